"""Can these labelled dots lie on one hand at all? A pose-free test before a cold fit.

Any two points on the hand are at most as far apart as the path between them through the
joint centres: from a dot to its link's joint, joint to joint down its digit to the digit's
base (finger MCP, thumb CMC, both fixed in the palm), across the palm to the other digit's
base and up to the other dot. Each leg is rigid, so for every configuration

    |x_i − x_j| ≤ r_i + |b_i − b_j| + r_j,

with ``r_i`` the path length from dot ``i`` to its digit's base ``b_i`` (0 and the dot
itself for palm dots). Two observations within ``e`` of their model points then satisfy
the same bound plus ``2 e``. The inliers of a fit (distance ≤ ``outlier_m``) are thus
pairwise consistent, so a fit with ``min_dots`` inliers needs ``min_dots`` dots that are
all consistent with each other — every such set lies in the ``(min_dots − 1)``-core of
the consistency graph (the largest subgraph where each dot has that many consistent
partners). "ok" also needs at most ``max_outlier_share`` of the labels to be outliers, so
at least that share of consistent labels. When the core is smaller, no fit can reach the
status "ok" and the solver need not run: on a real scene without the glove, where the
from-scratch labels are scattered over the room (122 of them a frame on the STB fabric),
this saves the cold fit's several full solves (30–100 ms a frame, measured 2026-12-15).
"""

from __future__ import annotations

import math

import numpy as np

from handmodel import DIGITS, SKIN_LINKS, HandModel
from handmodel.hand import digit_links


def reach_bounds(
    hand: HandModel, link: np.ndarray, p_link_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each point's path length to its digit's base, and that base.

    Parameters
    ----------
    hand : HandModel
    link : (M,) int
        Index into :data:`~handmodel.hand.SKIN_LINKS` of each point's link.
    p_link_m : (M, 3) float
        The points in their link frames [m].

    Returns
    -------
    reach_m : (M,) float64
        Path length from the point through its link's joint and the digit's joints to the
        digit's base [m]; 0 for palm points.
    base_m : (M, 3) float64
        The digit's base (finger MCP, thumb CMC) in the wrist frame [m]; a palm point's
        own position.
    """
    T = hand.placements(hand.rest_q(), SKIN_LINKS)
    origin = {name: np.asarray(T[name].translation) for name in SKIN_LINKS}
    to_base = np.zeros(len(SKIN_LINKS))  # link origin to its digit's base, along the digit
    base_of = np.zeros((len(SKIN_LINKS), 3))
    for digit in DIGITS:
        chain = digit_links(digit)
        base = origin[chain[0]]
        length = 0.0
        for k, name in enumerate(chain):
            if k:
                length += float(np.linalg.norm(origin[name] - origin[chain[k - 1]]))
            i = SKIN_LINKS.index(name)
            to_base[i], base_of[i] = length, base
    link = np.asarray(link, dtype=np.int64)
    p = np.asarray(p_link_m, dtype=np.float64).reshape(-1, 3)
    palm = link == SKIN_LINKS.index("palm")
    reach = np.where(palm, 0.0, np.linalg.norm(p, axis=1) + to_base[link])
    base = np.where(palm[:, None], p, base_of[link])  # the palm's frame is the wrist frame
    return reach, base


def consistent_core(
    xyz_m: np.ndarray, reach_m: np.ndarray, base_m: np.ndarray, k: int, tol_m: float
) -> np.ndarray:
    """The ``k``-core of the pairwise consistency graph of observed points (module doc).

    Parameters
    ----------
    xyz_m : (N, 3) float
        Observed positions [m].
    reach_m, base_m : (N,), (N, 3) float
        :func:`reach_bounds` of their labels.
    k : int
        Consistent partners each kept point needs.
    tol_m : float
        Allowance for the observations' distance from their model points, both added [m].

    Returns
    -------
    (N,) bool
        Points in the core (all False when it is empty).
    """
    y = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3)
    if len(y) == 0:
        return np.zeros(0, dtype=bool)
    d = np.linalg.norm(y[:, None] - y[None], axis=2)
    bound = (
        reach_m[:, None] + reach_m[None] + np.linalg.norm(base_m[:, None] - base_m[None], axis=2)
    )
    ok = d <= bound + tol_m
    np.fill_diagonal(ok, False)
    alive = np.ones(len(y), dtype=bool)
    while True:
        degree = ok[:, alive].sum(axis=1)
        drop = alive & (degree < k)
        if not drop.any():
            return alive
        alive &= ~drop


def reach_gate(
    xyz_m: np.ndarray,
    reach_m: np.ndarray,
    base_m: np.ndarray,
    min_dots: int,
    max_outlier_share: float,
    tol_m: float,
) -> tuple[str, str] | None:
    """``(status, message)`` when no pose can make a fit of these labels "ok", else None.

    An "ok" fit has at least ``need`` inliers (``min_dots``, and no more than
    ``max_outlier_share`` outliers), pairwise consistent with the hand's reach, so they lie
    in the ``need − 1``-core of the consistency graph (module docstring). Without
    ``min_dots`` consistent labels the fit would be "failed", with them but not a large
    enough share at best "implausible".

    Parameters
    ----------
    xyz_m, reach_m, base_m, tol_m
        As for :func:`consistent_core` (``tol_m``: twice the fitter's outlier distance).
    min_dots : int
        Inliers an "ok" fit needs.
    max_outlier_share : float
        Largest share of outliers an "ok" fit may have.

    Returns
    -------
    (str, str) or None
        ``("failed" | "implausible", message)``, or None when the solver should run.
    """
    n = len(reach_m)
    need = max(min_dots, math.ceil((1.0 - max_outlier_share) * n - 1e-9))
    if consistent_core(xyz_m, reach_m, base_m, need - 1, tol_m).sum() >= need:
        return None
    if need > min_dots and (
        consistent_core(xyz_m, reach_m, base_m, min_dots - 1, tol_m).sum() >= min_dots
    ):
        return (
            "implausible",
            f"fewer than {need} of the {n} labelled dots can lie on one hand together "
            "(their distances exceed the hand's reach): most labels would be outliers",
        )
    return (
        "failed",
        f"no {min_dots} of the {n} labelled dots can lie on one hand "
        "(their distances exceed the hand's reach)",
    )
