"""Frame-to-frame tracking: a constant-velocity Kalman filter around :class:`HandFitter`.

State
-----
``x = [δ (26), v (26)]`` with ``δ`` the tangent offset of the configuration from a
reference ``q_ref`` (wrist linear and angular parts in the wrist's local frame, joint
angles [rad]) and ``v`` its rate [m/s, rad/s]. After every update the reference moves
to the estimate and ``δ`` is reset to zero, so the wrist is always a small local
increment and no quaternion enters the filter. (The wrist velocity is not transported by
the reference's small per-frame rotation: a second-order effect at 30 Hz.)

Each frame
----------
1. ``predict`` with white-noise-acceleration process noise (per-axis spectral densities
   in :class:`TrackerOptions`).
2. The prediction, clamped to the joint limits, is the fit's warm start, and its
   covariance's inverse is the fit's prior information (:class:`KalmanPrior`).
3. The fit already combines prior and data (it is an iterated-EKF step); to update the
   filter without counting the prior twice, the measurement is the *de-priored* estimate
   ``z = δ̂ + R Λ (δ̂ − δ⁻)`` with ``R = (JᵀWJ + εI)⁻¹`` the data-only Gauss–Newton
   covariance and ``Λ`` the prior information, which makes the linear Kalman update land
   exactly on the fit's estimate while updating the velocity consistently.
4. Frames without a usable fit are predicted only (status "predicted"); after
   ``max_predicted_frames`` of them, or when a fit with the prior is implausible but a
   fresh fit without it is fine, the tracker re-initialises from the dots.

After every step the filter's state is kept as a :class:`FilterStep` (reference, state,
covariance, how it got there), which :meth:`HandTracker.pop_step` hands out: the
offline smoother (:mod:`fitting.smooth`) runs its backward pass over them.

Tuning
------
White-noise-acceleration spectral densities: wrist translation 0.2 m²/s³, wrist rotation
6 rad²/s³, joints 30 rad²/s³, i.e. per-frame (1/30 s) position standard deviations of
about 1.6 mm, 0.5° and 1.1° on top of the velocity's own uncertainty. Chosen by a sweep
of one common factor (0.01× … 10×) on ``synth`` motions at 30 Hz with 1 mm noise and
20 % wrong labels (``benchmarks/fit_bench.py`` scenarios ``mislabel_20`` and
``sparse_20``): fingertip error fell from 10× to 0.1× (sparse: median 1.75 → 1.22 mm,
p95 13.2 → 5.2 mm) and flattened or worsened below (0.03×: p95 5.3 mm, 0.01×: 6.1 mm).
The synthetic motions are smooth (minimum-jerk); real hands jerk more, so the default
stays at the upper edge of that optimum.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
from filterpy.kalman import KalmanFilter

from fitting.digits import DIGIT_JOINTS, DigitOptions, refit_suspect_digits, release_prior
from fitting.errors import FitError
from fitting.result import FitResult
from fitting.solve import FitOptions, HandFitter, KalmanPrior
from handmodel import DIGITS, Glove, HandModel

_NV = 26

#: What a tracker step did to the filter (:attr:`FilterStep.kind`).
STEP_KINDS: dict[str, str] = {
    "start": "(re)initialised from a fit without prior: no transition into this frame",
    "update": "predicted from the previous frame, then updated with this frame's fit",
    "predict": "predicted from the previous frame only (no usable fit)",
}


@dataclass(frozen=True)
class FilterStep:
    """The Kalman filter after one frame, as the smoother needs it.

    Attributes
    ----------
    kind : str
        One of :data:`STEP_KINDS`.
    dt : float
        Time step of the transition into this frame [s] (0 for ``start``).
    q_ref : (27,) float
        The configuration the state is a tangent offset from (its chart).
    x : (52,) float
        State ``[δ, v]`` after the step, in the chart of ``q_ref`` [m, rad; m/s, rad/s].
    P : (52, 52) float
        Its covariance.
    released : (26,) bool
        Tangent axes the filter forgot before this frame's update (a digit re-fit moved
        them): the transition into this frame does not carry them (:func:`forget_axes`).
    measurement_information : (26, 26) float
        The information of this frame's measurement (the fit's data information plus the
        floor) [1/m², 1/rad²]; zeros for ``predict``.
    measurement_q : (27,) float
        The measurement as a configuration: the fit with the prior taken back out (its
        de-priored estimate, step 3 above); NaN for ``predict``.
    """

    kind: str
    dt: float
    q_ref: np.ndarray
    x: np.ndarray
    P: np.ndarray
    released: np.ndarray
    measurement_information: np.ndarray
    measurement_q: np.ndarray


def constant_velocity(dt: float, spectral_density: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Transition ``F`` and white-noise-acceleration process noise ``Q`` over ``dt`` [s].

    Parameters
    ----------
    dt : float
        Time step [s], > 0.
    spectral_density : (n,) float
        Acceleration spectral density per tangent axis [m²/s³, rad²/s³].

    Returns
    -------
    F, Q : (2n, 2n) float
        For the state ``[δ, v]``.
    """
    qc = np.asarray(spectral_density, dtype=float)
    n = len(qc)
    I = np.eye(n)
    F = np.block([[I, dt * I], [np.zeros((n, n)), I]])
    Q = np.block(
        [
            [np.diag(qc * dt**3 / 3), np.diag(qc * dt**2 / 2)],
            [np.diag(qc * dt**2 / 2), np.diag(qc * dt)],
        ]
    )
    return F, Q


def forget_axes(
    x: np.ndarray, P: np.ndarray, axes: np.ndarray, position_var: float, velocity_var: np.ndarray
) -> None:
    """Drop what the state knows of tangent ``axes`` (in place): their rows and columns of
    ``P`` are cleared, their variances set to ``position_var`` [rad²] and
    ``velocity_var[axes]`` [rad²/s²], their velocity to zero."""
    v = np.asarray(axes, dtype=np.int64)
    n = len(x) // 2
    for block in (v, v + n):
        P[block, :] = 0.0
        P[:, block] = 0.0
    P[v, v] = position_var
    P[v + n, v + n] = velocity_var[v]
    x[v + n] = 0.0


def digit_axes(hand: HandModel, digits: list[int]) -> np.ndarray:
    """(k,) int tangent axes of the joints of ``digits`` (indices into ``DIGITS``)."""
    return np.array(
        [hand.q_index(j) - 1 for d in digits for j in DIGIT_JOINTS[DIGITS[d]]], dtype=np.int64
    )


def decay_hidden_velocity(
    x: np.ndarray, information_diag: np.ndarray, dt: float, options: TrackerOptions
) -> None:
    """Let the velocity of the joints a fit did not see decay (in place) over ``dt`` [s] with
    ``options.hidden_velocity_tau_s``: a joint whose information ``information_diag`` (26,)
    [1/rad²] (the fit's, without the floor) is below ``options.hidden_information`` keeps
    moving only for a while on what it did before it was hidden."""
    tau = options.hidden_velocity_tau_s
    if tau is None:
        return
    hidden = np.flatnonzero(np.asarray(information_diag)[6:] < options.hidden_information)
    x[_NV + 6 + hidden] *= math.exp(-dt / tau)


@dataclass(frozen=True)
class TrackerOptions:
    """Noise levels and recovery rules of :class:`HandTracker`.

    Attributes
    ----------
    accel_wrist_m : float
        Spectral density of the wrist's linear acceleration noise [m²/s³].
    accel_wrist_rad : float
        Spectral density of the wrist's angular acceleration noise [rad²/s³].
    accel_joint_rad : float
        Spectral density of the joints' angular acceleration noise [rad²/s³].
    initial_velocity_std : tuple of float
        Standard deviation of the unknown velocity at (re)initialisation: wrist linear
        [m/s], wrist angular [rad/s], joints [rad/s].
    information_floor : float
        ``ε`` added to the fit's information before inverting it [1/m², 1/rad²]: a joint
        without dots gets a measurement variance of 1/ε instead of infinity.
    max_predicted_frames : int
        Consecutive frames without a usable fit before the track is dropped.
    released_position_variance_rad2 : float
        Variance given to a digit's joints when a re-fit moves them away from the
        prediction, so that the filter takes the new pose [rad²].
    hidden_velocity_tau_s : float or None
        A joint that no dot constrains this frame (its data information below
        ``hidden_information``) keeps its velocity decaying with this time constant [s]
        instead of constant: a finger flexing as it disappears behind the hand would
        otherwise flex on until its joint limit (the tip 10 mm and more off within a few
        frames). Not in the paper. Off (None: constant velocity) by default: on the
        tuning seeds (``benchmarks/seeds.py``, 4 motions × 3 seeds × 60 frames) 0.15 s
        cut the digit-frames more than 10 mm off from 217 to 198 and the fingertip p95
        from 11.3 to 10.4 mm (0.05 s: 207, 10.9 mm; worse on ``random``), but the wrong
        fingers it saves are the ones the statuses flag, and no threshold then reached a
        flag recall of 90 % with a precision of 50 % (best 0.90 / 0.47).
    hidden_information : float
        [1/rad²]; one dot 1.5 mm noisy at 1 cm from the joint gives about 40.
    """

    accel_wrist_m: float = 0.2
    accel_wrist_rad: float = 6.0
    accel_joint_rad: float = 30.0
    initial_velocity_std: tuple[float, float, float] = (0.3, 3.0, 5.0)
    information_floor: float = 1e-2
    max_predicted_frames: int = 10
    released_position_variance_rad2: float = 1.0
    hidden_velocity_tau_s: float | None = None
    hidden_information: float = 1.0

    def __post_init__(self) -> None:
        tau = self.hidden_velocity_tau_s
        if tau is not None and not (isinstance(tau, int | float) and tau > 0):
            raise FitError(f"TrackerOptions.hidden_velocity_tau_s must be > 0 or None, got {tau!r}")
        positive = (
            "accel_wrist_m",
            "accel_wrist_rad",
            "accel_joint_rad",
            "information_floor",
            "released_position_variance_rad2",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise FitError(f"TrackerOptions.{name} must be a positive number, got {v!r}")
        if len(self.initial_velocity_std) != 3 or min(self.initial_velocity_std) <= 0:
            raise FitError(
                "TrackerOptions.initial_velocity_std must be 3 positive numbers, got "
                f"{self.initial_velocity_std!r}"
            )
        if self.max_predicted_frames < 0:
            raise FitError(
                f"TrackerOptions.max_predicted_frames must be >= 0, got {self.max_predicted_frames}"
            )

    def spectral_density(self) -> np.ndarray:
        """Per-tangent-axis acceleration spectral density (26,)."""
        return np.r_[
            np.full(3, self.accel_wrist_m),
            np.full(3, self.accel_wrist_rad),
            np.full(_NV - 6, self.accel_joint_rad),
        ]

    def velocity_variance(self) -> np.ndarray:
        """Per-tangent-axis initial velocity variance (26,)."""
        lin, ang, joint = self.initial_velocity_std
        return np.r_[np.full(3, lin**2), np.full(3, ang**2), np.full(_NV - 6, joint**2)]


class HandTracker:
    """Tracks the hand over frames: :class:`HandFitter` plus a Kalman temporal prior.

    Parameters
    ----------
    hand, glove
        As for :class:`HandFitter`.
    fit_options : FitOptions, optional
    options : TrackerOptions, optional
    digit_options : DigitOptions, optional
        When digits disagree with their dots, and whether to re-fit them
        (:func:`fitting.digits.refit_suspect_digits`).
    """

    def __init__(
        self,
        hand: HandModel,
        glove: Glove,
        fit_options: FitOptions | None = None,
        options: TrackerOptions | None = None,
        digit_options: DigitOptions | None = None,
    ) -> None:
        self.fitter = HandFitter(hand, glove, fit_options)
        self.hand = hand
        self.options = options or TrackerOptions()
        self.digit_options = digit_options or DigitOptions()
        self._qc = self.options.spectral_density()
        self._step: FilterStep | None = None
        self.reset()

    @property
    def tracking(self) -> bool:
        """Whether the filter holds a state (False before the first good fit and after a loss)."""
        return self._q_ref is not None

    def reset(self) -> None:
        """Forget the track: the next frame is fitted without a prior."""
        self._q_ref: np.ndarray | None = None
        self._kf = KalmanFilter(dim_x=2 * _NV, dim_z=_NV)
        self._kf.H = np.hstack([np.eye(_NV), np.zeros((_NV, _NV))])
        self._missed = 0
        self._released = np.zeros(_NV, dtype=bool)
        self._step = None

    def pop_step(self) -> FilterStep | None:
        """The filter after the last :meth:`step`, once (None if there was no step since,
        or the step left no track)."""
        step, self._step = self._step, None
        return step

    def _record(
        self,
        kind: str,
        dt: float,
        info: np.ndarray | None = None,
        q_meas: np.ndarray | None = None,
    ) -> None:
        self._step = FilterStep(
            kind=kind,
            dt=float(dt),
            q_ref=np.array(self._q_ref, dtype=float),
            x=self._kf.x[:, 0].copy(),
            P=np.array(self._kf.P, dtype=float),
            released=self._released.copy(),
            measurement_information=np.zeros((_NV, _NV)) if info is None else info,
            measurement_q=np.full(self.hand.nq, np.nan) if q_meas is None else q_meas,
        )
        self._released[:] = False

    def _start(self, result: FitResult) -> None:
        self._q_ref = result.q.copy()
        self._kf.x = np.zeros((2 * _NV, 1))
        P = np.zeros((2 * _NV, 2 * _NV))
        info = self._measurement_information(result)
        P[:_NV, :_NV] = np.linalg.inv(info)
        P[_NV:, _NV:] = np.diag(self.options.velocity_variance())
        self._kf.P = P
        self._missed = 0
        self._released[:] = False
        self._record("start", 0.0, info, self._q_ref.copy())

    def _measurement_information(self, result: FitResult) -> np.ndarray:
        return result.information + self.options.information_floor * np.eye(_NV)

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        return constant_velocity(dt, self._qc)

    def predict_q(self) -> np.ndarray | None:
        """The current state's configuration (None when not tracking)."""
        if self._q_ref is None:
            return None
        q = pin.integrate(self.hand.model, self._q_ref, self._kf.x[:_NV, 0])
        return self.hand.clamp(q)

    def peek(self, dt: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The prediction ``dt`` [s] ahead, without changing the filter.

        Returns
        -------
        (q_pred (27,), cov_tangent (26, 26)) or None
            Predicted configuration (clamped to the limits) and the covariance of its
            tangent error [m², rad²]; None when not tracking.
        """
        if self._q_ref is None:
            return None
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise FitError(f"dt must be a positive number of seconds, got {dt!r}")
        F, Q = self._transition(float(dt))
        x = F @ self._kf.x
        P = F @ self._kf.P @ F.T + Q
        q = self.hand.clamp(pin.integrate(self.hand.model, self._q_ref, x[:_NV, 0]))
        P_pos = P[:_NV, :_NV]
        return q, 0.5 * (P_pos + P_pos.T)

    def frozen_peek(self) -> Callable[[float], tuple[np.ndarray, np.ndarray] | None]:
        """:meth:`peek` on a copy of the state as it stands now: another thread may call
        it while this tracker moves on (a two-stage pipeline predicts a frame ahead)."""
        twin = copy.copy(self)  # the model and options are shared, read only
        twin._q_ref = None if self._q_ref is None else self._q_ref.copy()
        twin._kf = SimpleNamespace(x=self._kf.x.copy(), P=self._kf.P.copy())  # what peek reads
        return twin.peek

    def step(self, model_ids: np.ndarray, xyz_cam_m: np.ndarray, dt: float) -> FitResult:
        """Process one frame.

        Parameters
        ----------
        model_ids : (N,) int
            Glove dot ids of the labelled dots (may be empty).
        xyz_cam_m : (N, 3) float
            Their positions in the camera frame [m].
        dt : float
            Time since the previous frame [s], > 0.

        Returns
        -------
        FitResult
            The fit ("ok"), or the prediction ("predicted") when the frame gives no usable
            fit while a track exists, or the fit's own failure status when there is none.
        """
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise FitError(f"dt must be a positive number of seconds, got {dt!r}")
        fitter = self.fitter
        if self._q_ref is None:
            result = fitter.fit(model_ids, xyz_cam_m)
            result, _ = refit_suspect_digits(
                fitter, model_ids, xyz_cam_m, result, None, self.digit_options
            )
            if result.ok:
                self._start(result)
            return result
        F, Q = self._transition(float(dt))
        self._kf.predict(F=F, Q=Q)
        q_pred = self.hand.clamp(pin.integrate(self.hand.model, self._q_ref, self._kf.x[:_NV, 0]))
        P_pos = self._kf.P[:_NV, :_NV]
        prior = KalmanPrior(q_pred, np.linalg.inv(0.5 * (P_pos + P_pos.T)))
        result = fitter.fit(model_ids, xyz_cam_m, prior=prior, q_init=q_pred)
        if result.status == "implausible":
            # The prior may have led the fit astray (fast motion, a wrong track).
            fresh = fitter.fit(model_ids, xyz_cam_m)
            if fresh.ok:
                self._start(fresh)
                return fresh
        if result.ok:
            result, moved = refit_suspect_digits(
                fitter, model_ids, xyz_cam_m, result, prior, self.digit_options
            )
            if moved:
                # The prediction held those digits in the wrong place: forget it there.
                prior = release_prior(prior, self.hand, moved)
                self._release(moved)
            self._update(result, prior, dt)
            return result
        self._missed += 1
        if self._missed > self.options.max_predicted_frames:
            self.reset()
            return result
        self._record("predict", dt)
        predicted = fitter.evaluate(
            model_ids,
            xyz_cam_m,
            q_pred,
            status="predicted",
            message=f"no usable fit this frame ({result.status}: {result.message})",
        )
        return replace(
            predicted,
            covariance=0.5 * (P_pos + P_pos.T),
            prior_information=prior.information,
        )

    def _release(self, digits: list[int]) -> None:
        """Drop what the filter knows of these digits' joints (after a re-fit moved them)."""
        v = digit_axes(self.hand, digits)
        x = self._kf.x[:, 0].copy()
        P = np.array(self._kf.P, dtype=float)
        opt = self.options
        forget_axes(x, P, v, opt.released_position_variance_rad2, opt.velocity_variance())
        self._kf.x = x.reshape(-1, 1)
        self._kf.P = P
        self._released[v] = True

    def _update(self, result: FitResult, prior: KalmanPrior, dt: float) -> None:
        model = self.hand.model
        d_hat = pin.difference(model, self._q_ref, result.q)
        d_pred = self._kf.x[:_NV, 0]
        info = self._measurement_information(result)
        R = np.linalg.inv(info)
        z = d_hat + R @ prior.information @ (d_hat - d_pred)
        q_meas = pin.integrate(model, self._q_ref, z)
        self._kf.update(z.reshape(-1, 1), R=R)
        decay_hidden_velocity(self._kf.x, np.diag(result.information), dt, self.options)
        # Re-centre: the reference moves to the estimate, δ back to zero.
        self._q_ref = self.hand.clamp(pin.integrate(model, self._q_ref, self._kf.x[:_NV, 0]))
        self._kf.x[:_NV] = 0.0
        self._missed = 0
        self._record("update", dt, info, q_meas)
