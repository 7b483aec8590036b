"""Offline smoothing of a tracked take: a Rauch–Tung–Striebel pass over the filter's states.

The causal tracker (:mod:`fitting.tracker`) estimates each frame from the past alone. A
recording processed after the capture can use the future too: this module runs the
backward (RTS) pass of the same constant-velocity model over the states the filter kept
(:class:`~fitting.tracker.FilterStep`, one per frame, in a :class:`FilterLog`), fills short
gaps from both sides, and gives each measured frame a prior for a re-fit of its dots.

Charts
------
The filter's state at frame k is a tangent offset ``[δ, v]`` from its reference
``q_ref_k``, re-centred every frame, so the smoothed state of frame k+1 is moved into frame
k's chart before the RTS correction (smoothing on the manifold)::

    x̃ˢ_{k+1} = [ (q_ref_{k+1} ⊕ δˢ_{k+1}) ⊖ q_ref_k ,  vˢ_{k+1} ]
    C_k      = P_k F̃ᵀ (P⁻_{k+1})⁻¹
    xˢ_k     = x_k + C_k (x̃ˢ_{k+1} − x⁻_{k+1})
    Pˢ_k     = P_k + C_k (Pˢ_{k+1} − P⁻_{k+1}) C_kᵀ,      qˢ_k = q_ref_k ⊕ δˢ_k

with ``x⁻, P⁻`` the filter's own prediction into frame k+1 (after it forgot the axes of a
digit re-fit, :func:`~fitting.tracker.forget_axes`) and ``F̃`` the transition with those
axes' rows zeroed (a forgotten axis starts afresh, independent of the past). As in the
filter, neither covariances nor velocities are transported between charts (second order
at 30 Hz), and ``qˢ`` is clamped to the joint limits.

Gaps
----
A frame without a measurement (predicted, unreadable, no hand) whose measured frames on
either side are at most ``SmoothOptions.max_gap_s`` apart is *filled*: inside one track
the RTS pass has already interpolated it; across a track break (the tracker dropped the
track and re-initialised) it is the fusion of the forward prediction from the last
measured frame before and the backward prediction from the smoothed first frame after
(two-filter form of the same model). Longer gaps, and frames before the first or after the
last measurement, are not filled: extrapolation is not interpolation.

Re-fit
------
The smoothed pose is a linear blend in the tangent space; where it and a frame's trusted
dots disagree (the palm's or one digit's sit farther off than after the causal fit, each
distance capped at the outlier threshold), the frame is fitted again to those dots with
the *cavity* prior: the smoothed estimate with this frame's own measurement taken back
out (information form: Λ_c = Λˢ − HᵀMH, η_c = Λˢxˢ − HᵀMz), so that the dots are not
counted twice. In the linear limit that fit lands on the smoothed estimate itself. The
dots of digits the smoother distrusted (:mod:`fitting.refilter`) stay out of it: they
would pull the finger back where the causal fit had it wrong.

Why one file (~680 lines): the row layouts of the filter log and the smoothed track and the
pass that reads one and writes the other are one contract; split, a change to a layout
would be a change to files that must agree.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from fitting.digits import digit_of_dots
from fitting.errors import FitError
from fitting.result import FitResult
from fitting.solve import HandFitter, KalmanPrior
from fitting.tracker import FilterStep, TrackerOptions, constant_velocity
from handmodel import HandModel

_NV = 26
_NX = 2 * _NV
_NQ = 27
_TRI_X = np.triu_indices(_NX)
_TRI_V = np.triu_indices(_NV)
_KINDS = ("none", "start", "update", "predict")  # row codes 1.. ; 0 = never written


@dataclass(frozen=True)
class SmoothOptions:
    """Settings of the offline smoother.

    Attributes
    ----------
    max_gap_s : float
        Frames without a measurement are filled when the measured frames around them are
        at most this far apart [s].
    refit : bool
        Re-fit measured frames whose dots disagree with the smoothed pose.
    refit_rms_ratio : float
        ... disagree: the inlier RMS distance of the dots from the smoothed pose exceeds
        this multiple of the causal fit's, and by at least ``refit_margin_m`` ...
    refit_margin_m : float
        [m]
    uncertain_trust, lost_trust : float
        Weight in [0, 1] of the measurement information of a digit's joints in a frame
        whose causal digit report calls it ``uncertain`` / ``lost`` (:mod:`fitting.
        refilter`: the smoother runs on the forward pass re-run with these weights; 1 is
        the causal pass). Chosen on the tuning seeds (``benchmarks/seeds.py``, the 15 takes
        of ``benchmarks/offline_bench.py --seeds 0,1,2``; fingertip p95 of the smoothed
        result, causal 25.2 mm): uncertain 1 → 15.0 mm, 0.3 → 13.7, 0.1 → 10.8, 0.03 → 10.3,
        0.01 → 10.6 (lost 0); lost 0.03 instead of 0: 12.5. Not 0 for ``uncertain``: a digit
        unseen for seconds then keeps only the information floor, and its velocity runs
        it to a joint limit (fingertip p95 42 mm). Median and joint figures moved by less
        than 0.01 mm / 0.3°.
    """

    max_gap_s: float = 0.5
    refit: bool = True
    refit_rms_ratio: float = 1.25
    refit_margin_m: float = 0.0002
    uncertain_trust: float = 0.03
    lost_trust: float = 0.0

    def __post_init__(self) -> None:
        for name in ("max_gap_s", "refit_rms_ratio", "refit_margin_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise FitError(f"SmoothOptions.{name} must be a number >= 0, got {v!r}")
        for name in ("uncertain_trust", "lost_trust"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 <= v <= 1):
                raise FitError(f"SmoothOptions.{name} must be a number in [0, 1], got {v!r}")


def _sym(packed: np.ndarray, n: int) -> np.ndarray:
    i, j = _TRI_X if n == _NX else _TRI_V
    M = np.zeros((n, n))
    M[i, j] = packed
    M[j, i] = packed
    return M


def _pack(M: np.ndarray) -> np.ndarray:
    i, j = _TRI_X if len(M) == _NX else _TRI_V
    return 0.5 * (M[i, j] + M[j, i])


class _Rows:
    """A (frames, width) float64 table, in memory or in a ``.npy`` file read and written a
    row at a time (positioned reads and writes: the file's pages stay in the page cache,
    out of the process's resident memory, whatever the take's length). A new table's rows
    are zeros."""

    def __init__(self, n_frames: int, width: int, path: str | Path | None, resume: bool) -> None:
        if not (isinstance(n_frames, int | np.integer) and n_frames >= 0):
            raise FitError(f"n_frames must be an integer >= 0, got {n_frames!r}")
        self.path = None if path is None else Path(path)
        self.shape = (int(n_frames), int(width))
        self._fd: int | None = None
        if self.path is None:
            self._rows = np.zeros(self.shape)
            return
        try:
            if resume and self.path.is_file():
                self._open_existing()
            else:
                self._create()
        except (OSError, ValueError) as exc:
            raise FitError(f"cannot use the filter log {str(self.path)!r}: {exc}") from exc

    def _create(self) -> None:
        with open(self.path, "wb") as fh:  # type: ignore[arg-type]
            header = {"descr": "<f8", "fortran_order": False, "shape": self.shape}
            np.lib.format.write_array_header_1_0(fh, header)
            self._offset = fh.tell()
            fh.truncate(self._offset + self.shape[0] * self.shape[1] * 8)
        self._fd = os.open(self.path, os.O_RDWR)  # type: ignore[arg-type]

    def _open_existing(self) -> None:
        with open(self.path, "rb") as fh:  # type: ignore[arg-type]
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            else:
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            self._offset = fh.tell()
        if tuple(shape) != self.shape or dtype != np.float64 or fortran:
            raise FitError(
                f"{str(self.path)!r} holds {tuple(shape)} rows, expected {self.shape}: it was "
                "written for another take"
            )
        size = self.path.stat().st_size  # type: ignore[union-attr]
        if size < self._offset + self.shape[0] * self.shape[1] * 8:
            raise FitError(f"{str(self.path)!r} is cut short ({size} bytes)")
        self._fd = os.open(self.path, os.O_RDWR)  # type: ignore[arg-type]

    @property
    def n_frames(self) -> int:
        return self.shape[0]

    def get(self, frame: int) -> np.ndarray:
        """Row ``frame`` (a copy)."""
        if self._fd is None:
            return self._rows[frame].copy()
        if not 0 <= frame < self.shape[0]:
            raise IndexError(frame)
        n = self.shape[1] * 8
        raw = os.pread(self._fd, n, self._offset + frame * n)
        return np.frombuffer(raw, dtype="<f8").copy()

    def put(self, frame: int, row: np.ndarray) -> None:
        """Write row ``frame``."""
        row = np.asarray(row, dtype="<f8")
        if self._fd is None:
            self._rows[frame] = row
            return
        if not 0 <= frame < self.shape[0]:
            raise IndexError(frame)
        n = self.shape[1] * 8
        os.pwrite(self._fd, row.tobytes(), self._offset + frame * n)

    def flush(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)

    def close(self) -> None:
        fd = getattr(self, "_fd", None)  # None too when __init__ refused its arguments
        if fd is not None:
            self._fd = None
            os.close(fd)

    def __del__(self) -> None:
        self.close()


# Row layout of a FilterLog: code, time, dt, q_ref, x, P (upper triangle), released,
# measurement information (upper triangle), measurement q.
_F_LAYOUT = (
    ("code", 1),
    ("time", 1),
    ("dt", 1),
    ("q_ref", _NQ),
    ("x", _NX),
    ("P", len(_TRI_X[0])),
    ("released", _NV),
    ("M", len(_TRI_V[0])),
    ("q_meas", _NQ),
)


def _slices(layout: tuple[tuple[str, int], ...]) -> tuple[dict[str, slice], int]:
    out, at = {}, 0
    for name, n in layout:
        out[name] = slice(at, at + n)
        at += n
    return out, at


_F, _F_WIDTH = _slices(_F_LAYOUT)


class FilterLog(_Rows):
    """The tracker's :class:`~fitting.tracker.FilterStep` of every frame, one row each.

    Parameters
    ----------
    n_frames : int
    path : path, optional
        A ``.npy`` file, read and written a row at a time, so that long takes need little
        memory and an interrupted run resumes with its earlier frames' states (about 15 kB
        a frame); in memory without it.
    resume : bool
        Keep the rows of an existing file (it must have been made for ``n_frames``).
    """

    def __init__(
        self, n_frames: int, path: str | Path | None = None, *, resume: bool = False
    ) -> None:
        super().__init__(n_frames, _F_WIDTH, path, resume)

    def write(self, frame: int, time_s: float, step: FilterStep | None) -> None:
        """Row ``frame``: the filter after it at ``time_s`` [s] (None: no track)."""
        row = np.zeros(_F_WIDTH)
        row[_F["time"]] = time_s
        if step is None:
            row[_F["code"]] = 1 + _KINDS.index("none")
        else:
            row[_F["code"]] = 1 + _KINDS.index(step.kind)
            row[_F["dt"]] = step.dt
            row[_F["q_ref"]] = step.q_ref
            row[_F["x"]] = step.x
            row[_F["P"]] = _pack(step.P)
            row[_F["released"]] = step.released
            row[_F["M"]] = _pack(step.measurement_information)
            row[_F["q_meas"]] = step.measurement_q
        self.put(frame, row)

    def kind(self, frame: int) -> str | None:
        """The step kind of ``frame`` ("none" without a track; None if never written)."""
        code = int(self.get(frame)[0])
        return _KINDS[code - 1] if code > 0 else None

    def written(self, frame: int) -> bool:
        """Whether row ``frame`` holds a frame (an interrupted run leaves later rows empty)."""
        return self.kind(frame) is not None

    def time_s(self, frame: int) -> float:
        return float(self.get(frame)[_F["time"]][0])

    def read(self, frame: int) -> FilterStep | None:
        """The filter step of ``frame``; None without a track (or an unwritten row)."""
        row = self.get(frame)
        code = int(row[0])
        if code <= 1:
            return None
        return FilterStep(
            kind=_KINDS[code - 1],
            dt=float(row[_F["dt"]][0]),
            q_ref=row[_F["q_ref"]].copy(),
            x=row[_F["x"]].copy(),
            P=_sym(row[_F["P"]], _NX),
            released=row[_F["released"]] > 0.5,
            measurement_information=_sym(row[_F["M"]], _NV),
            measurement_q=row[_F["q_meas"]].copy(),
        )


#: What a smoothed frame is (:attr:`SmoothedFrame.kind`).
SMOOTHED_KINDS: dict[str, str] = {
    "kept": "no smoothed estimate: keep the causal result (no track, or a gap not filled)",
    "measured": "the frame had a measurement: smoothed, with the cavity prior for a re-fit",
    "filled": "no measurement; filled from the frames either side (gap within max_gap_s)",
}

_S_LAYOUT = (
    ("code", 1),
    ("q", _NQ),
    ("prior_q", _NQ),
    ("prior_info", len(_TRI_V[0])),
    ("data_info", len(_TRI_V[0])),
    ("cov", len(_TRI_V[0])),
)
_S, _S_WIDTH = _slices(_S_LAYOUT)
_S_KINDS = tuple(SMOOTHED_KINDS)


@dataclass(frozen=True)
class SmoothedFrame:
    """One frame of the smoothed track.

    Attributes
    ----------
    kind : str
        One of :data:`SMOOTHED_KINDS`.
    q : (27,) float
        Smoothed (or filled) configuration (a ``kept`` frame's is its causal pass's
        business: its smoothed prediction, or zeros without one).
    prior_q : (27,) float
        Mean of the prior a re-fit of this frame's dots takes: the cavity mean of a
        measured frame, ``q`` itself for a filled one.
    prior_information : (26, 26) float
        Its information [1/m², 1/rad²].
    data_information : (26, 26) float
        The frame's measurement information (zeros when filled) [1/m², 1/rad²].
    covariance : (26, 26) float
        Smoothed covariance of the tangent error at ``q`` [m², rad²].
    """

    kind: str
    q: np.ndarray
    prior_q: np.ndarray
    prior_information: np.ndarray
    data_information: np.ndarray
    covariance: np.ndarray


class SmoothedTrack(_Rows):
    """The smoothed frames of a take, one row each (in memory or a ``.npy`` file)."""

    def __init__(self, n_frames: int, path: str | Path | None = None) -> None:
        super().__init__(n_frames, _S_WIDTH, path, resume=False)  # zeros: every row "kept"

    def _write(self, frame: int, f: SmoothedFrame) -> None:
        row = np.empty(_S_WIDTH)
        row[0] = _S_KINDS.index(f.kind)
        row[_S["q"]] = f.q
        row[_S["prior_q"]] = f.prior_q
        row[_S["prior_info"]] = _pack(f.prior_information)
        row[_S["data_info"]] = _pack(f.data_information)
        row[_S["cov"]] = _pack(f.covariance)
        self.put(frame, row)

    def _set_kind(self, frame: int, kind: str) -> None:
        row = self.get(frame)
        row[0] = _S_KINDS.index(kind)
        self.put(frame, row)

    def kind(self, frame: int) -> str:
        return _S_KINDS[int(self.get(frame)[0])]

    def read(self, frame: int) -> SmoothedFrame:
        row = self.get(frame)
        return SmoothedFrame(
            kind=_S_KINDS[int(row[0])],
            q=row[_S["q"]].copy(),
            prior_q=row[_S["prior_q"]].copy(),
            prior_information=_sym(row[_S["prior_info"]], _NV),
            data_information=_sym(row[_S["data_info"]], _NV),
            covariance=_sym(row[_S["cov"]], _NV),
        )


def _inv(A: np.ndarray) -> np.ndarray:
    return np.linalg.inv(0.5 * (A + A.T))


def _psd(A: np.ndarray, floor: float) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return (V * np.maximum(w, floor)) @ V.T


@dataclass
class _State:
    """A smoothed state of one frame in its chart."""

    frame: int
    time_s: float
    step: FilterStep
    x: np.ndarray
    P: np.ndarray


class _Smoother:
    def __init__(self, hand: HandModel, options: TrackerOptions, smooth: SmoothOptions) -> None:
        self.hand = hand
        self.model = hand.model
        self.opt = options
        self.smooth = smooth
        self.qc = options.spectral_density()

    def q_of(self, q_ref: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return self.hand.clamp(pin.integrate(self.model, q_ref, delta))

    def predict(self, st: _State, nxt: FilterStep) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The filter's prediction into ``nxt`` from ``st``'s state, and ``F̃``."""
        F, Q = constant_velocity(nxt.dt, self.qc)
        x = F @ st.step.x
        P = F @ st.step.P @ F.T + Q
        v = np.flatnonzero(nxt.released)
        if v.size:
            rows = np.r_[v, v + _NV]
            F = F.copy()
            F[rows] = 0.0
            x[v + _NV] = 0.0
            P[rows, :] = 0.0
            P[:, rows] = 0.0
            P[v, v] = self.opt.released_position_variance_rad2
            P[v + _NV, v + _NV] = self.opt.velocity_variance()[v]
        return x, P, F

    def rts(self, st: FilterStep, frame: int, t: float, later: _State) -> _State:
        """One backward step: frame ``frame`` (filtered ``st``) from the smoothed ``later``."""
        x_pred, P_pred, F = self.predict(_State(frame, t, st, st.x, st.P), later.step)
        q_later = pin.integrate(self.model, later.step.q_ref, later.x[:_NV])
        x_later = np.r_[pin.difference(self.model, st.q_ref, q_later), later.x[_NV:]]
        C = np.linalg.solve(P_pred, F @ st.P).T
        x = st.x + C @ (x_later - x_pred)
        P = st.P + C @ (later.P - P_pred) @ C.T
        return _State(frame, t, st, x, 0.5 * (P + P.T))

    def measured(self, s: _State) -> SmoothedFrame:
        """A measured frame's smoothed pose and its cavity prior."""
        st = s.step
        M = st.measurement_information
        z = pin.difference(self.model, st.q_ref, st.measurement_q)
        L = _inv(s.P)
        eta = L @ s.x
        L[:_NV, :_NV] -= M
        eta[:_NV] -= M @ z
        Pc = _inv(_psd(L, self.opt.information_floor))
        xc = Pc @ eta
        floor = self.opt.information_floor * np.eye(_NV)
        return SmoothedFrame(
            kind="measured",
            q=self.q_of(st.q_ref, s.x[:_NV]),
            prior_q=self.q_of(st.q_ref, xc[:_NV]),
            prior_information=_inv(Pc[:_NV, :_NV]),
            data_information=M - floor,
            covariance=s.P[:_NV, :_NV].copy(),
        )

    def unmeasured(self, s: _State) -> SmoothedFrame:
        P = s.P[:_NV, :_NV]
        q = self.q_of(s.step.q_ref, s.x[:_NV])
        return SmoothedFrame("kept", q, q, _inv(P), np.zeros((_NV, _NV)), P.copy())

    def bridge(self, before: _State, after: _State, t: float) -> SmoothedFrame:
        """A frame at ``t`` between two tracks: forward from ``before``, backward from
        ``after``, fused in ``before``'s chart."""
        F, Q = constant_velocity(t - before.time_s, self.qc)
        xf = F @ before.x
        Pf = F @ before.P @ F.T + Q
        F, Q = constant_velocity(after.time_s - t, self.qc)
        Fi = F.copy()
        Fi[:_NV, _NV:] *= -1.0  # F(τ)⁻¹ = F(−τ)
        xb = Fi @ after.x
        Pb = Fi @ (after.P + Q) @ Fi.T
        qb = pin.integrate(self.model, after.step.q_ref, xb[:_NV])
        xb = np.r_[pin.difference(self.model, before.step.q_ref, qb), xb[_NV:]]
        Lf, Lb = _inv(Pf), _inv(Pb)
        P = _inv(Lf + Lb)
        x = P @ (Lf @ xf + Lb @ xb)
        q = self.q_of(before.step.q_ref, x[:_NV])
        Pq = P[:_NV, :_NV]
        return SmoothedFrame("filled", q, q, _inv(Pq), np.zeros((_NV, _NV)), Pq.copy())


def smooth_track(
    log: FilterLog,
    hand: HandModel,
    tracker_options: TrackerOptions | None = None,
    options: SmoothOptions | None = None,
    out: SmoothedTrack | None = None,
) -> SmoothedTrack:
    """Smooth a tracked take: the RTS backward pass, gap filling and cavity priors.

    Parameters
    ----------
    log : FilterLog
        The filter after every frame (unwritten rows count as frames without a track).
    hand : HandModel
    tracker_options : TrackerOptions, optional
        Those the track was made with (its process noise and forgetting).
    options : SmoothOptions, optional
    out : SmoothedTrack, optional
        Where to write (e.g. a ``.npy`` file for a long take); a new in-memory one by default.

    Returns
    -------
    SmoothedTrack
        One :class:`SmoothedFrame` per frame of ``log``.
    """
    sm = _Smoother(hand, tracker_options or TrackerOptions(), options or SmoothOptions())
    n = log.n_frames
    out = out if out is not None else SmoothedTrack(n)
    if out.n_frames != n:
        raise FitError(f"the smoothed track has {out.n_frames} frames, the log {n}")
    later: _State | None = None  # the smoothed frame after this one, in the same track
    measured_after: _State | None = None  # the next measured frame (any track)
    pending: list[int] = []  # frames between this one and measured_after, unmeasured
    broken = False  # whether a track break lies between this frame and measured_after
    for k in range(n - 1, -1, -1):
        t = log.time_s(k) if log.written(k) else math.nan
        st = log.read(k)
        if st is None:
            pending.append(k)
            broken, later = True, None
            continue
        if later is None or later.step.kind == "start":
            broken = broken or later is not None
            s = _State(k, t, st, st.x, st.P)
        else:
            s = sm.rts(st, k, t, later)
        if st.kind == "predict":
            out._write(k, sm.unmeasured(s))
            pending.append(k)
        else:
            if pending and measured_after is not None and all(log.written(g) for g in pending):
                if measured_after.time_s - t <= sm.smooth.max_gap_s + 1e-9:
                    for g in pending:
                        if broken:
                            out._write(g, sm.bridge(s, measured_after, log.time_s(g)))
                        else:
                            out._set_kind(g, "filled")
            pending, broken = [], False
            out._write(k, sm.measured(s))
            measured_after = s
        later = s
    return out


def refine_frame(
    fitter: HandFitter,
    model_ids: np.ndarray,
    xyz_cam_m: np.ndarray,
    frame: SmoothedFrame,
    q_causal: np.ndarray,
    options: SmoothOptions | None = None,
    trusted: np.ndarray | None = None,
) -> tuple[FitResult, bool]:
    """A measured frame's smoothed pose against its dots; re-fitted where they disagree.

    Parameters
    ----------
    fitter : HandFitter
    model_ids, xyz_cam_m : (N,), (N, 3)
        The frame's labelled dots (camera frame [m]).
    frame : SmoothedFrame
        Its smoothed frame (``kind`` "measured").
    q_causal : (27,) float
        The causal fit of the frame: the trusted dots disagree with the smoothed pose when
        their RMS distance from it exceeds ``refit_rms_ratio`` times theirs from this one,
        and by more than ``refit_margin_m`` (each distance capped at ``FitOptions.
        outlier_m``: a dot the smoothed pose moved its digit away from counts, as the
        inlier RMS alone would not, but a wrong label no more than any outlier).
    options : SmoothOptions, optional
    trusted : (N,) bool, optional
        The dots the smoother trusts (default all): the criterion and the re-fit take only
        these, so that dots of a digit the smoother distrusted (a wrong finger's, wrongly
        labelled) do not pull the re-fit back where the causal fit had it; the cavity
        prior holds that digit where the frames around put it.

    Returns
    -------
    (FitResult, bool)
        The smoothed pose with its residuals, covariance and the cavity prior as prior
        information (status "ok"), or the re-fit from it (residuals over all the dots);
        and whether it was re-fitted.
    """
    opt = options or SmoothOptions()
    if frame.kind != "measured":
        raise FitError(f"only measured frames are refined, got a {frame.kind!r} frame")
    ev = fitter.evaluate(model_ids, xyz_cam_m, frame.q, status="ok")
    keep = np.ones(len(ev.model_ids), dtype=bool) if trusted is None else np.asarray(trusted)
    if keep.shape != (len(ev.model_ids),) or keep.dtype != bool:
        raise FitError(
            f"trusted must be a bool mask of the {len(ev.model_ids)} dots, got "
            f"{keep.dtype} of shape {keep.shape}"
        )
    if opt.refit and keep.any():
        causal = fitter.evaluate(model_ids, xyz_cam_m, q_causal, status="ok")
        if _disagree(fitter, ev, causal, keep, opt):
            prior = KalmanPrior(frame.prior_q, frame.prior_information)
            ids, xyz = np.asarray(model_ids)[keep], np.asarray(xyz_cam_m)[keep]
            refit = fitter.fit(ids, xyz, prior=prior, q_init=frame.q)
            if refit.ok:
                if keep.all():
                    return refit, True
                full = fitter.evaluate(model_ids, xyz_cam_m, refit.q, status="ok")
                return replace(
                    refit,
                    model_ids=full.model_ids,
                    residuals_m=full.residuals_m,
                    outlier=full.outlier,
                ), True
    return (
        replace(
            ev,
            information=frame.data_information,
            prior_information=frame.prior_information,
            covariance=frame.covariance,
        ),
        False,
    )


def _disagree(
    fitter: HandFitter, ev: FitResult, causal: FitResult, keep: np.ndarray, opt: SmoothOptions
) -> bool:
    """Whether the kept dots of the palm or of any one digit sit off ``ev`` (refine_frame):
    per part, so that one finger moved away is not averaged out by the rest of the hand."""
    cap = fitter.options.outlier_m
    part = digit_of_dots(fitter.glove, ev.model_ids)
    for k in np.unique(part[keep]):
        mine = keep & (part == k)
        rms, rms_causal = (
            float(np.sqrt(np.mean(np.minimum(r.residuals_m[mine], cap) ** 2))) for r in (ev, causal)
        )
        if not rms <= max(opt.refit_rms_ratio * rms_causal, rms_causal + opt.refit_margin_m):
            return True
    return False


def filled_result(fitter: HandFitter, frame: SmoothedFrame) -> FitResult:
    """A filled frame as a :class:`FitResult` without dots (status "predicted": no fit
    this frame), with the fill's covariance, so that confidences can be read from it."""
    if frame.kind != "filled":
        raise FitError(f"expected a filled frame, got a {frame.kind!r} frame")
    none = np.zeros(0, dtype=np.int64)
    ev = fitter.evaluate(none, np.zeros((0, 3)), frame.q, status="predicted")
    return replace(
        ev,
        message="filled by the smoother",
        covariance=frame.covariance,
        prior_information=frame.prior_information,
    )


__all__ = [
    "SMOOTHED_KINDS",
    "FilterLog",
    "SmoothOptions",
    "SmoothedFrame",
    "SmoothedTrack",
    "filled_result",
    "refine_frame",
    "smooth_track",
]
