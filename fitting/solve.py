"""Per-frame fit of the articulated hand to labelled 3D dots.

Problem
-------
For labelled dots ``i`` with targets ``y_i`` (camera frame [m]) and model points ``x_i``
fixed on link ``l_i`` (the glove's ``p_link_m``), find the tangent increment ``s`` around
the current configuration that minimises

    F(q) = ½ Σ_i ρ_c(|p_i(q) − y_i|²) / σ²  +  ½ δ(q)ᵀ Λ δ(q),    δ = q ⊖ q_prior

subject to the joint limits, where ``ρ_c`` is a robust loss (Cauchy by default) and
``(q_prior, Λ)`` the temporal prior (a Kalman prediction), or a very weak pull toward the
start when there is none.

Solver choice
-------------
A hand-written projected Levenberg–Marquardt (Gauss–Newton with adaptive damping) on the
CasADi kinematics of :mod:`fitting.kinematics`, rather than CasADi ``sqpmethod`` +
``qrqp`` (measured on this machine: ~2 ms a fit of 300 dots without JIT, 0.7 ms with JIT
but 10–60 s of gcc per build). Reasons:

* The CasADi graph depends only on the 16 link poses, not on the dot count: the dots
  enter through per-link 4×4 moment matrices, so the normal equations ``JᵀWJ`` cost the
  same for 30 or 1000 dots, there is no "max dots" padding, and no compiler is needed
  (one SX evaluation of poses + Jacobian is ~30 µs through CasADi's buffer API).
* The robust loss is iteratively reweighted least squares: the weights are refreshed at
  every Gauss–Newton step, which an SQP with a fixed Gauss–Newton Hessian would need
  nested solves for, and the Cauchy scale is annealed (graduated non-convexity) so that
  a start a few centimetres off is not trapped by mislabels.
* The Gauss–Newton information ``JᵀWJ`` the Kalman filter needs is a by-product.
* Joint limits are boxes on the tangent step, handled exactly by an active-set solve of
  the damped normal equations and a final projection, so every returned ``q`` respects
  the limits.

Why one file: the objective, its solver and the evaluation of a given pose share the
robust loss, the moment matrices and the kinematics' buffers.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from fitting.errors import FitError
from fitting.initial import ransac_kabsch, robust_kabsch
from fitting.kinematics import SymbolicKinematics, points_world
from fitting.markers import MarkerSet
from fitting.reach import reach_bounds, reach_gate
from fitting.result import FitResult
from handmodel import FINGERS, SKIN_LINKS, Glove, HandModel, HandModelError

log = logging.getLogger(__name__)

_LOSSES = ("cauchy", "huber", "l2")
_NV = 26


@dataclass(frozen=True)
class FitOptions:
    """Settings of :class:`HandFitter`.

    Attributes
    ----------
    sigma_m : float
        Standard deviation of a dot's position [m]: triangulation noise plus skin
        stretch. It scales the data term against the prior (information in 1/σ²).
    loss : str
        Robust loss on a dot's distance: "cauchy" (default), "huber" or "l2".
    robust_scale_m : float
        Scale ``c`` of the robust loss [m]: dots much farther than this lose their pull.
    anneal_start_m : float
        Without a prior or start, the Cauchy/Huber scale starts here and halves every
        iteration down to ``robust_scale_m`` (graduated non-convexity) [m].
    anneal_start_warm_m : float
        The same when the fit starts from a prior or a given ``q_init`` (a good start
        needs less annealing) [m].
    outlier_m : float
        A dot whose final distance exceeds this is reported as an outlier [m].
    min_dots : int
        Fewer labelled dots than this give the status "not_enough_dots".
    max_iterations : int
        Gauss–Newton iterations per fit.
    step_tol : float
        Stop when the largest step component is below this ([m] or [rad]).
    max_rms_m : float
        A fit whose inlier RMS distance exceeds this is "implausible" [m].
    max_outlier_share : float
        A fit rejecting more than this share of the dots is "implausible".
    weak_prior_information : float
        Information [1/m², 1/rad²] pulling toward the start when there is no prior, so
        that joints without dots stay put instead of drifting.
    ransac_hypotheses : int
        Triples tried by the RANSAC initialisation (no prior, no start given).
    dip_pip_ratio : float
        Soft coupling of each finger's DIP to its PIP flexion, DIP ≈ ratio × PIP
        (method.md §7: it holds loosely, with errors of 6–14° per task).
    dip_pip_sigma_rad : float or None
        Standard deviation of that coupling [rad]; None turns it off. It weighs about as
        much as a couple of dots 1 mm off, so it only decides when a finger's distal
        phalanges are barely seen.
    dip_pip_max_distal_dots : int or None
        The coupling acts only on the fingers with at most this many labelled dots on
        their distal phalanx (None: on every finger): where more are seen, they decide
        the DIP and the coupling would only bias it.
    seed : int
        Seed of the initialisation's random generator.
    """

    sigma_m: float = 0.0015
    loss: str = "cauchy"
    robust_scale_m: float = 0.005
    anneal_start_m: float = 0.04
    anneal_start_warm_m: float = 0.015
    outlier_m: float = 0.012
    min_dots: int = 6
    max_iterations: int = 30
    step_tol: float = 1e-5
    max_rms_m: float = 0.006
    max_outlier_share: float = 0.5
    weak_prior_information: float = 1e-2
    ransac_hypotheses: int = 48
    dip_pip_ratio: float = 2.0 / 3.0
    dip_pip_sigma_rad: float | None = None
    dip_pip_max_distal_dots: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        positive = (
            "sigma_m",
            "robust_scale_m",
            "anneal_start_m",
            "anneal_start_warm_m",
            "outlier_m",
            "max_rms_m",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise FitError(f"FitOptions.{name} must be a positive number, got {v!r}")
        if self.loss not in _LOSSES:
            raise FitError(f"FitOptions.loss must be one of {_LOSSES}, got {self.loss!r}")
        if not 3 <= self.min_dots:
            raise FitError(f"FitOptions.min_dots must be at least 3, got {self.min_dots!r}")
        if self.max_iterations < 1:
            raise FitError(f"FitOptions.max_iterations must be >= 1, got {self.max_iterations}")
        if not 0.0 < self.max_outlier_share <= 1.0:
            raise FitError(
                f"FitOptions.max_outlier_share must be in (0, 1], got {self.max_outlier_share}"
            )
        sd = self.dip_pip_sigma_rad
        if sd is not None and not (isinstance(sd, int | float) and math.isfinite(sd) and sd > 0):
            raise FitError(f"FitOptions.dip_pip_sigma_rad must be > 0 [rad] or None, got {sd!r}")
        nd = self.dip_pip_max_distal_dots
        if nd is not None and not (isinstance(nd, int) and nd >= 0):
            raise FitError(
                f"FitOptions.dip_pip_max_distal_dots must be an int >= 0 or None, got {nd!r}"
            )


@dataclass(frozen=True)
class KalmanPrior:
    """A Gaussian prior on the configuration (usually a Kalman prediction).

    Attributes
    ----------
    q_mean : (27,) float
        Prior mean configuration (wrist in the camera frame [m], quaternion, angles [rad]).
    information : (26, 26) float
        Inverse covariance of the tangent error ``q ⊖ q_mean`` (wrist linear and angular
        parts in the wrist's local frame) [1/m², 1/rad²]; symmetric positive semidefinite.
    """

    q_mean: np.ndarray
    information: np.ndarray

    def __post_init__(self) -> None:
        q = np.asarray(self.q_mean, dtype=float)
        L = np.asarray(self.information, dtype=float)
        if q.shape != (27,) or not np.all(np.isfinite(q)):
            raise FitError(f"KalmanPrior.q_mean must be 27 finite numbers, got shape {q.shape}")
        if L.shape != (_NV, _NV) or not np.all(np.isfinite(L)):
            raise FitError(
                f"KalmanPrior.information must be a finite ({_NV}, {_NV}) matrix, got {L.shape}"
            )
        object.__setattr__(self, "q_mean", q)
        object.__setattr__(self, "information", 0.5 * (L + L.T))


@dataclass(frozen=True)
class _Solution:
    q: np.ndarray
    e2: np.ndarray
    cost: float
    iterations: int
    converged: bool
    information: np.ndarray
    covariance: np.ndarray
    prior_information: np.ndarray


def _weights(e2: np.ndarray, scale: float, loss: str) -> np.ndarray:
    """IRLS weights ρ'(e²) of the robust loss (1 for small distances)."""
    if loss == "cauchy":
        return 1.0 / (1.0 + e2 / scale**2)
    if loss == "huber":
        e = np.sqrt(e2)
        return np.where(e <= scale, 1.0, scale / np.maximum(e, 1e-300))
    return np.ones_like(e2)


def _rho(e2: np.ndarray, scale: float, loss: str) -> np.ndarray:
    """Robust loss of squared distances [m²] (equal to e² near zero)."""
    if loss == "cauchy":
        return scale**2 * np.log1p(e2 / scale**2)
    if loss == "huber":
        e = np.sqrt(e2)
        return np.where(e <= scale, e2, 2.0 * scale * e - scale**2)
    return e2


def _box_solve(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Approximately solve ``min ½ sᵀAs − bᵀs`` with ``lo ≤ s[6:] ≤ hi`` (active set).

    Joints whose unconstrained step crosses a bound are fixed at it and the rest re-solved;
    a few rounds suffice because the outer Gauss–Newton loop repeats it every iteration.
    """
    s = np.linalg.solve(A, b)
    if np.all(s[6:] >= lo) and np.all(s[6:] <= hi):
        return s  # the usual case: no bound in the way
    n = len(b)
    fixed = np.zeros(n, dtype=bool)
    s = np.zeros(n)
    for _ in range(8):
        free = ~fixed
        rhs = b[free] - A[np.ix_(free, fixed)] @ s[fixed]
        s[free] = np.linalg.solve(A[np.ix_(free, free)], rhs)
        sj = s[6:]
        viol = ((sj < lo - 1e-12) | (sj > hi + 1e-12)) & free[6:]
        if not viol.any():
            break
        idx = np.flatnonzero(viol)
        s[6 + idx] = np.clip(sj[idx], lo[idx], hi[idx])
        fixed[6 + idx] = True
    s[6:] = np.clip(s[6:], lo, hi)
    return s


class HandFitter:
    """Fits the hand model to labelled dots, one frame at a time.

    Parameters
    ----------
    hand : HandModel
        The hand (its Pinocchio model is the kinematics' source of truth).
    glove : Glove or MarkerSet
        The points fitted: a glove's ``ids``, ``link`` and ``p_link_m`` give each dot's
        model point; any other :class:`~fitting.markers.MarkerSet` works the same.
    options : FitOptions, optional
        Solver settings.

    Notes
    -----
    The kinematics are built once in the constructor (~30 ms); :meth:`fit` reuses them,
    and :meth:`set_offsets` changes the model points without rebuilding anything. An
    instance is not thread-safe.
    """

    def __init__(
        self, hand: HandModel, glove: Glove | MarkerSet, options: FitOptions | None = None
    ) -> None:
        self.hand = hand
        self.glove = glove
        self.markers = glove if isinstance(glove, MarkerSet) else MarkerSet.from_glove(glove)
        self.options = options or FitOptions()
        self.model = hand.model
        self.kin = SymbolicKinematics(hand.model, SKIN_LINKS)
        self._order = np.argsort(self.markers.ids, kind="stable")
        self._sorted_ids = np.asarray(self.markers.ids)[self._order]
        self._link = np.asarray(self.markers.link, dtype=np.int64)
        self._lower = hand.lower
        self._upper = hand.upper
        # The DIP ≈ ratio × PIP coupling as rows over q (a revolute joint's tangent index is
        # its q index minus one, the free-flyer's quaternion taking 4 q slots for 3).
        self._couple = np.zeros((len(FINGERS), hand.nq))
        for row, finger in enumerate(FINGERS):
            self._couple[row, hand.q_index(f"{finger}_dip")] = 1.0
            self._couple[row, hand.q_index(f"{finger}_pip")] = -self.options.dip_pip_ratio
        self._couple_v = np.delete(self._couple, 6, axis=1)  # the same rows over the tangent
        self._distal_link = np.array([SKIN_LINKS.index(f"{f}_distal") for f in FINGERS])
        self.set_offsets(self.markers.offset_m)

    def set_offsets(self, offset_m: np.ndarray) -> None:
        """Replace every point's offset on its link (M, 3) [m], in the marker set's order.

        Neither the kinematics nor anything else is rebuilt: the points are data.
        """
        p = np.asarray(offset_m, dtype=float)
        if p.shape != (len(self._link), 3) or not np.all(np.isfinite(p)):
            raise FitError(f"offsets must be ({len(self._link)}, 3) finite [m], got {p.shape}")
        self._p_link = p.copy()
        # Reference point sets for the rigid initialisation: the palm in its own (= wrist)
        # frame, and every point on the relaxed and on the flat hand in the wrist frame.
        self._p_neutral = points_world(self.kin.poses(self.hand.neutral_q()), self._link, p)
        self._p_rest = points_world(self.kin.poses(self.hand.rest_q()), self._link, p)
        # Pose-free reach of each point, for the test before a cold fit (fitting.reach).
        self._reach, self._base = reach_bounds(self.hand, self._link, p)

    # ----------------------------------------------------------------------------- inputs
    def rows(self, model_ids: np.ndarray) -> np.ndarray:
        """Glove array rows of dot ids (raises :class:`FitError` for unknown ids)."""
        ids = np.asarray(model_ids)
        if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
            raise FitError(f"model_ids must be a 1-D integer array, got {ids.dtype} {ids.shape}")
        pos = np.searchsorted(self._sorted_ids, ids)
        pos = np.minimum(pos, len(self._sorted_ids) - 1)
        bad = self._sorted_ids[pos] != ids
        if bad.any():
            raise FitError(
                f"model_ids contains {int(bad.sum())} ids not on the glove or marker set "
                f"(first {int(ids[bad][0])}); ids run "
                f"{int(self._sorted_ids[0])}..{int(self._sorted_ids[-1])}"
            )
        return self._order[pos]

    def _check_inputs(self, model_ids: np.ndarray, xyz_cam_m: np.ndarray) -> tuple:
        xyz = np.asarray(xyz_cam_m, dtype=float)
        ids = np.asarray(model_ids)
        if ids.size == 0:
            ids = ids.astype(np.int64).reshape(0)
        if xyz.size == 0:
            xyz = xyz.reshape(0, 3)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise FitError(f"xyz_cam_m must have shape (N, 3), got {xyz.shape}")
        if ids.shape != (len(xyz),):
            raise FitError(
                f"model_ids must have shape ({len(xyz)},) to match xyz_cam_m, got {ids.shape}"
            )
        if not np.all(np.isfinite(xyz)):
            n_bad = int(np.sum(~np.all(np.isfinite(xyz), axis=1)))
            raise FitError(
                f"xyz_cam_m contains NaN or infinite values in {n_bad} of {len(xyz)} rows; "
                "drop unseen dots instead of passing NaN"
            )
        return ids, xyz, self.rows(ids)

    # --------------------------------------------------------------------------- results
    def data_terms(self, residuals_m: np.ndarray) -> np.ndarray:
        """(N,) each dot's ½ ρ(e²)/σ² in the objective, from its distances (N,) [m]."""
        e2, opt = np.square(np.asarray(residuals_m, dtype=float).reshape(-1)), self.options
        return 0.5 * _rho(e2, opt.robust_scale_m, opt.loss) / opt.sigma_m**2

    def evaluate(
        self,
        model_ids: np.ndarray,
        xyz_cam_m: np.ndarray,
        q: np.ndarray,
        *,
        status: str,
        message: str = "",
    ) -> FitResult:
        """A :class:`FitResult` for a given ``q`` (no fit): residuals, outliers, cost."""
        ids, xyz, rows = self._check_inputs(model_ids, xyz_cam_m)
        return self._result(ids, xyz, rows, np.asarray(q, dtype=float), status, message)

    def _result(self, ids, xyz, rows, q, status, message, sol=None, t0=None) -> FitResult:
        if np.all(np.isfinite(q)):
            T = self.kin.poses(q)
            e = np.linalg.norm(points_world(T, self._link[rows], self._p_link[rows]) - xyz, axis=1)
            T_cw = pin.XYZQUATToSE3(q[:7]).homogeneous
        else:
            e = np.full(len(ids), np.nan)
            T_cw = np.full((4, 4), np.nan)
        return FitResult(
            q=q,
            joint_names=self.hand.joint_names,
            T_cam_wrist=T_cw,
            model_ids=ids.copy(),
            residuals_m=e,
            outlier=np.nan_to_num(e, nan=np.inf) > self.options.outlier_m,
            cost=sol.cost if sol is not None else math.nan,
            status=status,
            message=message,
            iterations=sol.iterations if sol is not None else 0,
            converged=sol.converged if sol is not None else False,
            time_s=time.perf_counter() - t0 if t0 is not None else 0.0,
            information=sol.information if sol is not None else np.zeros((_NV, _NV)),
            covariance=sol.covariance if sol is not None else None,
            prior_information=sol.prior_information if sol is not None else None,
        )

    # -------------------------------------------------------------------------------- fit
    def fit(
        self,
        model_ids: np.ndarray,
        xyz_cam_m: np.ndarray,
        *,
        prior: KalmanPrior | None = None,
        q_init: np.ndarray | None = None,
    ) -> FitResult:
        """Fit the hand to labelled dots.

        Parameters
        ----------
        model_ids : (N,) int
            Glove dot id of each observation (``glove.ids`` values; repeats allowed).
        xyz_cam_m : (N, 3) float
            Observed dot positions in the camera frame [m]; finite.
        prior : KalmanPrior, optional
            Temporal prior; its mean is also the warm start unless ``q_init`` is given.
        q_init : (27,) float, optional
            Start configuration. Without it and without a prior, the wrist pose is found
            from the dots (rigid fits, several candidates, the best full fit kept).

        Returns
        -------
        FitResult
            Never raises for a bad fit: see ``status`` (or call ``raise_for_status()``).

        Raises
        ------
        FitError
            Malformed input: shapes, NaN/inf positions, ids not on the glove.
        """
        t0 = time.perf_counter()
        ids, xyz, rows = self._check_inputs(model_ids, xyz_cam_m)
        opt = self.options
        fallback = (
            np.asarray(q_init, dtype=float)
            if q_init is not None
            else (prior.q_mean if prior is not None else np.full(27, np.nan))
        )
        if q_init is not None or prior is not None:
            try:
                fallback = self.hand.clamp(self.hand.check_q(fallback, enforce_limits=False))
            except HandModelError as exc:
                raise FitError(f"the start configuration is not valid: {exc}") from exc
        if len(ids) < opt.min_dots:
            msg = f"{len(ids)} labelled dots given, at least {opt.min_dots} needed"
            return self._result(ids, xyz, rows, fallback, "not_enough_dots", msg, t0=t0)
        link, P = self._link[rows], self._p_link[rows]
        if q_init is not None or prior is not None:
            starts, anneal = [fallback], opt.anneal_start_warm_m
        else:
            # Without a start, first ask whether enough of the labels could be inliers of
            # any pose at all (fitting.reach): "ok" needs min_dots inliers and at most
            # max_outlier_share outliers. If not, the fit could only fail: skip it.
            gate = reach_gate(
                xyz,
                self._reach[rows],
                self._base[rows],
                opt.min_dots,
                opt.max_outlier_share,
                2 * opt.outlier_m,
            )
            if gate is not None:
                return self._result(ids, xyz, rows, fallback, *gate, t0=t0)
            starts, anneal = self._initial_candidates(rows, xyz), opt.anneal_start_m
        solutions = [self._solve(q0, link, P, xyz, prior, anneal) for q0 in starts]
        best = min(solutions, key=lambda sol: sol.cost)
        status, msg = self._judge(best, len(ids))
        return self._result(ids, xyz, rows, best.q, status, msg, sol=best, t0=t0)

    def _judge(self, sol: _Solution, n: int) -> tuple[str, str]:
        opt = self.options
        if not np.all(np.isfinite(sol.q)):
            return "failed", "the solver produced a non-finite configuration"
        e = np.sqrt(sol.e2)
        inl = e <= opt.outlier_m
        if inl.sum() < opt.min_dots:
            return "failed", f"only {int(inl.sum())} of {n} dots fit within {opt.outlier_m} m"
        share = 1.0 - inl.mean()
        if share > opt.max_outlier_share:
            return "implausible", f"{share:.0%} of the dots are outliers"
        rms = float(np.sqrt(np.mean(sol.e2[inl])))
        if rms > opt.max_rms_m:
            return "implausible", f"inlier RMS {rms * 1e3:.1f} mm > {opt.max_rms_m * 1e3:.1f} mm"
        return "ok", ""

    # ------------------------------------------------------------------------ init poses
    def _initial_candidates(self, rows: np.ndarray, xyz: np.ndarray) -> list[np.ndarray]:
        opt = self.options
        rng = np.random.default_rng(opt.seed)
        kw = dict(scale_start_m=opt.anneal_start_m * 2, scale_end_m=opt.robust_scale_m)
        found: list[tuple[float, np.ndarray, np.ndarray]] = []
        palm = self._link[rows] == 0
        # The palm's frame is the wrist frame, so p_link_m of palm dots is wrist-frame.
        if palm.sum() >= 4:
            Pp, Yp = self._p_link[rows[palm]], xyz[palm]
            found.append(robust_kabsch(Pp, Yp, **kw))
            rs = ransac_kabsch(
                Pp, Yp, rng, n_hypotheses=opt.ransac_hypotheses, inlier_m=2 * opt.robust_scale_m
            )
            if rs is not None:
                found.append(robust_kabsch(Pp, Yp, R0=rs[0], t0=rs[1], **kw))
        for ref in (self._p_neutral, self._p_rest):
            found.append(robust_kabsch(ref[rows], xyz, **kw))
        found.sort(key=lambda f: f[2])
        q_neutral = self.hand.neutral_q()
        starts = []
        for R, t, _ in found[:2]:
            starts.append(
                self.hand.configuration(q_neutral[7:], R_world_wrist=R, p_world_wrist_m=t)
            )
        # The dots may be too flat to tell palm-up from palm-down: also try the best
        # candidate turned over about its long (y) axis.
        R, t, _ = found[0]
        P = self._p_neutral[rows]
        sv = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
        if sv[2] < 0.15 * sv[0]:
            flip = R @ np.diag([-1.0, 1.0, -1.0])
            c = P.mean(axis=0)
            starts.append(
                self.hand.configuration(
                    q_neutral[7:], R_world_wrist=flip, p_world_wrist_m=t + (R - flip) @ c
                )
            )
        return starts

    # ---------------------------------------------------------------------------- solver
    def _solve(
        self,
        q_start: np.ndarray,
        link: np.ndarray,
        P: np.ndarray,
        Y: np.ndarray,
        prior: KalmanPrior | None,
        anneal_start_m: float,
    ) -> _Solution:
        opt = self.options
        model, kin = self.model, self.kin
        K = len(SKIN_LINKS)
        inv_var = 1.0 / opt.sigma_m**2
        if prior is None:
            prior = KalmanPrior(q_start, opt.weak_prior_information * np.eye(_NV))
        Lam, q_mu = prior.information, prior.q_mean
        # Per-dot homogeneous model points and their outer products: with these, the
        # normal equations reduce to per-link 4×4 moments, independent of the dot count.
        N = len(P)
        Xh = np.hstack([np.ones((N, 1)), P])
        XX = (Xh[:, :, None] * Xh[:, None, :]).reshape(N, 16)
        S = np.zeros((K, N))
        S[link, np.arange(N)] = 1.0

        def residuals(T: np.ndarray) -> np.ndarray:
            Tl = T[link]
            return np.einsum("nj,nja->na", Xh, Tl) - Y

        # (4,) the coupling's weight per finger [1/rad²]
        w_couple = np.zeros(len(FINGERS))
        if opt.dip_pip_sigma_rad is not None:
            w_couple[:] = opt.dip_pip_sigma_rad**-2
            if opt.dip_pip_max_distal_dots is not None:
                seen = np.bincount(link, minlength=K)[self._distal_link]
                w_couple[seen > opt.dip_pip_max_distal_dots] = 0.0
        C, Cv = self._couple, self._couple_v
        H_couple = Cv.T @ (w_couple[:, None] * Cv)

        def objective(e2: np.ndarray, q: np.ndarray, scale: float) -> float:
            d = pin.difference(model, q_mu, q)
            data = 0.5 * inv_var * float(np.sum(_rho(e2, scale, opt.loss)))
            rc = C @ q
            return data + 0.5 * float(d @ Lam @ d) + 0.5 * float(w_couple @ (rc * rc))

        q = np.array(q_start, dtype=float)
        lin = kin.linearise(q)
        r = residuals(lin.T)
        e2 = np.einsum("na,na->n", r, r)
        lam = 1e-3
        scale = max(opt.robust_scale_m, anneal_start_m)
        converged = False
        iterations = 0
        H_data = np.zeros((_NV, _NV))
        for _ in range(opt.max_iterations):
            iterations += 1
            w = _weights(e2, scale, opt.loss) * inv_var
            M = (S @ (w[:, None] * XX)).reshape(K, 4, 4)
            J_flat = lin.J.reshape(K * 12, _NV)
            H_data = J_flat.T @ np.matmul(M, lin.J.reshape(K, 4, 3 * _NV)).reshape(K * 12, _NV)
            b = S @ ((w[:, None, None] * Xh[:, :, None] * r[:, None, :]).reshape(N, 12))
            g = J_flat.T @ b.reshape(K * 12)
            d = pin.difference(model, q_mu, q)
            H = H_data + Lam + H_couple
            g = g + Lam @ d + Cv.T @ (w_couple * (C @ q))
            cost = objective(e2, q, scale)
            lo, hi = self._lower - q[7:], self._upper - q[7:]
            diag = np.diag(H).copy() + 1e-9
            accepted = False
            for _ in range(8):
                s = _box_solve(H + lam * np.diag(diag), -g, lo, hi)
                q_try = pin.integrate(model, q, s)
                q_try[7:] = np.clip(q_try[7:], self._lower, self._upper)
                lin_try = kin.linearise(q_try)
                r_try = residuals(lin_try.T)
                e2_try = np.einsum("na,na->n", r_try, r_try)
                cost_try = objective(e2_try, q_try, scale)
                if cost_try <= cost:
                    accepted = True
                    lam = max(lam / 3.0, 1e-7)
                    q, lin, r, e2 = q_try, lin_try, r_try, e2_try
                    break
                lam *= 8.0
            final_scale = scale <= opt.robust_scale_m
            small = not accepted or float(np.max(np.abs(s))) < opt.step_tol
            if final_scale and small:
                converged = True
                break
            scale = max(opt.robust_scale_m, 0.5 * scale)
        info = 0.5 * (H_data + H_data.T)
        # The weak pull keeps the posterior invertible where neither dots nor the prior
        # say anything (a joint without dots whose prior was released).
        from_prior = Lam + H_couple + opt.weak_prior_information * np.eye(_NV)
        posterior = info + from_prior
        return _Solution(
            q=q,
            e2=e2,
            cost=objective(e2, q, opt.robust_scale_m),
            iterations=iterations,
            converged=converged,
            information=info,
            covariance=np.linalg.inv(0.5 * (posterior + posterior.T)),
            prior_information=0.5 * (from_prior + from_prior.T),
        )
