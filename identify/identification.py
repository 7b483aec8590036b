"""Dot identification by the pose-invariant neighbourhood score (method.md §5)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import linear_sum_assignment

from ._errors import IdentifyError
from ._hue import PAPER_HUES_DEG, hue_class
from ._kernels import break_ties, group_top_two, pair_log_scores, winner_takes_all
from .graph import DataGraph, ModelGraph

__all__ = ["IdentifyParams", "Labels", "candidate_pairs", "identify", "log_scores"]

_log = logging.getLogger(__name__)
#: Nearest data neighbours summed for every candidate before the leader is completed.
_N_FIRST = 4


@dataclass(frozen=True)
class IdentifyParams:
    """Parameters of :func:`identify` (method.md §5, §6).

    Attributes
    ----------
    score : {"eq2", "eq1"}
        eq. (2) (with phi on neighbour distances, the paper's proposal) or eq. (1)
        (White et al. 2007).
    assignment : {"wta", "optimal"}
        Winner-takes-all (Scholz et al. 2005, as in the paper) or the optimal one-to-one
        assignment maximising the summed log-scores (``linear_sum_assignment``).
    sigma_c_deg : float
        sigma_c [deg]. The paper prints 7.5 on a hue scale whose adjacent dot hues are 30
        apart (H = 30 n, 12 slots round the circle, method.md §1), i.e. one unit per
        standard degree, so 7.5 deg.
    sigma_d_m : float
        sigma_d [m] of phi in eq. (2). Default the paper's printed 200 mm, which makes
        phi ~ 1 for d_th = 20 mm (method.md §6); ``benchmarks/identify_bench.py`` sweeps
        it. :meth:`recommended` uses the sweep's choice.
    d_th_m : float
        Neighbour threshold d_th [m] the graphs were built with (checked, not used to
        rebuild).
    hue_gate_deg : float
        Candidate model nodes i of data node j need dst(c_i, c_j) <= hue_gate_deg;
        others have c_ij <= exp(-15**2 / (2 * 7.5**2)) = e^-2 and are not scored.
    hue_classes_deg : tuple of float
        Nominal dot hues [deg] (default the paper's 11). Model neighbours are tabled by
        the class of their hue; the max over i' in eq. (1)/(2) is taken over the model
        neighbours in the hue class of j'.
    log_floor : float or None
        Lower bound of each neighbour term ``max_i' log(phi c_i'j')``. It stands for the
        model neighbours of other hue classes, whose c-factor is about
        exp(-30**2 / (2 sigma_c**2)) = e^-8 for the paper's 30 deg spacing (that value
        is the default, ``None``). It also keeps one unmatched neighbour (an occluded or
        spurious dot) from zeroing a product of 20-30 factors.
    min_neighbours : int
        Data nodes with fewer neighbours are left unlabelled: method.md §1's information
        argument needs N >= 3 neighbours for a unique code. 0 labels every node.
    min_log_score : float
        WTA step (2) "if p_ij > 0 record the pair, else stop", in the log domain: pairs
        with log p_ij <= min_log_score are never recorded (default -inf: the paper).
    prune_log_margin : float or None
        Speed, not in the paper: a candidate of data node j scoring more than this below
        j's best candidate is not recorded, and its sum is abandoned as soon as a partial
        sum proves it (every term is <= 0). Default 24 = three neighbours left
        unexplained at the default floor (-8 each): such a pair could only win j in WTA
        after all better model nodes went elsewhere, and is then nearly always wrong.
        With a sharp sigma_d most wrong candidates hit the floor within a few
        neighbours, which makes scoring ~2x faster. None scores every candidate
        completely (the paper's assignment exactly).
    """

    score: Literal["eq2", "eq1"] = "eq2"
    assignment: Literal["wta", "optimal"] = "wta"
    sigma_c_deg: float = 7.5
    sigma_d_m: float = 0.200
    d_th_m: float = 0.020
    hue_gate_deg: float = 15.0
    hue_classes_deg: tuple[float, ...] = PAPER_HUES_DEG
    log_floor: float | None = None
    min_neighbours: int = 3
    min_log_score: float = -math.inf
    prune_log_margin: float | None = 24.0

    def __post_init__(self) -> None:
        if self.score not in ("eq1", "eq2"):
            raise IdentifyError(
                f"IdentifyParams.score must be 'eq1' or 'eq2'; received {self.score!r}"
            )
        if self.assignment not in ("wta", "optimal"):
            raise IdentifyError(
                f"IdentifyParams.assignment must be 'wta' or 'optimal'; received "
                f"{self.assignment!r}"
            )
        for name in ("sigma_c_deg", "sigma_d_m", "d_th_m", "hue_gate_deg"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and val > 0):
                raise IdentifyError(f"IdentifyParams.{name} must be > 0; received {val!r}")
        if len(self.hue_classes_deg) == 0:
            raise IdentifyError("IdentifyParams.hue_classes_deg must not be empty")
        if self.log_floor is not None and not self.log_floor <= 0:
            raise IdentifyError(
                f"IdentifyParams.log_floor must be <= 0 or None; received {self.log_floor!r}"
            )
        if self.prune_log_margin is not None and not self.prune_log_margin > 0:
            raise IdentifyError(
                "IdentifyParams.prune_log_margin must be > 0 or None; received "
                f"{self.prune_log_margin!r}"
            )
        if self.min_neighbours < 0:
            raise IdentifyError(
                f"IdentifyParams.min_neighbours must be >= 0; received {self.min_neighbours!r}"
            )

    @property
    def effective_log_floor(self) -> float:
        """The floor actually used (see ``log_floor``)."""
        if self.log_floor is not None:
            return float(self.log_floor)
        cls = np.sort(np.asarray(self.hue_classes_deg, dtype=np.float64) % 360.0)
        gaps = np.diff(np.concatenate([cls, cls[:1] + 360.0]))
        gap = float(gaps.min()) if cls.size > 1 else 180.0
        return -(gap**2) / (2.0 * self.sigma_c_deg**2)

    @classmethod
    def recommended(cls, **overrides: object) -> IdentifyParams:
        """eq. (2) with the sigma_d chosen by the benchmark sweep: 0.5 mm.

        Tuned on the project's renders (``benchmarks/identify_bench.py``), where rest-pose
        distances between dots on one link are exact and triangulation errs by ~0.1 mm;
        0.3-0.5 mm was best (0.5 more robust on wrist rotation and pinch), 200 mm (the
        paper's) clearly worst. A real glove stretches and a real rig errs more: re-run
        the sweep on enrolled data; expect ~1-2 mm.
        """
        kw: dict[str, object] = {"sigma_d_m": 0.0005}
        kw.update(overrides)
        return cls(**kw)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Labels:
    """Identification result, one entry per data node.

    Attributes
    ----------
    model_id : (N,) int64
        Model dot id (``ModelGraph.ids``) of each data node; -1 unlabelled.
    log_score : (N,) float64
        log p_ij of the assigned pair; -inf when unlabelled.
    confidence : (N,) float64 in [0, 1]
        ``1 - exp(-(log p_ij - max_{i' != i} log p_i'j))``: 0 when another candidate
        model node scores at least as well for this data node, -> 1 as the assigned pair
        beats every other candidate by a growing log-likelihood margin; 1 when it was the
        only candidate (within ``IdentifyParams.prune_log_margin``); 0 when unlabelled.
    """

    model_id: np.ndarray
    log_score: np.ndarray
    confidence: np.ndarray

    def __len__(self) -> int:
        return len(self.model_id)

    @staticmethod
    def unlabelled(n: int) -> Labels:
        """All ``n`` nodes unlabelled."""
        return Labels(
            model_id=np.full(n, -1, dtype=np.int64),
            log_score=np.full(n, -np.inf),
            confidence=np.zeros(n),
        )


def _class_offset(hue_deg: np.ndarray, centre_deg: np.ndarray) -> np.ndarray:
    """Signed hue offset [deg] in [-180, 180) from a class centre."""
    return np.ascontiguousarray((hue_deg - centre_deg + 180.0) % 360.0 - 180.0)


def candidate_pairs(
    data: DataGraph,
    model: ModelGraph,
    params: IdentifyParams,
    nodes: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Hue-gated candidate pairs (model node i, data node j).

    ``nodes`` (N,) bool: only these data nodes get candidates (default all).

    Returns
    -------
    pi, pj : (P,) int64
        Model and data node indices, grouped by data node (``pj`` non-decreasing).
    """
    n = len(data)
    m = len(model)
    if n == 0 or m == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.argsort(model.hue_deg, kind="stable")
    h_sorted = model.hue_deg[order]
    ext_h = np.concatenate([h_sorted - 360.0, h_sorted, h_sorted + 360.0])
    ext_i = np.concatenate([order, order, order])
    g = min(params.hue_gate_deg, 179.999)
    hj = data.hue_deg % 360.0
    lo = np.searchsorted(ext_h, hj - g, side="left")
    hi = np.searchsorted(ext_h, hj + g, side="right")
    hi = np.minimum(hi, lo + m)
    cnt = hi - lo
    cnt[data.degree() < params.min_neighbours] = 0
    if nodes is not None:
        cnt[~nodes] = 0
    pj = np.repeat(np.arange(n, dtype=np.int64), cnt)
    start = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
    pi = ext_i[start + np.arange(pj.size)].astype(np.int64)
    return pi, pj


def log_scores(
    data: DataGraph,
    model: ModelGraph,
    pi: np.ndarray,
    pj: np.ndarray,
    params: IdentifyParams,
    *,
    prune: bool = False,
) -> np.ndarray:
    """log p_ij of eq. (1) or eq. (2) (method.md §5) for the pairs (pi, pj).

    Computed in the log domain, ``log p_ij = log c_ij + sum_{j' in N^D(j)} max_{i' in
    N^M(i)} [log phi(d_ii', d_jj') + log c_i'j']`` with ``log c = -dst**2 / (2 sigma_c**2)``
    and ``log phi = -(d_ii' - d_jj')**2 / (2 sigma_d**2)`` (eq. (1): no phi), so that sums
    over 20-30 neighbours cannot underflow. The max over i' runs over the model neighbours
    of i in the hue class of j', floored at ``params.effective_log_floor``.

    With ``prune`` (and ``params.prune_log_margin`` set) the pairs must be grouped by
    data node, as :func:`candidate_pairs` returns them, and pairs more than the margin
    below their data node's best get -inf (see :class:`IdentifyParams`).

    Returns
    -------
    (P,) float64 log-scores (<= 0; -inf when pruned).
    """
    if pi.size == 0:
        return np.zeros(0)
    classes = np.asarray(params.hue_classes_deg, dtype=np.float64)
    m_table, m_extra, m_n_extra = model.padded_hue_table(params.hue_classes_deg)
    node_cls = hue_class(data.hue_deg, classes)
    d_cls = node_cls[data.indices]
    # hues as signed offsets from their class centre (same class -> plain difference)
    d_off = _class_offset(data.hue_deg, classes[node_cls])[data.indices]
    inv_2sc2 = 1.0 / (2.0 * params.sigma_c_deg**2)
    inv_2sd2 = 0.0 if params.score == "eq1" else 1.0 / (2.0 * params.sigma_d_m**2)
    margin = math.inf
    if prune and params.prune_log_margin is not None:
        if pj.size > 1 and np.any(pj[1:] < pj[:-1]):
            raise IdentifyError("log_scores(prune=True) needs the pairs grouped by data node")
        margin = float(params.prune_log_margin)
    return pair_log_scores(
        np.ascontiguousarray(pi, dtype=np.int64),
        np.ascontiguousarray(pj, dtype=np.int64),
        np.ascontiguousarray(model.hue_deg, dtype=np.float64),
        np.ascontiguousarray(data.hue_deg, dtype=np.float64),
        m_table,
        m_extra,
        m_n_extra,
        np.ascontiguousarray(data.indptr, dtype=np.int64),
        np.ascontiguousarray(d_cls, dtype=np.int64),
        np.ascontiguousarray(data.nbr_d_m, dtype=np.float64),
        np.ascontiguousarray(d_off, dtype=np.float64),
        inv_2sc2,
        inv_2sd2,
        params.effective_log_floor,
        margin,
        _N_FIRST,
    )


def identify(
    data: DataGraph,
    model: ModelGraph,
    params: IdentifyParams | None = None,
    *,
    nodes: np.ndarray | None = None,
) -> Labels:
    """Label data nodes with model dot ids (method.md §5).

    Scores every hue-gated candidate pair with eq. (1) or eq. (2) in the log domain
    (:func:`log_scores`), then assigns one-to-one, either winner-takes-all (repeatedly
    take the best remaining pair, retire its row and column; ties broken by model index
    then data position, so the result does not depend on the order of the data nodes)
    or optimally (``scipy.optimize.linear_sum_assignment`` on -log p).

    Parameters
    ----------
    data : DataGraph
    model : ModelGraph
    params : IdentifyParams, optional
    nodes : (N,) bool, optional
        Label only these data nodes (default all). Not in the paper, for speed: all data
        nodes still serve as neighbours in eq. (1)/(2), but only these are candidates,
        so the one-to-one assignment runs among them alone.

    Returns
    -------
    Labels
        One entry per data node (-1 for those not in ``nodes``).
    """
    p = IdentifyParams() if params is None else params
    if not math.isclose(data.d_th_m, p.d_th_m) or not math.isclose(model.d_th_m, p.d_th_m):
        _log.warning(
            "identify: graphs built with d_th %.4g m (data) / %.4g m (model), params say %.4g m",
            data.d_th_m,
            model.d_th_m,
            p.d_th_m,
        )
    n = len(data)
    if nodes is not None:
        nodes = np.asarray(nodes, dtype=bool).reshape(-1)
        if nodes.shape != (n,):
            raise IdentifyError(
                f"identify: nodes must be an ({n},) bool mask; received shape {nodes.shape}"
            )
    pi, pj = candidate_pairs(data, model, p, nodes)
    if pi.size == 0:
        return Labels.unlabelled(n)
    s = log_scores(data, model, pi, pj, p, prune=True)
    ok = s > p.min_log_score
    if not ok.all():
        pi, pj, s = pi[ok], pj[ok], s[ok]
        if pi.size == 0:
            return Labels.unlabelled(n)

    if p.assignment == "wta":
        # ties: lower model index first, then the data node's position (lexicographic
        # x, y, z), which does not depend on the order of the data nodes
        xyz = data.xyz_m
        rank = np.empty(n, dtype=np.int64)
        rank[np.lexsort((xyz[:, 2], xyz[:, 1], xyz[:, 0]))] = np.arange(n)
        # quicksort on the score, then the tie-break within equal scores (rare): a full
        # 3-key lexsort of ~20k pairs cost ~2 ms here
        order = np.argsort(-s)
        break_ties(order, s, pi, rank[pj])
        chosen = winner_takes_all(order, pi, pj, len(model), n)
    else:
        chosen = _optimal(pi, pj, s, len(model), n)

    labelled = np.flatnonzero(chosen >= 0)
    cp = chosen[labelled]
    out = Labels.unlabelled(n)
    model_id = out.model_id
    log_score = out.log_score
    conf = out.confidence
    model_id[labelled] = model.ids[pi[cp]]
    log_score[labelled] = s[cp]
    # best score of another candidate of the same data node
    best_p, second = group_top_two(pj, s, n)
    bl = best_p[labelled]
    other = np.where(bl == cp, second[labelled], s[np.maximum(bl, 0)])
    margin = s[cp] - other
    conf[labelled] = np.where(np.isinf(other), 1.0, -np.expm1(-np.maximum(margin, 0.0)))
    return out


def _optimal(pi: np.ndarray, pj: np.ndarray, s: np.ndarray, m: int, n: int) -> np.ndarray:
    """Optimal one-to-one assignment; per data node its chosen pair or -1."""
    rows = np.unique(pj)
    cols = np.unique(pi)
    r_of = np.full(n, -1, dtype=np.int64)
    r_of[rows] = np.arange(rows.size)
    c_of = np.full(m, -1, dtype=np.int64)
    c_of[cols] = np.arange(cols.size)
    # forbidden entries cost more than any feasible full assignment could save
    big = float(np.abs(s).max() + 1.0) * (rows.size + 1)
    cost = np.full((rows.size, cols.size), big)
    pair_at = np.full((rows.size, cols.size), -1, dtype=np.int64)
    cost[r_of[pj], c_of[pi]] = -s
    pair_at[r_of[pj], c_of[pi]] = np.arange(pi.size)
    r, c = linear_sum_assignment(cost)
    chosen = np.full(n, -1, dtype=np.int64)
    hit = pair_at[r, c] >= 0
    chosen[rows[r[hit]]] = pair_at[r[hit], c[hit]]
    return chosen
