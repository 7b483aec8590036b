"""Splitting dot regions that hold two dots: at the luma saddle between their darkness peaks.

Not in the paper (method.md §2 separates dots by their closed contours). Seen
obliquely, neighbouring dots are squeezed together and their gap of glove white
shrinks below a pixel; a camera's demosaicing and compression blur it further, and the
luma detector's 4-connected dot mask (:mod:`identify.colour`) then holds both dots in
one region, whose centroid lies between them. Inside such a region each dot is still a
peak of luma darkness (how far below the local glove white a pixel is), with a dip
between the two. :func:`split_regions` keeps the peaks that a deep enough dip separates
from every darker peak of their region and gives each pixel of the region to the peak
its steepest ascent reaches.

Measured on the tuning seeds 0-2 (20 frames a take; ``saddle_frac`` 0.9, darkness
smoothed by σ = 0.7 px, peaks at least 2 px apart; recall over the dots visible in both
cameras through the pipeline): webcam preset random 51.8 -> 55.8 %, grasp_sequence 71.4
-> 73.7 %, fist 71.1 -> 73.7 %; uncompressed 61.6 -> 64.8 %, 78.2 -> 80.5 %, 78.4 ->
80.8 %; label precision 99.05-99.46 % (was 99.15-99.60 %). Of the visible dots of a
webcam image of ``random`` (seed 0), 14 % had no detection within 4 px, 10 % now.
0.95 split single dots (webcam random 55.4 %), 0.8 kept merged ones; σ = 1 px smoothed
real dips away (webcam random 54.6 %). On a cluttered scene (a ``fist`` take, seed 0)
every frame stays ``ok``: webcam recall 66.7 -> 69.9 %, precision 99.7 -> 99.5 %;
uncompressed 72.4 -> 75.6 %, 99.7 -> 99.2 %.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["split_regions"]

#: The 8 neighbours (dy, dx) of a pixel.
_DY = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_DX = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)


@numba.njit(cache=True, nogil=True)
def _ascend(labels: np.ndarray, dark: np.ndarray, y: int, x: int) -> tuple[int, int]:
    """The peak (see :func:`split_regions`) that steepest ascent from (y, x) reaches
    inside the region of (y, x): to the darkest neighbour while one is darker, then
    along a plateau to earlier pixels in raster order."""
    hh, ww = labels.shape
    lab = labels[y, x]
    while True:
        by, bx, best = y, x, dark[y, x]
        ty, tx = -1, -1
        for t in range(8):
            yy, xx = y + _DY[t], x + _DX[t]
            if 0 <= yy < hh and 0 <= xx < ww and labels[yy, xx] == lab:
                if dark[yy, xx] > best:
                    by, bx, best = yy, xx, dark[yy, xx]
                elif t < 4 and ty < 0 and dark[yy, xx] == dark[y, x]:
                    ty, tx = yy, xx
        if by == y and bx == x:
            if ty < 0:
                return y, x
            by, bx = ty, tx
        y, x = by, bx


@numba.njit(cache=True, nogil=True)
def _line_min(dark: np.ndarray, y0: int, x0: int, y1: int, x1: int) -> float:
    """Smallest value of ``dark`` on the straight line between two pixels (nearest
    pixel every half pixel)."""
    n = int(2.0 * max(abs(y1 - y0), abs(x1 - x0))) + 1
    lo = min(dark[y0, x0], dark[y1, x1])
    for k in range(1, n):
        f = k / n
        yy = int(np.floor(y0 + f * (y1 - y0) + 0.5))
        xx = int(np.floor(x0 + f * (x1 - x0) + 0.5))
        lo = min(lo, dark[yy, xx])
    return lo


@numba.njit(cache=True, nogil=True)
def split_regions(
    labels: np.ndarray,
    n_lab: int,
    dark: np.ndarray,
    saddle_frac: float,
    min_sep_px: float,
) -> tuple[np.ndarray, int]:
    """Split the regions of ``labels`` that hold two or more darkness peaks.

    A peak is a local maximum of ``dark`` within its region (8 neighbours). The peaks of a
    region are taken darkest first; one is kept when, against every peak already kept
    in its region, it lies at least ``min_sep_px`` away and the straight line between
    them dips to at most ``saddle_frac`` times the lesser of the two peaks. Every pixel
    of a region with two or more kept peaks goes to the kept peak that steepest ascent
    from it reaches (a dropped peak belongs to the kept peak its test failed against).

    Parameters
    ----------
    labels : (H, W) int32
        Connected regions, 0 = none; not modified.
    n_lab : int
        Number of labels (the background's included), as ``cv2.connectedComponents``.
    dark : (H, W) float32
        Darkness (larger = darker, e.g. the local glove white minus luma, smoothed).
    saddle_frac : float
        In (0, 1]; 1 would split at any dip.
    min_sep_px : float
        Smallest distance between two kept peaks [px].

    Returns
    -------
    labels : (H, W) int32
        A new array when something was split (the new regions numbered from ``n_lab``
        on), else ``labels`` itself.
    n_lab : int
        The number of labels now.
    """
    hh, ww = labels.shape
    # peaks of each region, as flat indices, in a linked list per region
    head = np.full(n_lab, -1, np.int64)
    nxt = np.full(hh * ww, -1, np.int64)
    n_peaks = np.zeros(n_lab, np.int64)
    for y in range(hh):
        for x in range(ww):
            lab = labels[y, x]
            if lab == 0:
                continue
            d = dark[y, x]
            peak = True
            for t in range(8):
                yy, xx = y + _DY[t], x + _DX[t]
                if 0 <= yy < hh and 0 <= xx < ww and labels[yy, xx] == lab:
                    # plateaus: the first pixel in raster order is the peak
                    if dark[yy, xx] > d or (t < 4 and dark[yy, xx] == d):
                        peak = False
                        break
            if peak:
                q = y * ww + x
                nxt[q] = head[lab]
                head[lab] = q
                n_peaks[lab] += 1
    owner = np.full(hh * ww, -1, np.int64)  # kept peak (flat index) of each peak
    new_id = np.zeros(hh * ww, np.int32)  # label of each kept peak
    n_out = n_lab
    split = np.zeros(n_lab, np.bool_)
    min_sep2 = min_sep_px * min_sep_px
    for lab in range(1, n_lab):
        if n_peaks[lab] < 2:
            continue
        peaks = np.empty(n_peaks[lab], np.int64)
        q = head[lab]
        for k in range(n_peaks[lab]):
            peaks[k] = q
            q = nxt[q]
        vals = np.empty(peaks.size)
        for k in range(peaks.size):
            vals[k] = dark[peaks[k] // ww, peaks[k] % ww]
        order = np.argsort(-vals, kind="mergesort")
        kept = np.empty(peaks.size, np.int64)
        n_kept = 0
        for k in order:
            p = peaks[k]
            py, px = p // ww, p % ww
            fail = -1
            for m in range(n_kept):
                c = kept[m]
                cy, cx = c // ww, c % ww
                far = (py - cy) ** 2 + (px - cx) ** 2 >= min_sep2
                lo = _line_min(dark, py, px, cy, cx)
                if not (far and lo <= saddle_frac * min(vals[k], dark[cy, cx])):
                    fail = c
                    break
            if fail < 0:
                kept[n_kept] = p
                n_kept += 1
                owner[p] = p
            else:
                owner[p] = owner[fail]
        if n_kept >= 2:
            split[lab] = True
            new_id[kept[0]] = lab
            for m in range(1, n_kept):
                new_id[kept[m]] = n_out
                n_out += 1
    if n_out == n_lab:
        return labels, n_lab
    out = labels.copy()
    for y in range(hh):
        for x in range(ww):
            lab = labels[y, x]
            if lab > 0 and split[lab]:
                py, px = _ascend(labels, dark, y, x)
                out[y, x] = new_id[owner[py * ww + px]]
    return out, n_out
