"""Desynchronised stereo cameras: estimate the right camera's delay and compensate it.

Two USB webcams are never synchronised: the right camera exposes some ``d`` after the
left (up to a frame), so its dots show the hand at ``t + d``. A dot moving at 1 m/s
moves 17 mm in half a frame; across the epipolar lines that breaks the stereo match
(its band is 1.5 px), along them it changes the disparity and the depth by about
``Z/B`` times as much. The paper assumes synchronised cameras; this module is the
extension that makes unsynchronised ones usable.

Model
-----
A right-image dot ``u_r(t + d) ≈ u_r(t) + d · u̇_r``. Its *epipolar residual* (signed
distance from the epipolar line of its left partner, which is seen at ``t``) is then
``e ≈ d · g`` with ``g = n · u̇_r``, ``n`` the line's unit normal: motion across the
lines reveals the delay, whatever the depth.

Estimate (:class:`DelayEstimator`)
    Least squares of ``e`` on ``g`` over the labelled dot pairs of every ``ok`` frame,
    with exponential forgetting, one frame behind: the labels say which right detection
    is the same dot in frames ``k − 1``, ``k`` and ``k + 1``, and ``u̇_r`` of frame ``k``
    is the slope of the quadratic through those three right-image observations (at
    ``t_j + d``), taken at the middle of ``[t_k, t_k + d]`` — a central difference of
    the measurements themselves, not the Kalman filter's velocity, which lags under
    acceleration. Residuals more than ``outlier_px`` off the current line are wrong
    pairs and left out.

Compensation (:class:`DelayCompensation`), when triangulating and fitting
    1. Before matching, every right-image detection is moved back by the image motion
       over ``d`` of the nearest predicted dot facing the right camera (the Kalman
       prediction at ``t`` and at ``t + d``), so the stereo match (with a wider band:
       the prediction errs) and the first triangulation see a nearly synchronised pair.
    2. After labelling, before the fit, a dot labelled in the last frames too has its
       right centroid *at t* from the polynomial through its right observations at
       ``t_{k−2} + d``, ``t_{k−1} + d`` and ``t_k + d`` (interpolation between
       measurements when ``0 < d < Δt``, not the prediction's extrapolation) and is
       re-triangulated; the tracker fits those dots. Measured on a half-frame-late
       ``random`` take: the labelled dots' 3D error falls from about 1.1 mm after step
       1 to 0.4 mm, what a synchronised pair gives.

A negative ``d`` (the right camera exposes first) works the same way.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from fitting.tracker import HandTracker
from fitting.tracking import predict_dots
from handmodel import DotGloveError, Glove, HandModel
from identify import StereoCameras, triangulate

log = logging.getLogger(__name__)

#: Modes of :class:`DesyncOptions`.
MODES: tuple[str, ...] = ("off", "fixed", "estimate")


@dataclass(frozen=True)
class DesyncOptions:
    """How the pipeline treats a right camera that exposes later than the left.

    Attributes
    ----------
    mode : {"off", "fixed", "estimate"}
        ``"off"``: synchronised cameras (the paper). ``"fixed"``: compensate a known
        delay ``right_delay_s`` (e.g. from device timestamps). ``"estimate"``: estimate
        the delay from the data as the take goes, starting from ``right_delay_s``, and
        compensate the current estimate.
    right_delay_s : float
        The right camera's delay [s] (positive: it exposes after the left).
    max_delay_s : float
        Estimates are clamped to ±this [s].
    memory_frames : float
        Forgetting horizon of the estimate [frames]: older frames weigh ``e^{-1}`` less
        after this many.
    outlier_px : float
        Epipolar residuals farther than this from the current line are left out [px].
    min_rate_px_s : float
        Pairs whose image speed across the epipolar line is below this carry no
        information on the delay and are left out [px/s].
    epipolar_band_px : float
        The stereo match's epipolar band while compensating (when the pipeline is given
        no ``StereoParams``) [px]: step 1 moves the right dots by a *predicted* motion,
        whose error across the lines the paper's 1.5 px would not absorb. Chosen on the
        tuning seeds (half-frame delay, fist / grasp_sequence / random, 90 frames):
        fingertip p95 1.5 px → 117, 67, 28, 44, 52, 117 mm; 2.5 px → 42, 56, 14, 22, 49,
        86 mm; 3.5 px → 11, 18, 12, 11, 45, 61 mm.
    """

    mode: str = "off"
    right_delay_s: float = 0.0
    max_delay_s: float = 0.1
    memory_frames: float = 300.0
    outlier_px: float = 3.0
    min_rate_px_s: float = 20.0
    epipolar_band_px: float = 3.5

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise DotGloveError(f"desync mode must be one of {MODES}, got {self.mode!r}")
        if not (isinstance(self.max_delay_s, int | float) and 0 < self.max_delay_s <= 0.5):
            raise DotGloveError(f"max_delay_s must be in (0, 0.5] s, got {self.max_delay_s!r}")
        d = self.right_delay_s
        if not (isinstance(d, int | float) and math.isfinite(d) and abs(d) <= self.max_delay_s):
            raise DotGloveError(
                f"right_delay_s must be within ±{self.max_delay_s} s, got {self.right_delay_s!r}"
            )
        for name in ("memory_frames", "outlier_px", "min_rate_px_s", "epipolar_band_px"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise DotGloveError(f"DesyncOptions.{name} must be a positive number, got {v!r}")

    @property
    def active(self) -> bool:
        """Whether the pipeline compensates anything."""
        return self.mode != "off"


class DelayEstimator:
    """Recursive least squares of epipolar residuals on image speed: the delay [s].

    ``e_i ≈ d · g_i`` (module docstring); the estimate is ``Σ w e g / Σ w g²`` with the
    sums decaying by ``exp(−1 / memory_frames)`` per frame.
    """

    def __init__(self, initial_s: float, options: DesyncOptions) -> None:
        self.options = options
        self._decay = math.exp(-1.0 / options.memory_frames)
        self._initial = float(initial_s)
        self.reset()

    def reset(self) -> None:
        """Forget every observation (the estimate returns to its start)."""
        self._seg = 0.0
        self._sgg = 0.0
        self.n_pairs = 0
        self.n_frames = 0

    @property
    def delay_s(self) -> float:
        """The current estimate [s] (the start value until there is data)."""
        if self._sgg <= 0.0:
            return self._initial
        lim = self.options.max_delay_s
        return float(np.clip(self._seg / self._sgg, -lim, lim))

    def add(self, e_px: np.ndarray, g_px_s: np.ndarray) -> int:
        """Add one frame's residuals ``e`` [px] and image speeds ``g`` [px/s]; pairs used."""
        e = np.asarray(e_px, dtype=float).ravel()
        g = np.asarray(g_px_s, dtype=float).ravel()
        ok = np.isfinite(e) & np.isfinite(g) & (np.abs(g) >= self.options.min_rate_px_s)
        ok &= np.abs(e - self.delay_s * g) <= self.options.outlier_px
        self._seg *= self._decay
        self._sgg *= self._decay
        self.n_frames += 1
        if not ok.any():
            return 0
        self._seg += float(e[ok] @ g[ok])
        self._sgg += float(g[ok] @ g[ok])
        self.n_pairs += int(ok.sum())
        return int(ok.sum())


class _RightCamera:
    """The right camera of a rig: projections and epipolar residuals."""

    def __init__(self, rig: StereoCameras) -> None:
        self.K = np.asarray(rig.K_right, dtype=float)
        self.dist = np.asarray(rig.dist_right if rig.dist_right is not None else (), float)
        self.K_left = np.asarray(rig.K_left, dtype=float)
        self.dist_left = np.asarray(rig.dist_left if rig.dist_left is not None else (), float)
        self.R = np.asarray(rig.R, dtype=float)
        self.T = np.asarray(rig.T, dtype=float).reshape(3)
        self.f = 0.5 * (self.K[0, 0] + self.K[1, 1])
        t = self.T
        skew = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
        self.E = skew @ self.R
        self.centre = -self.R.T @ self.T  # right camera centre in the left frame
        self._rvec = cv2.Rodrigues(self.R)[0]

    def project_px(self, xyz_cam_m: np.ndarray) -> np.ndarray:
        """(N, 2) distorted right-image pixels of left-frame points."""
        if len(xyz_cam_m) == 0:
            return np.zeros((0, 2))
        d = self.dist if self.dist.size else None
        uv, _ = cv2.projectPoints(
            np.ascontiguousarray(xyz_cam_m, dtype=float).reshape(-1, 1, 3),
            self._rvec,
            self.T,
            self.K,
            d,
        )
        return uv.reshape(-1, 2)

    def undistort(self, uv_px: np.ndarray, left: bool) -> np.ndarray:
        """(N, 2) undistorted normalised coordinates of pixels of the left or right image."""
        uv = np.ascontiguousarray(uv_px, dtype=np.float64).reshape(-1, 1, 2)
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        K, dist = (self.K_left, self.dist_left) if left else (self.K, self.dist)
        return cv2.undistortPoints(uv, K, dist if dist.size else None).reshape(-1, 2)

    def epipolar(self, uv_left_px: np.ndarray, uv_right_px: np.ndarray) -> tuple:
        """Signed epipolar residuals [px] of pairs and the lines' unit normals (N, 2)."""
        xl = self.undistort(uv_left_px, left=True)
        xr = self.undistort(uv_right_px, left=False)
        lines = np.column_stack([xl, np.ones(len(xl))]) @ self.E.T
        lines /= np.hypot(lines[:, 0], lines[:, 1])[:, None]
        e = (np.sum(lines[:, :2] * xr, axis=1) + lines[:, 2]) * self.f
        return e, lines[:, :2]


def _lagrange(times: np.ndarray, at: float, derivative: bool = False) -> np.ndarray:
    """Weights (n,) of the Lagrange polynomial through ``times`` at ``at`` (or its slope)."""
    n = len(times)
    w = np.zeros(n)
    for j in range(n):
        others = [times[m] for m in range(n) if m != j]
        den = np.prod([times[j] - t for t in others])
        if not derivative:
            w[j] = np.prod([at - t for t in others]) / den
        else:
            w[j] = (
                sum(
                    np.prod([at - t for i, t in enumerate(others) if i != skip])
                    for skip in range(len(others))
                )
                / den
            )
    return w


@dataclass
class _Seen:
    """An ``ok`` frame's labelled pairs, indexed by glove dot (NaN where not labelled)."""

    time_s: float
    uv_right_px: np.ndarray  # (M, 2) detected right centroids
    e_px: np.ndarray  # (M,) their epipolar residuals against the left partner
    normal: np.ndarray  # (M, 2) unit normals of those epipolar lines


class DelayCompensation:
    """The pipeline's handling of a desynchronised right camera (module docstring).

    Parameters
    ----------
    rig : StereoCameras
    hand, glove
    options : DesyncOptions
    """

    def __init__(
        self, rig: StereoCameras, hand: HandModel, glove: Glove, options: DesyncOptions
    ) -> None:
        self.options = options
        self.hand, self.glove = hand, glove
        self.cam = _RightCamera(rig)
        self.estimator = DelayEstimator(options.right_delay_s, options)
        self._history: deque[_Seen] = deque(maxlen=2)
        self._index_of_id = np.full(int(glove.ids.max()) + 1, -1, dtype=np.int64)
        self._index_of_id[glove.ids] = np.arange(len(glove))

    @property
    def delay_s(self) -> float:
        """The delay compensated now [s]: fixed, or the current estimate."""
        if self.options.mode == "estimate":
            return self.estimator.delay_s
        return self.options.right_delay_s if self.options.mode == "fixed" else 0.0

    def reset(self) -> None:
        """Forget the recent frames (the delay estimate is kept: the cameras are the same)."""
        self._history.clear()

    # -- 1. before matching ------------------------------------------------------------
    def right_shift(self, tracker: HandTracker, dt: float) -> Callable | None:
        """A function: right detections (N, 2) [px] → their image motion over the delay.

        From the Kalman prediction at ``t`` and ``t + d`` (None without a track or delay).
        """
        d = self.delay_s
        if d == 0.0 or not tracker.tracking or dt + d <= 0.0:
            return None
        now, later = tracker.peek(dt), tracker.peek(dt + d)
        if now is None or later is None:
            return None
        p0 = predict_dots(self.hand, self.glove, now[0])
        p1 = predict_dots(self.hand, self.glove, later[0])
        facing = np.sum(p1.normal_cam * (self.cam.centre - p1.xyz_cam_m), axis=1) > 0.0
        if not facing.any():
            return None
        uv0 = self.cam.project_px(p0.xyz_cam_m[facing])
        uv1 = self.cam.project_px(p1.xyz_cam_m[facing])
        tree, motion = cKDTree(uv1), uv1 - uv0

        def shift(uv_px: np.ndarray) -> np.ndarray:
            if len(uv_px) == 0:
                return np.zeros((0, 2))
            _, k = tree.query(uv_px)
            return motion[k]

        return shift

    # -- 2. before fitting -------------------------------------------------------------
    def refine(
        self,
        model_id: np.ndarray,
        uv_left_px: np.ndarray,
        uv_right_px: np.ndarray,
        xyz_cam_m: np.ndarray,
        time_s: float,
    ) -> np.ndarray:
        """Labelled dots re-triangulated from their right centroid interpolated to ``t``.

        The right camera saw this frame's dots at ``t + d`` and the last frames' at
        ``t_j + d``: a dot labelled in them too has its right centroid at ``t`` from the
        polynomial through those observations (quadratic with two earlier frames, linear
        with one) — interpolation, not the prediction's extrapolation.

        Parameters
        ----------
        model_id : (N,) glove ids of the labelled dots
        uv_left_px, uv_right_px : (N, 2) detected centroids [px]
        xyz_cam_m : (N, 3) their triangulation after step 1 [m]
        time_s : float
            The frame's (left camera's) time [s].

        Returns
        -------
        (N, 3) [m]: refined positions where a dot has a history, ``xyz_cam_m`` elsewhere.
        """
        d = self.delay_s
        out = np.array(xyz_cam_m, dtype=float, copy=True)
        h = [f for f in self._history if f.time_s < time_s]
        if d == 0.0 or len(model_id) == 0 or not h:
            return out
        idx = self._index_of_id[model_id]
        uv_r = np.full(uv_right_px.shape, np.nan)
        # With both earlier frames where a dot has both, else the last one alone.
        for frames in (h[-1:], h[-2:]) if len(h) == 2 else (h[-1:],):
            past = np.stack([f.uv_right_px[idx] for f in frames])  # (n, N, 2)
            ok = np.all(np.isfinite(past[..., 0]), axis=0)
            times = np.array([f.time_s + d for f in frames] + [time_s + d])
            w = _lagrange(times, time_s)
            est = np.tensordot(w[:-1], past, axes=1) + w[-1] * uv_right_px
            uv_r[ok] = est[ok]
        sel = np.isfinite(uv_r[:, 0])
        if not sel.any():
            return out
        xl = self.cam.undistort(uv_left_px[sel], left=True)
        xr = self.cam.undistort(uv_r[sel], left=False)
        xyz = triangulate(xl, xr, self.cam.R, self.cam.T)
        good = np.isfinite(xyz).all(axis=1)
        rows = np.flatnonzero(sel)[good]
        out[rows] = xyz[good]
        return out

    # -- 3. after the fit: the estimate ------------------------------------------------
    def observe(
        self,
        ok: bool,
        model_id: np.ndarray,
        uv_left_px: np.ndarray,
        uv_right_px: np.ndarray,
        time_s: float,
    ) -> None:
        """Record a frame's kept labelled pairs (``ok`` False: a frame without a fit).

        Updates the estimate with the previous frame, whose right-image velocity the
        frames on either side now give.
        """
        if not ok:
            self._history.clear()
            return
        m = len(self.glove)
        seen = _Seen(time_s, np.full((m, 2), np.nan), np.full(m, np.nan), np.full((m, 2), np.nan))
        idx = self._index_of_id[model_id]
        e, normal = self.cam.epipolar(uv_left_px, uv_right_px)
        seen.uv_right_px[idx], seen.e_px[idx], seen.normal[idx] = uv_right_px, e, normal
        if len(self._history) == 2 and self.options.mode == "estimate":
            self._estimate(self._history[0], self._history[1], seen)
        self._history.append(seen)

    def _estimate(self, before: _Seen, mid: _Seen, after: _Seen) -> None:
        """``mid``'s residuals against the right-image speed of its dots.

        Its speed is the slope of the quadratic through the right observations at
        ``t_j + d`` of the three frames, at the middle of ``[t, t + d]`` (``mid``'s
        observation time minus ``d/2``).
        """
        both = np.isfinite(before.e_px) & np.isfinite(mid.e_px) & np.isfinite(after.e_px)
        if not both.any():
            return
        d = self.estimator.delay_s
        times = np.array([before.time_s, mid.time_s, after.time_s]) + d
        w = _lagrange(times, mid.time_s + 0.5 * d, derivative=True)
        uv = np.stack([f.uv_right_px[both] for f in (before, mid, after)])
        vel = np.tensordot(w, uv, axes=1)  # (K, 2) [px/s], distorted pixels
        g = np.sum(mid.normal[both] * vel, axis=1)
        self.estimator.add(mid.e_px[both], g)
