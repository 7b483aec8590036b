"""Stereo calibration from chessboard pairs, and the pictures of its report.

:func:`calibrate_stereo` detects the board with sub-pixel corners in left/right image
pairs (:mod:`capture.boards`), calibrates each camera (``cv2.calibrateCamera``) on every
image where that camera saw the board, then the pair (``cv2.stereoCalibrate``,
intrinsics fixed unless ``refine``) on the pairs where both did, and returns the rig of
the take format (:func:`capture.rig.save_rig` writes it). It refuses, with the reason,
when too few pairs are usable, when only one camera ever saw the board, when image sizes
differ, or when the reprojection error is above ``max_rms_px`` (unless ``force``).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from capture.boards import BoardSpec, StereoImages, detect_pair
from capture.errors import CalibrationError
from capture.rig import StereoRig

log = logging.getLogger(__name__)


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
    worst : StereoImages
        The pair of largest error, drawn in the report too.
    worst_left_px, worst_right_px : (cols*rows, 2) float32
        Its corners [px].
    preview_error, worst_error : ViewError
        The two pairs' errors after stereo calibration.
    """

    rig: StereoRig
    report: CalibrationReport
    preview: StereoImages
    corners_left_px: np.ndarray
    corners_right_px: np.ndarray
    worst: StereoImages
    worst_left_px: np.ndarray
    worst_right_px: np.ndarray
    preview_error: ViewError
    worst_error: ViewError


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
    left_names: list[str] = field(default_factory=list)
    right_names: list[str] = field(default_factory=list)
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
        cl, cr = detect_pair(pair.left, pair.right, board)
        if cl is not None:
            d.left.append(cl)
            d.left_names.append(pair.name)
        if cr is not None:
            d.right.append(cr)
            d.right_names.append(pair.name)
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
    per_image: dict[str, list[tuple[str, float]]] = {}
    for cam, corners, image_names in (
        ("left", d.left, d.left_names),
        ("right", d.right, d.right_names),
    ):
        rms, K, D, _, _, _, _, errs = cv2.calibrateCameraExtended(
            [obj] * len(corners), corners, size, None, None, flags=flags
        )
        intr[cam] = (float(rms), K, D.reshape(-1)[:5])
        per_image[cam] = sorted(
            zip(image_names, np.asarray(errs).reshape(-1).tolist(), strict=True),
            key=lambda t: -t[1],
        )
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
            _refusal(rms_left, rms_right, float(rms), opt.max_rms_px, per_image, ranked)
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
    best, worst = ranked[-1].name, ranked[0].name
    _, cl, cr = next(b for b in d.both if b[0] == best)
    _, wl, wr = next(b for b in d.both if b[0] == worst)
    return Calibration(
        rig, report, d.images[best], cl, cr, d.images[worst], wl, wr, ranked[-1], ranked[0]
    )


def _refusal(
    rms_left: float,
    rms_right: float,
    rms_stereo: float,
    max_rms: float,
    per_image: dict[str, list[tuple[str, float]]],
    ranked: Sequence[ViewError],
) -> str:
    """Why the calibration is refused, naming the cause the errors point to."""
    head = (
        f"RMS reprojection error above --max-rms {max_rms:g} px (left {rms_left:.3f}, right "
        f"{rms_right:.3f}, stereo {rms_stereo:.3f} px)"
    )
    bad_cams = [c for c, r in (("left", rms_left), ("right", rms_right)) if r > max_rms]
    if bad_cams:
        parts = []
        for cam in bad_cams:
            worst = [f"{n} ({e:.2f} px)" for n, e in per_image[cam][:5]]
            parts.append(f"the {cam} camera alone, worst images: {', '.join(worst)}")
        return (
            f"{head}: {'; '.join(parts)}. A single camera's error comes from its own "
            "images: blur or motion, a board that is not flat, or corners found on the wrong "
            "pattern (check --board); remove those images or pass --force"
        )
    worst = [f"{v.name} ({v.worst_px:.2f} px)" for v in ranked[:5]]
    errors = np.array([v.worst_px for v in ranked])
    if float(np.median(errors)) <= max_rms:
        cause = (
            "a few pairs disagree with the rest: their left and right images were not taken "
            "at the same moment (unsynchronised cameras, or files paired by name that do not "
            "belong together)"
        )
    else:
        cause = (
            "most pairs disagree: the cameras moved against each other during the recording, "
            "or the left and right images are not paired right (another order, another "
            "session, left and right swapped)"
        )
    return (
        f"{head}: each camera calibrates on its own, the pair does not; {cause}; worst "
        f"pairs: {', '.join(worst)}; remove them or pass --force"
    )


# --------------------------------------------------------------------------- pictures


def corners_picture(calib: Calibration, board: BoardSpec) -> np.ndarray:
    """The best pair (top) and the worst pair (bottom), left | right, corners drawn.

    OpenCV draws the corners in order, coloured row by row, with a line from each to the
    next: the same colours at the same corners in both images mean the views agree on
    the corner order.
    """
    rows = []
    for label, pair, cl, cr, err in (
        ("best", calib.preview, calib.corners_left_px, calib.corners_right_px, calib.preview_error),
        ("worst", calib.worst, calib.worst_left_px, calib.worst_right_px, calib.worst_error),
    ):
        out = []
        for img, c in ((pair.left, cl), (pair.right, cr)):
            im = img.copy()
            cv2.drawChessboardCorners(im, board.pattern, c.reshape(-1, 1, 2), True)
            out.append(im)
        pic = np.hstack(out)
        _label(
            pic,
            f"{label} pair {pair.name}: {err.left_px:.3f} px left, {err.right_px:.3f} px right",
        )
        rows.append(pic)
    return np.vstack(rows)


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
