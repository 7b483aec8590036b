"""Global pose from labelled dots when there is no prior: robust rigid (Kabsch) fits.

The articulated fit needs a start near the right wrist pose. Without a prior (first frame,
after a loss) the wrist pose comes from a rigid fit of the labelled dots to the same dots
on a reference hand (the palm dots alone, which move rigidly with the wrist, and all dots
of the relaxed or the flat hand). Mislabelled dots are handled by an annealed Cauchy
reweighting and, as a further candidate, a small RANSAC over triples of palm dots.
"""

from __future__ import annotations

import numpy as np


def kabsch(
    P: np.ndarray, Y: np.ndarray, w: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``R`` and translation ``t`` minimising ``Σ w |R P_i + t − Y_i|²``.

    Parameters
    ----------
    P, Y : (N, 3) float
        Model points and their targets [m].
    w : (N,) float, optional
        Non-negative weights (uniform by default).

    Returns
    -------
    R : (3, 3) rotation (det +1); t : (3,) [m].
    """
    w = np.ones(len(P)) if w is None else w
    ws = max(float(w.sum()), 1e-300)
    cp = (w @ P) / ws
    cy = (w @ Y) / ws
    C = ((P - cp) * w[:, None]).T @ (Y - cy)
    U, _, Vt = np.linalg.svd(C)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cy - R @ cp


def robust_kabsch(
    P: np.ndarray,
    Y: np.ndarray,
    *,
    scale_start_m: float,
    scale_end_m: float,
    iterations: int = 12,
    R0: np.ndarray | None = None,
    t0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Kabsch with annealed Cauchy reweighting; returns ``R``, ``t`` and the robust cost.

    The Cauchy scale halves from ``scale_start_m`` to ``scale_end_m`` [m], so distant
    mislabels lose their pull gradually instead of deciding the first estimate.
    """
    if R0 is None or t0 is None:
        R, t = kabsch(P, Y)
    else:
        R, t = R0, t0
    scale = scale_start_m
    for _ in range(iterations):
        e2 = np.sum((P @ R.T + t - Y) ** 2, axis=1)
        w = 1.0 / (1.0 + e2 / scale**2)
        R, t = kabsch(P, Y, w)
        scale = max(scale_end_m, 0.5 * scale)
    e2 = np.sum((P @ R.T + t - Y) ** 2, axis=1)
    return R, t, float(np.sum(np.log1p(e2 / scale_end_m**2)))


def ransac_kabsch(
    P: np.ndarray,
    Y: np.ndarray,
    rng: np.random.Generator,
    *,
    n_hypotheses: int,
    inlier_m: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Best rigid fit of random triples by inlier count (``None`` if fewer than 3 points)."""
    n = len(P)
    if n < 3:
        return None
    best: tuple[int, np.ndarray, np.ndarray] | None = None
    for _ in range(n_hypotheses):
        idx = rng.choice(n, size=3, replace=False)
        # Skip near-collinear triples: their rotation about the line is undetermined.
        a, b, c = P[idx]
        if np.linalg.norm(np.cross(b - a, c - a)) < 1e-5:
            continue
        R, t = kabsch(P[idx], Y[idx])
        count = int(np.sum(np.sum((P @ R.T + t - Y) ** 2, axis=1) < inlier_m**2))
        if best is None or count > best[0]:
            best = (count, R, t)
    if best is None:
        return None
    inl = np.sum((P @ best[1].T + best[2] - Y) ** 2, axis=1) < inlier_m**2
    if inl.sum() >= 3:
        return kabsch(P[inl], Y[inl])
    return best[1], best[2]
