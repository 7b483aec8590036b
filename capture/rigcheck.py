"""Is this rig still right for these cameras? The epipolar error of a take's own dots.

``dotglove rig check TAKE`` measures how far the take's detected dots lie from their
epipolar lines under the take's rig: a rig that no longer fits the cameras shows up as a
median error of several pixels, which breaks the stereo matching (its band is 1.5 px).
The dots come from a function the caller gives (the application uses the paper's
extraction), so this module knows cameras, not gloves.

Chance matches: a scene without the glove (a real room, a printed fabric) also yields
"dots", and among hundreds of them the nearest epipolar candidate of the same hue is
often within a pixel by chance, so a small median alone proves nothing. Every frame is
therefore matched again against decoys of the right image's dots: reflected through the
image centre, and shifted by ±12 px across their epipolar lines (no true correspondence
survives either, but the dots' density and hues do). A good or marginal median whose
matches are neither clearly more numerous nor clearly more exact than the decoy with the
most matches is reported ``inconclusive``; a bad median stays bad (chance does not
hide a rig error: it only fakes a good one). Measured (2026-12-15): on the real STB scene
152 matches at 0.39 px against 130 at 0.48 px by chance, on the real handpose3d room 304
at 0.94 px against 318 at 0.84 px; on a rendered glove take 2603 at 0.07 px against 934
at 1.89 px.

``rig check --delay`` also estimates how much later the right camera exposes than the
left (:func:`estimate_right_delay`), from the images alone: a right dot seen ``d`` late
sits ``d · g`` off its left partner's epipolar line, ``g`` its image speed across the
line, which the same dot's positions in the frames before and after give.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy.spatial import cKDTree

from capture.errors import CalibrationError
from capture.rig import StereoRig

log = logging.getLogger(__name__)

#: ``rig check`` verdicts by median epipolar error [px]; identify's band is 1.5 px.
GOOD_MEDIAN_PX = 0.5
MARGINAL_MEDIAN_PX = 1.0
MIN_CHECK_MATCHES = 20
#: Real matches are "no better than chance" when fewer than this many times the chance
#: matches and with a median within this fraction of the chance median.
CHANCE_COUNT_RATIO = 2.0
CHANCE_MEDIAN_FRACTION = 0.5
#: Shift of the decoy right dots across their epipolar lines [px] (half the band).
CHANCE_SHIFT_PX = 12.0

#: A dot detector for :func:`check_rig`: BGR image -> (uv_px (N, 2), hue_deg (N,)).
DotDetector = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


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
        ``"good"``, ``"marginal"``, ``"bad"`` or ``"inconclusive"`` (too few matches, or
        matches no better than chance).
    chance_matches : int
        Matches of the same frames against the decoy right dots with the most matches:
        what chance alone gives (module docstring).
    chance_median_px : float
        Their median epipolar error [px] (NaN without any).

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
    chance_matches: int = 0
    chance_median_px: float = math.nan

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
            "inconclusive": (
                f"rig check INCONCLUSIVE: fewer than {MIN_CHECK_MATCHES} dot matches (is "
                "the glove in view of both cameras?)"
                if self.n_matches < MIN_CHECK_MATCHES
                else "rig check INCONCLUSIVE: the dot matches are no better than chance "
                "(no glove in view? the scene's own spots say nothing about the rig)"
            ),
        }[self.verdict]
        return (
            f"{head}\nepipolar error: median {self.median_px:.3f} px, 90th percentile "
            f"{self.p90_px:.3f} px over {self.n_matches} matched dots in {self.n_frames} "
            f"frames ({self.n_dots_left} left, {self.n_dots_right} right dots); good below "
            f"{GOOD_MEDIAN_PX} px, bad above {MARGINAL_MEDIAN_PX} px\nby chance (decoy right "
            f"dots): {self.chance_matches} matches, median {self.chance_median_px:.3f} px"
        )


def _triangulate(xl: np.ndarray, xr: np.ndarray, R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of normalised points, (N, 3) in the left frame [m].

    The same system ``cv2.triangulatePoints`` solves, as one batched SVD: on a real
    scene's thousands of spots the candidate pairs reach ~10⁵, where OpenCV's per-point
    loop took 12 s a frame (STB's fabric, measured 2026-12-15) and this takes a fraction
    of a second.
    """
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([R, T.reshape(3, 1)])
    xl, xr = np.asarray(xl, np.float64), np.asarray(xr, np.float64)
    A = np.stack(
        [
            xl[:, :1] * P1[2] - P1[0],
            xl[:, 1:2] * P1[2] - P1[1],
            xr[:, :1] * P2[2] - P2[0],
            xr[:, 1:2] * P2[2] - P2[1],
        ],
        axis=1,
    )  # (N, 4, 4)
    X = np.linalg.svd(A)[2][:, -1]  # the right singular vector of the smallest value
    with np.errstate(divide="ignore", invalid="ignore"):
        return X[:, :3] / X[:, 3:]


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


def _verdict(n: int, median_px: float, n_chance: int, chance_median_px: float) -> str:
    if n < MIN_CHECK_MATCHES:
        return "inconclusive"
    if median_px > MARGINAL_MEDIAN_PX:
        return "bad"
    like_chance = n < CHANCE_COUNT_RATIO * n_chance and (
        abs(median_px - chance_median_px) < CHANCE_MEDIAN_FRACTION * chance_median_px
    )
    if like_chance:
        return "inconclusive"
    return "good" if median_px <= GOOD_MEDIAN_PX else "marginal"


def decoy_dots(uv_right_px: np.ndarray, rig: StereoRig) -> list[np.ndarray]:
    """Right-image dots moved so that no true correspondence survives (module docstring).

    Returns the dots reflected through the image centre and shifted by
    ±:data:`CHANCE_SHIFT_PX` across the epipolar line through each (lines meet at the
    right epipole; distortion is ignored, which a decoy can afford).
    """
    uv = np.asarray(uv_right_px, np.float64).reshape(-1, 2)
    corner = np.array([rig.image_size[0] - 1.0, rig.image_size[1] - 1.0])
    t = rig.T
    E = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ rig.R
    F = np.linalg.inv(rig.K_right).T @ E @ np.linalg.inv(rig.K_left)
    e = np.linalg.svd(F.T)[2][-1]  # the right epipole: Fᵀ e = 0
    if abs(e[2]) > 1e-9 * np.linalg.norm(e):
        along = uv - e[:2] / e[2]
    else:  # parallel cameras: the epipole is at infinity, every line has its direction
        along = np.tile(e[:2], (len(uv), 1))
    along /= np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-12)
    across = np.column_stack([-along[:, 1], along[:, 0]]) * CHANCE_SHIFT_PX
    return [corner - uv, uv + across, uv - across]


def check_rig(
    take: Any, detect: DotDetector, rig: StereoRig | None = None, max_frames: int = 10
) -> RigCheck:
    """Epipolar error of a take's own detected dots under its rig.

    Parameters
    ----------
    take : capture.take.Take
        Anything with ``n_frames``, ``frame(i) -> (left_bgr, right_bgr)`` and ``rig``.
    detect : DotDetector
        Dot centroids [px] and hues [deg] of one image.
    rig : StereoRig, optional
        The rig to check (default: the take's own).
    max_frames : int
        Frames examined, spread evenly over the take.

    Returns
    -------
    RigCheck
    """
    if not (isinstance(max_frames, int) and max_frames >= 1):
        raise CalibrationError(f"--frames must be a positive integer, got {max_frames!r}")
    rig = take.rig if rig is None else rig
    n = take.n_frames
    frames = sorted(set(np.rint(np.linspace(0, n - 1, min(max_frames, n))).astype(int).tolist()))
    errors, n_left, n_right = [], 0, 0
    chance: list[list[np.ndarray]] = [[], [], []]
    for i in frames:
        left_img, right_img = take.frame(i)
        (uvl, hl), (uvr, hr) = detect(left_img), detect(right_img)
        n_left, n_right = n_left + len(uvl), n_right + len(uvr)
        _, _, err = epipolar_matches(uvl, hl, uvr, hr, rig)
        errors.append(err)
        for k, decoy in enumerate(decoy_dots(uvr, rig)):
            chance[k].append(epipolar_matches(uvl, hl, decoy, hr, rig)[2])
        log.debug("frame %d: %d/%d dots, %d matches", i, len(uvl), len(uvr), len(err))
    err = np.concatenate(errors) if errors else np.zeros(0)
    decoys = [np.concatenate(c) if c else np.zeros(0) for c in chance]
    err_c = max(decoys, key=len)
    med = float(np.median(err)) if err.size else math.nan
    p90 = float(np.percentile(err, 90)) if err.size else math.nan
    med_c = float(np.median(err_c)) if err_c.size else math.nan
    verdict = _verdict(err.size, med, err_c.size, med_c)
    return RigCheck(
        len(frames), n_left, n_right, int(err.size), med, p90, verdict, int(err_c.size), med_c
    )


@dataclass(frozen=True)
class DelayEstimate:
    """How much later the right camera exposes than the left, from a take's images.

    Attributes
    ----------
    right_delay_ms : float
        The estimate [ms] (positive: the right camera is late); NaN without data.
    n_pairs : int
        Dot pairs it rests on (unambiguous stereo matches followed through three frames,
        moving across their epipolar line, not rejected as outliers).
    residual_px : float
        RMS of the epipolar residuals the delay leaves unexplained [px].
    n_triples : int
        Frame triples examined.
    """

    right_delay_ms: float
    n_pairs: int
    residual_px: float
    n_triples: int

    def summary(self) -> str:
        if not math.isfinite(self.right_delay_ms):
            return (
                f"right camera delay: no estimate (no dot moved across its epipolar line in "
                f"{self.n_triples} frame triples)"
            )
        return (
            f"right camera delay: {self.right_delay_ms:+.1f} ms (right after left) from "
            f"{self.n_pairs} moving dots in {self.n_triples} frame triples; residual "
            f"{self.residual_px:.2f} px"
        )


def _follow(
    uv: np.ndarray,
    hue: np.ndarray,
    uv_other: np.ndarray,
    hue_other: np.ndarray,
    max_px: float,
    hue_gate_deg: float,
) -> np.ndarray:
    """Index of the same dot in another frame (nearest of its hue, unambiguous) or -1."""
    out = np.full(len(uv), -1, dtype=np.int64)
    if len(uv) == 0 or len(uv_other) < 2:
        return out
    k = min(8, len(uv_other))
    dist, idx = cKDTree(uv_other).query(uv, k=k)
    dh = np.abs((hue[:, None] - hue_other[idx] + 180.0) % 360.0 - 180.0)
    dist = np.where(dh < hue_gate_deg, dist, np.inf)
    order = np.argsort(dist, axis=1)
    d0 = np.take_along_axis(dist, order[:, :1], axis=1)[:, 0]
    d1 = np.take_along_axis(dist, order[:, 1:2], axis=1)[:, 0]
    ok = (d0 <= max_px) & (d1 >= 2.0 * d0 + 2.0)
    out[ok] = np.take_along_axis(idx, order[:, :1], axis=1)[ok, 0]
    return out


def estimate_right_delay(
    take: Any,
    detect: DotDetector,
    rig: StereoRig | None = None,
    max_triples: int = 20,
    *,
    max_motion_px: float = 20.0,
    min_speed_px_s: float = 30.0,
    outlier_px: float = 2.0,
) -> DelayEstimate:
    """Estimate the right camera's delay from a take's images (module docstring).

    For triples of consecutive frames ``k − 1, k, k + 1`` spread over the take: the
    unambiguous stereo matches of frame ``k`` (:func:`epipolar_matches`, wide band) and
    their signed epipolar residual ``e``; each matched right dot followed to the frames
    before and after (nearest dot of its hue within ``max_motion_px``, unambiguous);
    its image velocity by the central difference, ``g`` its component across the
    epipolar line; then ``d = Σ e g / Σ g²``, refitted without residuals more than
    ``outlier_px`` off (wrong matches, wrong follows).

    Parameters
    ----------
    take : capture.take.Take
        With ``fps``, ``n_frames``, ``frame(i)`` and ``rig``.
    detect : DotDetector
    rig : StereoRig, optional
    max_triples : int
        Frame triples examined, spread evenly over the take.
    max_motion_px, min_speed_px_s, outlier_px : float
        Follow radius [px], slowest useful speed across the line [px/s], outlier gate [px].

    Returns
    -------
    DelayEstimate
    """
    if not (isinstance(max_triples, int) and max_triples >= 1):
        raise CalibrationError(f"max_triples must be a positive integer, got {max_triples!r}")
    rig = take.rig if rig is None else rig
    n, fps = take.n_frames, float(take.fps)
    if n < 3:
        return DelayEstimate(math.nan, 0, math.nan, 0)
    centres = np.unique(np.rint(np.linspace(1, n - 2, min(max_triples, n - 2))).astype(int))
    t = rig.T
    E = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ rig.R
    f_right = 0.5 * (rig.K_right[0, 0] + rig.K_right[1, 1])
    cache: dict[int, tuple] = {}

    def dots(i: int) -> tuple:
        if i not in cache:
            left_img, right_img = take.frame(i)
            cache[i] = (*detect(left_img), *detect(right_img))
        return cache[i]

    # Per triple: the middle frame's dots, and the velocity [px/s] of each right dot that
    # can be followed to both neighbouring frames (NaN where it cannot).
    triples = []
    for k in centres:
        uvl, hl, uvr, hr = dots(int(k))
        _, _, uvr_a, hr_a = dots(int(k) - 1)
        _, _, uvr_b, hr_b = dots(int(k) + 1)
        ja = _follow(uvr, hr, uvr_a, hr_a, max_motion_px, 15.0)
        jb = _follow(uvr, hr, uvr_b, hr_b, max_motion_px, 15.0)
        vel = np.full((len(uvr), 2), np.nan)
        ok = (ja >= 0) & (jb >= 0)
        vel[ok] = (uvr_b[jb[ok]] - uvr_a[ja[ok]]) * fps / 2.0  # central difference
        triples.append((uvl, hl, uvr, hr, vel))
    d = 0.0
    for _ in range(4):
        # Match with the right dots moved back by the current estimate (so that the wide
        # band's nearest-to-the-line rule does not favour small residuals), then fit the
        # raw residuals: d = Σ e g / Σ g², refitted without outliers.
        es, gs = [], []
        for uvl, hl, uvr, hr, vel in triples:
            moving = np.isfinite(vel[:, 0])
            if not moving.any():
                continue
            shifted = np.where(moving[:, None], uvr - d * vel, uvr)
            il, ir, _ = epipolar_matches(uvl, hl, shifted, hr, rig)
            keep = moving[ir]
            il, ir = il[keep], ir[keep]
            if il.size == 0:
                continue
            xl = cv2.undistortPoints(
                uvl[il].reshape(-1, 1, 2).astype(np.float64), rig.K_left, rig.dist_left
            ).reshape(-1, 2)
            xr = cv2.undistortPoints(
                uvr[ir].reshape(-1, 1, 2).astype(np.float64), rig.K_right, rig.dist_right
            ).reshape(-1, 2)
            lines = np.column_stack([xl, np.ones(len(xl))]) @ E.T
            lines /= np.hypot(lines[:, 0], lines[:, 1])[:, None]
            es.append((np.sum(lines[:, :2] * xr, axis=1) + lines[:, 2]) * f_right)
            gs.append(np.sum(lines[:, :2] * vel[ir], axis=1))
        e = np.concatenate(es) if es else np.zeros(0)
        g = np.concatenate(gs) if gs else np.zeros(0)
        use = np.abs(g) >= min_speed_px_s
        for _ in range(3):
            if not use.any():
                return DelayEstimate(math.nan, 0, math.nan, len(centres))
            d = float(e[use] @ g[use] / (g[use] @ g[use]))
            use = (np.abs(g) >= min_speed_px_s) & (np.abs(e - d * g) <= outlier_px)
    if not use.any():
        return DelayEstimate(math.nan, 0, math.nan, len(centres))
    rms = float(np.sqrt(np.mean((e[use] - d * g[use]) ** 2)))
    log.debug("delay estimate from %d of %d pairs", int(use.sum()), len(e))
    return DelayEstimate(d * 1e3, int(use.sum()), rms, len(centres))
