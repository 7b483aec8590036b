"""Designed dot colours: hues chosen so that every dot's neighbourhood is distinctive.

Why: identification (method.md §5) tells a dot from the other dots of its hue only by its
neighbours. A random assignment leaves many pairs of same-hue dots whose neighbourhoods
look alike: 94 % of the committed glove's dots see all 11 hues within d_th = 20 mm, so
eq. (1) ties (it scores only which hues are present), and eq. (2) is beaten where a
rival happens to have neighbours of the seen hues at the seen distances. Hues are ours
to choose, so :func:`design_hues` chooses them, in the spirit of coded patterns (De
Bruijn sequences, M-arrays: every window unique): it minimises a soft count of the
views of each dot in which a same-hue rival scores at least as well as the true model
node, under eq. (1) and eq. (2), for partial views of each dot's neighbourhood with
triangulation noise and neighbours moved by the pose.

The objective (:class:`DesignOptions` holds its settings). For model dot i and a *view*
V (a subset of the dots within d_th of i, those facing a random camera direction, each
kept with probability ``keep``), eq. (2) gives in the log domain

    log p_i'i = Σ_{k ∈ V} max(floor, max_{k' ∈ N(i'), hue k' = hue k}
                                     −(d_i'k' − d_ik)² / (2 σ_d²))

for every rival i' of i's hue (eq. (1): without the distance term), N the neighbours of
the pipeline's model graph (the whole rest-pose glove, ``whole``). The true node i
scores −c per seen neighbour (c = σ_n² / σ_d², the expected distance error term of two
noisy dots) except for those a view marks as moved (a neighbour on another link, across
a bent joint, with probability ``lost_cross``; a false or misplaced one on its own link,
``lost_same``), which it misses: the floor. A rival's terms use the noise-widened
σ² = σ_d² + 2 σ_n². Each (i, V, i') adds ``sigmoid((log p_i'i − log p_ii + margin) /
temperature)`` to the view's soft count S of winning rivals (eq. (1) and eq. (2) terms
weighted and added), and the objective is Σ_(i, V) g(S) with g(S) = s log(1 + S / s)
(``saturate`` s): a view already lost to several rivals gains little from losing one,
so the descent works on the views near the edge, which winner-takes-all decides (s = 0:
g(S) = S, the expected number of winning rivals). A move (one dot to another hue) is
scored exactly by re-summing the pairs it touches and their views.

Constraints: no two dots closer than ``adjacent_m`` share a hue (the first ring of
neighbours, about 1.5 dot spacings); hue counts stay within ``balance`` of each other.

Tried on the tuning seeds 0-2 and dropped (2026-12-22; eq. (2) + WTA precision on their
renders, 4 motions x 60 frames; the committed glove 85.60 %, today's 80.33 %): views taken
from rendered frames (the neighbours really seen, those a pose moved: 85.10 %; from the
random motion only, with the dots a bent hand brings within d_th: 84.97 %); rivals seen
with the dot weighted 0.3 (winner-takes-all mostly gives them their own node), 85.30 %;
no eq. (1) term, 84.96 %; 18 views instead of 12, 85.14 %; the committed glove refined
with its pairs weighted by how often the renders confused them (x 1 + 10 rate, 2 sweeps,
99 dots recoloured), 85.58 %. They spread like designs of one objective do; the errors
left are ~92 % on finger dots (the palm's rate is ~1 %), where intruding and moved
neighbours leave the true node few terms to win by.

:func:`score_glove` measures the result independently of the surrogate: it draws noisy
views, scores the true node and every same-hue rival exactly by eq. (1) and eq. (2) and
reports the share of views the true node wins and the median margin.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from handmodel._design_kernels import init_pairs, objective, score_views, sweep, tables
from handmodel.errors import DotGloveError
from handmodel.glove import HUES_DEG, Glove, generate_glove
from handmodel.hand import HandDimensions

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DesignOptions:
    """Settings of the hue design (:func:`design_hues`); lengths [m].

    Attributes
    ----------
    sweeps : int
        Passes over all dots (each dot tries every other hue once per pass). A 6th pass
        moved the tuning surrogate by +0.2 points only (2026-12-22): kept at 5.
    d_th_m : float
        Neighbour threshold of the identification (method.md §6: 20 mm).
    adjacent_m : float
        Dots closer than this never share a hue (first ring: ~1.5 spacings).
    sigma_d_m : float
        σ_d of eq. (2): the identification's recommended 0.5 mm.
    sigma_noise_m : float
        Error of a triangulated dot position (the renders': ~0.5 mm).
    log_floor : float
        Floor of a neighbour term: −(30°)² / (2 σ_c²) = −8 for σ_c = 7.5° (method.md §6).
    views : int
        Views drawn per dot.
    keep : float
        Probability that a facing neighbour is seen (detected in both cameras).
    facing_min : float
        Cosine above which a neighbour faces the view direction.
    weight_eq1, weight_eq2 : float
        Weights of the eq. (1) and eq. (2) terms of the objective.
    temperature : float
        Log-score scale of the sigmoid that counts a rival as winning.
    margin : float
        Log-score the true node is taken to lose to seen neighbours it cannot explain
        (dots of another finger or side, stretched skin, a wrong hue): a rival counts as
        winning from this far below the true node's score.
    balance : int
        Largest allowed difference between the counts of two hues.
    anneal : float
        Start temperature of simulated annealing (falls linearly to 0 over the sweeps);
        0: greedy descent. Tried on the tuning seeds, it did not pay.
    saturate : float
        s of the per-view loss g(S) = s log(1 + S / s); 0: g(S) = S. Chosen on the
        tuning seeds 0-2 among 0, 0.5, 0.25, 0.15, 0.1, 0.05.
    whole : bool
        The model graph is the whole rest-pose glove (the pipeline's default
        ``model_grouping="whole"``: palm and back dots within d_th are neighbours); False:
        one graph per side (method.md §4).
    lost_same, lost_cross : float
        Probability that a seen neighbour on the dot's own link (``lost_same``: a false or
        misplaced detection) or on another link (``lost_cross``: across a bent joint, skin
        stretch) is not where the rest pose puts it, so that the true node misses it as
        well (a floor term). Measured on renders of the tuning seeds: ~2-6 % and ~30 %;
        of 0.03 / 0.06 and 0.2 / 0.3 / 0.4, 0.03 and 0.3 score best on them.
    sigma_lost_m : float
        :func:`score_glove`: error of the distance to such a moved neighbour [m].
    """

    sweeps: int = 5
    d_th_m: float = 0.020
    adjacent_m: float = 0.010
    sigma_d_m: float = 0.0005
    sigma_noise_m: float = 0.0005
    log_floor: float = -8.0
    views: int = 12
    keep: float = 0.7
    facing_min: float = 0.2
    weight_eq1: float = 0.1
    weight_eq2: float = 1.0
    temperature: float = 2.0
    margin: float = 0.0
    balance: int = 6
    whole: bool = True
    anneal: float = 0.0
    saturate: float = 0.15
    lost_same: float = 0.03
    lost_cross: float = 0.3
    sigma_lost_m: float = 0.003

    def __post_init__(self) -> None:
        for name in ("d_th_m", "sigma_d_m", "sigma_noise_m", "temperature", "sigma_lost_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise DotGloveError(f"DesignOptions.{name} must be > 0, got {v!r}")
        if not 0 <= self.adjacent_m < self.d_th_m:
            raise DotGloveError(
                f"DesignOptions.adjacent_m must be in [0, d_th_m), got {self.adjacent_m!r}"
            )
        for name in ("sweeps", "views", "balance"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (0 if name == "sweeps" else 1)):
                raise DotGloveError(f"DesignOptions.{name} must be a positive integer, got {v!r}")
        for name in ("lost_same", "lost_cross"):
            v = getattr(self, name)
            if not 0 <= v < 1:
                raise DotGloveError(f"DesignOptions.{name} must be in [0, 1), got {v!r}")
        if not 0 < self.keep <= 1:
            raise DotGloveError(f"DesignOptions.keep must be in (0, 1], got {self.keep!r}")
        if not self.log_floor < 0:
            raise DotGloveError(f"DesignOptions.log_floor must be < 0, got {self.log_floor!r}")
        if self.anneal < 0 or self.saturate < 0:
            raise DotGloveError(
                f"DesignOptions.anneal and saturate must be >= 0, got {self.anneal!r}, "
                f"{self.saturate!r}"
            )
        if self.weight_eq1 < 0 or self.weight_eq2 < 0:
            raise DotGloveError("DesignOptions weights must be >= 0")


# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class _Neighbourhoods:
    """CSR lists of each dot's neighbours within d_th (all of them: what a camera may see).

    ``model`` marks the neighbours of the dot's own side (its model graph neighbours,
    method.md §4); ``view`` (nnz, views) which entries each view sees.
    """

    indptr: np.ndarray
    indices: np.ndarray
    d_m: np.ndarray
    model: np.ndarray
    view: np.ndarray
    adj_indptr: np.ndarray
    adj_indices: np.ndarray


def _neighbourhoods(glove: Glove, opt: DesignOptions, rng: np.random.Generator) -> _Neighbourhoods:
    p, n = glove.p_rest_m, glove.n_rest
    m = len(glove)
    tree = cKDTree(p)
    pairs = tree.query_pairs(opt.d_th_m, output_type="ndarray").astype(np.int64)
    both = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), np.int64)
    both = both[np.lexsort((both[:, 1], both[:, 0]))]
    indptr = np.searchsorted(both[:, 0], np.arange(m + 1)).astype(np.int64)
    idx = both[:, 1].copy()
    d = np.linalg.norm(p[both[:, 0]] - p[idx], axis=1)
    model = np.ones(idx.size, bool) if opt.whole else glove.side[both[:, 0]] == glove.side[idx]
    # Views: a direction about the dot's normal; neighbours facing it, each seen at random.
    v = n[:, None, :] + 0.8 * rng.standard_normal((m, opt.views, 3))
    v /= np.linalg.norm(v, axis=2, keepdims=True)
    facing = np.einsum("qd,qvd->qv", n[idx], v[both[:, 0]]) > opt.facing_min
    seen = facing & (rng.random(facing.shape) < opt.keep)
    p_lost = np.where(glove.link[both[:, 0]] == glove.link[idx], opt.lost_same, opt.lost_cross)
    lost = seen & (rng.random(facing.shape) < p_lost[:, None])
    view = seen.astype(np.int8) + lost.astype(np.int8)
    adj = d < opt.adjacent_m
    a_rows = both[adj]
    adj_indptr = np.searchsorted(a_rows[:, 0], np.arange(m + 1)).astype(np.int64)
    return _Neighbourhoods(indptr, idx, d, model, view, adj_indptr, a_rows[:, 1].copy())


# --------------------------------------------------------------------------- kernels


# --------------------------------------------------------------------------- driver

#: Largest glove :func:`design_hues` takes: the pair sums need ~36 bytes per dot².
MAX_DESIGN_DOTS = 2000


class _State:
    """Hues, member lists, neighbour tables and pair sums of one design run."""

    def __init__(self, hue: np.ndarray, nbh: _Neighbourhoods, opt: DesignOptions) -> None:
        n_hues = len(HUES_DEG)
        hue = hue.astype(np.int64).copy()
        m = hue.size
        self.nb = (nbh.indptr, nbh.indices, nbh.d_m, nbh.model, nbh.view)
        tab, tid, cnt = tables(hue, nbh.indptr, nbh.indices, nbh.d_m, nbh.model, n_hues)
        members = np.full((n_hues, m), -1, dtype=np.int64)
        n_members = np.zeros(n_hues, dtype=np.int64)
        pos = np.zeros(m, dtype=np.int64)
        for i, h in enumerate(hue):
            members[h, n_members[h]] = i
            pos[i] = n_members[h]
            n_members[h] += 1
        v = opt.views
        self.st = (
            hue,
            members,
            n_members,
            tab,
            tid,
            cnt,
            np.zeros((m, v)),
            np.zeros((m, v)),
            np.zeros((m, m, v), dtype=np.int16),
            np.zeros((m, m, v), dtype=np.float32),
            np.full(m, -1.0),
            pos,
            np.zeros((m, v)),
        )
        s2 = opt.sigma_d_m**2 + 2.0 * opt.sigma_noise_m**2
        self.par = np.array(
            [
                1.0 / (2.0 * s2),
                opt.log_floor,
                opt.sigma_noise_m**2 / opt.sigma_d_m**2,
                opt.weight_eq1,
                opt.weight_eq2,
                opt.temperature,
                opt.margin,
                opt.saturate,
            ]
        )
        self.objective = float(init_pairs(self.st, self.nb, self.par))

    @property
    def hue(self) -> np.ndarray:
        return self.st[0]


def _repair(hue: np.ndarray, nbh: _Neighbourhoods, rng: np.random.Generator) -> np.ndarray:
    """Give every dot that shares a hue with an adjacent dot a hue none of them has."""
    hue = hue.copy()
    n_hues = len(HUES_DEG)
    counts = np.bincount(hue, minlength=n_hues)
    for k in rng.permutation(hue.size):
        adj = nbh.adj_indices[nbh.adj_indptr[k] : nbh.adj_indptr[k + 1]]
        if not np.any(hue[adj] == hue[k]):
            continue
        free = np.setdiff1d(np.arange(n_hues), hue[adj])
        if free.size == 0:
            raise DotGloveError(
                f"dot {k} has neighbours of every hue within the adjacency radius: "
                "lower adjacent_m or spread the dots"
            )
        counts[hue[k]] -= 1
        hue[k] = int(free[np.argmin(counts[free])])
        counts[hue[k]] += 1
    return hue


@dataclass(frozen=True)
class DesignReport:
    """What :func:`design_hues` did.

    Attributes
    ----------
    objective_start, objective_end : float
        The objective per view (see the module docstring; lower is better) before and
        after.
    moved : tuple of int
        Dots that changed hue in each sweep.
    """

    objective_start: float
    objective_end: float
    moved: tuple[int, ...]


def design_hues(
    glove: Glove, options: DesignOptions | None = None, seed: int = 0
) -> tuple[np.ndarray, DesignReport]:
    """Choose the hue of every dot of ``glove`` (positions kept) by the objective above.

    Parameters
    ----------
    glove : Glove
        Positions, normals and sides of the dots; its hues are the starting point.
    options : DesignOptions, optional
    seed : int
        Seed of the views and of the order in which dots are visited.

    Returns
    -------
    hue_index : (M,) int64
        Index into :data:`~handmodel.glove.HUES_DEG` per dot.
    report : DesignReport
    """
    opt = options or DesignOptions()
    if len(glove) > MAX_DESIGN_DOTS:
        raise DotGloveError(
            f"design_hues takes at most {MAX_DESIGN_DOTS} dots, got a glove of {len(glove)}"
        )
    rng = np.random.default_rng(seed)
    nbh = _neighbourhoods(glove, opt, rng)
    state = _State(_repair(glove.hue_index, nbh, rng), nbh, opt)
    start = state.objective
    moved: list[int] = []
    for k in range(opt.sweeps):
        order = rng.permutation(len(glove)).astype(np.int64)
        uniform = rng.random(len(glove))
        # the annealing temperature falls linearly to 0: the last sweep is greedy
        temp = opt.anneal * max(0.0, 1.0 - k / max(opt.sweeps - 1, 1))
        n, gain = sweep(
            order, state.st, state.nb, state.par, nbh.adj_indptr, nbh.adj_indices,
            opt.balance, uniform, temp,
        )  # fmt: skip
        moved.append(int(n))
        state.objective += gain
        log.info("design sweep %d: %d dots changed hue, objective %.4f", k, n, state.objective)
        if n == 0 and temp == 0.0:
            break
    end = float(objective(state.st, state.par))
    per_view = len(glove) * opt.views
    return state.hue.copy(), DesignReport(start / per_view, end / per_view, tuple(moved))


def design_glove(
    dims: HandDimensions | None = None,
    n_dots: int = 1000,
    dot_radius_m: float = 0.0025,
    seed: int = 0,
    options: DesignOptions | None = None,
) -> tuple[Glove, DesignReport]:
    """A glove with designed hues: :func:`~handmodel.glove.generate_glove`'s dots, recoloured.

    The positions are those ``generate_glove(dims, n_dots, dot_radius_m, seed)`` places
    (Poisson-disc, evenly spaced, every link covered); :func:`design_hues` then chooses
    the hues. Same arguments, same glove.
    """
    glove = generate_glove(dims, n_dots=n_dots, dot_radius_m=dot_radius_m, seed=seed)
    hue, report = design_hues(glove, options, seed=seed)
    return replace(glove, hue_index=hue), report


def adjacent_same_hue(glove: Glove, adjacent_m: float = DesignOptions.adjacent_m) -> int:
    """Number of pairs of dots closer than ``adjacent_m`` [m] that share a hue."""
    pairs = cKDTree(glove.p_rest_m).query_pairs(adjacent_m, output_type="ndarray")
    return int(np.sum(glove.hue_index[pairs[:, 0]] == glove.hue_index[pairs[:, 1]]))


def score_glove(
    glove: Glove, options: DesignOptions | None = None, seed: int = 0
) -> dict[str, Any]:
    """How distinctive the glove's neighbourhoods are under eq. (1) and eq. (2).

    Draws ``options.views`` views per dot as the design does (but from ``seed``'s own
    stream, so a design is not scored on the views it was fitted to), adds distance
    noise of two dots' triangulation errors (σ = √2 ``sigma_noise_m``) and scores the
    true node and every same-hue rival exactly by eq. (1) and eq. (2) (method.md §5, in
    the log domain with the floor). Hue noise is left out: the hues are 30° apart and
    the renders' jitter at most 10°.

    Returns
    -------
    dict
        For ``"eq1"`` and ``"eq2"``: ``win_rate`` (share of views in which the true node
        beats every rival; a tie with n rivals counts 1/(n+1)) and ``margin_median`` (true
        minus best rival log-score); also ``adjacent_same_hue`` (pairs closer than
        ``adjacent_m`` sharing a hue), ``distinct_hues_within_d_th`` (median number of
        other hues among a dot's neighbours) and ``views``.
    """
    opt = options or DesignOptions()
    rng = np.random.default_rng([seed, 1])
    nbh = _neighbourhoods(glove, opt, rng)
    hue = glove.hue_index.astype(np.int64)
    tab, _, cnt = tables(hue, nbh.indptr, nbh.indices, nbh.d_m, nbh.model, len(HUES_DEG))
    members = np.full((len(HUES_DEG), len(glove)), -1, dtype=np.int64)
    n_members = np.bincount(hue, minlength=len(HUES_DEG)).astype(np.int64)
    for h in range(len(HUES_DEG)):
        idx = np.flatnonzero(hue == h)
        members[h, : idx.size] = idx
    noise = rng.normal(0.0, math.sqrt(2.0) * opt.sigma_noise_m, nbh.view.shape)
    noise[nbh.view == 2] = rng.normal(0.0, opt.sigma_lost_m, int(np.sum(nbh.view == 2)))
    nb = (nbh.indptr, nbh.indices, nbh.d_m, nbh.model, nbh.view)
    res = score_views(
        hue, tab, cnt, members, n_members, nb, noise, 1.0 / (2 * opt.sigma_d_m**2), opt.log_floor
    )
    distinct = [
        len(set(hue[nbh.indices[nbh.indptr[i] : nbh.indptr[i + 1]]].tolist()) - {hue[i]})
        for i in range(len(glove))
    ]
    out: dict[str, Any] = {}
    for e, name in enumerate(("eq1", "eq2")):
        out[name] = {
            "win_rate": round(float(res[2 + e].mean()), 4),
            "margin_median": round(float(np.median(res[e])), 2),
        }
    out["adjacent_same_hue"] = adjacent_same_hue(glove, opt.adjacent_m)
    out["distinct_hues_within_d_th"] = float(np.median(distinct)) if distinct else 0.0
    out["views"] = int(res[0].size)
    return out
