"""Compiled inner loops of the hue design (:mod:`handmodel.design`).

Why numba: a design pass tries every dot in every other hue, and each trial re-scores a
few thousand (dot, rival) pairs over ~36 neighbours and several views; in numpy that is
seconds per dot, compiled about a millisecond.

The state of a run: ``hue``; per hue its member dots (``members``, ``n_members``, ``pos``);
per dot and hue the distances and indices of its model neighbours of that hue (``tab``,
``tid``, ``cnt``); per dot and view its true scores (``t1``, ``t2``); per ordered pair
(dot i, rival r) and view the rival's eq. (1) unexplained-neighbour count ``u1`` and
eq. (2) log-score ``s2``, valid while i and r share a hue; per dot and view the soft
count ``S`` of its winning rivals, whose saturating loss is the objective. A move of
dot k to hue h is scored from the pairs it touches (:func:`move`), so a trial costs a few
thousand pair updates instead of a pass over all ~90 000 pairs.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["init_pairs", "move", "objective", "score_views", "set_hue", "sweep", "tables"]


@numba.njit(cache=True, nogil=True)
def tables(hue, indptr, indices, d_m, model, n_hues):
    """Per dot and hue: distances to (and indices of) its model neighbours of that hue."""
    m = hue.size
    width = 1
    for i in range(m):
        width = max(width, indptr[i + 1] - indptr[i])
    tab = np.zeros((m, n_hues, width))
    tid = np.full((m, n_hues, width), -1, dtype=np.int64)
    cnt = np.zeros((m, n_hues), dtype=np.int64)
    for i in range(m):
        for q in range(indptr[i], indptr[i + 1]):
            if model[q]:
                h = hue[indices[q]]
                tab[i, h, cnt[i, h]] = d_m[q]
                tid[i, h, cnt[i, h]] = indices[q]
                cnt[i, h] += 1
    return tab, tid, cnt


@numba.njit(cache=True, nogil=True, inline="always")
def _sigmoid(x):
    if x > 30.0:
        return 1.0
    if x < -30.0:
        return 0.0
    return 1.0 / (1.0 + math.exp(-x))


@numba.njit(cache=True, nogil=True, inline="always")
def _t1(cnt, r, hh, new, k, h0, h, dk):
    """1 if no model neighbour of r has hue hh (an eq. (1) floor term), else 0."""
    c = cnt[r, hh]
    if new and dk[r] >= 0.0:  # r's tables hold k, which moves from h0 to h
        if hh == h0:
            c -= 1
        if hh == h:
            c += 1
    return 1 if c <= 0 else 0


@numba.njit(cache=True, nogil=True, inline="always")
def _t2(tab, tid, cnt, r, hh, d, new, k, h0, h, dk, inv2s2, floor):
    """max(floor, max over r's model neighbours of hue hh of −(d' − d)² / (2σ²))."""
    best = floor
    skip = new and hh == h0 and dk[r] >= 0.0
    for w in range(cnt[r, hh]):
        if skip and tid[r, hh, w] == k:
            continue
        e = tab[r, hh, w] - d
        best = max(best, -e * e * inv2s2)
    if new and hh == h and dk[r] >= 0.0:
        e = dk[r] - d
        best = max(best, -e * e * inv2s2)
    return best


@numba.njit(cache=True, nogil=True)
def _full_true(i, hue, tab, tid, cnt, nb, par, new, k, h0, h, dk, o1, o2):
    """True scores of dot i in each view (eq. (1) into o1, eq. (2) into o2)."""
    indptr, indices, d_m, model, view = nb
    inv2s2, floor, c_true = par[0], par[1], par[2]
    o1[:] = 0.0
    o2[:] = 0.0
    for q in range(indptr[i], indptr[i + 1]):
        j = indices[q]
        hh = h if (new and j == k) else hue[j]
        if model[q]:
            a1, a2 = 0.0, -c_true
        else:  # a neighbour of the other side: the true node explains it only by chance
            a1 = floor * _t1(cnt, i, hh, new, k, h0, h, dk)
            a2 = _t2(tab, tid, cnt, i, hh, d_m[q], new, k, h0, h, dk, inv2s2, floor)
        for v in range(view.shape[1]):
            if view[q, v]:
                o1[v] += a1
                # a moved neighbour (view 2: across a bent joint) the true node misses too
                o2[v] += floor if view[q, v] == 2 else a2


@numba.njit(cache=True, nogil=True)
def _full_pair(i, r, hue, tab, tid, cnt, nb, par, new, k, h0, h, dk, o1, o2):
    """Rival r's eq. (1) floor count (o1) and eq. (2) score (o2) per view of dot i."""
    indptr, indices, d_m, _, view = nb
    inv2s2, floor = par[0], par[1]
    o1[:] = 0
    o2[:] = 0.0
    for q in range(indptr[i], indptr[i + 1]):
        j = indices[q]
        hh = h if (new and j == k) else hue[j]
        a1 = _t1(cnt, r, hh, new, k, h0, h, dk)
        a2 = _t2(tab, tid, cnt, r, hh, d_m[q], new, k, h0, h, dk, inv2s2, floor)
        for v in range(view.shape[1]):
            if view[q, v]:
                o1[v] += a1
                o2[v] += a2


@numba.njit(cache=True, nogil=True)
def _partial_pair(i, r, hue, tab, tid, cnt, nb, par, k, h0, h, dk, u_old, s_old, o1, o2):
    """Pair sums after the move from the stored ones: only terms that can change.

    Those are i's entry for k (its hue changes) and, when r's tables hold k, i's
    entries of hue h0 or h.
    """
    indptr, indices, d_m, _, view = nb
    inv2s2, floor = par[0], par[1]
    for v in range(view.shape[1]):
        o1[v] = u_old[v]
        o2[v] = s_old[v]
    r_holds_k = dk[r] >= 0.0
    for q in range(indptr[i], indptr[i + 1]):
        j = indices[q]
        hh = hue[j]
        if not (j == k or (r_holds_k and (hh == h0 or hh == h))):
            continue
        hn = h if j == k else hh
        d = d_m[q]
        da1 = _t1(cnt, r, hn, True, k, h0, h, dk) - _t1(cnt, r, hh, False, k, h0, h, dk)
        da2 = _t2(tab, tid, cnt, r, hn, d, True, k, h0, h, dk, inv2s2, floor) - _t2(
            tab, tid, cnt, r, hh, d, False, k, h0, h, dk, inv2s2, floor
        )
        for v in range(view.shape[1]):
            if view[q, v]:
                o1[v] += da1
                o2[v] += da2


@numba.njit(cache=True, nogil=True, inline="always")
def _fv(u1, s2, t1, t2, par, sign, row):
    """Add ``sign`` x one pair's sigmoid-counted wins of the rival to each view's ``row``."""
    floor, w1, w2, temp, margin = par[1], par[3], par[4], par[5], par[6]
    for v in range(t1.size):
        row[v] += sign * (
            w1 * _sigmoid((floor * u1[v] - t1[v] + margin) / temp)
            + w2 * _sigmoid((s2[v] - t2[v] + margin) / temp)
        )


@numba.njit(cache=True, nogil=True, inline="always")
def _g(x, c):
    """Loss of one (dot, view) from its soft count x of winning rivals: x, or with c > 0
    the saturating c log(1 + x / c), so that views lost to many rivals weigh little."""
    if c <= 0.0:
        return x
    return c * math.log1p(max(x, 0.0) / c)


@numba.njit(cache=True, nogil=True)
def _sum_g(S, par):
    total = 0.0
    for i in range(S.shape[0]):
        for v in range(S.shape[1]):
            total += _g(S[i, v], par[7])
    return total


@numba.njit(cache=True, nogil=True)
def init_pairs(st, nb, par):
    """Fill the true scores and the sums of every same-hue pair; return the objective."""
    hue, members, n_members, tab, tid, cnt, t1, t2, u1, s2, dk, _, S = st
    o1 = np.zeros(t1.shape[1], dtype=u1.dtype)
    o2 = np.zeros(t1.shape[1], dtype=s2.dtype)
    for i in range(hue.size):
        _full_true(i, hue, tab, tid, cnt, nb, par, False, -1, -1, -1, dk, t1[i], t2[i])
    S[:] = 0.0
    for i in range(hue.size):
        hi = hue[i]
        for a in range(n_members[hi]):
            r = members[hi, a]
            if r == i:
                continue
            _full_pair(i, r, hue, tab, tid, cnt, nb, par, False, -1, -1, -1, dk, o1, o2)
            u1[i, r] = o1
            s2[i, r] = o2
            _fv(u1[i, r], s2[i, r], t1[i], t2[i], par, 1.0, S[i])
    return _sum_g(S, par)


@numba.njit(cache=True, nogil=True)
def objective(st, par):
    """The objective from the stored pair sums (recounted, not the running view sums)."""
    hue, members, n_members, _, _, _, t1, t2, u1, s2, _, _, _ = st
    S = np.zeros(t1.shape)
    for i in range(hue.size):
        hi = hue[i]
        for a in range(n_members[hi]):
            r = members[hi, a]
            if r != i:
                _fv(u1[i, r], s2[i, r], t1[i], t2[i], par, 1.0, S[i])
    return _sum_g(S, par)


@numba.njit(cache=True, nogil=True, inline="always")
def _touch(i, tflag, touched, n_t):
    if not tflag[i]:
        tflag[i] = True
        touched[n_t] = i
        n_t += 1
    return n_t


@numba.njit(cache=True, nogil=True)
def move(k, h, commit, st, nb, par, mark, tn1, tn2, dS, touched, tflag):
    """Change of the objective if dot k took hue h; with ``commit`` also make the move.

    The pairs it changes add their change to their true dot's views in ``dS`` (zero on
    entry and on return); ``touched`` (M,) int lists those dots (``tflag`` marks them).
    """
    hue, members, n_members, tab, tid, cnt, t1, t2, u1, s2, dk, _, S = st
    n_t = 0
    indptr, indices, d_m, model, _ = nb
    h0 = hue[k]
    n_v = t1.shape[1]
    o1 = np.zeros(n_v, dtype=u1.dtype)
    o2 = np.zeros(n_v, dtype=s2.dtype)
    for q in range(indptr[k], indptr[k + 1]):
        if model[q]:
            dk[indices[q]] = d_m[q]
        j = indices[q]
        mark[j] = True
        _full_true(j, hue, tab, tid, cnt, nb, par, True, k, h0, h, dk, tn1[j], tn2[j])
    delta = 0.0
    # (a) k as the true dot: rivals of hue h0 go, rivals of hue h come
    for a in range(n_members[h0]):
        r = members[h0, a]
        if r != k:
            n_t = _touch(k, tflag, touched, n_t)
            _fv(u1[k, r], s2[k, r], t1[k], t2[k], par, -1.0, dS[k])
    for a in range(n_members[h]):
        r = members[h, a]
        _full_pair(k, r, hue, tab, tid, cnt, nb, par, True, k, h0, h, dk, o1, o2)
        n_t = _touch(k, tflag, touched, n_t)
        _fv(o1, o2, t1[k], t2[k], par, 1.0, dS[k])
        if commit:
            u1[k, r] = o1
            s2[k, r] = o2
    # (b) k as a rival: of the dots of hue h0 no longer, of those of hue h now
    for a in range(n_members[h0]):
        i = members[h0, a]
        if i != k:
            n_t = _touch(i, tflag, touched, n_t)
            _fv(u1[i, k], s2[i, k], t1[i], t2[i], par, -1.0, dS[i])
    for a in range(n_members[h]):
        i = members[h, a]
        _full_pair(i, k, hue, tab, tid, cnt, nb, par, True, k, h0, h, dk, o1, o2)
        ti1, ti2 = (tn1[i], tn2[i]) if mark[i] else (t1[i], t2[i])
        n_t = _touch(i, tflag, touched, n_t)
        _fv(o1, o2, ti1, ti2, par, 1.0, dS[i])
        if commit:
            u1[i, k] = o1
            s2[i, k] = o2
    # (c) dots that see k, against their other rivals
    for q in range(indptr[k], indptr[k + 1]):
        i = indices[q]
        hi = hue[i]
        for a in range(n_members[hi]):
            r = members[hi, a]
            if r == k or r == i:
                continue
            _partial_pair(i, r, hue, tab, tid, cnt, nb, par, k, h0, h, dk, u1[i, r],
                          s2[i, r], o1, o2)  # fmt: skip
            n_t = _touch(i, tflag, touched, n_t)
            _fv(o1, o2, tn1[i], tn2[i], par, 1.0, dS[i])
            _fv(u1[i, r], s2[i, r], t1[i], t2[i], par, -1.0, dS[i])
            if commit:
                u1[i, r] = o1
                s2[i, r] = o2
    # (d) every other dot, against rivals whose tables hold k
    for q in range(indptr[k], indptr[k + 1]):
        if not model[q]:
            continue
        r = indices[q]
        hr = hue[r]
        for a in range(n_members[hr]):
            i = members[hr, a]
            if mark[i] or i == r or i == k:
                continue
            _partial_pair(i, r, hue, tab, tid, cnt, nb, par, k, h0, h, dk, u1[i, r],
                          s2[i, r], o1, o2)  # fmt: skip
            n_t = _touch(i, tflag, touched, n_t)
            _fv(o1, o2, t1[i], t2[i], par, 1.0, dS[i])
            _fv(u1[i, r], s2[i, r], t1[i], t2[i], par, -1.0, dS[i])
            if commit:
                u1[i, r] = o1
                s2[i, r] = o2
    for a in range(n_t):
        i = touched[a]
        for v in range(S.shape[1]):
            delta += _g(S[i, v] + dS[i, v], par[7]) - _g(S[i, v], par[7])
            if commit:
                S[i, v] += dS[i, v]
            dS[i, v] = 0.0
        tflag[i] = False
    if commit:
        for q in range(indptr[k], indptr[k + 1]):
            j = indices[q]
            t1[j] = tn1[j]
            t2[j] = tn2[j]
        set_hue(k, h, st, nb)
    for q in range(indptr[k], indptr[k + 1]):
        dk[indices[q]] = -1.0
        mark[indices[q]] = False
    return delta


@numba.njit(cache=True, nogil=True)
def set_hue(k, h_new, st, nb):
    """Give dot k the hue h_new, keeping member lists and neighbour tables in step."""
    hue, members, n_members, tab, tid, cnt = st[0], st[1], st[2], st[3], st[4], st[5]
    pos = st[11]
    indptr, indices, d_m, model, _ = nb
    h_old = hue[k]
    if h_old == h_new:
        return
    last = members[h_old, n_members[h_old] - 1]
    members[h_old, pos[k]] = last
    pos[last] = pos[k]
    n_members[h_old] -= 1
    members[h_new, n_members[h_new]] = k
    pos[k] = n_members[h_new]
    n_members[h_new] += 1
    hue[k] = h_new
    for q in range(indptr[k], indptr[k + 1]):
        if not model[q]:
            continue
        j = indices[q]
        for w in range(cnt[j, h_old]):
            if tid[j, h_old, w] == k:
                last_w = cnt[j, h_old] - 1
                tab[j, h_old, w] = tab[j, h_old, last_w]
                tid[j, h_old, w] = tid[j, h_old, last_w]
                cnt[j, h_old] = last_w
                break
        tab[j, h_new, cnt[j, h_new]] = d_m[q]
        tid[j, h_new, cnt[j, h_new]] = k
        cnt[j, h_new] += 1


@numba.njit(cache=True, nogil=True)
def sweep(order, st, nb, par, adj_indptr, adj_indices, balance, uniform, temp):
    """One pass of annealed descent: each dot in ``order`` takes its best allowed hue.

    The best other hue is taken when it lowers the objective or, at temperature ``temp``
    > 0, with probability exp(-delta / temp) (``uniform``: one draw per dot of ``order``);
    ``temp`` 0 is greedy descent. Returns the number of dots that changed hue and the
    change of the objective.
    """
    hue, n_members = st[0], st[2]
    n_hues = n_members.size
    m = hue.size
    mark = np.zeros(m, dtype=np.bool_)
    tn1 = np.zeros(st[6].shape)
    tn2 = np.zeros(st[6].shape)
    dS = np.zeros(st[6].shape)
    touched = np.zeros(m, dtype=np.int64)
    tflag = np.zeros(m, dtype=np.bool_)
    moved = 0
    gain = 0.0
    for t in range(order.size):
        k = order[t]
        h0 = hue[k]
        spread = n_members.max() - n_members.min()
        best_h, best = h0, np.inf
        for h in range(n_hues):
            if h == h0:
                continue
            clash = False
            for a in range(adj_indptr[k], adj_indptr[k + 1]):
                if hue[adj_indices[a]] == h:
                    clash = True
                    break
            if clash:
                continue
            n_members[h] += 1
            n_members[h0] -= 1
            new_spread = n_members.max() - n_members.min()
            n_members[h] -= 1
            n_members[h0] += 1
            if new_spread > balance and new_spread > spread:
                continue
            delta = move(k, h, False, st, nb, par, mark, tn1, tn2, dS, touched, tflag)
            if delta < best:
                best_h, best = h, delta
        if best_h == h0:
            continue
        if best < -1e-9 or (temp > 0.0 and uniform[t] < math.exp(-best / temp)):
            gain += move(k, best_h, True, st, nb, par, mark, tn1, tn2, dS, touched, tflag)
            moved += 1
    return moved, gain


@numba.njit(cache=True, nogil=True)
def score_views(hue, tab, cnt, members, n_members, nb, noise, inv2s2, floor):
    """Exact eq. (1) and eq. (2) log-scores of each dot and its rivals, per view.

    ``noise`` (nnz, views) is added to the seen neighbour distances [m]. Returns, per dot
    and view, the margin of the true node over its best rival for eq. (1) and eq. (2)
    and its share of a win (1 alone, 1/(n+1) tied with n rivals, 0 beaten).
    """
    indptr, indices, d_m, _, view = nb
    m, n_v = hue.size, view.shape[1]
    out = np.zeros((4, m, n_v))
    for i in range(m):
        hi = hue[i]
        for v in range(n_v):
            best = np.full(2, -np.inf)
            own = np.zeros(2)
            ties = np.zeros(2)
            for a in range(-1, n_members[hi]):
                r = i if a < 0 else members[hi, a]
                if a >= 0 and r == i:
                    continue
                s1 = 0.0
                s2 = 0.0
                for q in range(indptr[i], indptr[i + 1]):
                    if not view[q, v]:
                        continue
                    h = hue[indices[q]]
                    if cnt[r, h] == 0:
                        s1 += floor
                    d = d_m[q] + noise[q, v]
                    b = floor
                    for w in range(cnt[r, h]):
                        e = tab[r, h, w] - d
                        b = max(b, -e * e * inv2s2)
                    s2 += b
                if a < 0:
                    own[0], own[1] = s1, s2
                    continue
                for e, s in ((0, s1), (1, s2)):
                    if s > best[e]:
                        best[e] = s
                    if s == own[e]:
                        ties[e] += 1
            for e in range(2):
                out[e, i, v] = own[e] - best[e]
                if own[e] > best[e]:
                    out[2 + e, i, v] = 1.0
                elif own[e] == best[e]:
                    out[2 + e, i, v] = 1.0 / (1.0 + ties[e])
    return out
