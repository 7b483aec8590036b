"""Subject calibration: the wearer's hand and the glove as worn, from one calibration take.

Every motion-capture system has this step (Vicon's subject calibration, OpenSim's
scaling, the range-of-motion calibration of marker-based hand solvers). Here it is a
bundle adjustment (:mod:`fitting.bundle`) over the take's keyframes:

* **shape** ``θ`` shared by all frames (:data:`SHAPE_NAMES`): the 15 segment lengths, the
  first-joint centre of each digit (MCP row, thumb CMC; 15), a proportional scale ``s``
  (hand length over the default's; it only anchors the priors) and how the glove sits
  (:class:`~handmodel.worn.Worn`, 12: palm shift, per digit a sleeve slide and roll);
* **one pose per frame** (26 each), within the widest documented joint ranges, with the
  anatomical ranges as a soft prior;
* **each marker's offset** on its link, with a prior: for a glove, the printed glove
  stretched onto the estimated hand and sitting as estimated (:func:`~handmodel.worn.
  stretch_glove`), so the prior moves with ``θ`` (its derivative by finite differences,
  refreshed between rounds); for other markers, their given offsets and spreads.

Priors toward anthropometric proportions: each segment within ``segment_sigma`` (relative)
of ``s`` times the default hand's, each joint centre within ``base_sigma_m`` of ``s`` times
the default's. A distal segment's length (to the fingertip) is seen by no joint: it comes
from where the glove's dots sit on that phalanx (the stretched prior) and the proportions.

Refusals (:class:`~fitting.excitation.NotExcited`, :mod:`fitting.excitation`): the take
must move every digit (the joint ranges seen by a first fit), and afterwards the
information matrix must pin every joint centre and every segment with a joint at both
ends (posterior standard deviations below ``max_centre_std_m`` and ``max_segment_std_m``).
The first catches a digit held still (a frozen thumb: the glove's layout alone still
places its centre within about 2 mm); the second a digit the cameras hardly saw.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fitting.bundle import (
    BundleAdjuster,
    BundleResult,
    BundleState,
    MarkerData,
    Observations,
    OffsetPrior,
    PoseAnchor,
    RangePrior,
    ThetaPrior,
)
from fitting.errors import FitError
from fitting.excitation import check_information, check_motion, joint_ranges
from fitting.kinematics import ShapeKinematics
from fitting.markers import MarkerSet
from fitting.shape import (
    I_CEN,
    I_LEN,
    I_SCALE,
    I_WORN,
    N_THETA,
    dims_of,
    glove_mean_jacobian,
    shape_placements,
    shape_prior,
    theta_of,
)
from fitting.solve import FitOptions, HandFitter
from handmodel import (
    DIGITS,
    JOINT_LIMITS,
    SEGMENTS,
    SKIN_LINKS,
    Glove,
    HandDimensions,
    HandModel,
    Subject,
    Worn,
    load_hand,
    stretch_glove,
    widen_limits,
)
from handmodel.subject import rest_positions, widest_limits

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SubjectOptions:
    """Settings of :func:`calibrate_subject` (chosen on tuning seeds; see the benchmark).

    Attributes
    ----------
    sigma_m : float
        Standard deviation of an observed marker position [m] (triangulation + skin).
    band_sigma_gain : float
        A glove dot in a joint's skin band (its own link's skinning weight ``w`` below 1:
        it moves partly with the neighbouring bone) gets ``sigma_m × (1 + gain (1 − w))``.
    robust_scale_m : float
        Cauchy scale of the data term [m].
    offset_sigma_m : float
        Spread of a glove dot about its stretched, worn position [m].
    segment_sigma : float
        Relative spread of a segment's length about ``s`` × the default hand's.
    base_sigma_m : float
        Spread of a joint centre about ``s`` × the default hand's [m].
    scale_sigma : float
        Spread of ``s`` about its start.
    worn_sigma : (float, float, float)
        Spreads of the palm shift [m], sleeve slide [m] and sleeve roll [rad].
    range_sigma_rad : float
        Steepness of the soft anatomical joint ranges [rad]: 10°, because a steeper one
        lets the geometry and the dots absorb a wearer's real excess range (on a skinned
        take with a thumb MCP at −20°: 2° gave −11° back, 5° −17°, 10° −19°).
    keyframes : int
        Frames in the bundle adjustment (chosen to spread over poses and views).
    rounds : int
        Bundle adjustments, the glove prior re-linearised in between.
    max_iterations : int
        Levenberg–Marquardt iterations per round.
    max_centre_std_m : float
        A joint centre whose posterior standard deviation (any axis) exceeds this is not
        determined by the take (refused) [m]. Measured on skinned calibration takes: at
        most 0.8 mm for digits that move, 1.8 mm for a thumb that does not.
    max_segment_std_m : float
        The same for a segment with a joint at both ends [m] (0.6 mm moving, 1.1 mm not).
    min_range_scale : float
        Factor on :data:`MIN_RANGE_DEG` (1: as documented).
    widen_margin_rad : float
        A range that was exceeded is widened to what was seen plus this [rad]...
    widen_min_excess_rad : float
        ... when the take went beyond it by more than this (fit noise stays inside).
    """

    sigma_m: float = 0.001
    band_sigma_gain: float = 3.0
    robust_scale_m: float = 0.003
    offset_sigma_m: float = 0.002
    segment_sigma: float = 0.08
    base_sigma_m: float = 0.005
    scale_sigma: float = 0.10
    worn_sigma: tuple[float, float, float] = (0.003, 0.003, math.radians(8.0))
    range_sigma_rad: float = math.radians(10.0)
    keyframes: int = 60
    rounds: int = 2
    max_iterations: int = 25
    max_centre_std_m: float = 0.002
    max_segment_std_m: float = 0.0015
    min_range_scale: float = 1.0
    widen_margin_rad: float = math.radians(2.0)
    widen_min_excess_rad: float = math.radians(4.0)

    def __post_init__(self) -> None:
        for name in ("sigma_m", "robust_scale_m", "offset_sigma_m", "segment_sigma"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise FitError(f"SubjectOptions.{name} must be a positive number, got {v!r}")
        if self.keyframes < 5 or self.rounds < 1 or self.max_iterations < 1:
            raise FitError("SubjectOptions needs keyframes >= 5, rounds >= 1, max_iterations >= 1")


@dataclass(frozen=True)
class FrameObservation:
    """One frame's labelled markers and a first pose.

    Attributes
    ----------
    ids : (N,) int
        Marker ids (glove dot ids).
    xyz_cam_m : (N, 3)
        Their positions, camera frame [m].
    q : (27,) or None
        A pose fitted with the starting hand (None: no pose; the frame is not used).
    """

    ids: np.ndarray
    xyz_cam_m: np.ndarray
    q: np.ndarray | None


def _keyframes(hand: HandModel, Q: np.ndarray, usable: np.ndarray, n: int) -> np.ndarray:
    """Frames spread over poses and views: farthest-point sampling on joint angles and
    the palm's normal (so palm-side and back-side views are both kept)."""
    idx = np.flatnonzero(usable)
    if len(idx) <= n:
        return idx
    R = np.stack([_rotation(q) for q in Q[idx]])
    feat = np.hstack([Q[idx, 7:], R[:, :, 2]])
    chosen = [int(np.argmin(np.abs(idx - idx.mean())))]
    d = np.linalg.norm(feat - feat[chosen[0]], axis=1)
    while len(chosen) < n:
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(feat - feat[k], axis=1))
    return np.sort(idx[chosen])


def _rotation(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q[3:7]
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# -- the result ----------------------------------------------------------------------------
@dataclass(frozen=True)
class SubjectEstimate:
    """What :func:`calibrate_subject` found.

    Attributes
    ----------
    dims : HandDimensions
        The wearer's hand (length and breadth: ``s`` × the default's; its shape holds the
        segment lengths and joint centres).
    worn : Worn
        How the glove sits (meaningful for a glove only).
    theta, theta_std, prior_std : (P,) float
        The shape parameters (:data:`SHAPE_NAMES`), their posterior standard deviations
        (information matrix) and their prior's [m, 1, rad].
    markers : MarkerSet
        The markers with their calibrated offsets.
    offset_std_m : (M,) float
        Each offset's standard deviation per axis (shape and poses fixed) [m].
    limits : dict
        The subject's joint ranges [rad] (anatomical, widened where the take went further).
    observed_range : dict
        Per joint, the range the calibrated hand's fits of the take showed [rad].
    residual_mm : (M,) float
        Each marker's median distance to its model point over the keyframes [mm] (NaN: not
        seen).
    n_obs : (M,) int
        Keyframes that saw each marker.
    keyframes : (K,) int
        Indices (into the frames given) of the frames in the bundle adjustment.
    rms_mm : float
        RMS distance of the inlier observations (≤ 3 robust scales) at the solution [mm].
    iterations : int
        Levenberg–Marquardt iterations over all rounds.
    motion : dict
        Per digit, the joints' ranges in the first fits [deg].
    """

    dims: HandDimensions
    worn: Worn
    theta: np.ndarray
    theta_std: np.ndarray
    prior_std: np.ndarray
    markers: MarkerSet
    offset_std_m: np.ndarray
    limits: dict[str, tuple[float, float]]
    observed_range: dict[str, tuple[float, float]]
    residual_mm: np.ndarray
    n_obs: np.ndarray
    keyframes: np.ndarray
    rms_mm: float
    iterations: int
    motion: dict[str, dict[str, float]] = field(default_factory=dict)

    def segment_lengths(self) -> dict[str, float]:
        """Each segment's length [m]."""
        return dict(zip(SEGMENTS, self.theta[I_LEN].tolist(), strict=True))

    def segment_std(self) -> dict[str, float]:
        """Each segment length's standard deviation [m]."""
        return dict(zip(SEGMENTS, self.theta_std[I_LEN].tolist(), strict=True))

    def hand_length_m(self) -> float:
        """The calibrated hand's length: wrist joint to middle fingertip, flat [m].

        (``dims.length_m`` is the proportional scale's, which per-digit factors move.)
        """
        hand = load_hand(dims=self.dims)
        return float(np.linalg.norm(hand.tip_positions(hand.rest_q())[DIGITS.index("middle")]))

    def hand(self) -> HandModel:
        """The calibrated hand with the subject's joint ranges."""
        return load_hand(dims=self.dims, limits=self.limits)

    def report(self) -> dict[str, Any]:
        """What the calibration measured, JSON-ready (mm, degrees)."""
        res = self.residual_mm[np.isfinite(self.residual_mm)]
        widened = {
            j: [round(math.degrees(v), 1) for v in self.limits[j]]
            for j in self.limits
            if self.limits[j] != JOINT_LIMITS[j]
        }
        centre = self.theta[I_CEN].reshape(-1, 3)
        centre_std = self.theta_std[I_CEN].reshape(-1, 3)
        return {
            "hand_length_mm": round(self.hand_length_m() * 1e3, 2),
            "scale": round(float(self.theta[I_SCALE]), 5),
            "segments_mm": {
                k: {"length": round(v * 1e3, 3), "std": round(self.segment_std()[k] * 1e3, 3)}
                for k, v in self.segment_lengths().items()
            },
            "joint_centres_mm": {
                d: {
                    "xyz": [round(float(v) * 1e3, 3) for v in centre[i]],
                    "std": [round(float(v) * 1e3, 3) for v in centre_std[i]],
                }
                for i, d in enumerate(DIGITS)
            },
            "worn": {
                "palm_shift_mm": [round(float(v) * 1e3, 3) for v in self.worn.palm_m],
                "sleeve_slide_mm": dict(
                    zip(DIGITS, (round(float(v) * 1e3, 3) for v in self.worn.slide_m), strict=True)
                ),
                "sleeve_roll_deg": dict(
                    zip(
                        DIGITS,
                        (round(math.degrees(float(v)), 2) for v in self.worn.roll_rad),
                        strict=True,
                    )
                ),
            },
            "residual_mm": {
                "rms": round(self.rms_mm, 4),
                "median_per_marker": round(float(np.median(res)), 4) if res.size else None,
                "p95_per_marker": round(float(np.percentile(res, 95)), 4) if res.size else None,
                "per_marker": {
                    int(i): [None if not np.isfinite(r) else round(float(r), 3), int(n)]
                    for i, r, n in zip(self.markers.ids, self.residual_mm, self.n_obs, strict=True)
                },
            },
            "markers_seen": int(np.count_nonzero(self.n_obs)),
            "keyframes": [int(k) for k in self.keyframes],
            "iterations": self.iterations,
            "motion_deg": self.motion,
            "widened_limits_deg": widened,
        }

    def subject(self, glove: Glove, name: str = "") -> Subject:
        """The :class:`~handmodel.subject.Subject` of a glove calibrated here."""
        rows = self.markers.rows(glove.ids)
        p_link = np.asarray(self.markers.offset_m)[rows]
        nominal = stretch_glove(glove, self.dims, self.worn)
        hand = load_hand(dims=self.dims)
        worn = replace(
            nominal,
            p_link_m=np.round(p_link, 9),
            p_rest_m=np.round(rest_positions(hand, np.asarray(glove.link), p_link), 9),
        )
        return Subject(name, self.dims, dict(self.limits), worn, {"report": self.report()})


# -- the calibration -----------------------------------------------------------------------
def calibrate_subject(
    hand: HandModel,
    points: Glove | MarkerSet,
    frames: Sequence[FrameObservation],
    options: SubjectOptions | None = None,
) -> SubjectEstimate:
    """Estimate the wearer's hand and each marker's offset from one calibration take.

    Parameters
    ----------
    hand : HandModel
        The hand the frames' first poses were fitted with (its size is the start; any
        size and shape works, the structure is the parametric hand's).
    points : Glove or MarkerSet
        A glove (the prior of each dot: the glove stretched onto the estimated hand, as
        worn) or any other marker set (the prior: its offsets and spreads).
    frames : sequence of FrameObservation
        The take's labelled markers, each frame with a first pose (frames without one
        are left out).
    options : SubjectOptions, optional

    Returns
    -------
    SubjectEstimate

    Raises
    ------
    NotExcited
        The take does not move a digit enough, or leaves a joint centre or segment
        undetermined (the message names the digit).
    FitError
        Malformed frames (unknown ids, NaN), too few usable frames, a calibration that
        went astray.
    """
    opt = options or SubjectOptions()
    glove = points if isinstance(points, Glove) else None
    markers = MarkerSet.from_glove(glove) if glove is not None else points
    if not isinstance(markers, MarkerSet):
        raise FitError(f"points must be a Glove or a MarkerSet, got {type(points)}")
    M = len(markers)
    Q_all = np.full((len(frames), hand.nq), np.nan)
    for i, fr in enumerate(frames):
        if fr.q is not None and np.all(np.isfinite(fr.q)):
            Q_all[i] = hand.clamp(hand.check_q(fr.q, enforce_limits=False))
    motion = check_motion(hand, Q_all, opt.min_range_scale)
    n_labelled = np.array([len(fr.ids) for fr in frames])
    usable = np.all(np.isfinite(Q_all), axis=1) & (n_labelled >= 20)
    if np.count_nonzero(usable) < 10:
        raise FitError(f"only {int(usable.sum())} frames have a pose and 20 labelled markers")
    keys = _keyframes(hand, Q_all, usable, opt.keyframes)
    f_idx, m_idx, xyz = [], [], []
    for k, i in enumerate(keys):
        fr = frames[i]
        y = np.asarray(fr.xyz_cam_m, dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(y)):
            raise FitError(f"frame {i}: marker positions contain NaN or inf")
        rows = markers.rows(np.asarray(fr.ids))
        _, first = np.unique(rows, return_index=True)  # one observation per marker
        f_idx.append(np.full(first.size, k))
        m_idx.append(rows[first])
        xyz.append(y[first])
    obs = Observations(np.concatenate(f_idx), np.concatenate(m_idx), np.concatenate(xyz))

    wide = widest_limits()
    lo = np.array([wide[j][0] for j in hand.joint_names])
    hi = np.array([wide[j][1] for j in hand.joint_names])
    anat_lo = np.array([JOINT_LIMITS[j][0] for j in hand.joint_names])
    anat_hi = np.array([JOINT_LIMITS[j][1] for j in hand.joint_names])
    theta = theta_of(hand.dims)
    s0 = float(theta[I_SCALE])
    if glove is not None:
        mu, N = glove_mean_jacobian(glove, theta)
        sigma = np.full(M, opt.offset_sigma_m)
    else:
        mu, N = np.asarray(markers.offset_m), None
        sigma = np.minimum(np.asarray(markers.prior_sigma_m), 0.05)  # unseen ones stay put
    kin = ShapeKinematics(hand.model, SKIN_LINKS, shape_placements())
    ba = BundleAdjuster(kin, hand.model, markers.link, N_THETA, lo, hi)
    shape_residual, prior_std = shape_prior(
        s0, opt.segment_sigma, opt.base_sigma_m, opt.scale_sigma, opt.worn_sigma
    )
    offset_prior = OffsetPrior(mu, sigma, theta, N)
    Q0 = Q_all[keys].copy()
    Q0[:, 7:] = np.clip(Q0[:, 7:], lo, hi)
    sigma_obs = np.full(M, opt.sigma_m)
    if glove is not None:  # dots in a joint's skin band stretch and fold: trust them less
        own = np.asarray(glove.weights)[np.arange(M), np.asarray(glove.link)]
        sigma_obs *= 1.0 + opt.band_sigma_gain * (1.0 - own)
    data = MarkerData(obs, markers.link, sigma_obs, opt.robust_scale_m)
    terms = [
        data,
        offset_prior,
        ThetaPrior(shape_residual),
        RangePrior(anat_lo, anat_hi, opt.range_sigma_rad),
        PoseAnchor(Q0, 1e-2),
    ]
    state = BundleState(Q0, theta.copy(), mu.copy())
    iterations = 0
    result: BundleResult | None = None
    for rnd in range(opt.rounds):
        result = ba.solve(terms, state, max_iterations=opt.max_iterations)
        state, iterations = result.state, iterations + result.iterations
        log.info(
            "subject round %d: %d iterations, cost %.1f, scale %.4f",
            rnd,
            result.iterations,
            result.cost,
            state.theta[I_SCALE],
        )
        if glove is not None and rnd + 1 < opt.rounds:
            mu, N = glove_mean_jacobian(glove, state.theta)
            offset_prior.relinearise(mu, state.theta, N)
    assert result is not None  # rounds >= 1 (validated)
    theta_std = np.sqrt(np.maximum(np.diag(result.theta_covariance), 0.0))
    check_information(theta_std, opt.max_centre_std_m, opt.max_segment_std_m)
    dims = dims_of(state.theta)

    # Residuals per marker at the solution.
    lin = ba.linearise(state)
    e_mm = np.linalg.norm(data.residuals(state, lin), axis=1) * 1e3
    n_obs = np.bincount(obs.marker, minlength=M)
    residual = np.full(M, np.nan)
    order = np.argsort(obs.marker, kind="stable")
    bounds = np.searchsorted(obs.marker[order], np.arange(M + 1))
    for m in np.flatnonzero(n_obs):
        residual[m] = np.median(e_mm[order[bounds[m] : bounds[m + 1]]])
    inl = e_mm <= 3e3 * opt.robust_scale_m
    rms = float(np.sqrt(np.mean(e_mm[inl] ** 2))) if inl.any() else math.nan

    # The ranges the calibrated hand shows over the whole take widen the anatomical ones.
    calibrated = markers.with_offsets(state.offsets)
    seen = _observed_ranges(dims, calibrated, frames, Q_all)
    excess = opt.widen_min_excess_rad
    observed = {
        j: (
            a if a < JOINT_LIMITS[j][0] - excess else JOINT_LIMITS[j][0],
            b if b > JOINT_LIMITS[j][1] + excess else JOINT_LIMITS[j][1],
        )
        for j, (a, b) in seen.items()
    }
    limits = widen_limits(observed, opt.widen_margin_rad)
    return SubjectEstimate(
        dims=dims,
        worn=Worn.from_vector(state.theta[I_WORN]),
        theta=state.theta.copy(),
        theta_std=theta_std,
        prior_std=prior_std,
        markers=calibrated,
        offset_std_m=result.offset_std_m,
        limits=limits,
        observed_range=seen,
        residual_mm=residual,
        n_obs=n_obs,
        keyframes=keys,
        rms_mm=rms,
        iterations=iterations,
        motion=motion,
    )


def _observed_ranges(
    dims: HandDimensions, markers: MarkerSet, frames: Sequence[FrameObservation], Q: np.ndarray
) -> dict[str, tuple[float, float]]:
    """Each joint's range over the take, fitted with the calibrated hand and offsets."""
    hand = load_hand(dims=dims, limits=widest_limits())
    fitter = HandFitter(hand, markers, FitOptions(robust_scale_m=0.003))
    fitted = []
    for fr, q in zip(frames, Q, strict=True):
        if len(fr.ids) < 20 or not np.all(np.isfinite(q)):
            continue
        res = fitter.fit(np.asarray(fr.ids), np.asarray(fr.xyz_cam_m), q_init=q)
        if res.ok:
            fitted.append(res.q)
    # A range is widened only by what a good share of the take shows (a held pose), not
    # by the few frames a fit may get wrong.
    return joint_ranges(hand, np.array(fitted), share=0.03, least=5)
