"""Synthetic stereo frames of a dotted patch, for the tests (not a renderer).

A small, dependency-free stand-in for the project's renderer: a curved patch of
coloured dots seen by an ideal stereo rig, drawn as anti-aliased discs on a white
"glove" blob on black. Randomness only through an explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from identify import PAPER_HUES_DEG

__all__ = ["SimpleRig", "dot_patch", "project", "render_pair", "render_view", "rigid_motion"]


@dataclass(frozen=True)
class SimpleRig:
    """Minimal rig satisfying :class:`identify.StereoCameras` (right camera at +x)."""

    K_left: np.ndarray = field(
        default_factory=lambda: np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    )
    dist_left: np.ndarray = field(default_factory=lambda: np.zeros(5))
    K_right: np.ndarray = field(
        default_factory=lambda: np.array([[605.0, 0, 322.0], [0, 603.0, 238.0], [0, 0, 1]])
    )
    dist_right: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: cv2.Rodrigues(np.array([0.002, -0.04, 0.001]))[0])
    T: np.ndarray = field(default_factory=lambda: np.array([-0.065, 0.0005, 0.001]))
    image_size: tuple[int, int] = (640, 480)


def dot_patch(
    rng: np.random.Generator,
    n: int = 300,
    spacing_m: float = 0.0068,
    size_m: tuple[float, float] = (0.16, 0.12),
    curvature_per_m: float = 6.0,
    hues_deg: tuple[float, ...] = PAPER_HUES_DEG,
) -> tuple[np.ndarray, np.ndarray]:
    """Dots on a curved patch (z = c (x^2 + y^2) / 2) with a minimum spacing.

    Neighbours closer than 12 mm get different hues where possible (greedy), as on the
    project's glove.

    Returns
    -------
    xyz_m : (M, 3) positions [m], patch centred at the origin, facing -z.
    hue_deg : (M,) hues [deg] from ``hues_deg``.
    """
    pts: list[np.ndarray] = []
    tries = 0
    grid: dict[tuple[int, int], list[int]] = {}
    while len(pts) < n and tries < 50 * n:
        tries += 1
        xy = (rng.random(2) - 0.5) * np.asarray(size_m)
        cell = (int(np.floor(xy[0] / spacing_m)), int(np.floor(xy[1] / spacing_m)))
        near = [
            k
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for k in grid.get((cell[0] + dx, cell[1] + dy), [])
        ]
        if any(np.hypot(*(pts[k] - xy)) < spacing_m for k in near):
            continue
        grid.setdefault(cell, []).append(len(pts))
        pts.append(xy)
    xy = np.array(pts).reshape(-1, 2)
    z = 0.5 * curvature_per_m * (xy**2).sum(1)
    xyz = np.column_stack([xy, z])
    hues = np.asarray(hues_deg, dtype=np.float64)
    hue_idx = np.full(len(xyz), -1)
    for i in rng.permutation(len(xyz)):
        d = np.linalg.norm(xyz - xyz[i], axis=1)
        used = set(hue_idx[(d < 0.012) & (hue_idx >= 0)].tolist())
        free = [k for k in range(hues.size) if k not in used]
        hue_idx[i] = rng.choice(free) if free else rng.integers(hues.size)
    return xyz, hues[hue_idx]


def rigid_motion(xyz_m: np.ndarray, rvec: np.ndarray, t_m: np.ndarray) -> np.ndarray:
    """``R(rvec) @ x + t`` for every row of ``xyz_m``."""
    R = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    return xyz_m @ R.T + np.asarray(t_m, dtype=np.float64)


def project(xyz_cam_m: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) of points in a camera frame (OpenCV model)."""
    if len(xyz_cam_m) == 0:
        return np.zeros((0, 2))
    uv, _ = cv2.projectPoints(
        np.ascontiguousarray(xyz_cam_m, dtype=np.float64), np.zeros(3), np.zeros(3), K, dist
    )
    return uv.reshape(-1, 2)


def render_view(
    uv_px: np.ndarray,
    hue_deg: np.ndarray,
    radius_px: np.ndarray,
    image_size: tuple[int, int],
    glove_radius_scale: float = 3.0,
) -> np.ndarray:
    """Draw dots (anti-aliased discs) on a white blob (union of larger discs) on black."""
    w, h = image_size
    img = np.zeros((h, w, 3), np.uint8)
    sh = 4
    scale = 1 << sh
    for (u, v), r in zip(uv_px, radius_px, strict=True):
        cv2.circle(
            img,
            (round(u * scale), round(v * scale)),
            round(r * glove_radius_scale * scale),
            (255, 255, 255),
            -1,
            cv2.LINE_AA,
            sh,
        )
    for (u, v), hue, r in zip(uv_px, hue_deg, radius_px, strict=True):
        bgr = cv2.cvtColor(np.uint8([[[round(hue / 2) % 180, 255, 255]]]), cv2.COLOR_HSV2BGR)
        cv2.circle(
            img,
            (round(u * scale), round(v * scale)),
            round(r * scale),
            tuple(int(c) for c in bgr[0, 0]),
            -1,
            cv2.LINE_AA,
            sh,
        )
    return img


def render_pair(
    xyz_cam_m: np.ndarray,
    hue_deg: np.ndarray,
    rig: SimpleRig,
    dot_radius_m: float = 0.0025,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Render a stereo pair of dots given in the left camera frame.

    Returns
    -------
    left_bgr, right_bgr : (H, W, 3) uint8
    uv_left_px, uv_right_px : (M, 2) true dot centres [px]
    """
    xyz_r = xyz_cam_m @ rig.R.T + rig.T
    uv_l = project(xyz_cam_m, rig.K_left, rig.dist_left)
    uv_r = project(xyz_r, rig.K_right, rig.dist_right)
    r_l = rig.K_left[0, 0] * dot_radius_m / xyz_cam_m[:, 2]
    r_r = rig.K_right[0, 0] * dot_radius_m / xyz_r[:, 2]
    left = render_view(uv_l, hue_deg, r_l, rig.image_size)
    right = render_view(uv_r, hue_deg, r_r, rig.image_size)
    return left, right, uv_l, uv_r
