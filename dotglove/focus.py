"""Where to look and what to identify once the hand is tracked (speed, not in the paper).

The paper extracts every image whole and identifies every dot from scratch each frame
(method.md §2, §5). Once the Kalman track holds, its prediction already says where the
hand is and which glove dot most detections are (tracking-by-fitting), so:

- **Regions of interest.** Each camera's dots are extracted only inside the box of the
  predicted dots' projections (:func:`hand_boxes`), grown per dot by its predicted
  position's uncertainty; the whole image is searched when there is no track, after a
  frame without an ``ok`` fit, every ``FocusOptions.full_every`` frames, so that a
  hand the prediction misses is found again, and when much of an image's glove-white
  lies outside its box (:func:`white_outside`: a second glove in view).
- **Identification where it is needed** (:func:`identify_nodes`). eq. (2) runs on the
  detections the prediction does not explain, and on a rotating sample of those it does
  (``sample_every``): the sample's confident labels are the votes that tell a wrong
  track (:func:`fitting.tracking.merge_labels`); every ``identify_full_every`` frames,
  and whenever the track is declared lost, all detections are identified.

The same projection tells whether a fitted hand explains the detections an image shows
(:func:`unexplained_dots`: two gloves' worth of dots make a frame ``lost``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from fitting.tracking import PredictedDots, predict_dots
from handmodel import DotGloveError

Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class FocusOptions:
    """When and how much of the images and dots the tracked pipeline looks at.

    Attributes
    ----------
    roi : bool
        Extract inside the predicted hand's box in each image while the track holds.
    full_every : int
        Search the whole images at least every this many frames (re-detection).
    margin_m : float
        Margin around each predicted dot [m], beyond ``margin_sigmas`` standard
        deviations of its predicted position: about two dot spacings, for the skin the
        rigid links do not model.
    margin_sigmas : float
    max_reach_m : float
        ``margin_sigmas`` σ is capped here [m]: a joint without dots keeps the
        information floor's variance (tens of rad²), whose linearised σ reaches far
        beyond what the joint's range allows; the periodic whole search finds such a
        digit's dots if it did move that far.
    margin_px : int
        Margin in the image [px] on top (centroid of a dot cut by the box edge).
    max_area_share : float
        A box covering more than this share of the image is replaced by the whole
        image (nothing to gain).
    white_level : int
        A pixel whose every channel is above this (0..255) is glove-white, for
        :func:`white_outside`.
    max_white_outside : float
        When more than this share of an image's glove-white pixels lie outside its box,
        that frame is searched whole: another glove (or the hand far from where it was
        predicted) is in view, which the box would hide from the check that a fit
        explains the images' dots. Measured on rendered takes (tuning seed 0, 4 motions ×
        20 frames, black and grey backgrounds): at most 0.000 for one glove; a second
        one 100 px beside the first, 0.24 (40 px beside, it is inside the box anyway).
    identify_subset : bool
        While the track holds, run eq. (2) only on the detections the prediction does
        not explain and on a sample of those it does.
    sample_every : int
        The sample: every this-many-th explained detection (rotating with the frame).
    identify_full_every : int
        Identify every detection at least every this many frames.
    """

    roi: bool = True
    full_every: int = 15
    margin_m: float = 0.010
    margin_sigmas: float = 3.0
    max_reach_m: float = 0.03
    margin_px: int = 4
    max_area_share: float = 0.8
    white_level: int = 160
    max_white_outside: float = 0.05
    identify_subset: bool = True
    sample_every: int = 4
    identify_full_every: int = 10

    def __post_init__(self) -> None:
        ints = {
            "full_every": (1, 10_000),
            "margin_px": (0, 10_000),
            "sample_every": (1, 10_000),
            "identify_full_every": (1, 10_000),
            "white_level": (0, 254),
        }
        for name, (lo, hi) in ints.items():
            v = getattr(self, name)
            if not (isinstance(v, int) and lo <= v <= hi):
                raise DotGloveError(
                    f"FocusOptions.{name} must be an int in [{lo}, {hi}], got {v!r}"
                )
        for name, hi in (
            ("margin_m", 0.2),
            ("margin_sigmas", 10.0),
            ("max_reach_m", 1.0),
            ("max_area_share", 1.0),
            ("max_white_outside", 1.0),
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0.0 <= v <= hi):
                raise DotGloveError(f"FocusOptions.{name} must be in [0, {hi}], got {v!r}")


def hand_boxes(
    pred: PredictedDots,
    cameras: tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], ...],
    image_size: tuple[int, int],
    options: FocusOptions,
) -> tuple[Box | None, ...]:
    """Per camera, the image box [px] that holds every predicted glove dot, with margins.

    Parameters
    ----------
    pred : PredictedDots
        Every glove dot's predicted position (left-camera frame [m]) and σ [m].
    cameras : tuple of (K, dist, R, t)
        Each camera's intrinsics, distortion and pose ``x_cam = R x_left + t`` [m].
    image_size : (width, height) [px]
    options : FocusOptions

    Returns
    -------
    tuple of (x0, y0, x1, y1) or None
        None where the whole image should be searched: a dot behind or too near the
        camera, or a box that covers most of the image anyway.
    """
    w, h = image_size
    xyz = np.asarray(pred.xyz_cam_m, dtype=float).reshape(-1, 3)
    out: list[Box | None] = []
    if len(xyz) == 0:
        return tuple(None for _ in cameras)
    spread = options.margin_sigmas * np.asarray(pred.sigma_m, dtype=float)
    reach = options.margin_m + np.minimum(spread, options.max_reach_m)
    for camera in cameras:
        uv, z = project(xyz, camera)
        if not np.all(z > 0.05):
            out.append(None)
            continue
        K = camera[0]
        m = 0.5 * (K[0, 0] + K[1, 1]) * reach / z + options.margin_px
        x0, y0 = np.min(uv - m[:, None], axis=0)
        x1, y1 = np.max(uv + m[:, None], axis=0)
        box = (
            max(int(np.floor(x0)), 0),
            max(int(np.floor(y0)), 0),
            min(int(np.ceil(x1)) + 1, w),
            min(int(np.ceil(y1)) + 1, h),
        )
        if not np.all(np.isfinite([x0, y0, x1, y1])) or box[2] <= box[0] or box[3] <= box[1]:
            out.append(None)
        elif (box[2] - box[0]) * (box[3] - box[1]) > options.max_area_share * w * h:
            out.append(None)
        else:
            out.append(box)
    return tuple(out)


def white_outside(image_bgr: np.ndarray, box: Box, level: int, step: int = 4) -> float:
    """The share of an image's glove-white pixels (every channel above ``level``) that lie
    outside ``box`` = (x0, y0, x1, y1) [px]; 0 without any. Counted on every ``step``-th
    row and column (a glove is hundreds of pixels; this costs about 0.1 ms at 720p)."""
    h, w = image_bgr.shape[:2]
    sw, sh = max(w // step, 1), max(h // step, 1)
    sample = cv2.resize(image_bgr, (sw, sh), interpolation=cv2.INTER_NEAREST)
    white = cv2.inRange(sample, (level + 1,) * 3, (255,) * 3)
    total = cv2.countNonZero(white)
    if total == 0:
        return 0.0
    # sample j is pixel floor(j s) (OpenCV's nearest): inside when x0 <= j s < x1
    x0, y0, x1, y1 = box
    j0, j1 = (max(math.ceil(c * sw / w), 0) for c in (x0, x1))
    i0, i1 = (max(math.ceil(c * sh / h), 0) for c in (y0, y1))
    inside = white[i0:i1, j0:j1]
    return 1.0 - (cv2.countNonZero(inside) if inside.size else 0) / total


def project(
    xyz_cam_m: np.ndarray, camera: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) image points [px] and (M,) depths [m] of left-camera points (M, 3) [m] in
    ``camera`` = (K, dist, R, t), ``x_cam = R x_left + t``."""
    K, dist, R, t = camera
    xyz = np.asarray(xyz_cam_m, dtype=float).reshape(-1, 3)
    R, t = np.asarray(R, dtype=float), np.asarray(t, dtype=float).reshape(3)
    x = xyz @ R.T + t
    z = x[:, 2]
    if len(xyz) == 0:
        return np.zeros((0, 2)), z
    if np.any(np.asarray(dist) != 0):
        K, dist = np.asarray(K, dtype=float), np.asarray(dist, dtype=float)
        uv = cv2.projectPoints(xyz, cv2.Rodrigues(R)[0], t, K, dist)[0].reshape(-1, 2)
    else:  # a pinhole: projectPoints costs more than this whole function otherwise
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = x[:, :2] / z[:, None] @ K[:2, :2].T + K[:2, 2]
    return uv, z


def unexplained_dots(
    xyz_cam_m: np.ndarray,
    uv_px: tuple[np.ndarray, ...],
    cameras: tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], ...],
    far_px: float,
) -> tuple[int, int]:
    """(most, of how many): over the images, the largest number of detections farther
    than ``far_px`` [px] from every glove dot ``xyz_cam_m`` (M, 3) [m] projected into
    that image, and that image's number of detections. ``uv_px``: per camera the
    detections (N, 2) [px] (an empty array leaves that image out)."""
    worst = (0, 0)
    for uv, camera in zip(uv_px, cameras, strict=True):
        if len(uv) == 0 or len(xyz_cam_m) == 0:
            continue
        proj, _ = project(xyz_cam_m, camera)
        # pruned at far_px (a neighbour at exactly far_px still explains the dot)
        d, _ = cKDTree(proj).query(uv, distance_upper_bound=np.nextafter(far_px, np.inf))
        far = int(np.count_nonzero(d > far_px))
        if far > worst[0]:
            worst = (far, len(uv))
    return worst


class Focus:
    """The schedule of one tracked stream: which frames are searched whole, which dots
    identified. Holds the counters; :class:`dotglove.pipeline.Pipeline` owns one.

    Parameters
    ----------
    options : FocusOptions
    cameras : tuple of (K, dist, R, t)
        As for :func:`hand_boxes`.
    image_size : (width, height) [px]
    """

    def __init__(
        self,
        options: FocusOptions,
        cameras: tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], ...],
        image_size: tuple[int, int],
    ) -> None:
        self.options = options
        self.cameras = cameras
        self.image_size = image_size
        self.since_full = 0  # frames since the images were last searched whole
        self.frames = 0  # frames identified

    def wants_boxes(self, tracked: bool) -> bool:
        """Whether the next frame may be searched in boxes (counts it; once per frame)."""
        o = self.options
        use = o.roi and tracked and self.since_full + 1 < o.full_every
        self.since_full = self.since_full + 1 if use else 0
        return use

    def boxes(self, pred: PredictedDots | None) -> tuple[Box | None, Box | None]:
        """Both images' boxes around ``pred`` ((None, None) unless both are usable)."""
        if pred is None:
            return (None, None)
        b = hand_boxes(pred, self.cameras, self.image_size, self.options)
        return (None, None) if b[0] is None or b[1] is None else (b[0], b[1])

    def checked(
        self, images: tuple[np.ndarray, np.ndarray], boxes: tuple[Box | None, Box | None]
    ) -> tuple[Box | None, Box | None]:
        """``boxes``, or (None, None) when an image shows much glove-white outside its box
        (``FocusOptions.max_white_outside``). Reads no state (stage 1 may call it)."""
        o = self.options
        if boxes[0] is None or boxes[1] is None:
            return (None, None)
        for image, box in zip(images, boxes, strict=True):
            if not (isinstance(image, np.ndarray) and image.ndim == 3):
                return (None, None)  # the extraction says what is wrong with it
            if white_outside(image, box, o.white_level) > o.max_white_outside:
                return (None, None)
        return boxes

    def boxes_job(
        self, peek, dt: float, hand, glove
    ) -> Callable[[], tuple[Box | None, Box | None]]:
        """:meth:`boxes` as a job for another thread: ``peek`` is a frozen prediction
        (:meth:`fitting.tracker.HandTracker.frozen_peek`), ``dt`` [s] how far ahead."""

        def job() -> tuple[Box | None, Box | None]:
            pred = peek(dt)
            return self.boxes(None if pred is None else predict_dots(hand, glove, *pred))

        return job

    def nodes(self, explained: np.ndarray | None) -> np.ndarray | None:
        """The dots eq. (2) should score this frame (None: all); counts the frame.

        ``explained`` (N,) bool: the dots the prediction labels (None: no prediction).
        """
        frame, self.frames = self.frames, self.frames + 1
        o = self.options
        if explained is None or not o.identify_subset or frame % o.identify_full_every == 0:
            return None
        return identify_nodes(explained, frame, o.sample_every)


def identify_nodes(explained: np.ndarray, frame: int, every: int) -> np.ndarray:
    """(N,) the detections to identify: all unexplained ones and a rotating sample.

    ``explained`` (N,) bool marks the detections the prediction labels; of those, the
    ones at positions ``k`` with ``k % every == frame % every`` (in their order) are
    sampled, so that ``every`` consecutive frames cover all of them.
    """
    explained = np.asarray(explained, dtype=bool).reshape(-1)
    rank = np.cumsum(explained) - 1
    return ~explained | (rank % every == frame % every)


__all__ = [
    "Focus",
    "FocusOptions",
    "hand_boxes",
    "identify_nodes",
    "project",
    "unexplained_dots",
    "white_outside",
]
