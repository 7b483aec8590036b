"""Both hands in one view: side by side (any one-hand motion) or in contact.

Not in the paper (one hand). :func:`two_hands_q` gives both hands' configurations, wrist
in the left camera frame:

- **any one-hand motion** (:data:`synth.motions.MOTIONS`), "both apart": the hands side
  by side, each making the motion on its own;
- **contact motions** (:data:`CONTACT_MOTIONS`), the hands moving as a pair:

  ``clapping``
      palms meet and part (0.8 s a clap: 0.25 s closing, 0.15 s palms touching, 0.25 s
      opening to a 10 cm gap, 0.15 s open), flat hands;
  ``interlaced``
      fingers of both hands interleaved, palms facing: the left hand shifted half a
      finger spacing along the fingers' row, both hands' fingers spread and flexed
      (MCP 60°, PIP 50°, DIP 25°) so that they cross between the other's, then held;
  ``pass``
      the hands meet and part, the right's fingertips (a pinch, as if holding an object)
      to the left's open palm, hand over. No object is drawn.

  Each contact motion starts with both hands facing the cameras 20 cm apart for 0.3 s
  (a tracker starts as it would on any take), then turns them, in 0.5 s, into a pair
  facing each other (palms along the camera's x axis, yawed 15–30° as a pair so that the
  cameras see one hand's back and the other's palm side) and sways the pair gently.

Where the hands touch is computed from the skin mesh (the palm's palmar extent), so the
palms of ``clapping`` touch exactly (gap 0). Nothing keeps one hand's skin out of the
other's: held interlaced, about a tenth of the right glove's dots lie inside the left's
skin, up to 9 mm deep (the fingers are thicker than the gaps they cross), and ``pass``
presses the fingertips up to 7 mm into the palm (tests/test_synth_two_hands.py measures
it). The renderer draws both into one depth buffer, so each hand's truth visibility is
what the cameras see.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache

import numpy as np

from capture.errors import TakeError
from capture.rig import StereoRig
from handmodel import MIRROR, HandModel, HandSurface, load_hand
from synth.motions import (
    _R_PALM_TO_CAMERA,
    MOTIONS,
    POSES,
    _Context,
    _default_hand,
    _evaluate,
    _min_jerk,
    _rot_y,
    motion_q,
)
from synth.skin import skin_mesh_vertices

_START_APART_M = 0.20  # contact motions: hand centres this far apart at the start
_START_S, _TURN_S = 0.3, 0.5  # facing the cameras, then turning into a pair [s]
_CLAP_OPEN_M = 0.10  # palm gap of an open clap [m]
_CLAP_PHASES_S = (0.25, 0.15, 0.25, 0.15)  # closing, touching, opening, open [s]

_CLAP_POSE = {"thumb_cmc_flex": -20.0}  # flat, the thumb along the index: palms meet first
_INTERLACE_POSE = {
    "index_mcp_abd": 20.0,
    "middle_mcp_abd": 5.0,
    "ring_mcp_abd": -12.0,
    "little_mcp_abd": -20.0,
    **{f"{f}_mcp_flex": 60.0 for f in ("index", "middle", "ring", "little")},
    **{f"{f}_pip": 50.0 for f in ("index", "middle", "ring", "little")},
    **{f"{f}_dip": 25.0 for f in ("index", "middle", "ring", "little")},
    "thumb_cmc_flex": -20.0,
}
_INTERLACE_GAP_M = 0.004  # palm gap of the interlaced grip [m]
_PASS_GIVE = POSES["pinch"]


@cache
def _palm_extent_m(hand: HandModel, pose: tuple[tuple[str, float], ...]) -> float:
    """How far the skin reaches palmar [m] from the hand centre's plane (wrist z = 0) in
    a pose: two hands with palms facing touch when their centres are twice this apart."""
    ctx = _Context(hand, StereoRig.default(), 0)
    q = hand.configuration(ctx.angles(dict(pose)))
    v, _ = skin_mesh_vertices(hand, HandSurface(hand.dims, hand.side).mesh(), q)
    return float(v[:, 2].max())  # wrist +z is palmar (synth.motions' placement)


def _pose(ctx: _Context, pose: dict) -> np.ndarray:
    return ctx.angles({**POSES["flat"], **pose})


class _Pair:
    """Both hands' joint angles, orientations and centres as functions of time, written
    for the right hand (the left is its mirror in the pair's midplane plus ``dz_m``)."""

    def __init__(self, right: _Context, rig: StereoRig, t: np.ndarray) -> None:
        self.ctx = right
        self.rig = rig
        self.t = t
        rng = right.rng
        self.yaw = float(rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(15.0, 30.0)))
        self.turn = _min_jerk((t - _START_S) / _TURN_S)  # 0 facing the cameras, 1 a pair

    def place(
        self,
        hands: tuple[HandModel, HandModel],
        angles: tuple[np.ndarray, np.ndarray],
        half_gap_m: np.ndarray,
        dz_m: np.ndarray | float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Both hands' configurations: each hand's centre ``half_gap_m`` (F,) [m] from
        the pair's midplane (palms facing it once turned), the left shifted ``dz_m`` [m]
        along the midplane (the fingers' row), the pair yawed and swayed."""
        t, s = self.t, self.turn
        ctx = self.ctx
        home = ctx.place.home
        R_sway, shift = ctx.sway(t, amp_deg=5.0, amp_m=0.01)
        # Palm normal from the cameras (-z) to the other hand (-x), thumb to the cameras.
        R_turn = _rot_y(0.5 * math.pi * s)
        G = R_sway @ _rot_y(self.yaw * s)  # the pair's own yaw, turned in with the hands
        x = 0.5 * _START_APART_M + s * (half_gap_m - 0.5 * _START_APART_M)
        offset_r = np.column_stack([x, np.zeros_like(x), 0.5 * s * dz_m])
        offset_l = np.column_stack([-x, np.zeros_like(x), -0.5 * s * dz_m])
        out = []
        for hand, a, off, mirror in (
            (hands[0], angles[0], offset_r, False),
            (hands[1], angles[1], offset_l, True),
        ):
            place = _Context(hand, self.rig, 0).place
            R = R_turn @ _R_PALM_TO_CAMERA
            if mirror:
                R = MIRROR @ R @ MIRROR
            R = G @ R
            c = home + np.einsum("fij,fj->fi", G, off) + shift
            lo, hi = hand.lower + 1e-6, hand.upper - 1e-6
            out.append(
                np.stack(
                    [
                        hand.configuration(
                            np.clip(a[i], lo, hi),
                            R_world_wrist=R[i],
                            p_world_wrist_m=c[i] - R[i] @ place.c_wrist,
                        )
                        for i in range(len(t))
                    ]
                )
            )
        return out[0], out[1]


def _blend(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    return a + s[:, None] * (b - a)


def _clapping(pair: _Pair, hands) -> tuple[np.ndarray, np.ndarray]:
    t, ctx = pair.t, pair.ctx
    a = np.tile(_pose(ctx, _CLAP_POSE), (len(t), 1))
    touch = _palm_extent_m(hands[0], tuple(_CLAP_POSE.items()))
    # Gap between the palms: from open (ready) to 0 and back, one clap per period.
    close, held, opening, _ = _CLAP_PHASES_S
    period = sum(_CLAP_PHASES_S)
    u = np.mod(t - _START_S - _TURN_S, period)
    closing = 1.0 - _min_jerk(u / close) + _min_jerk((u - close - held) / opening)
    gap = _CLAP_OPEN_M * np.where(t < _START_S + _TURN_S, 1.0, closing)
    return pair.place(hands, (a, a), touch + 0.5 * gap)


def _finger_spacing_m(hand: HandModel) -> float:
    """Mean spacing of the fingers' MCP joints across the palm [m] (rest pose)."""
    P = hand.placements(hand.rest_q())
    x = [P[f"{f}_proximal"].translation[0] for f in ("index", "middle", "ring", "little")]
    return float(abs(x[0] - x[-1]) / 3.0)


def _interlaced(pair: _Pair, hands) -> tuple[np.ndarray, np.ndarray]:
    t, ctx = pair.t, pair.ctx
    flat, grip = _pose(ctx, {}), _pose(ctx, _INTERLACE_POSE)
    s = _min_jerk((t - _START_S - _TURN_S) / 0.5)  # close into the grip in 0.5 s
    a = _blend(flat, grip, s)
    # The palms stop a few mm apart: the flexed fingers cross between the other's.
    touch = _palm_extent_m(hands[0], ()) + 0.5 * _INTERLACE_GAP_M
    ready = touch + 0.5 * _CLAP_OPEN_M
    half = ready + s * (touch - ready)
    return pair.place(hands, (a, a), half, dz_m=-0.5 * _finger_spacing_m(hands[0]))


def _pass(pair: _Pair, hands) -> tuple[np.ndarray, np.ndarray]:
    t, ctx = pair.t, pair.ctx
    give, take = _pose(ctx, _PASS_GIVE), _pose(ctx, {"thumb_cmc_abd": 30.0})
    cupped = _pose(ctx, POSES["relaxed"])
    # Meet 0.5 s after turning, hold 0.3 s (hand over), part in 0.5 s; the giver opens,
    # the taker closes while they touch.
    t0 = _START_S + _TURN_S
    meet = _min_jerk((t - t0) / 0.5) - _min_jerk((t - t0 - 0.8) / 0.5)
    over = _min_jerk((t - t0 - 0.5) / 0.3)
    a_r = _blend(give, take, over)
    a_l = _blend(take, cupped, over)
    # The giver's fingertips reach palmar about a finger's length: stop when they meet the
    # other palm's skin.
    tips = hands[0].tip_positions(hands[0].configuration(give))
    reach = float(np.max(tips[:, 2])) + 0.008  # fingertip pad radius, about
    touch = 0.5 * (reach + _palm_extent_m(hands[0], ()))
    ready = touch + 0.5 * _CLAP_OPEN_M
    return pair.place(hands, (a_r, a_l), ready + meet * (touch - ready))


_CONTACT: dict[str, Callable] = {
    "clapping": _clapping,
    "interlaced": _interlaced,
    "pass": _pass,
}
#: Two-hand motions (hands in contact), accepted by :func:`two_hands_q` beside the
#: one-hand :data:`synth.motions.MOTIONS`.
CONTACT_MOTIONS: tuple[str, ...] = tuple(_CONTACT)


def two_hands_q(
    name: str,
    n_frames: int,
    *,
    fps: float = 30.0,
    seed: int = 0,
    hands: tuple[HandModel, HandModel] | None = None,
    rig: StereoRig | None = None,
    apart_m: float = 0.16,
) -> tuple[np.ndarray, np.ndarray]:
    """Both hands' configurations for a named motion.

    A one-hand motion is made side by side ("both apart"): the right hand's centre
    ``apart_m / 2`` to the camera's right of the one-hand home, the left hand's as far to
    its left, the left's motion drawn with ``seed + 1`` (the hands move independently)
    and mirrored about its own home. A contact motion (:data:`CONTACT_MOTIONS`) moves the
    hands as a pair (module docstring); ``apart_m`` does not apply to it.

    Parameters
    ----------
    name : str
        One of :data:`synth.motions.MOTIONS` or :data:`CONTACT_MOTIONS`.
    n_frames, fps, seed, rig
        As for :func:`synth.motion_q`.
    hands : (right HandModel, left HandModel), optional
        Default: the committed right and left hands.
    apart_m : float
        Distance between the two hand centres [m], in [0.06, 0.4]. Below 0.12 the hands
        touch or overlap in view as they sway ("touching": the render draws them in one
        depth buffer, but nothing keeps one hand's skin out of the other's).

    Returns
    -------
    q_right, q_left : (F, 27) float64
        Within joint limits.

    Raises
    ------
    TakeError
        For an unknown motion, bad frame count or rate, hands not (right, left).
    """
    if not (isinstance(apart_m, int | float) and 0.06 <= apart_m <= 0.4):
        raise TakeError(f"apart_m must be a distance in [0.06, 0.4] m, got {apart_m!r}")
    right, left = hands if hands is not None else (_default_hand(), _left_hand())
    if (right.side, left.side) != ("right", "left"):
        raise TakeError(f"hands must be (right, left), got ({right.side}, {left.side})")
    if not isinstance(n_frames, int | np.integer) or isinstance(n_frames, bool) or n_frames < 1:
        raise TakeError(f"n_frames must be a positive integer, got {n_frames!r}")
    rig = rig or StereoRig.default()
    if name in _CONTACT:
        if not (isinstance(fps, int | float) and 0 < fps <= 1000):
            raise TakeError(f"fps must be a number in (0, 1000], got {fps!r}")
        t = np.arange(int(n_frames)) / float(fps)
        return _CONTACT[name](_Pair(_Context(right, rig, seed), rig, t), (right, left))
    if name not in MOTIONS:
        raise TakeError(
            f"unknown motion {name!r}; two-hand motions are: {', '.join(CONTACT_MOTIONS)}, "
            f"and side by side any of: {', '.join(MOTIONS)}"
        )
    out = []
    for hand, k, sign in ((right, 0, 1.0), (left, 1, -1.0)):
        motion_q(name, 1, fps=fps, seed=seed + k, hand=hand, rig=rig)  # validates the rest
        ctx = _Context(hand, rig, seed + k)
        ctx.place.home = ctx.place.home + np.array([sign * 0.5 * apart_m, 0.0, 0.0])
        t = np.arange(int(n_frames)) / float(fps)
        ctx.t_end_s = float(t[-1])
        out.append(_evaluate(name, ctx, hand, t))
    return out[0], out[1]


@cache
def _left_hand() -> HandModel:
    return load_hand(side="left")


__all__ = ["CONTACT_MOTIONS", "two_hands_q"]
