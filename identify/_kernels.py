"""Compiled inner loops of the identification (method.md §5).

Why numba: the score of eq. (2) for one candidate pair (i, j) is a sum over the data
neighbours j' of a max over the same-hue model neighbours i'. For ~400 data nodes with
~90 same-hue candidates each, ~25 data neighbours and ~2-3 same-hue model neighbours per
class, that is ~36k pairs x ~25 ragged max-reductions. The numpy version (gather every
(pair, j', i') triple into flat arrays, then ``np.maximum.reduceat`` and ``np.add.reduceat``)
allocates several arrays of ~2-5 M elements per frame and took ~40-60 ms here, far over
the 15 ms budget of the whole stage; the loop below takes a few ms. The winner-takes-all
assignment (method.md §5) is a sequential greedy loop and is compiled for the same reason.
Kernels use ``cache=True`` so the compile cost (~1-2 s) is paid once per machine, and
``error_model="numpy"`` so that a degenerate input (e.g. a singular triangulation) gives
inf / nan like numpy instead of raising ZeroDivisionError deep inside a kernel.

Why one file: the kernels share these settings and helpers (``_hue_d``), and each is a
loop that its stage's module calls once; split by stage they would be thin files.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["group_top_two", "pair_log_scores", "winner_takes_all"]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _hue_d(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


@numba.njit(cache=True, nogil=True, fastmath=True, inline="always", error_model="numpy")
def _term(
    i: int,
    q: int,
    m_table: np.ndarray,
    m_extra: np.ndarray,
    m_n_extra: np.ndarray,
    d_nbr_class: np.ndarray,
    d_nbr_d: np.ndarray,
    d_nbr_hue: np.ndarray,
    inv_2sc2: float,
    inv_2sd2: float,
    log_floor: float,
) -> float:
    """max(log_floor, max_{i'} [log phi + log c_i'j']) for data neighbour entry q."""
    k = d_nbr_class[q]
    dd = d_nbr_d[q]
    hq = d_nbr_hue[q]
    best = log_floor
    for w in range(m_table.shape[2]):
        dhh = m_table[i, k, w, 0] - hq
        ddd = m_table[i, k, w, 1] - dd
        best = max(best, -dhh * dhh * inv_2sc2 - ddd * ddd * inv_2sd2)
    for w in range(m_n_extra[i, k]):
        dhh = m_extra[i, k, w, 0] - hq
        ddd = m_extra[i, k, w, 1] - dd
        best = max(best, -dhh * dhh * inv_2sc2 - ddd * ddd * inv_2sd2)
    return best


@numba.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def pair_log_scores(
    pi: np.ndarray,
    pj: np.ndarray,
    model_hue: np.ndarray,
    data_hue: np.ndarray,
    m_table: np.ndarray,
    m_extra: np.ndarray,
    m_n_extra: np.ndarray,
    d_indptr: np.ndarray,
    d_nbr_class: np.ndarray,
    d_nbr_d: np.ndarray,
    d_nbr_hue: np.ndarray,
    inv_2sc2: float,
    inv_2sd2: float,
    log_floor: float,
    prune: float,
    n_first: int,
) -> np.ndarray:
    """log p_ij of eq. (2) (eq. (1) when ``inv_2sd2 == 0``) for candidate pairs.

    ``log p_ij = log c_ij + sum_{j'} max(log_floor, max_{i'} [log phi + log c_i'j'])`` with
    i' restricted to model neighbours of i in the hue class of j'.

    ``m_table`` (M, K, W, 2) holds, per model node and hue class, its first W neighbours
    as (hue offset [deg] from the class centre, distance [m]); unused slots have a hue
    offset so large that they never beat ``log_floor``; the rare further neighbours are
    in ``m_extra`` (``m_n_extra`` of them per cell). The fixed width makes the inner max
    branch-free (vectorised): ~2x faster than ragged ranges here. ``d_nbr_hue`` are the
    data neighbours' offsets from their class centre, so same-class differences need no
    modulo.

    Pruning (``prune < inf``; pairs grouped by data node, ``pj`` non-decreasing): a pair
    scoring below ``max_i log p_ij - prune`` of its data node gets -inf. Every term is
    <= 0, so a partial sum bounds the score from above and such a pair is abandoned as
    soon as its partial sum falls below the best complete score so far minus ``prune``;
    the best is found early by summing the ``n_first`` nearest neighbours of every
    candidate and completing the leader first. A last pass applies the final threshold,
    so the result does not depend on the order of visits.
    """
    n = pi.size
    out = np.empty(n)
    p0 = 0
    while p0 < n:
        j = pj[p0]
        p1 = p0 + 1
        while p1 < n and pj[p1] == j:
            p1 += 1
        lo = d_indptr[j]
        hi = d_indptr[j + 1]
        mid = hi if prune == np.inf else min(lo + n_first, hi)
        lead = p0
        for p in range(p0, p1):
            i = pi[p]
            dh = _hue_d(model_hue[i], data_hue[j])
            s = -dh * dh * inv_2sc2
            for q in range(lo, mid):
                s += _term(
                    i, q, m_table, m_extra, m_n_extra, d_nbr_class, d_nbr_d, d_nbr_hue,
                    inv_2sc2, inv_2sd2, log_floor,
                )  # fmt: skip
            out[p] = s
            if s > out[lead]:
                lead = p
        if mid < hi:
            best = -np.inf
            for t in range(p1 - p0 + 1):
                p = lead if t == 0 else p0 + t - 1  # the leader first, then the rest
                if t > 0 and p == lead:
                    continue
                i = pi[p]
                s = out[p]
                thr = best - prune
                if s >= thr:
                    for q in range(mid, hi):
                        s += _term(
                            i, q, m_table, m_extra, m_n_extra, d_nbr_class, d_nbr_d,
                            d_nbr_hue, inv_2sc2, inv_2sd2, log_floor,
                        )  # fmt: skip
                        if s < thr:
                            break
                out[p] = s if s >= thr else -np.inf
                best = max(best, out[p])
        if prune < np.inf:
            thr = out[p0:p1].max() - prune
            for p in range(p0, p1):
                if out[p] < thr:
                    out[p] = -np.inf
        p0 = p1
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def break_ties(order: np.ndarray, s: np.ndarray, key1: np.ndarray, key2: np.ndarray) -> None:
    """Within runs of equal ``s[order]``, sort ``order`` by (key1, key2) in place."""
    n = order.size
    a = 0
    while a < n:
        b = a + 1
        while b < n and s[order[b]] == s[order[a]]:
            b += 1
        for t in range(a + 1, b):  # insertion sort: runs are short
            o = order[t]
            r = t - 1
            while r >= a and (
                key1[order[r]] > key1[o] or (key1[order[r]] == key1[o] and key2[order[r]] > key2[o])
            ):
                order[r + 1] = order[r]
                r -= 1
            order[r + 1] = o
        a = b


@numba.njit(cache=True, nogil=True, error_model="numpy")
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


@numba.njit(cache=True, nogil=True, error_model="numpy")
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


# --------------------------------------------------------------------------- extraction


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def neighbour_label(dot: np.ndarray, q: int, pw: int) -> int:
    """The largest label among the 8 neighbours of flat index ``q`` in a label image
    of row length ``pw`` padded by one pixel (a region-growing round's adoption)."""
    a = max(dot[q - pw - 1], dot[q - pw], dot[q - pw + 1], dot[q - 1])
    b = max(dot[q + 1], dot[q + pw - 1], dot[q + pw], dot[q + pw + 1])
    return max(a, b)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def dot_regions(
    labels: np.ndarray,
    n_lab: int,
    s: np.ndarray,
    v: np.ndarray,
    h: np.ndarray,
    s_th: int,
    v_min_dot: int,
    min_area: int,
    max_area: int,
    min_frac: float,
    grow_rounds: int,
    cos_h: np.ndarray,
    sin_h: np.ndarray,
    taken: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dot nodes from the labelled regions enclosed by edges (method.md §2).

    ``labels`` (H, W) int32 are 4-connected regions of non-edge pixels (0 = edge). A
    region is a dot when its area is in ``[min_area, max_area]`` and at least
    ``min_frac`` of its pixels are saturated (``s > s_th`` and ``v > v_min_dot``).
    Saturated edge pixels then join the dot among their 8 neighbours (the highest dot
    number on ties), ``grow_rounds`` times, pixels adopted in a round counting as dot
    pixels in the next. Per dot: the centroid weighted by ``s - s_th`` over its saturated
    pixels, the same-weighted circular mean of OpenCV hue (via ``cos_h``/``sin_h`` tables
    indexed by H) and the saturated pixel count. Dots are in label order.

    ``taken`` is the ``dots`` map of an earlier call on the same image (or empty): a
    region that shares a pixel with one of its dots is not a dot here.

    Returns
    -------
    u, v : (N,) float64 centroid [px] in the coordinates of ``labels``
    hue_deg : (N,) float64 in [0, 360)
    count : (N,) float64 number of saturated dot pixels
    dots : ((H + 2) * (W + 2),) int32
        Dot number + 1 of every pixel (0 none) on a 1-px border, row-major.
    """
    hh, ww = labels.shape
    area = np.zeros(n_lab, np.int64)
    n_sat = np.zeros(n_lab, np.int64)
    blocked = np.zeros(n_lab, np.bool_)
    pw = ww + 2
    for y in range(hh):
        # run-length counts: most pixels sit in long runs of one big region, and
        # incrementing one counter per pixel would serialise on its memory cell
        cur = labels[y, 0]
        run = 0
        run_sat = 0
        for x in range(ww):
            lab = labels[y, x]
            if lab != cur:
                area[cur] += run
                n_sat[cur] += run_sat
                cur = lab
                run = 0
                run_sat = 0
            run += 1
            run_sat += (s[y, x] > s_th) & (v[y, x] > v_min_dot)
        area[cur] += run
        n_sat[cur] += run_sat
    if taken.size:
        for y in range(hh):
            row = (y + 1) * pw + 1
            for x in range(ww):
                if taken[row + x] > 0:
                    blocked[labels[y, x]] = True
    lut = np.zeros(n_lab, np.int32)  # dot number + 1 of each region, 0 = not a dot
    n = 0
    for lab in range(1, n_lab):
        if blocked[lab]:
            continue
        if min_area <= area[lab] <= max_area and n_sat[lab] >= min_frac * area[lab]:
            n += 1
            lut[lab] = n
    wsum = np.zeros(n)
    su = np.zeros(n)
    sv = np.zeros(n)
    sc = np.zeros(n)
    ss = np.zeros(n)
    cnt = np.zeros(n)
    # dot number + 1 of every pixel (its region's, or adopted for edge pixels), on a
    # 1-px zero border so that the 8 neighbours need no bounds checks
    dot = np.zeros((hh + 2) * pw, np.int32)
    if n == 0:
        return su, sv, sc, cnt, dot
    edge = np.empty(n_sat[0], np.int64)  # padded flat index of saturated edge pixels
    pending = 0
    # one pass: the dot map, the saturated edge pixels, and the sums over the dots' own
    # (non-edge) saturated pixels
    for y in range(hh):
        row = (y + 1) * pw + 1
        for x in range(ww):
            lab = labels[y, x]
            d = lut[lab]
            dot[row + x] = d
            sp = s[y, x]
            if sp <= s_th or v[y, x] <= v_min_dot:
                continue
            if lab == 0:
                edge[pending] = row + x
                pending += 1
            elif d > 0:
                d -= 1
                w = float(sp) - s_th
                wsum[d] += w
                su[d] += w * x
                sv[d] += w * y
                hp = h[y, x]
                sc[d] += w * cos_h[hp]
                ss[d] += w * sin_h[hp]
                cnt[d] += 1.0
    # grow the dots over their (saturated) edge ring, synchronously per round
    best = np.empty(pending, np.int32)
    adopted = np.empty(pending, np.int64)
    n_adopted = 0
    for _ in range(grow_rounds):
        if pending == 0:
            break
        for t in range(pending):
            best[t] = neighbour_label(dot, edge[t], pw)
        left = 0
        for t in range(pending):
            if best[t] > 0:
                dot[edge[t]] = best[t]
                adopted[n_adopted] = edge[t]
                n_adopted += 1
            else:
                edge[left] = edge[t]
                left += 1
        pending = left
    for t in range(n_adopted):
        q = adopted[t]
        y = q // pw - 1
        x = q - (y + 1) * pw - 1
        d = dot[q] - 1
        sp = s[y, x]
        w = float(sp) - s_th
        wsum[d] += w
        su[d] += w * x
        sv[d] += w * y
        hp = h[y, x]
        sc[d] += w * cos_h[hp]
        ss[d] += w * sin_h[hp]
        cnt[d] += 1.0
    hue = np.empty(n)
    for d in range(n):
        su[d] /= wsum[d]
        sv[d] /= wsum[d]
        hue[d] = np.rad2deg(np.arctan2(ss[d], sc[d])) % 360.0
    return su, sv, hue, cnt, dot


# --------------------------------------------------------------------------- stereo


@numba.njit(cache=True, nogil=True, error_model="numpy")
def triangulate_dlt(xl: np.ndarray, xr: np.ndarray, R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Least-squares DLT points (N, 3) of ``P1 = [I | 0]``, ``P2 = [R | T]``.

    ``xl``, ``xr`` (N, 2) are undistorted normalised coordinates; the 3x3 normal
    equations of each point are solved in closed form (adjugate).
    """
    n = xl.shape[0]
    out = np.empty((n, 3))
    A = np.empty((4, 3))
    b = np.empty(4)
    for p in range(n):
        # rows x * P[2] - P[0], y * P[2] - P[1] of both cameras: A X = b
        A[0, 0], A[0, 1], A[0, 2], b[0] = -1.0, 0.0, xl[p, 0], 0.0
        A[1, 0], A[1, 1], A[1, 2], b[1] = 0.0, -1.0, xl[p, 1], 0.0
        for r in range(2):
            c = xr[p, r]
            for k in range(3):
                A[2 + r, k] = c * R[2, k] - R[r, k]
            b[2 + r] = -(c * T[2] - T[r])
        m00 = m01 = m02 = m11 = m12 = m22 = 0.0
        v0 = v1 = v2 = 0.0
        for r in range(4):
            a0, a1, a2, br = A[r, 0], A[r, 1], A[r, 2], b[r]
            m00 += a0 * a0
            m01 += a0 * a1
            m02 += a0 * a2
            m11 += a1 * a1
            m12 += a1 * a2
            m22 += a2 * a2
            v0 += a0 * br
            v1 += a1 * br
            v2 += a2 * br
        c00 = m11 * m22 - m12 * m12
        c01 = m02 * m12 - m01 * m22
        c02 = m01 * m12 - m02 * m11
        c11 = m00 * m22 - m02 * m02
        c12 = m01 * m02 - m00 * m12
        c22 = m00 * m11 - m01 * m01
        det = m00 * c00 + m01 * c01 + m02 * c02
        out[p, 0] = (c00 * v0 + c01 * v1 + c02 * v2) / det
        out[p, 1] = (c01 * v0 + c11 * v1 + c12 * v2) / det
        out[p, 2] = (c02 * v0 + c12 * v1 + c22 * v2) / det
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def stereo_candidates(
    lines: np.ndarray,
    xr: np.ndarray,
    hue_l: np.ndarray,
    hue_r: np.ndarray,
    f_right: float,
    band_px: float,
    gate_deg: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (l, r) within ``band_px`` of the epipolar line and ``gate_deg`` in hue.

    ``lines`` (Nl, 3) are normalised epipolar lines (a, b, c with a^2 + b^2 = 1) in the
    right camera's normalised coordinates; ``xr`` (Nr, 2) the right dots there.

    Returns il, ir (sorted by il, then ir), the epipolar distance [px] and the circular
    hue distance [deg] of every pair.

    Only the right dots a line's band can reach are tested: over the dots' x range the
    band covers a range of y (for steep lines: over their y range, one of x), found by
    bisection in the dots sorted by y (x). The same pairs as testing all (2.4x faster on
    STB's rectified pair with its 2 200 chance dots an image, measured 2026-12-15).
    """
    nl = lines.shape[0]
    nr = xr.shape[0]
    cap = 16 * (nl + 1)
    il = np.empty(cap, np.int64)
    ir = np.empty(cap, np.int64)
    epi = np.empty(cap)
    dh = np.empty(cap)
    k = 0
    band_n = band_px / f_right
    by_x = np.argsort(xr[:, 0], kind="mergesort")
    by_y = np.argsort(xr[:, 1], kind="mergesort")
    sx, sy = xr[by_x, 0].copy(), xr[by_y, 1].copy()
    finite = nr > 0 and np.isfinite(xr).all()  # else (or for a non-finite line) test all
    todo, every = np.empty(nr, np.int64), np.arange(nr)
    for a in range(nl):
        la, lb, lc = lines[a, 0], lines[a, 1], lines[a, 2]
        ha = hue_l[a]
        m = nr + 1
        if finite and np.isfinite(la) and np.isfinite(lb) and np.isfinite(lc):
            # the window along the line's larger coefficient: y (divided by b) or x (by a)
            if abs(lb) >= abs(la):
                u, o, lo_o, hi_o, srt, order = lb, la, sx[0], sx[-1], sy, by_y
            else:
                u, o, lo_o, hi_o, srt, order = la, lb, sy[0], sy[-1], sx, by_x
            t1, t2 = -(o * lo_o + lc) / u, -(o * hi_o + lc) / u
            w = band_n / abs(u) + 1e-7  # a margin far above rounding: the test decides
            i0 = np.searchsorted(srt, min(t1, t2) - w, "left")
            i1 = np.searchsorted(srt, max(t1, t2) + w, "right")
            m = i1 - i0
            if m * m <= nr:  # a narrow window: into index order (insertion, a few dots)
                for j in range(m):
                    v, i = order[i0 + j], j - 1
                    while i >= 0 and todo[i] > v:
                        todo[i + 1], i = todo[i], i - 1
                    todo[i + 1] = v
            else:  # a wide one (a wide baseline): testing all is cheaper than sorting
                m = nr + 1
        idx = every if m > nr else todo[:m]
        for b in idx:
            e = abs(la * xr[b, 0] + lb * xr[b, 1] + lc)
            if e > band_n:
                continue
            d = _hue_d(ha, hue_r[b])
            if d > gate_deg:
                continue
            if k == cap:
                cap *= 2
                il = np.concatenate((il, np.empty(cap - k, np.int64)))
                ir = np.concatenate((ir, np.empty(cap - k, np.int64)))
                epi = np.concatenate((epi, np.empty(cap - k)))
                dh = np.concatenate((dh, np.empty(cap - k)))
            il[k] = a
            ir[k] = b
            epi[k] = e * f_right
            dh[k] = d
            k += 1
    return il[:k], ir[:k], epi[:k], dh[:k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def mutual_best(
    il: np.ndarray, ir: np.ndarray, cost: np.ndarray, nl: int, nr: int, margin: float
) -> np.ndarray:
    """Mask of pairs that are the cheapest of both their dots, by ``margin`` over the rest.

    Ties (equal lowest costs) count as ambiguous whenever ``margin > 0``; with
    ``margin == 0`` the first pair in order wins.
    """
    best_l = np.full(nl, -1, np.int64)
    second_l = np.full(nl, np.inf)
    best_r = np.full(nr, -1, np.int64)
    second_r = np.full(nr, np.inf)
    for p in range(il.size):
        c = cost[p]
        for side in range(2):
            o = il[p] if side == 0 else ir[p]
            best = best_l if side == 0 else best_r
            second = second_l if side == 0 else second_r
            b = best[o]
            if b < 0:
                best[o] = p
            elif c < cost[b]:
                second[o] = cost[b]
                best[o] = p
            elif c < second[o]:
                second[o] = c
    keep = np.zeros(il.size, np.bool_)
    for p in range(il.size):
        a = il[p]
        b = ir[p]
        keep[p] = (
            best_l[a] == p
            and best_r[b] == p
            and second_l[a] - cost[p] >= margin
            and second_r[b] - cost[p] >= margin
        )
    return keep


# --------------------------------------------------------------------------- graphs


@numba.njit(cache=True, nogil=True, error_model="numpy")
def segments_inside(
    uv: np.ndarray, edges: np.ndarray, mask: np.ndarray, step_px: float, keep: np.ndarray
) -> None:
    """Clear ``keep[e]`` when the image segment of edge e leaves ``mask`` (in place).

    The segment ``uv[a] -> uv[b]`` is sampled at ``ceil(length / step_px) + 1`` evenly
    spaced points (both ends included), each rounded to the nearest pixel; a sample
    outside the image counts as outside the mask. Edges already cleared are skipped.
    """
    hh, ww = mask.shape
    for e in range(edges.shape[0]):
        if not keep[e]:
            continue
        a = edges[e, 0]
        b = edges[e, 1]
        ua, va = uv[a, 0], uv[a, 1]
        du, dv = uv[b, 0] - ua, uv[b, 1] - va
        n_s = max(int(np.ceil(np.sqrt(du * du + dv * dv) / step_px)), 1) + 1
        for k in range(n_s):
            t = k / (n_s - 1)
            x = int(np.rint(ua * (1.0 - t) + uv[b, 0] * t))
            y = int(np.rint(va * (1.0 - t) + uv[b, 1] * t))
            if x < 0 or x >= ww or y < 0 or y >= hh or not mask[y, x]:
                keep[e] = False
                break


@numba.njit(cache=True, nogil=True, error_model="numpy")
def sorted_csr(
    edges: np.ndarray, d_m: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Symmetric CSR of an undirected edge list, each row sorted by (distance, index)."""
    deg = np.zeros(n + 1, np.int64)
    for e in range(edges.shape[0]):
        deg[edges[e, 0] + 1] += 1
        deg[edges[e, 1] + 1] += 1
    indptr = np.cumsum(deg)
    fill = indptr[:-1].copy()
    indices = np.empty(2 * edges.shape[0], np.int64)
    dist = np.empty(2 * edges.shape[0])
    for e in range(edges.shape[0]):
        for side in range(2):
            a = edges[e, side]
            b = edges[e, 1 - side]
            q = fill[a]
            indices[q] = b
            dist[q] = d_m[e]
            fill[a] = q + 1
    # insertion sort per row (rows hold ~10-30 entries)
    for a in range(n):
        lo = indptr[a]
        for q in range(lo + 1, indptr[a + 1]):
            bi = indices[q]
            bd = dist[q]
            r = q - 1
            while r >= lo and (dist[r] > bd or (dist[r] == bd and indices[r] > bi)):
                indices[r + 1] = indices[r]
                dist[r + 1] = dist[r]
                r -= 1
            indices[r + 1] = bi
            dist[r + 1] = bd
    return indptr, indices, dist
