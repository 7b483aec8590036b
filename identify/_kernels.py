"""Compiled inner loops of the identification (method.md §5).

Why numba: the score of eq. (2) for one candidate pair (i, j) is a sum over the data
neighbours j' of a max over the same-hue model neighbours i'. For ~400 data nodes with
~90 same-hue candidates each, ~25 data neighbours and ~2-3 same-hue model neighbours per
class, that is ~36k pairs x ~25 ragged max-reductions. The numpy version (gather every
(pair, j', i') triple into flat arrays, then ``np.maximum.reduceat`` and ``np.add.reduceat``)
allocates several arrays of ~2-5 M elements per frame and took ~40-60 ms here, far over
the 15 ms budget of the whole stage; the loop below takes a few ms. The winner-takes-all
assignment (method.md §5) is a sequential greedy loop and is compiled for the same reason.
Kernels use ``cache=True`` so the compile cost (~1-2 s) is paid once per machine.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["group_top_two", "pair_log_scores", "winner_takes_all"]


@numba.njit(cache=True, nogil=True)
def _hue_d(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


@numba.njit(cache=True, nogil=True)
def pair_log_scores(
    pi: np.ndarray,
    pj: np.ndarray,
    model_hue: np.ndarray,
    data_hue: np.ndarray,
    m_ptr: np.ndarray,
    m_nbr_d: np.ndarray,
    m_nbr_hue: np.ndarray,
    d_indptr: np.ndarray,
    d_nbr_class: np.ndarray,
    d_nbr_d: np.ndarray,
    d_nbr_hue: np.ndarray,
    inv_2sc2: float,
    inv_2sd2: float,
    log_floor: float,
) -> np.ndarray:
    """log p_ij of eq. (2) (eq. (1) when ``inv_2sd2 == 0``) for candidate pairs.

    ``m_nbr_hue`` and ``d_nbr_hue`` are signed offsets [deg] of the neighbours' hues
    from the centre of their hue class, so same-class differences need no modulo.

    ``log p_ij = log c_ij + sum_{j'} max(log_floor, max_{i'} [log phi + log c_i'j'])`` with
    i' restricted to model neighbours of i in the hue class of j'.
    """
    n = pi.size
    out = np.empty(n)
    for p in range(n):
        i = pi[p]
        j = pj[p]
        dh = _hue_d(model_hue[i], data_hue[j])
        s = -dh * dh * inv_2sc2
        for q in range(d_indptr[j], d_indptr[j + 1]):
            k = d_nbr_class[q]
            dd = d_nbr_d[q]
            hq = d_nbr_hue[q]
            best = log_floor
            for r in range(m_ptr[i, k], m_ptr[i, k + 1]):
                # both hues are offsets from the same class centre: no wrap-around
                dhh = m_nbr_hue[r] - hq
                ddd = m_nbr_d[r] - dd
                v = -dhh * dhh * inv_2sc2 - ddd * ddd * inv_2sd2
                if v > best:
                    best = v
            s += best
        out[p] = s
    return out


@numba.njit(cache=True, nogil=True)
def winner_takes_all(
    order: np.ndarray, pi: np.ndarray, pj: np.ndarray, n_model: int, n_data: int
) -> np.ndarray:
    """Greedy assignment over pairs visited in ``order`` (best first).

    Returns, per data node, the index of its chosen pair or -1.
    """
    model_used = np.zeros(n_model, dtype=np.bool_)
    chosen = np.full(n_data, -1, dtype=np.int64)
    left = min(n_model, n_data)
    for t in range(order.size):
        p = order[t]
        i = pi[p]
        j = pj[p]
        if model_used[i] or chosen[j] >= 0:
            continue
        model_used[i] = True
        chosen[j] = p
        left -= 1
        if left == 0:
            break
    return chosen


@numba.njit(cache=True, nogil=True)
def group_top_two(pj: np.ndarray, s: np.ndarray, n_data: int) -> tuple[np.ndarray, np.ndarray]:
    """Per data node: index of its best pair (-1 if none) and the second-best score."""
    best = np.full(n_data, -1, dtype=np.int64)
    second = np.full(n_data, -np.inf)
    for p in range(pj.size):
        j = pj[p]
        b = best[j]
        if b < 0:
            best[j] = p
        elif s[p] > s[b]:
            second[j] = s[b]
            best[j] = p
        elif s[p] > second[j]:
            second[j] = s[p]
    return best, second
