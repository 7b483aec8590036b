"""Stereo correspondence of dots and triangulation (method.md §3)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from ._cameras import StereoCameras, check_cameras
from ._errors import IdentifyError
from ._kernels import mutual_best, stereo_candidates, triangulate_dlt, winner_takes_all
from .extract import Dots2D

__all__ = ["Dots3D", "StereoParams", "match_stereo", "triangulate", "undistort_normalised"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StereoParams:
    """Parameters of :func:`match_stereo` (method.md §3).

    Attributes
    ----------
    epipolar_band_px : float
        Largest distance [px] of a right dot from the epipolar line of a left dot
        (measured on undistorted coordinates, scaled by the right focal length).
    hue_gate_deg : float
        Largest circular hue difference [deg] of a pair. Was 15 (half the 30 deg spacing
        of the glove's hues, method.md §1); 30 since real cameras' colours (JPEG 4:2:0,
        Bayer) put 5-9 % of the left/right hue differences above 20 deg. With the greedy
        assignment, on the tuning seeds: +2.5 points of recall over the visible dots at
        JPEG 60, +1.3 uncompressed, precision unchanged (99.3 %): the epipolar band and
        the cost decide, and eq. (2) and the tracked prediction judge the hue later.
    z_min_m, z_max_m : float
        Allowed depth range [m] of a triangulated pair in the left camera frame.
    ambiguity_margin : float
        A pair is kept only when it is the best candidate of both of its dots and every
        other candidate of either dot costs at least this much more. The cost of a pair
        is ``(epi / epipolar_band_px)**2 + (dhue / hue_gate_deg)**2``. Default 0 (was
        0.05): the mutual best pair is kept and eq. (2)'s neighbourhood score and the
        tracked prediction judge it; dropping near-ties cost 2 points of recall over the
        visible dots on the tuning seeds, with no precision gained.
    assignment : {"greedy", "mutual"}
        ``"greedy"`` (default): take pairs cheapest first, each dot once; it resolves
        the chains of preferences along an epipolar line that the mutual best leaves
        unpaired (with noisy hues, 60 % of the lost true pairs had neither dot paired).
        ``"mutual"`` (before): keep the pairs that are the best of both their dots, by
        ``ambiguity_margin``.
    """

    epipolar_band_px: float = 1.5
    hue_gate_deg: float = 30.0
    z_min_m: float = 0.15
    z_max_m: float = 1.5
    ambiguity_margin: float = 0.0
    assignment: str = "greedy"

    def __post_init__(self) -> None:
        if not self.epipolar_band_px > 0 or not self.hue_gate_deg > 0:
            raise IdentifyError(
                "StereoParams needs epipolar_band_px > 0 and hue_gate_deg > 0; received "
                f"{self.epipolar_band_px!r}, {self.hue_gate_deg!r}"
            )
        if not 0 < self.z_min_m < self.z_max_m:
            raise IdentifyError(
                "StereoParams needs 0 < z_min_m < z_max_m; received "
                f"{self.z_min_m!r}, {self.z_max_m!r}"
            )
        if self.assignment not in ("mutual", "greedy"):
            raise IdentifyError(
                "StereoParams.assignment must be 'mutual' or 'greedy'; received "
                f"{self.assignment!r}"
            )
        if self.ambiguity_margin < 0:
            raise IdentifyError(
                f"StereoParams.ambiguity_margin must be >= 0; received {self.ambiguity_margin!r}"
            )


@dataclass(frozen=True)
class Dots3D:
    """Triangulated dots (nodes of the data graph, method.md §3).

    Attributes
    ----------
    xyz_cam_m : (N, 3) float64
        Positions [m] in the LEFT camera frame (OpenCV: x right, y down, z forward).
    hue_deg : (N,) float64
        Circular mean of the left and right hues [deg].
    uv_left_px, uv_right_px : (N, 2) float64
        Detected (distorted) centroids [px] in each image.
    index_left, index_right : (N,) int64
        Indices into the :class:`Dots2D` of each image.
    """

    xyz_cam_m: np.ndarray
    hue_deg: np.ndarray
    uv_left_px: np.ndarray
    uv_right_px: np.ndarray
    index_left: np.ndarray
    index_right: np.ndarray

    def __len__(self) -> int:
        return len(self.hue_deg)

    def take(self, index: np.ndarray) -> Dots3D:
        """The dots at ``index`` ((K,) int, in that order)."""
        i = np.asarray(index, dtype=np.int64).reshape(-1)
        return Dots3D(
            self.xyz_cam_m[i],
            self.hue_deg[i],
            self.uv_left_px[i],
            self.uv_right_px[i],
            self.index_left[i],
            self.index_right[i],
        )

    @staticmethod
    def empty() -> Dots3D:
        """Dots3D with zero dots and correctly shaped arrays."""
        return Dots3D(
            xyz_cam_m=np.zeros((0, 3)),
            hue_deg=np.zeros(0),
            uv_left_px=np.zeros((0, 2)),
            uv_right_px=np.zeros((0, 2)),
            index_left=np.zeros(0, dtype=np.int64),
            index_right=np.zeros(0, dtype=np.int64),
        )


def undistort_normalised(uv_px: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Undistorted normalised image coordinates of pixel coordinates.

    Parameters
    ----------
    uv_px : (N, 2) array [px]
    K : (3, 3) array
    dist : (k,) OpenCV distortion coefficients (may be empty)

    Returns
    -------
    (N, 2) float64, ``(x / z, y / z)`` of the viewing rays.
    """
    uv = np.ascontiguousarray(uv_px, dtype=np.float64).reshape(-1, 1, 2)
    if uv.shape[0] == 0:
        return np.zeros((0, 2))
    d = dist if dist.size else None
    return cv2.undistortPoints(uv, K, d).reshape(-1, 2)


def triangulate(
    xn_left: np.ndarray, xn_right: np.ndarray, R: np.ndarray, T: np.ndarray
) -> np.ndarray:
    """Linear triangulation (DLT) from undistorted normalised coordinates.

    Solves the four DLT equations of ``P1 = [I | 0]``, ``P2 = [R | T]`` for the
    inhomogeneous point in the least-squares sense (3x3 normal equations in closed
    form per point, compiled: :func:`_kernels.triangulate_dlt`; ``cv2.triangulatePoints``
    takes an SVD per point and was ~10x slower here).

    Parameters
    ----------
    xn_left, xn_right : (N, 2) float64
        Normalised coordinates in the left and right camera.
    R : (3, 3), T : (3,) [m]
        ``x_right = R @ x_left + T``.

    Returns
    -------
    (N, 3) float64 points [m] in the left camera frame.
    """
    if len(xn_left) == 0:
        return np.zeros((0, 3))
    return triangulate_dlt(
        np.ascontiguousarray(xn_left, dtype=np.float64).reshape(-1, 2),
        np.ascontiguousarray(xn_right, dtype=np.float64).reshape(-1, 2),
        np.ascontiguousarray(R, dtype=np.float64),
        np.ascontiguousarray(T, dtype=np.float64).reshape(3),
    )


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def match_stereo(
    left: Dots2D,
    right: Dots2D,
    cams: StereoCameras,
    params: StereoParams | None = None,
) -> Dots3D:
    """Correspond left and right dots and triangulate them (method.md §3).

    A left dot and a right dot are candidates when the right dot lies within
    ``epipolar_band_px`` of the left dot's epipolar line (on undistorted coordinates),
    their circular hue difference is at most ``hue_gate_deg``, and the triangulated point
    lies within ``[z_min_m, z_max_m]`` in front of both cameras. A candidate pair is kept
    when it is the mutual best of its two dots with a margin (see
    :class:`StereoParams`); ambiguous dots are dropped.

    Parameters
    ----------
    left, right : Dots2D
        Dots of the left and right image.
    cams : StereoCameras
        Calibrated rig; its ``image_size`` must equal both images' size.
    params : StereoParams, optional

    Returns
    -------
    Dots3D
        Sorted by ``index_left``; empty when no pair survives.

    Raises
    ------
    IdentifyError
        When the image sizes differ from each other or from the rig.
    """
    p = StereoParams() if params is None else params
    cam = check_cameras(cams)
    if left.glove_mask.shape != right.glove_mask.shape:
        raise IdentifyError(
            f"left and right images differ in size: {left.image_size} vs {right.image_size} "
            "(width, height)"
        )
    cam.check_image_shape(left.glove_mask.shape, "the left image")
    if len(left) == 0 or len(right) == 0:
        return Dots3D.empty()

    xl = undistort_normalised(left.uv_px, cam.K_left, cam.dist_left)
    xr = undistort_normalised(right.uv_px, cam.K_right, cam.dist_right)
    E = _skew(cam.T) @ cam.R
    lines = np.column_stack([xl, np.ones(len(xl))]) @ E.T  # (Nl, 3) lines in right image
    lines /= np.hypot(lines[:, 0], lines[:, 1])[:, None]
    f_right = 0.5 * (cam.K_right[0, 0] + cam.K_right[1, 1])
    il, ir, epi, dh = stereo_candidates(
        lines,
        xr,
        np.ascontiguousarray(left.hue_deg, dtype=np.float64),
        np.ascontiguousarray(right.hue_deg, dtype=np.float64),
        f_right,
        p.epipolar_band_px,
        p.hue_gate_deg,
    )
    if il.size == 0:
        return Dots3D.empty()
    X = triangulate(xl[il], xr[ir], cam.R, cam.T)
    # parallel rays (e.g. identical left and right images) triangulate to inf / nan
    X[~np.isfinite(X).all(axis=1)] = 0.0
    z_right = X @ cam.R[2] + cam.T[2]
    ok = (X[:, 2] >= p.z_min_m) & (X[:, 2] <= p.z_max_m) & (z_right > 0)
    if not ok.all():
        il, ir, X, epi, dh = il[ok], ir[ok], X[ok], epi[ok], dh[ok]
    if il.size == 0:
        return Dots3D.empty()
    cost = (epi / p.epipolar_band_px) ** 2 + (dh / p.hue_gate_deg) ** 2

    # candidates come sorted by il, so the kept pairs are sorted by index_left
    if p.assignment == "greedy":
        # cheapest pair first, each dot used once (ties: by il, then ir: stable sort)
        chosen = winner_takes_all(np.argsort(cost, kind="stable"), ir, il, len(right), len(left))
        keep = np.zeros(il.size, dtype=bool)
        keep[chosen[chosen >= 0]] = True
    else:
        keep = mutual_best(il, ir, cost, len(left), len(right), p.ambiguity_margin)
    il, ir, X = il[keep], ir[keep], X[keep]
    ang = np.deg2rad(np.stack([left.hue_deg[il], right.hue_deg[ir]]))
    hue = np.rad2deg(np.arctan2(np.sin(ang).sum(0), np.cos(ang).sum(0))) % 360.0
    _log.debug("match_stereo: %d left, %d right, %d pairs", len(left), len(right), il.size)
    return Dots3D(
        xyz_cam_m=X,
        hue_deg=hue,
        uv_left_px=left.uv_px[il],
        uv_right_px=right.uv_px[ir],
        index_left=il.astype(np.int64),
        index_right=ir.astype(np.int64),
    )
