"""What the images say about each fitted digit: dots expected but not found, and
fingertips off the glove.

Not in the paper. A fit can only weigh the dots it was given: a finger fitted in the
wrong place, or left where the prediction put it while its dots were hidden, has a
posterior σ (:mod:`fitting.digits`) that says "unknown", not "wrong". The two images say
more. At the fitted pose, a dot of the digit's two distal links that faces a camera, lies
in its image and is not hidden behind another part of the glove must have been detected
there; and the fingertip must project onto the glove's silhouette in both images (a
hidden fingertip is behind the glove, so it projects onto the glove too). A right digit
explains its image: on the tuning seeds (``benchmarks/seeds.py``) the fingertip of the
true pose was never more than 3 px off the silhouette, and about 16 % of its expected
dots go undetected (merged, blurred, or hidden in ways the dot-splat occlusion test below
misses), against about 60 % for a digit whose fingertip is more than 10 mm off.

:func:`digit_image_evidence` computes both as a :class:`fitting.digits.DigitEvidence`,
which :func:`fitting.digits.digit_reports` turns into statuses.

Occlusion is tested against the glove's own dots, splatted into a depth grid of
``EvidenceParams.occlusion_px`` cells: a dot is hidden when a dot in its cell or a
neighbouring one is nearer the camera by more than ``occlusion_depth_m``. The dots are
about 5 mm apart, so the splats cover the glove's surface as a camera sees it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dotglove.focus import project
from fitting.digits import DigitEvidence
from handmodel import DIGITS, DotGloveError

Camera = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class EvidenceParams:
    """Tolerances of the image evidence.

    Attributes
    ----------
    found_px : float
        A dot expected in an image is found when a detection lies within this [px].
    min_facing_cos : float
        A dot is expected only when its normal faces the camera at least this much (the
        cosine of the angle to the line of sight): dots seen edge-on are seldom detected.
    occlusion_px : float
        Cell size of the occlusion grid [px].
    occlusion_depth_m : float
        A dot is hidden by a nearer one in its grid neighbourhood when that one is nearer
        by more than this [m] (dots of the same patch of glove are not).
    max_off_glove_px : float
        How far [px] from the glove silhouette is searched; farther reads as this.
    """

    found_px: float = 3.0
    min_facing_cos: float = 0.3
    occlusion_px: float = 4.0
    occlusion_depth_m: float = 0.008
    max_off_glove_px: float = 30.0

    def __post_init__(self) -> None:
        for name in ("found_px", "occlusion_px", "occlusion_depth_m", "max_off_glove_px"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0.0 < v < 1e3):
                raise DotGloveError(f"EvidenceParams.{name} must be in (0, 1000), got {v!r}")
        if not (isinstance(self.min_facing_cos, int | float) and -1 <= self.min_facing_cos < 1):
            raise DotGloveError(
                f"EvidenceParams.min_facing_cos must be in [-1, 1), got {self.min_facing_cos!r}"
            )


def hidden_dots(uv_px: np.ndarray, depth_m: np.ndarray, params: EvidenceParams) -> np.ndarray:
    """(M,) whether each projected dot is hidden by a nearer dot (see the module notes).

    ``uv_px`` (M, 2) [px] image points, ``depth_m`` (M,) [m] their depths; points with a
    non-finite coordinate hide nothing and count as hidden.
    """
    uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
    z = np.asarray(depth_m, dtype=float).reshape(-1)
    ok = np.all(np.isfinite(uv), axis=1) & np.isfinite(z) & (z > 0)
    out = ~ok
    if not np.any(ok):
        return out
    cell = np.floor(uv[ok] / params.occlusion_px).astype(np.int64)
    cell -= cell.min(axis=0) - 1  # a one-cell border for the neighbourhood
    shape = tuple(cell.max(axis=0) + 2)
    grid = np.full(shape, np.inf)
    np.minimum.at(grid, (cell[:, 0], cell[:, 1]), z[ok])
    near = grid.copy()
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            if du or dv:
                near[1:-1, 1:-1] = np.minimum(
                    near[1:-1, 1:-1], grid[1 + du : shape[0] - 1 + du, 1 + dv : shape[1] - 1 + dv]
                )
    out[ok] = near[cell[:, 0], cell[:, 1]] < z[ok] - params.occlusion_depth_m
    return out


def off_silhouette_px(
    uv_px: np.ndarray, mask: np.ndarray, box: Box | None, max_px: float
) -> np.ndarray:
    """(M,) distance [px] from each image point to the nearest glove pixel of ``mask``
    (H, W) bool, capped at ``max_px``; NaN where it cannot be told (outside the image or
    outside ``box``, the region the mask was computed in; None: the whole image)."""
    uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
    h, w = mask.shape
    x0, y0, x1, y1 = (0, 0, w, h) if box is None else box
    out = np.full(len(uv), np.nan)
    r = int(np.ceil(max_px))
    for i, (u, v) in enumerate(uv):
        if not (np.isfinite(u) and np.isfinite(v)):
            continue
        iu, iv = round(u), round(v)
        if not (x0 <= iu < x1 and y0 <= iv < y1):
            continue
        a, b = max(iv - r, 0), max(iu - r, 0)
        ys, xs = np.nonzero(mask[a : iv + r + 1, b : iu + r + 1])
        if ys.size == 0:
            out[i] = max_px
        else:
            out[i] = min(float(np.sqrt(np.min((ys + a - iv) ** 2 + (xs + b - iu) ** 2))), max_px)
    return out


def digit_image_evidence(
    xyz_cam_m: np.ndarray,
    normal_cam: np.ndarray,
    dot_digit: np.ndarray,
    tips_cam_m: np.ndarray,
    cameras: Sequence[Camera],
    image_size: tuple[int, int],
    detections_px: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    boxes: Sequence[Box | None],
    params: EvidenceParams | None = None,
    tip_dot: np.ndarray | None = None,
) -> DigitEvidence:
    """The image evidence of every digit at a fitted pose.

    Parameters
    ----------
    xyz_cam_m, normal_cam : (M, 3)
        Every glove dot at the pose [m] and its unit normal, left-camera frame.
    dot_digit : (M,) int
        Digit index (into DIGITS) of the dots that count as the digit's evidence (its two
        distal links), -1 for the rest (they only hide dots).
    tips_cam_m : (5, 3)
        Fingertips at the pose [m], DIGITS order.
    cameras : per camera (K, dist, R, t), ``x_cam = R x_left + t``
    image_size : (width, height) [px]
    detections_px : per camera (N, 2) [px], every dot detected in that image
    masks : per camera (H, W) bool, the glove silhouette
    boxes : per camera the region searched (x0, y0, x1, y1) [px], or None (whole image)
    params : EvidenceParams, optional
    tip_dot : (M,) bool, optional
        The evidence dots on a fingertip's link: counted again alone
        (``DigitEvidence.tip_expected`` / ``tip_missing``; None: not counted).

    Returns
    -------
    DigitEvidence
    """
    p = params or EvidenceParams()
    xyz = np.asarray(xyz_cam_m, dtype=float).reshape(-1, 3)
    nrm = np.asarray(normal_cam, dtype=float).reshape(-1, 3)
    digit = np.asarray(dot_digit, dtype=np.int64).reshape(-1)
    tips = np.asarray(tips_cam_m, dtype=float).reshape(-1, 3)
    n_cam = len(cameras)
    if not (len(detections_px) == len(masks) == len(boxes) == n_cam):
        raise DotGloveError(
            f"digit_image_evidence needs detections, masks and boxes per camera ({n_cam}), "
            f"got {len(detections_px)}, {len(masks)}, {len(boxes)}"
        )
    if nrm.shape != xyz.shape or digit.shape != (len(xyz),) or tips.shape != (len(DIGITS), 3):
        raise DotGloveError(
            f"digit_image_evidence needs xyz and normals (M, 3), dot_digit (M,) and tips "
            f"({len(DIGITS)}, 3); got {xyz.shape}, {nrm.shape}, {digit.shape}, {tips.shape}"
        )
    tip = np.zeros(len(xyz), dtype=bool) if tip_dot is None else np.asarray(tip_dot, dtype=bool)
    if tip.shape != digit.shape:
        raise DotGloveError(f"tip_dot must have shape {digit.shape}, got {tip.shape}")
    w, h = image_size
    expected = np.zeros(len(DIGITS), dtype=np.int64)
    missing = np.zeros(len(DIGITS), dtype=np.int64)
    tip_expected = np.zeros(len(DIGITS), dtype=np.int64)
    tip_missing = np.zeros(len(DIGITS), dtype=np.int64)
    off = np.full(len(DIGITS), np.nan)
    for camera, det, mask, box in zip(cameras, detections_px, masks, boxes, strict=True):
        _, _, R, t = camera
        centre = -np.asarray(R, dtype=float).T @ np.asarray(t, dtype=float).reshape(3)
        uv, z = project(xyz, camera)
        sight = centre - xyz
        cos = np.sum(nrm * sight, axis=1) / np.maximum(np.linalg.norm(sight, axis=1), 1e-9)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        exp = (digit >= 0) & inside & (cos > p.min_facing_cos) & ~hidden_dots(uv, z, p)
        det = np.asarray(det, dtype=float).reshape(-1, 2)
        found = np.zeros(len(xyz), dtype=bool)
        if len(det) and np.any(exp):
            d, _ = cKDTree(det).query(uv[exp], distance_upper_bound=p.found_px * (1 + 1e-9))
            found[exp] = d <= p.found_px
        expected += np.bincount(digit[exp], minlength=len(DIGITS))
        missing += np.bincount(digit[exp & ~found], minlength=len(DIGITS))
        tip_expected += np.bincount(digit[exp & tip], minlength=len(DIGITS))
        tip_missing += np.bincount(digit[exp & tip & ~found], minlength=len(DIGITS))
        tip_uv, _ = project(tips, camera)
        d_tip = off_silhouette_px(tip_uv, np.asarray(mask, dtype=bool), box, p.max_off_glove_px)
        off = np.fmax(off, d_tip)
    return DigitEvidence(expected, missing, off, tip_expected, tip_missing)


__all__ = [
    "EvidenceParams",
    "digit_image_evidence",
    "hidden_dots",
    "off_silhouette_px",
]
