"""The forward pass again, with per-frame measurement trust: what the offline smoother runs on.

The causal filter (:mod:`fitting.tracker`) trusts every fit with the information its dots
give it. A fit can be confident and wrong: a finger in the wrong local minimum, or fitted
to wrongly labelled dots, has as many dots as a right one. Causally nothing better is
known; offline the frames either side are, and the Rauch–Tung–Striebel pass
(:mod:`fitting.smooth`) over the causal states would only spread the wrong pose over them
(the filtered states it starts from have already taken it in).

:func:`refilter` re-runs the same constant-velocity Kalman filter over the measurements the
causal pass logged (:class:`~fitting.smooth.FilterLog`: each frame's de-priored fit
``z_k`` and its information ``M_k``), with the information of each tangent axis scaled by
a trust weight ``w_k ∈ [0, 1]`` per frame and axis (robust / weighted Kalman filtering:
``R_k → D⁻¹ R_k D⁻¹`` with ``D = diag(√w_k)``, the information floor kept)::

    M'_k = D (M_k − εI) D + εI

so that a measurement the caller distrusts (a digit its own report calls uncertain) moves
the state little, and the smoother's backward pass carries the trusted frames into it
rather than the reverse. Everything else is the causal filter's: the transition, the
process noise, the axes forgotten at a digit re-fit (:func:`~fitting.tracker.forget_axes`),
the re-centring of the chart after each update, the starts and losses of the track. With
every weight 1 the output reproduces the causal log (up to rounding).

The measurement of frame k is logged as a configuration (``q_meas = q_ref ⊕ z`` in the
causal chart); here it is taken back into this filter's own chart, ``z'_k = q_meas ⊖
q'_ref``, which differs from the causal one only where the weights changed the track.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from filterpy.kalman import update as kalman_update

from fitting.errors import FitError
from fitting.smooth import FilterLog
from fitting.tracker import (
    FilterStep,
    TrackerOptions,
    constant_velocity,
    decay_hidden_velocity,
    forget_axes,
)
from handmodel import HandModel

_NV = 26


def weighted_information(M: np.ndarray, w: np.ndarray, floor: float) -> np.ndarray:
    """``D (M − εI) D + εI`` with ``D = diag(√w)`` (module notes): the information ``M``
    (26, 26) [1/m², 1/rad²] with each tangent axis trusted by ``w`` (26,) in [0, 1]."""
    d = np.sqrt(np.clip(w, 0.0, 1.0))
    data = M - floor * np.eye(_NV)
    return d[:, None] * data * d[None, :] + floor * np.eye(_NV)


def refilter(
    log: FilterLog,
    hand: HandModel,
    weights: np.ndarray,
    tracker_options: TrackerOptions | None = None,
    out: FilterLog | None = None,
) -> FilterLog:
    """The causal forward pass of ``log`` again with its measurements weighted.

    Parameters
    ----------
    log : FilterLog
        The causal filter's log (unwritten rows count as frames without a track).
    hand : HandModel
    weights : (F, 26) float
        Trust in [0, 1] of each frame's measurement, per tangent axis (1: as measured).
    tracker_options : TrackerOptions, optional
        Those the track was made with.
    out : FilterLog, optional
        Where to write (a ``.npy`` one for a long take); a new in-memory one by default.

    Returns
    -------
    FilterLog
        One row per frame, as the causal filter would have logged it with the weights.
    """
    opt = tracker_options or TrackerOptions()
    n = log.n_frames
    w_all = np.asarray(weights, dtype=float)
    if w_all.shape != (n, _NV) or not np.all(np.isfinite(w_all)):
        raise FitError(f"weights must be finite of shape ({n}, {_NV}), got {w_all.shape}")
    if np.any((w_all < 0) | (w_all > 1)):
        raise FitError("weights must lie in [0, 1]")
    out = out if out is not None else FilterLog(n)
    if out.n_frames != n:
        raise FitError(f"the output log has {out.n_frames} frames, the input {n}")
    model, qc, floor = hand.model, opt.spectral_density(), opt.information_floor
    H = np.hstack([np.eye(_NV), np.zeros((_NV, _NV))])
    q_ref: np.ndarray | None = None
    x = np.zeros(2 * _NV)
    P = np.zeros((2 * _NV, 2 * _NV))
    for k in range(n):
        if not log.written(k):
            continue  # an interrupted run's rows: left unwritten here too
        st = log.read(k)
        t = log.time_s(k)
        if st is None:
            out.write(k, t, None)
            q_ref = None
            continue
        M = st.measurement_information
        if st.kind == "start" or (q_ref is None and st.kind == "update"):
            Mw = weighted_information(M, w_all[k], floor)
            q_ref = st.measurement_q.copy()
            x = np.zeros(2 * _NV)
            P = np.zeros((2 * _NV, 2 * _NV))
            P[:_NV, :_NV] = np.linalg.inv(Mw)
            P[_NV:, _NV:] = np.diag(opt.velocity_variance())
            out.write(k, t, _step("start", 0.0, q_ref, x, P, st.released, Mw, q_ref))
            continue
        if q_ref is None:  # a prediction without a track: the causal log has none
            raise FitError(f"frame {k} of the log predicts without a track")
        F, Q = constant_velocity(st.dt, qc)
        x = F @ x
        P = F @ P @ F.T + Q
        if st.kind == "predict":
            out.write(k, t, _step("predict", st.dt, q_ref, x, P, st.released, M, st.measurement_q))
            continue
        v = np.flatnonzero(st.released)
        if v.size:
            forget_axes(x, P, v, opt.released_position_variance_rad2, opt.velocity_variance())
        Mw = weighted_information(M, w_all[k], floor)
        R = np.linalg.inv(Mw)
        z = pin.difference(model, q_ref, st.measurement_q)
        x, P = kalman_update(x, P, z, R, H)  # the causal filter's update (Joseph form)
        decay_hidden_velocity(x, np.diag(M) - floor, st.dt, opt)
        q_ref = hand.clamp(pin.integrate(model, q_ref, x[:_NV]))
        x[:_NV] = 0.0
        out.write(k, t, _step("update", st.dt, q_ref, x, P, st.released, Mw, st.measurement_q))
    return out


def _step(kind, dt, q_ref, x, P, released, M, q_meas) -> FilterStep:
    return FilterStep(
        kind=kind,
        dt=float(dt),
        q_ref=np.array(q_ref, dtype=float),
        x=x.copy(),
        P=0.5 * (P + P.T),
        released=np.asarray(released, dtype=bool).copy(),
        measurement_information=M,
        measurement_q=np.array(q_meas, dtype=float),
    )


__all__ = ["refilter", "weighted_information"]
