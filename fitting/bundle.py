"""Bundle adjustment of a hand over many frames: poses, shape and marker offsets at once.

Problem
-------
Frames ``f`` (one configuration ``q_f`` each), shape parameters ``θ`` shared by all frames
(segment lengths and joint centres in the kinematics, :class:`~fitting.kinematics.
ShapeKinematics`, plus parameters only priors see), and markers ``m`` with an offset
``p_m`` on their link shared by all frames. Observations ``y_fm`` (camera frame [m]):

    F = ½ Σ_fm ρ(|T_l(q_f, θ) p̃_m − y_fm|²) / σ²  +  ½ Σ_terms |r_term|²

with a robust loss ρ (Cauchy) and Gaussian prior terms: on each offset about a mean that
may move with ``θ`` (a glove stretched onto the estimated hand), on ``θ`` (proportions),
on the joints beyond their anatomical range (soft), a weak anchor of each pose. Hard
bounds on the joints are kept by projection.

Design
------
As in mink's ``solve_ik`` (each task contributes ``H, c`` to one quadratic objective, the
solver apart), every term here is a small object with ``cost(state, lin)`` and
``accumulate(state, lin, eq)`` that adds its Gauss–Newton normal equations to a shared
:class:`NormalEquations`; :class:`BundleAdjuster` only sums, solves and steps.

Solver: Levenberg–Marquardt on the tangent of every pose (26 per frame), ``θ`` and the
offsets (3 per marker). A marker's offset enters its residuals linearly through its
link's rotation (``∂r/∂p = R``, ``RᵀR = I``), so each offset block of ``JᵀWJ`` is a
multiple of the identity and the offsets are eliminated exactly (Schur complement, as
points are in photogrammetric bundle adjustment). The reduced system over poses and
``θ`` is dense: its size is 26 F + P (about 1600 for 60 frames), built from one dense
block per link over the columns that link's markers touch (the wrist, the link's chain,
``θ``). Damping acts on the reduced system; the offsets follow exactly.

Derivatives are exact: CasADi for the kinematics (poses and their Jacobians in ``dq`` and
``θ``), analytic for the marker residuals; tests compare them with finite differences.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pinocchio as pin
from scipy.linalg import cho_factor, cho_solve
from scipy.sparse import csr_matrix

from fitting.errors import FitError
from fitting.kinematics import ShapeKinematics

log = logging.getLogger(__name__)

_NV = 26


@dataclass(frozen=True)
class Observations:
    """Labelled marker positions over frames.

    Attributes
    ----------
    frame : (N,) int64
        Frame index of each observation, in ``[0, F)``.
    marker : (N,) int64
        Row in the marker set of each observation (at most one per frame and marker).
    xyz_m : (N, 3) float64
        Observed position, camera frame [m].
    """

    frame: np.ndarray
    marker: np.ndarray
    xyz_m: np.ndarray

    def __post_init__(self) -> None:
        f = np.asarray(self.frame, dtype=np.int64).reshape(-1)
        m = np.asarray(self.marker, dtype=np.int64).reshape(-1)
        y = np.asarray(self.xyz_m, dtype=float).reshape(-1, 3)
        if not (len(f) == len(m) == len(y)) or not np.all(np.isfinite(y)):
            raise FitError("Observations need equal lengths and finite positions")
        object.__setattr__(self, "frame", f)
        object.__setattr__(self, "marker", m)
        object.__setattr__(self, "xyz_m", y)

    def __len__(self) -> int:
        return int(self.frame.size)


@dataclass
class BundleState:
    """What the bundle adjustment estimates.

    Attributes
    ----------
    Q : (F, 27) float64
        One configuration per frame (wrist in the camera frame).
    theta : (P,) float64
        Shape parameters; the first ``ShapeKinematics.n_params`` drive the kinematics.
    offsets : (M, 3) float64
        Each marker's position on its link [m].
    """

    Q: np.ndarray
    theta: np.ndarray
    offsets: np.ndarray

    def copy(self) -> BundleState:
        return BundleState(self.Q.copy(), self.theta.copy(), self.offsets.copy())


@dataclass
class Linearisation:
    """Link poses and Jacobians of every frame at one state (shared by the terms)."""

    T: np.ndarray  # (F, K, 4, 3)
    Jq: np.ndarray  # (F, K, 4, 3, 26)
    Jt: np.ndarray  # (F, K, 4, 3, P) (zero beyond the kinematic parameters)


class NormalEquations:
    """Gauss–Newton normal equations ``H x = −g`` over ``[dq_f (26 F), dθ (P), dp_m (3 M)]``.

    Kept by blocks: frames ``ff`` (F, 26, 26), frame–shape ``ft`` (F, 26, P), shape ``tt``
    (P, P), per-marker scalar ``mm`` (M,) (the offset block is ``mm · I``), shape–marker
    ``tm`` (M, P, 3), and frame–marker blocks ``fm`` (N, 26, 3) for the pairs
    ``(pair_f, pair_m)``; gradients ``gf`` (F, 26), ``gt`` (P,), ``gm`` (M, 3).
    """

    def __init__(self, F: int, P: int, M: int) -> None:
        self.F, self.P, self.M = F, P, M
        self.ff, self.ft, self.tt = np.zeros((F, _NV, _NV)), np.zeros((F, _NV, P)), np.zeros((P, P))
        self.mm, self.tm = np.zeros(M), np.zeros((M, P, 3))
        self.gf, self.gt, self.gm = np.zeros((F, _NV)), np.zeros(P), np.zeros((M, 3))
        self.pair_f = np.zeros(0, dtype=np.int64)
        self.pair_m = np.zeros(0, dtype=np.int64)
        self.fm = np.zeros((0, _NV, 3))


class Term(Protocol):
    """A part of the objective: its cost and its normal equations at a state."""

    def cost(self, state: BundleState, lin: Linearisation) -> float: ...

    def accumulate(self, state: BundleState, lin: Linearisation, eq: NormalEquations) -> None: ...


def _cauchy(e2: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Cauchy loss ρ(e²) and its weight ρ'(e²)."""
    return scale**2 * np.log1p(e2 / scale**2), 1.0 / (1.0 + e2 / scale**2)


class MarkerData:
    """Observed marker positions: ``ρ(|T_l(q_f, θ) p̃_m − y|²) / σ²`` (Cauchy ρ).

    Parameters
    ----------
    obs : Observations
    link : (M,) int
        Link (frame index of the kinematics) of each marker.
    sigma_m : float or (M,) float
        Standard deviation of an observed position [m], one for all or per marker.
    robust_scale_m : float
        Scale of the Cauchy loss [m].
    """

    def __init__(
        self,
        obs: Observations,
        link: np.ndarray,
        sigma_m: float | np.ndarray,
        robust_scale_m: float,
    ) -> None:
        self.obs = obs
        self.link = np.asarray(link, dtype=np.int64)[obs.marker]
        sigma = np.broadcast_to(np.asarray(sigma_m, dtype=float), np.shape(link))
        self.inv_var = (1.0 / sigma**2)[obs.marker]
        self.scale = robust_scale_m

    def residuals(self, state: BundleState, lin: Linearisation) -> np.ndarray:
        """(N, 3) model minus observed [m]."""
        o = self.obs
        Xh = np.hstack([np.ones((len(o), 1)), state.offsets[o.marker]])
        return np.einsum("nj,nja->na", Xh, lin.T[o.frame, self.link]) - o.xyz_m

    def cost(self, state: BundleState, lin: Linearisation) -> float:
        r = self.residuals(state, lin)
        rho, _ = _cauchy(np.einsum("na,na->n", r, r), self.scale)
        return 0.5 * float(np.sum(self.inv_var * rho))

    def accumulate(self, state: BundleState, lin: Linearisation, eq: NormalEquations) -> None:
        o = self.obs
        Xh = np.hstack([np.ones((len(o), 1)), state.offsets[o.marker]])
        Tl = lin.T[o.frame, self.link]
        r = np.einsum("nj,nja->na", Xh, Tl) - o.xyz_m
        _, w = _cauchy(np.einsum("na,na->n", r, r), self.scale)
        w = w * self.inv_var
        A = np.einsum("nj,njav->nav", Xh, lin.Jq[o.frame, self.link], optimize=True)  # (N,3,26)
        C = np.einsum("nj,njap->nap", Xh, lin.Jt[o.frame, self.link], optimize=True)  # (N,3,P)
        B = Tl[:, 1:, :].transpose(0, 2, 1)  # (N, 3, 3): ∂r/∂p = R
        sw = np.sqrt(w)[:, None, None]
        Aw, Cw = A * sw, C * sw
        rw = r * sw[:, :, 0]
        P = C.shape[2]
        # Per frame by BLAS (observations are grouped by frame, see _groups).
        for f, sel in self._frames(eq.F):
            a = Aw[sel].reshape(-1, _NV)
            c = Cw[sel].reshape(-1, P)
            eq.ff[f] += a.T @ a
            eq.ft[f] += a.T @ c
            eq.gf[f] += a.T @ rw[sel].reshape(-1)
        c_all = Cw.reshape(-1, P)
        eq.tt += c_all.T @ c_all
        eq.gt += c_all.T @ rw.reshape(-1)
        sel_m = self._marker_sum(eq.M)
        eq.mm += sel_m @ w  # Bᵀ B = I
        wB = B * w[:, None, None]
        eq.tm += (sel_m @ np.einsum("nap,nab->npb", C, wB).reshape(len(o), -1)).reshape(eq.M, P, 3)
        eq.gm += sel_m @ np.einsum("nab,na->nb", wB, r)
        eq.pair_f = np.concatenate([eq.pair_f, o.frame])
        eq.pair_m = np.concatenate([eq.pair_m, o.marker])
        eq.fm = np.concatenate([eq.fm, np.einsum("nav,nab->nvb", A, wB)])

    def _frames(self, F: int) -> list[tuple[int, np.ndarray]]:
        if not hasattr(self, "_frame_groups"):
            order = np.argsort(self.obs.frame, kind="stable")
            bounds = np.searchsorted(self.obs.frame[order], np.arange(F + 1))
            self._frame_groups = [
                (f, order[bounds[f] : bounds[f + 1]]) for f in range(F) if bounds[f + 1] > bounds[f]
            ]
        return self._frame_groups

    def _marker_sum(self, M: int):
        """Sparse (M, N) matrix summing per-observation rows into their markers."""
        if not hasattr(self, "_msum"):
            n = len(self.obs)
            self._msum = csr_matrix((np.ones(n), (self.obs.marker, np.arange(n))), shape=(M, n))
        return self._msum


class OffsetPrior:
    """Each marker's offset about a mean that may move with θ: ``(p_m − μ_m(θ)) / σ_m``.

    ``μ(θ) ≈ μ0 + N (θ − θ0)`` (linearised where the prior was last updated, see
    :meth:`relinearise`).

    Parameters
    ----------
    mean : callable θ -> (M, 3) or None
        The prior mean at θ [m]; None: a fixed mean ``mean0``.
    mean0 : (M, 3)
        The mean at ``theta0`` [m].
    sigma_m : (M,) float
        Spread of each offset about its mean [m] (inf: no prior).
    theta0 : (P,)
    jacobian : (M, 3, P) or None
        ``∂μ/∂θ`` at ``theta0`` (None: zero).
    """

    def __init__(
        self,
        mean0: np.ndarray,
        sigma_m: np.ndarray,
        theta0: np.ndarray,
        jacobian: np.ndarray | None = None,
    ) -> None:
        self.mu0 = np.asarray(mean0, dtype=float)
        self.info = 1.0 / np.asarray(sigma_m, dtype=float) ** 2  # 0 where sigma is inf
        self.theta0 = np.asarray(theta0, dtype=float).copy()
        P = len(self.theta0)
        self.N = np.zeros((len(self.mu0), 3, P)) if jacobian is None else np.asarray(jacobian)

    def mean(self, theta: np.ndarray) -> np.ndarray:
        """(M, 3) prior mean at θ (linearised) [m]."""
        return self.mu0 + np.einsum("map,p->ma", self.N, theta - self.theta0)

    def relinearise(self, mean0: np.ndarray, theta0: np.ndarray, jacobian: np.ndarray) -> None:
        """Move the linearisation point of ``μ(θ)``."""
        self.mu0, self.theta0, self.N = np.asarray(mean0), np.asarray(theta0).copy(), jacobian

    def cost(self, state: BundleState, lin: Linearisation) -> float:
        d = state.offsets - self.mean(state.theta)
        return 0.5 * float(np.sum(self.info[:, None] * d * d))

    def accumulate(self, state: BundleState, lin: Linearisation, eq: NormalEquations) -> None:
        d = state.offsets - self.mean(state.theta)
        w = self.info
        eq.mm += w
        eq.gm += w[:, None] * d
        # ∂d/∂θ = −N
        eq.tm -= w[:, None, None] * self.N.transpose(0, 2, 1)
        eq.tt += np.einsum("m,map,maq->pq", w, self.N, self.N)
        eq.gt -= np.einsum("m,map,ma->p", w, self.N, d)


class ThetaPrior:
    """A Gaussian prior on θ given as whitened residuals ``r(θ)`` and their Jacobian.

    Parameters
    ----------
    residual : callable θ -> (r (R,), J (R, P))
        Whitened (unit variance) residuals of the prior and ``∂r/∂θ``.
    """

    def __init__(self, residual) -> None:
        self.residual = residual

    def cost(self, state: BundleState, lin: Linearisation) -> float:
        r, _ = self.residual(state.theta)
        return 0.5 * float(r @ r)

    def accumulate(self, state: BundleState, lin: Linearisation, eq: NormalEquations) -> None:
        r, J = self.residual(state.theta)
        eq.tt += J.T @ J
        eq.gt += J.T @ r


class RangePrior:
    """Soft joint ranges: ``(θ − upper)/σ`` above, ``(lower − θ)/σ`` below, zero inside.

    Parameters
    ----------
    lower, upper : (20,) [rad]
        The range inside which a joint costs nothing (the anatomical limits).
    sigma_rad : float
        How steeply leaving it costs [rad].
    """

    def __init__(self, lower: np.ndarray, upper: np.ndarray, sigma_rad: float) -> None:
        self.lower, self.upper = np.asarray(lower), np.asarray(upper)
        self.info = 1.0 / sigma_rad**2

    def _excess(self, Q: np.ndarray) -> np.ndarray:
        a = Q[:, 7:]
        return np.maximum(a - self.upper, 0.0) - np.maximum(self.lower - a, 0.0)

    def cost(self, state: BundleState, lin: Linearisation) -> float:
        e = self._excess(state.Q)
        return 0.5 * self.info * float(np.sum(e * e))

    def accumulate(self, state: BundleState, lin: Linearisation, eq: NormalEquations) -> None:
        e = self._excess(state.Q)
        active = (e != 0.0).astype(float)
        idx = np.arange(6, _NV)
        eq.ff[:, idx, idx] += self.info * active
        eq.gf[:, 6:] += self.info * e


class PoseAnchor:
    """A weak pull of every joint angle toward its start: hidden joints stay put.

    Parameters
    ----------
    Q0 : (F, 27)
    information : float
        [1/rad²]
    """

    def __init__(self, Q0: np.ndarray, information: float) -> None:
        self.A0 = np.asarray(Q0)[:, 7:].copy()
        self.info = float(information)

    def cost(self, state: BundleState, lin: Linearisation) -> float:
        d = state.Q[:, 7:] - self.A0
        return 0.5 * self.info * float(np.sum(d * d))

    def accumulate(self, state: BundleState, lin: Linearisation, eq: NormalEquations) -> None:
        idx = np.arange(6, _NV)
        eq.ff[:, idx, idx] += self.info
        eq.gf[:, 6:] += self.info * (state.Q[:, 7:] - self.A0)


@dataclass(frozen=True)
class BundleResult:
    """What :meth:`BundleAdjuster.solve` returns.

    Attributes
    ----------
    state : BundleState
    cost : float
        Final objective.
    iterations : int
    converged : bool
    theta_covariance : (P, P) float
        Covariance of θ: the inverse of the information matrix (poses and offsets
        marginalised) at the solution, with the data term's σ and robust weights.
    offset_std_m : (M,) float
        Standard deviation of each offset (per axis, θ and poses fixed) [m].
    """

    state: BundleState
    cost: float
    iterations: int
    converged: bool
    theta_covariance: np.ndarray
    offset_std_m: np.ndarray


class BundleAdjuster:
    """Levenberg–Marquardt over poses, shape and offsets (module docstring).

    Parameters
    ----------
    kin : ShapeKinematics
        Link poses in configuration and kinematic shape parameters (frames: the links).
    model : pinocchio.Model
        The model the configurations live on (integration; each link's chain of joints).
    link : (M,) int
        Link of each marker (index into ``kin.frames``).
    n_theta : int
        Size of θ (at least ``kin.n_params``; the rest only priors see).
    lower, upper : (20,) [rad]
        Hard joint bounds, kept by projection.
    """

    def __init__(
        self,
        kin: ShapeKinematics,
        model: pin.Model,
        link: np.ndarray,
        n_theta: int,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> None:
        if n_theta < kin.n_params:
            raise FitError(f"n_theta ({n_theta}) must cover the kinematics' {kin.n_params}")
        self.kin = kin
        self.model = model
        self.link = np.asarray(link, dtype=np.int64)
        self.P = int(n_theta)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        # Tangent columns each link's pose depends on: the wrist and its chain of joints.
        self._chain: dict[int, np.ndarray] = {}
        for k, name in enumerate(kin.frames):
            j = model.frames[model.getFrameId(name)].parentJoint
            cols = []
            while j > 1:
                cols.append(int(model.joints[j].idx_v))
                j = model.parents[j]
            self._chain[k] = np.array([*range(6), *sorted(cols)], dtype=np.int64)

    # ---------------------------------------------------------------------------- pieces
    def linearise(self, state: BundleState) -> Linearisation:
        T, Jq, Jt = self.kin.linearise_shape(state.Q, state.theta[: self.kin.n_params])
        if self.P > self.kin.n_params:
            pad = np.zeros((*Jt.shape[:-1], self.P - self.kin.n_params))
            Jt = np.concatenate([Jt, pad], axis=-1)
        return Linearisation(T, Jq, Jt)

    def normal_equations(self, terms, state: BundleState, lin: Linearisation) -> NormalEquations:
        F, M = len(state.Q), len(state.offsets)
        eq = NormalEquations(F, self.P, M)
        for term in terms:
            term.accumulate(state, lin, eq)
        return eq

    def _reduce(self, eq: NormalEquations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eliminate the offsets: the reduced ``S`` and ``r`` over [dq (26 F), dθ (P)]."""
        F, P, M = eq.F, eq.P, eq.M
        Z = _NV * F + P
        S = np.zeros((Z, Z))
        for f in range(F):
            sl = slice(_NV * f, _NV * (f + 1))
            S[sl, sl] = eq.ff[f]
            S[sl, _NV * F :] = eq.ft[f]
            S[_NV * F :, sl] = eq.ft[f].T
        S[_NV * F :, _NV * F :] = eq.tt
        r = np.concatenate([eq.gf.reshape(-1), eq.gt])
        h = np.maximum(eq.mm, 1e-12)
        inv_sqrt_h = 1.0 / np.sqrt(h)
        link_of_pair = self.link[eq.pair_m]
        for k, chain in self._chain.items():
            markers = np.flatnonzero(self.link == k)
            if markers.size == 0:
                continue
            C = len(chain)
            row_of = np.full(M, -1)
            row_of[markers] = np.arange(markers.size)
            W = np.zeros((3 * markers.size, F * C + P))
            sel = np.flatnonzero(link_of_pair == k)
            i = row_of[eq.pair_m[sel]]
            f = eq.pair_f[sel]
            blk = eq.fm[sel][:, chain, :] * inv_sqrt_h[eq.pair_m[sel], None, None]  # (n, C, 3)
            rows = 3 * i[:, None, None] + np.arange(3)[None, None, :]
            cols = (f * C)[:, None, None] + np.arange(C)[None, :, None]
            W[rows, cols] = blk
            W[:, F * C :] = (
                (eq.tm[markers] * inv_sqrt_h[markers, None, None]).transpose(0, 2, 1).reshape(-1, P)
            )
            idx = np.concatenate(
                [(_NV * np.arange(F)[:, None] + chain[None, :]).reshape(-1), _NV * F + np.arange(P)]
            )
            S[np.ix_(idx, idx)] -= W.T @ W
            gm = (eq.gm[markers] * inv_sqrt_h[markers, None]).reshape(-1)
            r[idx] -= W.T @ gm
        return S, r, h

    def _back_substitute(self, eq: NormalEquations, z: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Offset steps ``dp_m = −(g_m + H_mz z) / h_m`` (M, 3)."""
        F = eq.F
        zf = z[: _NV * F].reshape(F, _NV)
        zt = z[_NV * F :]
        Hz = np.einsum("mpb,p->mb", eq.tm, zt)
        np.add.at(Hz, eq.pair_m, np.einsum("nvb,nv->nb", eq.fm, zf[eq.pair_f]))
        return -(eq.gm + Hz) / h[:, None]

    def _apply(self, state: BundleState, z: np.ndarray, dp: np.ndarray) -> BundleState:
        F = len(state.Q)
        new = state.copy()
        zf = z[: _NV * F].reshape(F, _NV)
        for f in range(F):
            q = pin.integrate(self.model, state.Q[f], zf[f])
            q[7:] = np.clip(q[7:], self.lower, self.upper)
            new.Q[f] = q
        new.theta = state.theta + z[_NV * F :]
        new.offsets = state.offsets + dp
        return new

    @staticmethod
    def total_cost(terms, state: BundleState, lin: Linearisation) -> float:
        return float(sum(t.cost(state, lin) for t in terms))

    # -------------------------------------------------------------------------------- LM
    def solve(
        self,
        terms,
        state: BundleState,
        *,
        max_iterations: int = 30,
        rel_tol: float = 1e-6,
        callback=None,
    ) -> BundleResult:
        """Minimise the sum of ``terms`` from ``state`` (Levenberg–Marquardt)."""
        lin = self.linearise(state)
        cost = self.total_cost(terms, state, lin)
        lam = 1e-4
        converged = False
        it = 0
        for it in range(1, max_iterations + 1):
            eq = self.normal_equations(terms, state, lin)
            S, r, h = self._reduce(eq)
            d = np.diag(S).copy() + 1e-9
            accepted = False
            for _ in range(10):
                try:
                    c = cho_factor(S + lam * np.diag(d), lower=False, check_finite=False)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                z = -cho_solve(c, r, check_finite=False)
                dp = self._back_substitute(eq, z, h)
                trial = self._apply(state, z, dp)
                lin_t = self.linearise(trial)
                cost_t = self.total_cost(terms, trial, lin_t)
                if cost_t <= cost:
                    accepted = True
                    gain = (cost - cost_t) / max(cost, 1e-300)
                    state, lin, cost = trial, lin_t, cost_t
                    lam = max(lam / 5.0, 1e-9)
                    break
                lam *= 10.0
            if callback is not None:
                callback(it, state, cost)
            log.debug("bundle iteration %d: cost %.6g, lambda %.2g", it, cost, lam)
            if not accepted or gain < rel_tol:
                converged = True
                break
        eq = self.normal_equations(terms, state, lin)
        S, _, h = self._reduce(eq)
        cov = self._theta_covariance(S)
        return BundleResult(
            state=state,
            cost=cost,
            iterations=it,
            converged=converged,
            theta_covariance=cov,
            offset_std_m=1.0 / np.sqrt(h),
        )

    def _theta_covariance(self, S: np.ndarray) -> np.ndarray:
        P = self.P
        Z = len(S)
        try:
            c = cho_factor(S + 1e-12 * np.eye(Z), lower=False, check_finite=False)
        except np.linalg.LinAlgError:
            return np.full((P, P), math.inf)
        E = np.zeros((Z, P))
        E[Z - P :, :] = np.eye(P)
        X = cho_solve(c, E, check_finite=False)
        cov = X[Z - P :, :]
        return 0.5 * (cov + cov.T)
