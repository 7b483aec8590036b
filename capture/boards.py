"""Chessboard targets and the stereo image pairs a calibration reads them from.

:func:`detect_board` finds a board's inner corners with sub-pixel accuracy in one image;
:func:`iter_pairs` yields left/right :class:`StereoImages` from a folder, two globs, one
video per camera or a side-by-side video. :mod:`capture.calibrate` calibrates from them.
"""

from __future__ import annotations

import glob
import logging
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from capture.errors import CalibrationError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
_DETECT_FLAGS = (
    cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
)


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
    slower). Of the two orders 180° apart that a board's corners can come in, the one
    whose first corner is nearer the image's top-left is returned: a convention for one
    image only, ambiguous when both ends are about as near. For a stereo pair use
    :func:`detect_pair`, which makes both views agree by construction.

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
    if np.linalg.norm(c[-1]) < np.linalg.norm(c[0]):  # a convention: first near top-left
        c = np.ascontiguousarray(c[::-1])
    return c


def orient_like(reference_px: np.ndarray, corners_px: np.ndarray) -> np.ndarray:
    """``corners_px`` in the corner order of ``reference_px`` (the same board, another view).

    OpenCV returns a board's corners in one of two orders, 180° apart (a board with
    different row and column counts has no other symmetry). Two views of a stereo rig see
    the board turned nearly alike, so the right order is the one whose corners, centred,
    lie close to the reference's; the other is their point reflection, about twice the
    board's spread away. This holds for any turn of the board in the image (a sign test
    on one image's corners flips unstably when the board's diagonal is near the image's
    anti-diagonal) as long as the cameras are rolled less than 90° against each other.

    Parameters
    ----------
    reference_px, corners_px : (N, 2) float
        Corners of the same board in two images [px].

    Returns
    -------
    (N, 2) float32
        ``corners_px`` or its reverse.
    """
    a = np.asarray(reference_px, dtype=np.float64)
    b = np.asarray(corners_px, dtype=np.float64)
    if a.shape != b.shape:
        raise CalibrationError(f"corner lists differ in shape: {a.shape} and {b.shape}")
    a, b_c = a - a.mean(axis=0), b - b.mean(axis=0)
    same = np.linalg.norm(b_c - a, axis=1).sum()
    flipped = np.linalg.norm(b_c[::-1] - a, axis=1).sum()
    out = corners_px if same <= flipped else corners_px[::-1]
    return np.ascontiguousarray(out, dtype=np.float32)


def detect_pair(
    left_bgr: np.ndarray, right_bgr: np.ndarray, board: BoardSpec
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Corners of the board in both images of a pair, in the same order by construction.

    The left corners come as :func:`detect_board` orders them (each camera's own
    calibration does not care which); the right ones follow the left's order
    (:func:`orient_like`). Either is None where the board is not found.
    """
    cl, cr = detect_board(left_bgr, board), detect_board(right_bgr, board)
    if cl is not None and cr is not None:
        cr = orient_like(cl, cr)
    return cl, cr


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
