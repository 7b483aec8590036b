"""Stereo calibration from chessboard pairs, and a calibration health check of a take.

``dotglove calibrate PAIRS --board 9x6 --square-mm 25 --out rig.yaml`` detects the board
with sub-pixel corners in left/right image pairs, calibrates each camera
(``cv2.calibrateCamera``) on every image where that camera saw the board, then the pair
(``cv2.stereoCalibrate``, intrinsics fixed unless ``--refine``) on the pairs where both
did, and writes the rig YAML of the take format (:func:`synth.rig.save_rig`). It refuses,
with the reason and without writing anything, when too few pairs are usable, when only one
camera ever saw the board, when image sizes differ, or when the reprojection error is above
``--max-rms`` (unless ``--force``).

``dotglove rig check TAKE`` measures the epipolar error of the take's own detected dots
under the take's rig: a rig that no longer fits the cameras shows up as a median error of
several pixels, which breaks the stereo matching (its band is 1.5 px).
"""

from __future__ import annotations

import argparse
import glob
import json
import logging
import math
import re
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from handmodel.errors import DotGloveError
from synth.rig import StereoRig, save_rig

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
#: ``rig check`` verdicts by median epipolar error [px]; identify's band is 1.5 px.
GOOD_MEDIAN_PX = 0.5
MARGINAL_MEDIAN_PX = 1.0
MIN_CHECK_MATCHES = 20

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
_DETECT_FLAGS = (
    cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
)


class CalibrationError(DotGloveError, ValueError):
    """Calibration refused (too few boards, mismatched images, high error) or bad input."""


# --------------------------------------------------------------------------- the board


@dataclass(frozen=True)
class BoardSpec:
    """A chessboard target.

    Attributes
    ----------
    cols, rows : int
        Inner corners per row and per column (OpenCV's ``patternSize``); they must differ
        so that the board's orientation is unambiguous.
    square_m : float
        Side of a printed square [m] (measure it on the print).
    """

    cols: int
    rows: int
    square_m: float

    def __post_init__(self) -> None:
        if not all(isinstance(v, int) and v >= 3 for v in (self.cols, self.rows)):
            raise CalibrationError(
                f"the board needs at least 3x3 inner corners, got {self.cols!r}x{self.rows!r}"
            )
        if self.cols == self.rows:
            raise CalibrationError(
                f"a square board ({self.cols}x{self.rows} inner corners) has an ambiguous "
                "orientation; use one with different counts, e.g. 9x6"
            )
        if not (isinstance(self.square_m, int | float) and math.isfinite(self.square_m)):
            raise CalibrationError(f"square size must be a number, got {self.square_m!r}")
        if not 0.001 <= self.square_m <= 1.0:
            raise CalibrationError(
                f"square size must be between 1 mm and 1 m, got {self.square_m * 1e3:g} mm"
            )

    @classmethod
    def parse(cls, board: str, square_mm: float) -> BoardSpec:
        """``"9x6"`` and the square side [mm] -> BoardSpec."""
        m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", board)
        if m is None:
            raise CalibrationError(
                f"--board must be COLSxROWS inner corners such as 9x6, got {board!r}"
            )
        return cls(int(m.group(1)), int(m.group(2)), float(square_mm) * 1e-3)

    @property
    def pattern(self) -> tuple[int, int]:
        """OpenCV ``patternSize`` ``(cols, rows)``."""
        return self.cols, self.rows

    def object_points_m(self) -> np.ndarray:
        """Inner corners in the board frame, (cols*rows, 3) float32 [m], row by row."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        xy = np.column_stack([i.ravel(), j.ravel()]) * self.square_m
        return np.column_stack([xy, np.zeros(len(xy))]).astype(np.float32)

    def describe(self) -> str:
        """E.g. ``"9x6 inner corners, 25 mm squares"``."""
        return f"{self.cols}x{self.rows} inner corners, {self.square_m * 1e3:g} mm squares"


def detect_board(image_bgr: np.ndarray, board: BoardSpec) -> np.ndarray | None:
    """Sub-pixel inner corners of the board in an image, or None when it is not found.

    Uses ``cv2.findChessboardCorners`` and ``cv2.cornerSubPix`` (on rendered boards
    ``findChessboardCornersSB`` was less accurate, about 0.1 px against 0.05 px, and
    slower). The corners are ordered so that the
    first is the upper-left one in the image, which keeps the order of a left and a right
    view of the same board the same.

    Parameters
    ----------
    image_bgr : (H, W, 3) or (H, W) uint8
    board : BoardSpec

    Returns
    -------
    (cols*rows, 2) float32 [px] or None
    """
    grey = image_bgr if image_bgr.ndim == 2 else cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
    ok, corners = cv2.findChessboardCorners(grey, board.pattern, flags=_DETECT_FLAGS)
    if not ok:
        return None
    c = corners.reshape(board.rows, board.cols, 2)
    # Window of about a third of the corner spacing: large enough for accuracy, small
    # enough not to reach the neighbouring corners.
    spacing = np.min(np.linalg.norm(np.diff(c, axis=1), axis=2))
    half = int(np.clip(spacing / 3.0, 2, 11))
    corners = cv2.cornerSubPix(grey, corners, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    c = corners.reshape(-1, 2).astype(np.float32)
    if (c[-1] - c[0]).sum() < 0:
        c = c[::-1].copy()
    return c


# --------------------------------------------------------------------------- pairs


@dataclass(frozen=True, eq=False)
class StereoImages:
    """One left/right image pair to calibrate from.

    Attributes
    ----------
    name : str
        How to name the pair in messages (file stem or ``frame N``).
    left, right : (H, W, 3) uint8
        BGR images.
    """

    name: str
    left: np.ndarray
    right: np.ndarray


def _images_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def _expand(pattern: str) -> list[Path]:
    p = Path(pattern)
    if p.is_dir():
        return _images_in(p)
    return sorted(Path(f) for f in glob.glob(pattern) if Path(f).suffix.lower() in IMAGE_SUFFIXES)


def _read(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise CalibrationError(f"cannot read image {str(path)!r}")
    return img


def _image_pairs(left: list[Path], right: list[Path], what: str) -> Iterator[StereoImages]:
    if not left or not right:
        raise CalibrationError(
            f"{what}: found {len(left)} left and {len(right)} right images "
            f"(extensions {', '.join(IMAGE_SUFFIXES)})"
        )
    if len(left) != len(right):
        raise CalibrationError(
            f"{what}: {len(left)} left images but {len(right)} right images; pairs are "
            "matched by sorted file name, so both cameras need the same number"
        )
    for lp, rp in zip(left, right, strict=True):
        yield StereoImages(
            lp.stem if lp.stem == rp.stem else f"{lp.name}|{rp.name}", _read(lp), _read(rp)
        )


def _video_frames(path: Path, stride: int) -> Iterator[tuple[int, np.ndarray]]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise CalibrationError(f"cannot open video {str(path)!r}")
    try:
        i = 0
        while True:
            ok, img = cap.read()
            if not ok or img is None:
                return
            if i % stride == 0:
                yield i, img
            i += 1
    finally:
        cap.release()


def _video_pairs(left: Path, right: Path | None, stride: int) -> Iterator[StereoImages]:
    if right is None:  # side by side: left | right
        for i, img in _video_frames(left, stride):
            w = img.shape[1] // 2
            yield StereoImages(f"frame {i}", img[:, :w].copy(), img[:, w : 2 * w].copy())
        return
    for (i, lf), (_, rf) in zip(
        _video_frames(left, stride), _video_frames(right, stride), strict=False
    ):
        yield StereoImages(f"frame {i}", lf, rf)


def iter_pairs(paths: Sequence[str], stride: int = 1) -> Iterator[StereoImages]:
    """The stereo pairs named on the command line.

    Parameters
    ----------
    paths : sequence of str
        One of: a folder with ``left/`` and ``right/`` image folders (or ``left.mp4`` and
        ``right.mp4``, or ``stereo.mp4``, as in a take); a side-by-side video (left half,
        right half); two globs or folders (left images, right images), paired by sorted
        name; two videos.
    stride : int
        Use every ``stride``-th frame of a video (images are all used).

    Yields
    ------
    StereoImages
    """
    if not (isinstance(stride, int) and stride >= 1):
        raise CalibrationError(f"--stride must be a positive integer, got {stride!r}")
    paths = list(paths)
    if len(paths) == 1:
        root = Path(paths[0])
        if root.is_dir():
            if (root / "left").is_dir() and (root / "right").is_dir():
                yield from _image_pairs(
                    _images_in(root / "left"), _images_in(root / "right"), f"folder {str(root)!r}"
                )
            elif (root / "left.mp4").is_file() and (root / "right.mp4").is_file():
                yield from _video_pairs(root / "left.mp4", root / "right.mp4", stride)
            elif (root / "stereo.mp4").is_file():
                yield from _video_pairs(root / "stereo.mp4", None, stride)
            else:
                raise CalibrationError(
                    f"folder {str(root)!r} has neither left/ and right/ image folders nor "
                    "left.mp4 and right.mp4 nor stereo.mp4"
                )
        elif root.is_file() and root.suffix.lower() in VIDEO_SUFFIXES:
            yield from _video_pairs(root, None, stride)
        else:
            raise CalibrationError(
                f"PAIRS {paths[0]!r} is not a folder or a side-by-side video; give a folder "
                "with left/ and right/, a video, or two globs (left, right)"
            )
    elif len(paths) == 2:
        a, b = (Path(p) for p in paths)
        if a.is_file() and b.is_file() and a.suffix.lower() in VIDEO_SUFFIXES:
            yield from _video_pairs(a, b, stride)
        else:
            yield from _image_pairs(
                _expand(paths[0]), _expand(paths[1]), f"globs {paths[0]!r} and {paths[1]!r}"
            )
    else:
        raise CalibrationError(
            f"PAIRS takes one folder or video, or two globs (left, right); got {len(paths)} "
            "arguments (quote globs so the shell does not expand them)"
        )


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class CalibrationOptions:
    """Options of :func:`calibrate_stereo`.

    Attributes
    ----------
    min_pairs : int
        Fewest pairs with the board seen by both cameras.
    max_rms_px : float
        Largest accepted RMS reprojection error [px] of either camera or the pair.
    force : bool
        Write the rig even when the RMS error is above ``max_rms_px``.
    fix_k3 : bool
        Hold the radial coefficient k3 at zero (for lenses of little distortion).
    refine : bool
        Let the stereo step refine the intrinsics too (default: keep them fixed).
    """

    min_pairs: int = 10
    max_rms_px: float = 1.0
    force: bool = False
    fix_k3: bool = False
    refine: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.min_pairs, int) and self.min_pairs >= 3):
            raise CalibrationError(f"--min-pairs must be an integer >= 3, got {self.min_pairs!r}")
        if not (isinstance(self.max_rms_px, int | float) and self.max_rms_px > 0):
            raise CalibrationError(f"--max-rms must be positive [px], got {self.max_rms_px!r}")


@dataclass(frozen=True)
class ViewError:
    """RMS reprojection error of one pair after stereo calibration.

    Attributes
    ----------
    name : str
    left_px, right_px : float
        RMS over the pair's corners in each image [px].
    """

    name: str
    left_px: float
    right_px: float

    @property
    def worst_px(self) -> float:
        """The larger of the two [px]."""
        return max(self.left_px, self.right_px)


@dataclass(frozen=True)
class CalibrationReport:
    """What the calibration found; ``to_dict`` is the JSON report.

    Attributes
    ----------
    board : str
    image_size : (int, int)
        ``(width, height)`` [px].
    n_pairs : int
        Pairs read.
    n_left, n_right, n_both : int
        Pairs with the board found in the left image, the right image, both.
    failed : tuple of (str, str)
        ``(pair name, reason)`` of the pairs not used by the stereo step.
    rms_left_px, rms_right_px, rms_stereo_px : float
        RMS reprojection errors [px] of each camera's calibration and of the pair.
    focal_left_px, focal_right_px : float
        Mean of fx and fy [px].
    baseline_mm : float
        Distance between the optical centres [mm].
    rotation_deg : float
        Angle of the rotation between the cameras [deg].
    rectified_row_error_px : float
        Median vertical offset [px] of the corresponding corners after rectification.
    views : tuple of ViewError
        Per pair used by the stereo step.
    worst_views : tuple of str
        Names of the (up to) three pairs of largest error, worst first.
    forced : bool
        The RMS error exceeded the threshold and ``force`` wrote the rig anyway.
    """

    board: str
    image_size: tuple[int, int]
    n_pairs: int
    n_left: int
    n_right: int
    n_both: int
    failed: tuple[tuple[str, str], ...]
    rms_left_px: float
    rms_right_px: float
    rms_stereo_px: float
    focal_left_px: float
    focal_right_px: float
    baseline_mm: float
    rotation_deg: float
    rectified_row_error_px: float
    views: tuple[ViewError, ...] = field(repr=False)
    worst_views: tuple[str, ...]
    forced: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (errors rounded to 1e-4 px)."""
        d = asdict(self)
        d["failed"] = [{"pair": n, "reason": r} for n, r in self.failed]
        d["views"] = [
            {"pair": v.name, "left_px": round(v.left_px, 4), "right_px": round(v.right_px, 4)}
            for v in self.views
        ]
        for k, v in d.items():
            if isinstance(v, float):
                d[k] = round(v, 4)
        d["image_size"] = list(self.image_size)
        d["worst_views"] = list(self.worst_views)
        return d

    def summary(self) -> str:
        """A few lines for a person."""
        lines = [
            f"board: {self.board}; images {self.image_size[0]}x{self.image_size[1]} px",
            f"boards found: left {self.n_left}/{self.n_pairs}, right {self.n_right}/"
            f"{self.n_pairs}, both {self.n_both}/{self.n_pairs}",
            f"RMS reprojection error: left {self.rms_left_px:.3f} px, right "
            f"{self.rms_right_px:.3f} px, stereo {self.rms_stereo_px:.3f} px",
            f"focal length: left {self.focal_left_px:.1f} px, right {self.focal_right_px:.1f} px",
            f"baseline {self.baseline_mm:.2f} mm, rotation between cameras "
            f"{self.rotation_deg:.3f} deg",
            f"rectified rows: median offset {self.rectified_row_error_px:.3f} px",
        ]
        if self.worst_views:
            worst = {v.name: v for v in self.views}
            lines.append(
                "worst pairs: "
                + ", ".join(f"{n} ({worst[n].worst_px:.3f} px)" for n in self.worst_views)
            )
        if self.failed:
            lines.append(f"unused pairs ({len(self.failed)}): " + _list_failed(self.failed))
        if self.forced:
            lines.append("WARNING: RMS error above --max-rms; written because of --force")
        return "\n".join(lines)


@dataclass(frozen=True, eq=False)
class Calibration:
    """A calibrated rig, its report and one pair (with corners) for the pictures.

    Attributes
    ----------
    rig : StereoRig
    report : CalibrationReport
    preview : StereoImages
        The pair of lowest error.
    corners_left_px, corners_right_px : (cols*rows, 2) float32
        Detected corners of ``preview`` [px].
    """

    rig: StereoRig
    report: CalibrationReport
    preview: StereoImages
    corners_left_px: np.ndarray
    corners_right_px: np.ndarray


def _list_failed(failed: Sequence[tuple[str, str]], limit: int = 12) -> str:
    text = ", ".join(f"{n} ({r})" for n, r in failed[:limit])
    return text + (f", … and {len(failed) - limit} more" if len(failed) > limit else "")


# --------------------------------------------------------------------------- calibration


@dataclass
class _Detections:
    size: tuple[int, int] | None = None
    n_pairs: int = 0
    left: list[np.ndarray] = field(default_factory=list)
    right: list[np.ndarray] = field(default_factory=list)
    both: list[tuple[str, np.ndarray, np.ndarray]] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    images: dict[str, StereoImages] = field(default_factory=dict)


def _detect_all(pairs: Iterable[StereoImages], board: BoardSpec) -> _Detections:
    d = _Detections()
    for pair in pairs:
        hl, wl = pair.left.shape[:2]
        hr, wr = pair.right.shape[:2]
        if (wl, hl) != (wr, hr):
            raise CalibrationError(
                f"pair {pair.name}: the left image is {wl}x{hl} px but the right one "
                f"{wr}x{hr} px; both cameras must deliver the same image size"
            )
        if d.size is None:
            d.size = (wl, hl)
        elif d.size != (wl, hl):
            raise CalibrationError(
                f"pair {pair.name} is {wl}x{hl} px but earlier pairs are "
                f"{d.size[0]}x{d.size[1]} px; calibrate one resolution at a time"
            )
        d.n_pairs += 1
        cl, cr = detect_board(pair.left, board), detect_board(pair.right, board)
        if cl is not None:
            d.left.append(cl)
        if cr is not None:
            d.right.append(cr)
        if cl is not None and cr is not None:
            d.both.append((pair.name, cl, cr))
            d.images[pair.name] = pair
        else:
            where = (
                "both images"
                if cl is None and cr is None
                else ("left image" if cl is None else "right image")
            )
            d.failed.append((pair.name, f"no board in the {where}"))
        log.debug("pair %s: left %s, right %s", pair.name, cl is not None, cr is not None)
    return d


def _check_counts(d: _Detections, board: BoardSpec, min_pairs: int) -> None:
    if d.n_pairs == 0:
        raise CalibrationError("no image pairs to calibrate from")
    if len(d.both) >= min_pairs:
        return
    for cam, mine, other in (("left", d.left, d.right), ("right", d.right, d.left)):
        if mine and not other:
            o = "right" if cam == "left" else "left"
            raise CalibrationError(
                f"the board ({board.describe()}) was found in the {cam} camera only "
                f"({len(mine)} of {d.n_pairs} images) and never in the {o} one: check the "
                f"{o} images (focus, exposure, the whole board in view) and the --board size"
            )
    if not d.left and not d.right:
        raise CalibrationError(
            f"the board ({board.describe()}) was not found in any of the {d.n_pairs} pairs: "
            "check --board (inner corners, not squares) and that the whole board is in view"
        )
    raise CalibrationError(
        f"only {len(d.both)} of {d.n_pairs} pairs show the board in both images, at least "
        f"{min_pairs} are needed (--min-pairs); failed: {_list_failed(d.failed)}"
    )


def _rectified_row_error(rig: StereoRig, both: list[tuple[str, np.ndarray, np.ndarray]]) -> float:
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
        rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, rig.image_size, rig.R, rig.T
    )
    cl = np.concatenate([c for _, c, _ in both]).reshape(-1, 1, 2).astype(np.float64)
    cr = np.concatenate([c for _, _, c in both]).reshape(-1, 1, 2).astype(np.float64)
    yl = cv2.undistortPoints(cl, rig.K_left, rig.dist_left, R=R1, P=P1).reshape(-1, 2)[:, 1]
    yr = cv2.undistortPoints(cr, rig.K_right, rig.dist_right, R=R2, P=P2).reshape(-1, 2)[:, 1]
    return float(np.median(np.abs(yl - yr)))


def calibrate_stereo(
    pairs: Iterable[StereoImages], board: BoardSpec, options: CalibrationOptions | None = None
) -> Calibration:
    """Calibrate a stereo pair from chessboard views.

    Parameters
    ----------
    pairs : iterable of StereoImages
        E.g. :func:`iter_pairs`.
    board : BoardSpec
    options : CalibrationOptions, optional

    Returns
    -------
    Calibration

    Raises
    ------
    CalibrationError
        Image sizes differ (within a pair or between pairs); fewer than
        ``options.min_pairs`` pairs show the board in both images (naming the failed
        pairs); the board was found by one camera only; the RMS reprojection error exceeds
        ``options.max_rms_px`` and ``options.force`` is false (naming the worst pairs).
    """
    opt = CalibrationOptions() if options is None else options
    d = _detect_all(pairs, board)
    _check_counts(d, board, opt.min_pairs)
    size = d.size
    if size is None:  # unreachable after _check_counts; keeps the type narrow
        raise CalibrationError("no image pairs to calibrate from")
    obj = board.object_points_m()
    flags = cv2.CALIB_FIX_K3 if opt.fix_k3 else 0

    intr = {}
    for cam, corners in (("left", d.left), ("right", d.right)):
        rms, K, D, _, _ = cv2.calibrateCamera(
            [obj] * len(corners), corners, size, None, None, flags=flags
        )
        intr[cam] = (float(rms), K, D.reshape(-1)[:5])
        log.info("%s camera: %d views, RMS %.3f px", cam, len(corners), rms)

    names = [n for n, _, _ in d.both]
    stereo_flags = (
        (cv2.CALIB_USE_INTRINSIC_GUESS | flags) if opt.refine else cv2.CALIB_FIX_INTRINSIC
    )
    rms, K1, D1, K2, D2, R, T, _, _, _, _, per_view = cv2.stereoCalibrateExtended(
        [obj] * len(names),
        [c for _, c, _ in d.both],
        [c for _, _, c in d.both],
        intr["left"][1].copy(),
        intr["left"][2].copy(),
        intr["right"][1].copy(),
        intr["right"][2].copy(),
        size,
        np.eye(3),
        np.zeros((3, 1)),
        flags=stereo_flags,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-9),
    )
    rig = StereoRig(K1, D1.reshape(-1)[:5], K2, D2.reshape(-1)[:5], R, T.reshape(3), size)
    views = tuple(
        ViewError(n, float(e[0]), float(e[1])) for n, e in zip(names, per_view, strict=True)
    )
    ranked = sorted(views, key=lambda v: -v.worst_px)
    rms_left, rms_right = intr["left"][0], intr["right"][0]
    worst_rms = max(rms_left, rms_right, float(rms))
    forced = worst_rms > opt.max_rms_px
    if forced and not opt.force:
        raise CalibrationError(
            f"RMS reprojection error {worst_rms:.3f} px (left {rms_left:.3f}, right "
            f"{rms_right:.3f}, stereo {float(rms):.3f}) is above --max-rms "
            f"{opt.max_rms_px:g} px; worst pairs: "
            + ", ".join(f"{v.name} ({v.worst_px:.2f} px)" for v in ranked[:5])
            + "; remove them (blur, motion, unsynchronised frames) or pass --force"
        )
    rvec, _ = cv2.Rodrigues(rig.R)
    report = CalibrationReport(
        board=board.describe(),
        image_size=size,
        n_pairs=d.n_pairs,
        n_left=len(d.left),
        n_right=len(d.right),
        n_both=len(d.both),
        failed=tuple(d.failed),
        rms_left_px=rms_left,
        rms_right_px=rms_right,
        rms_stereo_px=float(rms),
        focal_left_px=float(0.5 * (rig.K_left[0, 0] + rig.K_left[1, 1])),
        focal_right_px=float(0.5 * (rig.K_right[0, 0] + rig.K_right[1, 1])),
        baseline_mm=rig.baseline_m * 1e3,
        rotation_deg=float(np.rad2deg(np.linalg.norm(rvec))),
        rectified_row_error_px=_rectified_row_error(rig, d.both),
        views=views,
        worst_views=tuple(v.name for v in ranked[:3]),
        forced=forced,
    )
    best = ranked[-1].name
    _, cl, cr = next(b for b in d.both if b[0] == best)
    return Calibration(rig, report, d.images[best], cl, cr)


# --------------------------------------------------------------------------- pictures


def corners_picture(calib: Calibration, board: BoardSpec) -> np.ndarray:
    """Side-by-side BGR picture of the preview pair with its detected corners drawn."""
    out = []
    for img, c in (
        (calib.preview.left, calib.corners_left_px),
        (calib.preview.right, calib.corners_right_px),
    ):
        im = img.copy()
        cv2.drawChessboardCorners(im, board.pattern, c.reshape(-1, 1, 2), True)
        out.append(im)
    pic = np.hstack(out)
    _label(pic, f"detected corners, pair {calib.preview.name}")
    return pic


def rectified_picture(
    rig: StereoRig, left_bgr: np.ndarray, right_bgr: np.ndarray, line_step_px: int = 32
) -> np.ndarray:
    """The pair as recorded (top) and rectified (bottom), with horizontal lines.

    After rectification a point of the scene lies on the same row in both images: the
    lines let a person see whether rows line up.

    Parameters
    ----------
    rig : StereoRig
    left_bgr, right_bgr : (H, W, 3) uint8
    line_step_px : int
        Spacing of the lines [px].

    Returns
    -------
    (2H, 2W, 3) uint8
    """
    size = rig.image_size
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
        rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, size, rig.R, rig.T, alpha=0
    )
    rect = []
    for img, K, D, Rr, P in (
        (left_bgr, rig.K_left, rig.dist_left, R1, P1),
        (right_bgr, rig.K_right, rig.dist_right, R2, P2),
    ):
        mx, my = cv2.initUndistortRectifyMap(K, D, Rr, P, size, cv2.CV_32FC1)
        rect.append(cv2.remap(img, mx, my, cv2.INTER_LINEAR))
    rows = []
    for pair, label in (((left_bgr, right_bgr), "as recorded"), (tuple(rect), "rectified")):
        pic = np.hstack(pair).copy()
        for y in range(line_step_px // 2, pic.shape[0], line_step_px):
            cv2.line(pic, (0, y), (pic.shape[1] - 1, y), (0, 200, 0), 1, cv2.LINE_AA)
        cv2.line(pic, (size[0], 0), (size[0], pic.shape[0] - 1), (0, 0, 255), 2)
        _label(pic, label)
        rows.append(pic)
    return np.vstack(rows)


def _label(pic: np.ndarray, text: str) -> None:
    cv2.putText(pic, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(pic, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)


def write_report(calib: Calibration, board: BoardSpec, folder: str | Path) -> list[Path]:
    """Write ``report.json``, ``calibrate_corners.png`` and ``calibrate_rectified.png``."""
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    paths = [root / "report.json", root / "calibrate_corners.png", root / "calibrate_rectified.png"]
    paths[0].write_text(json.dumps(calib.report.to_dict(), indent=1) + "\n", encoding="utf-8")
    pics = (
        corners_picture(calib, board),
        rectified_picture(calib.rig, calib.preview.left, calib.preview.right),
    )
    for path, pic in zip(paths[1:], pics, strict=True):
        if not cv2.imwrite(str(path), pic):
            raise CalibrationError(f"cannot write {str(path)!r}")
    return paths


# --------------------------------------------------------------------------- rig check


@dataclass(frozen=True)
class RigCheck:
    """Epipolar consistency of a take's detected dots with its rig.

    Attributes
    ----------
    n_frames : int
        Frames examined.
    n_dots_left, n_dots_right : int
        Dots detected over those frames in each camera.
    n_matches : int
        Unambiguous left/right dot pairs (same hue, plausible depth, nearest to the
        epipolar line by a clear margin).
    median_px, p90_px : float
        Median and 90th percentile of their distance from the epipolar line [px]
        (NaN without matches).
    verdict : str
        ``"good"``, ``"marginal"``, ``"bad"`` or ``"inconclusive"`` (too few matches).

    Notes
    -----
    Only errors across the epipolar lines show: a rotation about the baseline-normal axis
    (yaw, for a horizontal pair) or a wrong baseline length moves dots along their lines
    and changes depths, not this figure. With a badly wrong rig some matches are wrong
    pairs that happen to lie near the line, so the median is then a lower bound and
    ``n_matches`` drops.
    """

    n_frames: int
    n_dots_left: int
    n_dots_right: int
    n_matches: int
    median_px: float
    p90_px: float
    verdict: str

    @property
    def ok(self) -> bool:
        """Whether the rig is fit for dot matching (good or marginal)."""
        return self.verdict in ("good", "marginal")

    def summary(self) -> str:
        """The verdict line and the figures behind it."""
        head = {
            "good": "rig OK: the dots lie on their epipolar lines",
            "marginal": "rig MARGINAL: matching works but a recalibration would help",
            "bad": "rig BAD: the dots miss their epipolar lines; recalibrate "
            "(dotglove calibrate) or check that this rig.yaml belongs to these cameras",
            "inconclusive": f"rig check INCONCLUSIVE: fewer than {MIN_CHECK_MATCHES} dot "
            "matches (is the glove in view of both cameras?)",
        }[self.verdict]
        return (
            f"{head}\nepipolar error: median {self.median_px:.3f} px, 90th percentile "
            f"{self.p90_px:.3f} px over {self.n_matches} matched dots in {self.n_frames} "
            f"frames ({self.n_dots_left} left, {self.n_dots_right} right dots); good below "
            f"{GOOD_MEDIAN_PX} px, bad above {MARGINAL_MEDIAN_PX} px"
        )


def _triangulate(xl: np.ndarray, xr: np.ndarray, R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Linear triangulation (OpenCV) of normalised points, (N, 3) in the left frame [m]."""
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([R, T.reshape(3, 1)])
    X = cv2.triangulatePoints(P1, P2, xl.T.astype(np.float64), xr.T.astype(np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (X[:3] / X[3]).T


def epipolar_matches(
    uv_left_px: np.ndarray,
    hue_left_deg: np.ndarray,
    uv_right_px: np.ndarray,
    hue_right_deg: np.ndarray,
    rig: StereoRig,
    *,
    band_px: float = 25.0,
    hue_gate_deg: float = 15.0,
    depth_m: tuple[float, float] = (0.1, 3.0),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unambiguous nearest epipolar matches of dots, and their epipolar error.

    A right dot is a candidate of a left dot when their circular hue difference is below
    ``hue_gate_deg``, it lies within ``band_px`` of the left dot's epipolar line and the
    pair triangulates within ``depth_m`` in front of both cameras. A left dot keeps its
    nearest candidate when the second nearest is at least twice as far plus 1 px, and the
    right dot is claimed by no other left dot. The band is wide on purpose: a bad rig
    must still yield matches, whose error then shows.

    Parameters
    ----------
    uv_left_px, uv_right_px : (N, 2), (M, 2) float
        Detected (distorted) dot centroids [px].
    hue_left_deg, hue_right_deg : (N,), (M,) float
        Their hues [deg].
    rig : StereoRig
    band_px, hue_gate_deg : float
        Candidate gates [px], [deg].
    depth_m : (float, float)
        Plausible depth range [m].

    Returns
    -------
    il, ir : (K,) int64
        Indices of the matched left and right dots.
    err_px : (K,) float64
        Distance of the right dot from the left dot's epipolar line [px], on undistorted
        coordinates scaled by the right camera's focal length.
    """
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    uvl = np.asarray(uv_left_px, np.float64).reshape(-1, 2)
    uvr = np.asarray(uv_right_px, np.float64).reshape(-1, 2)
    if len(uvl) == 0 or len(uvr) == 0:
        return empty
    xl = cv2.undistortPoints(uvl.reshape(-1, 1, 2), rig.K_left, rig.dist_left).reshape(-1, 2)
    xr = cv2.undistortPoints(uvr.reshape(-1, 1, 2), rig.K_right, rig.dist_right).reshape(-1, 2)
    t = rig.T
    E = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ rig.R
    lines = np.column_stack([xl, np.ones(len(xl))]) @ E.T
    lines /= np.hypot(lines[:, 0], lines[:, 1])[:, None]
    f_right = 0.5 * (rig.K_right[0, 0] + rig.K_right[1, 1])
    epi = np.abs(lines[:, :2] @ xr.T + lines[:, 2:3]) * f_right  # (N, M) [px]
    dh = np.abs(
        (np.asarray(hue_left_deg)[:, None] - np.asarray(hue_right_deg)[None, :] + 180.0) % 360.0
        - 180.0
    )
    il, ir = np.nonzero((epi <= band_px) & (dh < hue_gate_deg))
    if il.size == 0:
        return empty
    X = _triangulate(xl[il], xr[ir], rig.R, rig.T)
    z_right = X @ rig.R[2] + rig.T[2]
    ok = (X[:, 2] >= depth_m[0]) & (X[:, 2] <= depth_m[1]) & (z_right > 0)
    cand = np.full(epi.shape, np.inf)
    cand[il[ok], ir[ok]] = epi[il[ok], ir[ok]]
    if cand.shape[1] >= 2:
        two = np.partition(cand, 1, axis=1)[:, :2]
    else:
        two = np.column_stack([cand[:, 0], np.full(len(cand), np.inf)])
    best = np.argmin(cand, axis=1)
    keep = np.isfinite(two[:, 0]) & (two[:, 1] >= 2.0 * two[:, 0] + 1.0)
    il = np.nonzero(keep)[0]
    ir = best[keep]
    claimed = np.bincount(ir, minlength=len(uvr))
    unique = claimed[ir] == 1
    il, ir = il[unique], ir[unique]
    return il.astype(np.int64), ir.astype(np.int64), epi[il, ir]


def _verdict(n: int, median_px: float) -> str:
    if n < MIN_CHECK_MATCHES:
        return "inconclusive"
    if median_px <= GOOD_MEDIAN_PX:
        return "good"
    return "marginal" if median_px <= MARGINAL_MEDIAN_PX else "bad"


def check_rig(take: Any, rig: StereoRig | None = None, max_frames: int = 10) -> RigCheck:
    """Epipolar error of a take's own detected dots under its rig.

    Parameters
    ----------
    take : synth.take.Take
        Anything with ``n_frames``, ``frame(i) -> (left_bgr, right_bgr)`` and ``rig``.
    rig : StereoRig, optional
        The rig to check (default: the take's own).
    max_frames : int
        Frames examined, spread evenly over the take.

    Returns
    -------
    RigCheck
    """
    from identify import extract_dots

    if not (isinstance(max_frames, int) and max_frames >= 1):
        raise CalibrationError(f"--frames must be a positive integer, got {max_frames!r}")
    rig = take.rig if rig is None else rig
    n = take.n_frames
    frames = sorted(set(np.rint(np.linspace(0, n - 1, min(max_frames, n))).astype(int).tolist()))
    errors, n_left, n_right = [], 0, 0
    for i in frames:
        left_img, right_img = take.frame(i)
        dl, dr = extract_dots(left_img), extract_dots(right_img)
        n_left, n_right = n_left + len(dl), n_right + len(dr)
        _, _, err = epipolar_matches(dl.uv_px, dl.hue_deg, dr.uv_px, dr.hue_deg, rig)
        errors.append(err)
        log.debug("frame %d: %d/%d dots, %d matches", i, len(dl), len(dr), len(err))
    err = np.concatenate(errors) if errors else np.zeros(0)
    med = float(np.median(err)) if err.size else math.nan
    p90 = float(np.percentile(err, 90)) if err.size else math.nan
    return RigCheck(len(frames), n_left, n_right, int(err.size), med, p90, _verdict(err.size, med))


# --------------------------------------------------------------------------- CLI


def _cmd_calibrate(args: argparse.Namespace) -> int:
    board = BoardSpec.parse(args.board, args.square_mm)
    options = CalibrationOptions(
        min_pairs=args.min_pairs,
        max_rms_px=args.max_rms,
        force=args.force,
        fix_k3=args.fix_k3,
        refine=args.refine,
    )
    calib = calibrate_stereo(iter_pairs(args.pairs, args.stride), board, options)
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True)
    save_rig(calib.rig, out)
    lines = [calib.report.summary(), f"wrote rig {out}"]
    if args.report:
        written = write_report(calib, board, args.report)
        lines.append("wrote report " + ", ".join(str(p) for p in written))
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def _cmd_rig_check(args: argparse.Namespace) -> int:
    from synth.take import read_take

    result = check_rig(read_take(args.take), max_frames=args.frames)
    if args.json:
        sys.stdout.write(json.dumps(asdict(result)) + "\n")
    else:
        sys.stdout.write(result.summary() + "\n")
    return 0 if result.ok else 1


def register(sub: Any) -> None:
    """Add the ``calibrate`` and ``rig check`` subcommands to argparse subparsers ``sub``."""
    text = "stereo calibration from chessboard pairs; writes the rig YAML of the take format"
    p = sub.add_parser("calibrate", help=text, description=text)
    p.add_argument(
        "pairs",
        nargs="+",
        metavar="PAIRS",
        help="a folder with left/ and right/ images (or left.mp4 and right.mp4, or "
        "stereo.mp4), a side-by-side video, or two quoted globs: 'left/*.png' 'right/*.png'",
    )
    p.add_argument("--board", required=True, help="inner corners COLSxROWS, e.g. 9x6")
    p.add_argument("--square-mm", type=float, required=True, help="side of a square [mm]")
    p.add_argument("--out", required=True, help="rig YAML to write")
    p.add_argument("--min-pairs", type=int, default=10, help="fewest usable pairs (10)")
    p.add_argument("--max-rms", type=float, default=1.0, help="largest RMS error [px] (1.0)")
    p.add_argument("--force", action="store_true", help="write even above --max-rms")
    p.add_argument("--stride", type=int, default=1, help="use every K-th video frame (1)")
    p.add_argument("--report", metavar="DIR", help="write report.json and PNG pictures here")
    p.add_argument("--fix-k3", action="store_true", help="hold the k3 distortion at zero")
    p.add_argument("--refine", action="store_true", help="refine intrinsics in the stereo step")
    p.set_defaults(func=_cmd_calibrate)

    text = "inspect a take's calibration"
    rig = sub.add_parser("rig", help=text, description=text)
    rig_sub = rig.add_subparsers(dest="rig_command", metavar="ACTION", required=True)
    text = (
        "epipolar error of the take's own dots under its rig (median px); exit 1 when the "
        "rig is bad or the check inconclusive"
    )
    c = rig_sub.add_parser("check", help=text, description=text)
    c.add_argument("take", metavar="TAKE", help="take folder")
    c.add_argument("--frames", type=int, default=10, help="frames to examine (10)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.set_defaults(func=_cmd_rig_check)
