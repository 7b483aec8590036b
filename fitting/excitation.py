"""Does a take excite the hand? Joint ranges seen, and the refusals that name a digit.

A calibration must see every joint centre turn: :func:`check_motion` refuses a take
whose first fits show a digit's joints moving less than :data:`MIN_RANGE_DEG`, and
:func:`check_information` one whose bundle adjustment left a joint centre or an inner
segment poorly determined (posterior standard deviations from the information matrix).
Both raise :class:`NotExcited`, whose message names the digit. :func:`joint_ranges` is
also what widens a subject's joint ranges.
"""

from __future__ import annotations

import math

import numpy as np

from fitting.errors import FitError
from fitting.shape import N_KIN, SHAPE_NAMES
from handmodel import DIGITS, HandModel

#: Least range of motion [deg] each joint must show in the take (see :func:`joint_ranges`).
MIN_RANGE_DEG: dict[str, float] = {
    **{f"{f}_{j}": v for f in DIGITS[1:] for j, v in (("mcp_flex", 30.0), ("pip", 30.0))},
    **{f"{f}_dip": 15.0 for f in DIGITS[1:]},
    "thumb_cmc_abd": 12.0,
    "thumb_cmc_flex": 12.0,
    "thumb_mcp": 8.0,
    "thumb_ip": 12.0,
}


def digit_name(digit: str) -> str:
    """How a person names a digit: "the thumb", "the index finger", …"""
    return "the thumb" if digit == "thumb" else f"the {digit} finger"


class NotExcited(FitError):
    """The take does not determine part of the hand (the message names the digit)."""


def joint_ranges(
    hand: HandModel, Q: np.ndarray, share: float = 0.01, least: int = 2
) -> dict[str, tuple[float, float]]:
    """Per joint, the range of its angle over configurations (F, 27) [rad].

    The ends are order statistics that leave out the ``share`` most extreme frames on
    each side, at least ``least`` of them, so that a few wrong fits neither excite a
    joint nor widen its range.
    """
    Q = np.asarray(Q, dtype=float).reshape(-1, hand.nq)
    Q = Q[np.all(np.isfinite(Q), axis=1)]
    if len(Q) == 0:
        return {j: (0.0, 0.0) for j in hand.joint_names}
    k = min(max(least, int(share * len(Q))), (len(Q) - 1) // 2)
    A = np.sort(Q[:, 7:], axis=0)
    lo, hi = A[k], A[len(A) - 1 - k]
    return {j: (float(a), float(b)) for j, a, b in zip(hand.joint_names, lo, hi, strict=True)}


def check_motion(hand: HandModel, Q: np.ndarray, scale: float = 1.0) -> dict[str, dict[str, float]]:
    """Refuse a take that does not move every digit enough (:data:`MIN_RANGE_DEG`).

    Returns
    -------
    dict
        Per digit, each joint's range seen [deg].

    Raises
    ------
    NotExcited
        Naming every digit that moved too little, its joints' ranges and what is needed.
    """
    ranges = joint_ranges(hand, Q)
    seen = {d: {} for d in DIGITS}
    short: dict[str, list[str]] = {}
    for joint in sorted(ranges, key=lambda j: DIGITS.index(j.split("_")[0])):
        lo, hi = ranges[joint]
        digit = joint.split("_")[0]
        deg = math.degrees(hi - lo)
        seen[digit][joint] = round(deg, 1)
        need = MIN_RANGE_DEG.get(joint, 0.0) * scale
        if deg < need:
            short.setdefault(digit, []).append(f"{joint} {deg:.0f}° (needs {need:.0f}°)")
    if short:
        what = "; ".join(f"{digit_name(d)}: {', '.join(v)}" for d, v in short.items())
        raise NotExcited(
            f"the take does not move {' or '.join(digit_name(d) for d in short)} enough to "
            f"calibrate it ({what}); perform the whole calibration sequence (README: your "
            "hand, the subject calibration)"
        )
    return seen


def check_information(theta_std: np.ndarray, max_centre_m: float, max_segment_m: float) -> None:
    """Refuse when the take left a joint centre or an inner segment undetermined.

    Parameters
    ----------
    theta_std : (P,) float
        Posterior standard deviations of θ (:data:`~fitting.shape.SHAPE_NAMES`) [m].
    max_centre_m, max_segment_m : float
        Largest allowed for a joint centre's axes and for a segment with a joint at both
        ends [m] (a distal segment, to the fingertip, is seen by no joint: not checked).

    Raises
    ------
    NotExcited
        Naming each digit and its undetermined parameters.
    """
    bad: dict[str, list[str]] = {}
    for p in range(N_KIN):
        name = SHAPE_NAMES[p]
        part = name.split(":")[1]
        if name.startswith("length:") and part.endswith("_distal"):
            continue  # no joint beyond it: the glove's layout and the proportions decide it
        if theta_std[p] > (max_segment_m if name.startswith("length:") else max_centre_m):
            digit = part.split("_")[0]
            if name.startswith("length:"):
                what = f"{part} length"
            else:
                what = f"{digit} joint centre {name[-1]}"
            bad.setdefault(digit, []).append(f"{what} ±{theta_std[p] * 1e3:.1f} mm")
    if bad:
        raise NotExcited(
            f"the take does not determine {' or '.join(digit_name(d) for d in bad)}: "
            + "; ".join(", ".join(v) for v in bad.values())
            + " (standard deviations); keep it in view of both cameras and move every "
            "joint of it through its range in the calibration sequence"
        )
