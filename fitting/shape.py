"""The shape of a hand as parameters θ: segment lengths, joint centres, scale, glove fit.

θ (:data:`SHAPE_NAMES`, P = 43):

* ``length:<link>`` (15): each link's length, :data:`~handmodel.hand.SEGMENTS` order [m];
* ``centre:<digit>:<axis>`` (15): each digit's first joint centre (finger MCP, thumb
  CMC), wrist frame [m];
* ``scale`` (1): the proportional scale ``s`` (hand length over the default's); the priors
  pull lengths and centres toward ``s`` × the default hand's;
* ``worn:…`` (12): how the glove sits (:class:`~handmodel.worn.Worn`).

The first 30 set placements of the kinematics (:func:`shape_placements`, ``t = G θ``);
``scale`` and ``worn`` move only the priors: the glove stretched onto the hand of θ
(:func:`glove_mean`) and the proportions (:func:`shape_prior`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fitting.errors import FitError
from handmodel import (
    DIGITS,
    SEGMENTS,
    Glove,
    HandDimensions,
    HandModelError,
    HandShape,
    Worn,
    stretch_glove,
)
from handmodel.hand import (
    BUCHHOLZ,
    DEFAULT_BREADTH_M,
    DEFAULT_LENGTH_M,
    digit_links,
    finger_joint_names,
)

_AXES = ("x", "y", "z")
#: Names of the shape parameters θ, in order.
SHAPE_NAMES: tuple[str, ...] = (
    *(f"length:{lk}" for lk in SEGMENTS),
    *(f"centre:{d}:{a}" for d in DIGITS for a in _AXES),
    "scale",
    "worn:palm_x",
    "worn:palm_y",
    *(f"worn:slide:{d}" for d in DIGITS),
    *(f"worn:roll:{d}" for d in DIGITS),
)
I_LEN = slice(0, len(SEGMENTS))
I_CEN = slice(len(SEGMENTS), len(SEGMENTS) + 3 * len(DIGITS))
I_SCALE = I_CEN.stop
I_WORN = slice(I_SCALE + 1, I_SCALE + 1 + Worn.SIZE)
N_KIN = I_CEN.stop
N_THETA = len(SHAPE_NAMES)


def shape_placements() -> dict[str, np.ndarray]:
    """Placements of the hand that ``θ``'s kinematic part sets (``t = G θ``), by name."""
    G: dict[str, np.ndarray] = {}
    for k, digit in enumerate(DIGITS):
        joints, links = finger_joint_names(digit), digit_links(digit)
        g = np.zeros((3, N_KIN))
        g[:, I_CEN.start + 3 * k : I_CEN.start + 3 * k + 3] = np.eye(3)
        G[joints[0]] = g
        ends = ((joints[2], links[0]), (joints[3], links[1]), (f"{digit}_tip", links[2]))
        for name, link in ends:
            g = np.zeros((3, N_KIN))
            g[1, SEGMENTS.index(link)] = 1.0
            G[name] = g
    return G


def _default_lengths() -> np.ndarray:
    d = HandDimensions()
    return np.array([x for digit in DIGITS for x in d.phalanx_lengths(digit)])


def theta_of(dims: HandDimensions, worn: Worn | None = None) -> np.ndarray:
    """θ of a hand (and of how the glove sits)."""
    theta = np.zeros(N_THETA)
    theta[I_LEN] = [x for digit in DIGITS for x in dims.phalanx_lengths(digit)]
    theta[I_CEN] = np.concatenate([dims.base_position(d) for d in DIGITS])
    theta[I_SCALE] = dims.length_m / DEFAULT_LENGTH_M
    theta[I_WORN] = (worn or Worn()).vector()
    return theta


def dims_of(theta: np.ndarray) -> HandDimensions:
    """The hand of θ (length and breadth ``s`` times the default's, shape from the rest).

    Raises
    ------
    FitError
        If θ is outside what :class:`~handmodel.hand.HandShape` can hold (a calibration
        that went astray).
    """
    s = float(theta[I_SCALE])
    if not 0.6 <= s <= 1.4:
        raise FitError(f"the calibration's hand scale {s:.3f} is implausible")
    plain = HandDimensions(s * DEFAULT_LENGTH_M, s * DEFAULT_BREADTH_M)
    scale = []
    for digit in DIGITS:
        fractions = BUCHHOLZ[digit] if digit == "thumb" else BUCHHOLZ[digit][1:]
        scale += [c * plain.length_m for c in fractions]
    base = np.concatenate([plain.nominal_base_position(d) for d in DIGITS])
    try:
        shape = HandShape(
            tuple(np.asarray(theta[I_LEN]) / np.asarray(scale)),
            tuple(np.asarray(theta[I_CEN]) - base),
        )
    except HandModelError as exc:
        raise FitError(f"the calibrated hand is implausible: {exc}") from exc
    return replace(plain, shape=shape)


def glove_mean(glove: Glove, theta: np.ndarray) -> np.ndarray:
    """(M, 3) offsets of the printed glove on the hand of θ, sitting as θ says [m]."""
    worn = stretch_glove(glove, dims_of(theta), Worn.from_vector(theta[I_WORN]))
    return np.asarray(worn.p_link_m)


_FD_STEP = np.array([1e-4] * N_KIN + [1e-4] + [1e-4] * (2 + len(DIGITS)) + [1e-3] * len(DIGITS))


def glove_mean_jacobian(glove: Glove, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`glove_mean` at θ and its derivative (M, 3, P), by forward differences."""
    mu = glove_mean(glove, theta)
    N = np.zeros((*mu.shape, N_THETA))
    for p in range(N_THETA):
        t = theta.copy()
        t[p] += _FD_STEP[p]
        N[:, :, p] = (glove_mean(glove, t) - mu) / _FD_STEP[p]
    return mu, N


def shape_prior(
    s0: float,
    segment_sigma: float,
    base_sigma_m: float,
    scale_sigma: float,
    worn_sigma: tuple[float, float, float],
):
    """The prior on θ: whitened residuals ``r(θ)`` with their Jacobian, and prior spreads.

    Each segment within ``segment_sigma`` (relative) of ``s`` times the default hand's,
    each joint centre within ``base_sigma_m`` [m] of ``s`` times the default's, ``s``
    within ``scale_sigma`` of ``s0``, the glove's sitting within ``worn_sigma`` (palm
    shift [m], sleeve slide [m], roll [rad]) of as printed.

    Returns
    -------
    residual : callable θ -> (r (R,), J (R, P))
    prior_std : (P,) float
        The prior's spread of each parameter (at ``s0``).
    """
    L_def = _default_lengths()
    b_def = np.concatenate([HandDimensions().base_position(d) for d in DIGITS])
    sp, ss, sr = worn_sigma
    w_sig = np.array([sp, sp, *([ss] * len(DIGITS)), *([sr] * len(DIGITS))])
    nL, nB = len(L_def), len(b_def)

    def residual(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = theta[I_SCALE]
        L, b = theta[I_LEN], theta[I_CEN]
        r = np.concatenate(
            [
                (L / (s * L_def) - 1.0) / segment_sigma,
                (b - s * b_def) / base_sigma_m,
                [(s - s0) / scale_sigma],
                theta[I_WORN] / w_sig,
            ]
        )
        J = np.zeros((len(r), N_THETA))
        rows = np.arange(nL)
        J[rows, I_LEN.start + rows] = 1.0 / (s * L_def * segment_sigma)
        J[rows, I_SCALE] = -L / (s**2 * L_def * segment_sigma)
        rows_b = nL + np.arange(nB)
        J[rows_b, I_CEN.start + np.arange(nB)] = 1.0 / base_sigma_m
        J[rows_b, I_SCALE] = -b_def / base_sigma_m
        J[nL + nB, I_SCALE] = 1.0 / scale_sigma
        rows_w = nL + nB + 1 + np.arange(Worn.SIZE)
        J[rows_w, I_WORN.start + np.arange(Worn.SIZE)] = 1.0 / w_sig
        return r, J

    prior_std = np.zeros(N_THETA)
    prior_std[I_LEN] = segment_sigma * s0 * L_def
    prior_std[I_CEN] = base_sigma_m
    prior_std[I_SCALE] = scale_sigma
    prior_std[I_WORN] = w_sig
    return residual, prior_std
