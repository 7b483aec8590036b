"""Chessboard stereo pairs rendered exactly under a known rig (for calibration tests).

A board of ``cols x rows`` inner corners has ``(cols + 1) x (rows + 1)`` squares of side
``square_m`` and a white margin of one square. Board frame: origin at the first inner
corner, x along a row of corners, y along a column, z into the board (away from a camera
facing it); inner corner ``(i, j)`` sits at ``(i * square_m, j * square_m, 0)``, listed
row by row (``i`` fastest) as OpenCV's ``findChessboardCorners`` orders them.

Rendering is exact for the distorted camera model: every output sample is undistorted
(OpenCV's iterative inverse, run to convergence once per camera), its ray intersected
with the board plane and the square colour looked up; ``supersample**2`` samples per
pixel are averaged for anti-aliasing. No OpenGL is involved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from capture.rig import StereoRig
from synth.errors import RenderError

PAPER_DN = 225.0
INK_DN = 30.0
BACKGROUND_DN = 110.0


@dataclass(frozen=True)
class Chessboard:
    """A printed chessboard.

    Attributes
    ----------
    cols, rows : int
        Inner corners per row and per column (OpenCV's ``patternSize``).
    square_m : float
        Side of a square [m].
    """

    cols: int = 9
    rows: int = 6
    square_m: float = 0.025

    def __post_init__(self) -> None:
        if not all(isinstance(v, int) and v >= 2 for v in (self.cols, self.rows)):
            raise RenderError(
                f"a chessboard needs at least 2x2 inner corners, got {self.cols!r}x{self.rows!r}"
            )
        if not (math.isfinite(self.square_m) and self.square_m > 0):
            raise RenderError(f"square_m must be positive [m], got {self.square_m!r}")

    def corners_m(self) -> np.ndarray:
        """Inner corners in the board frame, (cols * rows, 3) float64 [m], row by row."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        xy = np.column_stack([i.ravel(), j.ravel()]).astype(np.float64) * self.square_m
        return np.column_stack([xy, np.zeros(len(xy))])

    def outline_m(self) -> np.ndarray:
        """The four corners of the paper (squares plus margin), (4, 3) [m]."""
        s = self.square_m
        x0, y0 = -2 * s, -2 * s
        x1, y1 = (self.cols + 1) * s, (self.rows + 1) * s
        return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class BoardPose:
    """Pose of the board in the left camera frame.

    Attributes
    ----------
    R_left_board : (3, 3) float64
        Rotation of board coordinates into the left camera frame.
    t_left_board_m : (3,) float64
        Board origin in the left camera frame [m].
    """

    R_left_board: np.ndarray
    t_left_board_m: np.ndarray

    def in_camera(self, rig: StereoRig, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """``(R_cam_board, t_cam_board_m)`` for ``"left"`` or ``"right"``."""
        _, _, R, t = rig.camera(camera)
        return R @ self.R_left_board, R @ self.t_left_board_m + t


@lru_cache(maxsize=8)
def _rays(
    K: tuple[float, ...], dist: tuple[float, ...], size: tuple[int, int], ss: int
) -> np.ndarray:
    """Undistorted normalised rays ``(x, y)`` of all sub-samples, (H*ss, W*ss, 2) float32."""
    w, h = size
    off = (np.arange(ss) + 0.5) / ss - 0.5
    u = (np.arange(w)[:, None] + off[None, :]).ravel()
    v = (np.arange(h)[:, None] + off[None, :]).ravel()
    uu, vv = np.meshgrid(u, v)
    pts = np.column_stack([uu.ravel(), vv.ravel()]).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    Km = np.array(K, dtype=np.float64).reshape(3, 3)
    xn = cv2.undistortPointsIter(pts, Km, np.array(dist), None, None, crit)
    return xn.reshape(h * ss, w * ss, 2).astype(np.float32)


def render_view(
    rig: StereoRig,
    camera: str,
    board: Chessboard,
    pose: BoardPose,
    *,
    supersample: int = 4,
    noise_sigma_dn: float = 1.5,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """One camera's image of the board.

    Parameters
    ----------
    rig : StereoRig
    camera : {"left", "right"}
    board : Chessboard
    pose : BoardPose
    supersample : int
        Samples per pixel along each axis (anti-aliasing).
    noise_sigma_dn : float
        Standard deviation of additive Gaussian noise [DN]; needs ``rng`` when > 0.
    rng : numpy.random.Generator, optional

    Returns
    -------
    (H, W, 3) uint8
        BGR image (grey).
    """
    if not (isinstance(supersample, int) and supersample >= 1):
        raise RenderError(f"supersample must be a positive integer, got {supersample!r}")
    if noise_sigma_dn > 0 and rng is None:
        raise RenderError("noise_sigma_dn > 0 needs an explicit rng (numpy.random.Generator)")
    K, dist, _, _ = rig.camera(camera)
    w, h = rig.image_size
    ss = supersample
    img = np.full((h, w), BACKGROUND_DN, dtype=np.float32)
    box = _paper_box(rig, camera, board, pose)
    if box is not None:
        u0, v0, u1, v1 = box
        rays = _rays(tuple(K.ravel()), tuple(dist.ravel()), (w, h), ss)
        x = rays[v0 * ss : v1 * ss, u0 * ss : u1 * ss, 0]
        y = rays[v0 * ss : v1 * ss, u0 * ss : u1 * ss, 1]
        # Board coordinates of a ray by the inverse plane homography [r1 r2 t]^-1; the
        # third component is positive where the plane lies in front of the camera.
        R, t = pose.in_camera(rig, camera)
        Hinv = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t])).astype(np.float32)
        bw = Hinv[2, 0] * x + Hinv[2, 1] * y + Hinv[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.float32(1.0 / board.square_m) / bw
        bx = (Hinv[0, 0] * x + Hinv[0, 1] * y + Hinv[0, 2]) * scale
        by = (Hinv[1, 0] * x + Hinv[1, 1] * y + Hinv[1, 2]) * scale
        # Squares span [-1, cols] x [-1, rows] in square units; the paper one square more.
        cols, rows = board.cols, board.rows
        paper = (bw > 0) & (bx >= -2) & (bx < cols + 1) & (by >= -2) & (by < rows + 1)
        ix, iy = np.floor(bx), np.floor(by)
        black = paper & (ix >= -1) & (ix < cols) & (iy >= -1) & (iy < rows) & ((ix + iy) % 2 == 0)
        sub = np.where(paper, np.float32(PAPER_DN), np.float32(BACKGROUND_DN))
        sub[black] = INK_DN
        img[v0:v1, u0:u1] = sub.reshape(v1 - v0, ss, u1 - u0, ss).mean(axis=(1, 3))
    if noise_sigma_dn > 0:
        img = img + rng.normal(0.0, noise_sigma_dn, img.shape).astype(np.float32)
    grey = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


def _paper_box(
    rig: StereoRig, camera: str, board: Chessboard, pose: BoardPose
) -> tuple[int, int, int, int] | None:
    """Pixel box ``(u0, v0, u1, v1)`` (end exclusive) holding the paper, or None."""
    w, h = rig.image_size
    c = board.outline_m()
    s = np.linspace(0.0, 1.0, 33)[:, None]
    edges = np.concatenate([c[k] + s * (c[(k + 1) % 4] - c[k]) for k in range(4)])
    p_left = edges @ pose.R_left_board.T + pose.t_left_board_m
    _, _, R, t = rig.camera(camera)
    if np.any(p_left @ R[2] + t[2] <= 1e-3):
        return 0, 0, w, h  # the paper crosses the camera plane: render everything
    uv = rig.project(p_left, camera)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 3
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 4
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, w), min(v1, h)
    if u0 >= u1 or v0 >= v1:
        return None
    return int(u0), int(v0), int(u1), int(v1)


def _rot(rvec: np.ndarray) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return R


def _inside(rig: StereoRig, board: Chessboard, pose: BoardPose, margin_px: float) -> bool:
    """Whether the whole paper lies in front of and inside both images."""
    w, h = rig.image_size
    outline_left = board.outline_m() @ pose.R_left_board.T + pose.t_left_board_m
    for cam in ("left", "right"):
        _, _, R, t = rig.camera(cam)
        if np.any(outline_left @ R[2] + t[2] <= 0.05):
            return False
        uv = rig.project(outline_left, cam)
        lo = np.all(uv >= margin_px)
        hi = np.all(uv[:, 0] <= w - 1 - margin_px) and np.all(uv[:, 1] <= h - 1 - margin_px)
        if not (lo and hi):
            return False
    return True


def board_poses(
    rig: StereoRig,
    board: Chessboard,
    n: int,
    rng: np.random.Generator,
    *,
    distance_m: tuple[float, float] = (0.3, 0.55),
    max_tilt_deg: float = 40.0,
    max_roll_deg: float = 20.0,
    margin_px: float = 8.0,
) -> list[BoardPose]:
    """Varied board poses, the whole paper seen by both cameras.

    The board centre is aimed at random points spread over the image so that corners
    reach its edges (where the distortion is strong), tilted by up to ``max_tilt_deg``
    about its x and y axes and rolled by up to ``max_roll_deg`` about the view axis.

    Parameters
    ----------
    rig : StereoRig
    board : Chessboard
    n : int
        Number of poses.
    rng : numpy.random.Generator
    distance_m : (float, float)
        Range of the board centre's depth [m].
    max_tilt_deg, max_roll_deg : float
        Largest out-of-plane and in-plane rotations [deg].
    margin_px : float
        Smallest distance [px] of the paper from the image border.

    Returns
    -------
    list of BoardPose
    """
    K = rig.K_left
    w, h = rig.image_size
    centre_board = np.array(
        [(board.cols - 1) * board.square_m / 2, (board.rows - 1) * board.square_m / 2, 0.0]
    )
    poses: list[BoardPose] = []
    tries = 0
    while len(poses) < n:
        tries += 1
        if tries > 200 * n:
            raise RenderError(
                f"found only {len(poses)} of {n} board poses inside both images; "
                "use a smaller board or a larger distance range"
            )
        z = rng.uniform(*distance_m)
        u, v = rng.uniform(0.15, 0.85) * w, rng.uniform(0.15, 0.85) * h
        c = np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0]) * z
        tilt = np.deg2rad(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
        roll = np.deg2rad(rng.uniform(-max_roll_deg, max_roll_deg))
        # Board facing the camera (its z forward, away from the camera), then tilted.
        R = _rot([0.0, 0.0, roll]) @ _rot([tilt[0], 0.0, 0.0]) @ _rot([0.0, tilt[1], 0.0])
        pose = BoardPose(R, c - R @ centre_board)
        if _inside(rig, board, pose, margin_px):
            poses.append(pose)
    return poses


def render_pairs(
    rig: StereoRig,
    board: Chessboard,
    poses: list[BoardPose],
    rng: np.random.Generator,
    *,
    supersample: int = 4,
    noise_sigma_dn: float = 1.5,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(left_bgr, right_bgr)`` of the board at each pose (see :func:`render_view`)."""
    return [
        tuple(
            render_view(
                rig,
                cam,
                board,
                pose,
                supersample=supersample,
                noise_sigma_dn=noise_sigma_dn,
                rng=rng,
            )
            for cam in ("left", "right")
        )
        for pose in poses
    ]
