"""Named hand motions: joint trajectories through the hand model, wrist in the camera frame.

Poses are GRASP-taxonomy grips (Feix et al.) written as joint angles in degrees; thumb
angles of the precision grips were solved once so that the thumb tip meets its target
(index tip, index/middle tips, the side of the index middle phalanx) on the default hand.
Transitions use minimum-jerk profiles: a 90° finger flexion over 0.5 s peaks near
340°/s, within what people do and what a 30–60 Hz camera samples without gaps.

The hand is placed in the LEFT camera frame (OpenCV axes), its centre about 40 cm in
front of the pair, midway between the cameras, so both cameras see it. Rotations turn the
hand about its centre, so it stays in view. Every returned configuration is within the
joint limits. A left hand makes the right hand's motion mirrored in the plane midway
between the cameras (same angles, same seed, same keyframes).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from functools import cache

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from capture.errors import TakeError
from capture.rig import StereoRig
from handmodel import DIGITS, FINGERS, MIRROR, HandModel, load_hand

_Pose = Mapping[str, float]


def _fingers(mcp: float, pip: float, dip: float, which: tuple[str, ...] = FINGERS) -> dict:
    return {
        k: v
        for f in which
        for k, v in ((f"{f}_mcp_flex", mcp), (f"{f}_pip", pip), (f"{f}_dip", dip))
    }


#: Grasp poses [deg] by name (missing joints are 0 = flat).
POSES: dict[str, _Pose] = {
    "flat": {"thumb_cmc_abd": 10.0},
    "relaxed": {**_fingers(15.0, 20.0, 10.0), "thumb_cmc_abd": 20.0, "thumb_mcp": 10.0},
    "fist": {
        **_fingers(85.0, 100.0, 60.0),
        "thumb_cmc_abd": 15.0,
        "thumb_cmc_flex": 40.0,
        "thumb_mcp": 45.0,
        "thumb_ip": 40.0,
    },
    "pinch": {
        "index_mcp_flex": 45.0,
        "index_pip": 40.0,
        "index_dip": 20.0,
        **_fingers(20.0, 25.0, 10.0, ("middle", "ring", "little")),
        "thumb_cmc_abd": 35.9,
        "thumb_cmc_flex": 19.8,
        "thumb_mcp": 23.7,
        "thumb_ip": 27.3,
    },
    "tripod": {
        **_fingers(45.0, 40.0, 20.0, ("index", "middle")),
        "index_mcp_abd": -5.0,
        "middle_mcp_abd": 5.0,
        **_fingers(50.0, 60.0, 30.0, ("ring", "little")),
        "thumb_cmc_abd": 29.2,
        "thumb_cmc_flex": 24.7,
        "thumb_mcp": 19.0,
        "thumb_ip": 14.0,
    },
    "power_sphere": {
        **_fingers(40.0, 45.0, 25.0),
        "index_mcp_abd": 10.0,
        "ring_mcp_abd": -8.0,
        "little_mcp_abd": -15.0,
        "thumb_cmc_abd": 50.0,
        "thumb_cmc_flex": 15.0,
        "thumb_mcp": 15.0,
        "thumb_ip": 15.0,
    },
    "lateral": {
        **_fingers(70.0, 90.0, 50.0),
        "thumb_cmc_abd": 20.9,
        "thumb_cmc_flex": -17.0,
        "thumb_mcp": 49.0,
        "thumb_ip": 79.0,
    },
    "point": {
        "index_mcp_flex": 5.0,
        **_fingers(85.0, 100.0, 60.0, ("middle", "ring", "little")),
        "thumb_cmc_abd": 15.0,
        "thumb_cmc_flex": 35.0,
        "thumb_mcp": 40.0,
        "thumb_ip": 30.0,
    },
}

_GRASP_SEQUENCE = ("flat", "fist", "pinch", "tripod", "power_sphere", "lateral", "point")

# Palm toward the cameras, fingers up in the image, thumb to the image's right:
# wrist x -> camera x, wrist y -> camera -y, wrist z (palmar) -> camera -z.
_R_PALM_TO_CAMERA = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
_DISTANCE_M = 0.40


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class _Placement:
    """Wrist pose from a hand-centre position and a wrist orientation (camera frame)."""

    def __init__(self, hand: HandModel, rig: StereoRig) -> None:
        # Centre of the hand in the wrist frame: middle of the palm and fingers, flat.
        tips = hand.tip_positions(hand.rest_q())
        self.c_wrist = np.array([0.5 * tips[:, 0].mean(), 0.45 * tips[:, 1].max(), 0.0])
        mid = 0.5 * rig.centre_m("right")
        self.home = np.array([mid[0], mid[1], mid[2] + _DISTANCE_M])

    def q(self, hand: HandModel, angles: np.ndarray, R: np.ndarray, c: np.ndarray) -> np.ndarray:
        if hand.side == "left":
            # The right hand's motion mirrored in the plane x = home_x between the cameras
            # (handmodel.hand: same angles, wrist (M R M, mirrored centre)); c_wrist is the
            # left hand's own, already mirrored.
            R = MIRROR @ R @ MIRROR
            c = self.home + MIRROR @ (c - self.home)
        p = c - R @ self.c_wrist
        return hand.configuration(angles, R_world_wrist=R, p_world_wrist_m=p)


class _Context:
    def __init__(self, hand: HandModel, rig: StereoRig, seed: int) -> None:
        self.hand = hand
        self.rng = np.random.default_rng(seed)
        self.place = _Placement(hand, rig)
        self.lo = hand.lower + 1e-6
        self.hi = hand.upper - 1e-6
        self.t_end_s = 0.0  # last frame's time [s]: random keyframes are drawn up to it

    def angles(self, pose: _Pose) -> np.ndarray:
        a = np.zeros(len(self.hand.joint_names))
        for name, deg in pose.items():
            a[self.hand.q_index(name) - 7] = math.radians(deg)
        return np.clip(a, self.lo, self.hi)

    def sway(self, t: np.ndarray, amp_deg: float = 8.0, amp_m: float = 0.015) -> tuple:
        """Gentle hand sway: small rotations about the hand centre and small translations."""
        ph = self.rng.uniform(0, 2 * np.pi, size=6)
        freq = self.rng.uniform(0.15, 0.35, size=6)  # [Hz]
        w = 2 * np.pi * freq[None, :] * t[:, None] + ph[None, :]
        rotvec = math.radians(amp_deg) * np.sin(w[:, :3])
        shift = amp_m * np.sin(w[:, 3:]) * np.array([1.0, 1.0, 1.3])
        return Rotation.from_rotvec(rotvec).as_matrix(), shift


def _schedule(
    ctx: _Context, t: np.ndarray, poses: list[np.ndarray], hold_s: float, move_s: float
) -> np.ndarray:
    """Angles (F, 20): hold each pose ``hold_s``, move to the next in ``move_s``, cycling."""
    period = hold_s + move_s
    k = np.floor(t / period).astype(int)
    s = _min_jerk((t - k * period - hold_s) / move_s)
    a = np.stack([poses[i % len(poses)] for i in k])
    b = np.stack([poses[(i + 1) % len(poses)] for i in k])
    return a + s[:, None] * (b - a)


def _static(pose: str) -> Callable[[_Context, np.ndarray], tuple]:
    def motion(ctx: _Context, t: np.ndarray) -> tuple:
        # Open, then close into the grip in 0.8 s, then hold it with a gentle sway.
        flat, grip = ctx.angles(POSES["relaxed"]), ctx.angles(POSES[pose])
        s = _min_jerk((t - 0.3) / 0.8)
        angles = flat + s[:, None] * (grip - flat)
        R_sway, shift = ctx.sway(t)
        return angles, _R_PALM_TO_CAMERA @ R_sway, ctx.place.home + shift

    return motion


def _open(back: bool) -> Callable[[_Context, np.ndarray], tuple]:
    def motion(ctx: _Context, t: np.ndarray) -> tuple:
        flat, relaxed = ctx.angles(POSES["flat"]), ctx.angles(POSES["relaxed"])
        s = 0.5 - 0.5 * np.cos(2 * np.pi * t / 4.0)  # slow 4 s open/relax cycle
        angles = flat + 0.5 * s[:, None] * (relaxed - flat)
        R_sway, shift = ctx.sway(t)
        R0 = _R_PALM_TO_CAMERA @ (_rot_y(math.pi) if back else np.eye(3))
        return angles, R0 @ R_sway, ctx.place.home + shift

    return motion


def _rot_y(a: float | np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.multiply.outer(np.atleast_1d(a), [0.0, 1.0, 0.0])).as_matrix()[
        0 if np.ndim(a) == 0 else slice(None)
    ]


def _wrist_rotation(ctx: _Context, t: np.ndarray) -> tuple:
    # Supination <-> pronation about the forearm (wrist y) axis: 180° in 1.2 s, hold 0.4 s.
    s = _schedule(ctx, t, [np.zeros(1), np.ones(1)], hold_s=0.4, move_s=1.2)[:, 0]
    angles = np.tile(ctx.angles(POSES["relaxed"]), (len(t), 1))
    R_sway, shift = ctx.sway(t, amp_deg=4.0)
    R = _R_PALM_TO_CAMERA @ _rot_y(math.pi * s) @ R_sway
    return angles, R, ctx.place.home + shift


def _fist(ctx: _Context, t: np.ndarray) -> tuple:
    poses = [ctx.angles(POSES["flat"]), ctx.angles(POSES["fist"])]
    angles = _schedule(ctx, t, poses, hold_s=0.4, move_s=0.6)
    R_sway, shift = ctx.sway(t, amp_deg=5.0, amp_m=0.01)
    return angles, _R_PALM_TO_CAMERA @ R_sway, ctx.place.home + shift


def _grasp_sequence(ctx: _Context, t: np.ndarray) -> tuple:
    poses = [ctx.angles(POSES[p]) for p in _GRASP_SEQUENCE]
    angles = _schedule(ctx, t, poses, hold_s=0.5, move_s=0.7)
    R_sway, shift = ctx.sway(t)
    return angles, _R_PALM_TO_CAMERA @ R_sway, ctx.place.home + shift


def _random(ctx: _Context, t: np.ndarray) -> tuple:
    """Smooth random motion: min-jerk moves between random keyframes 0.5-1.1 s apart."""
    n_joints = len(ctx.lo)
    span = ctx.hi - ctx.lo
    times = [0.0]
    while times[-1] <= ctx.t_end_s:
        times.append(times[-1] + float(ctx.rng.uniform(0.5, 1.1)))
    n = len(times)
    keys_a = ctx.lo + span * ctx.rng.uniform(0.05, 0.95, size=(n, n_joints))
    # Orientation parameters: roll about the forearm [0, 180°] (palm to back), tilts ±25°.
    keys_r = np.column_stack(
        [
            ctx.rng.uniform(0.0, math.pi, n),
            ctx.rng.uniform(-1, 1, (n, 2)) * math.radians(25.0),
        ]
    )
    keys_c = ctx.place.home + ctx.rng.uniform(-1, 1, (n, 3)) * np.array([0.04, 0.03, 0.07])
    times_a = np.asarray(times)
    k = np.clip(np.searchsorted(times_a, t, side="right") - 1, 0, n - 2)
    s = _min_jerk((t - times_a[k]) / (times_a[k + 1] - times_a[k]))[:, None]

    def lerp(keys: np.ndarray) -> np.ndarray:
        return keys[k] + s * (keys[k + 1] - keys[k])

    angles = np.clip(lerp(keys_a), ctx.lo, ctx.hi)
    r = lerp(keys_r)
    tilt = Rotation.from_rotvec(np.column_stack([r[:, 1], np.zeros(len(t)), r[:, 2]]))
    R = _R_PALM_TO_CAMERA @ tilt.as_matrix() @ _rot_y(r[:, 0])
    return angles, R, lerp(keys_c)


# -- the calibration sequence ------------------------------------------------------------
# A subject calibration needs every joint centre seen turning: flat hand on both sides
# (every dot seen), spread (MCP abduction), fist, each finger flexed alone (so that no
# finger hides another), thumb circles (both CMC axes) and the thumb touching each
# fingertip (thumb MCP and IP, opposition). Moves are 0.4–0.6 s, like the other motions'.
_SPREAD = {
    "index_mcp_abd": 15.0,
    "ring_mcp_abd": -12.0,
    "little_mcp_abd": -18.0,
    "thumb_cmc_abd": 45.0,
    "thumb_cmc_flex": -15.0,
}
_TOUCH_FLEX = {"index": 35.0, "middle": 40.0, "ring": 45.0, "little": 50.0}  # MCP/PIP [deg]
_TOUCH_GAP_M = 0.012  # tip frames (on the bones' axes) this far apart: pads touch


def _touch_pose(ctx: _Context, finger: str) -> np.ndarray:
    """Angles with the thumb tip on ``finger``'s tip (solved on this hand, within limits)."""
    flex = _TOUCH_FLEX[finger]
    pose = {f"{finger}_mcp_flex": flex, f"{finger}_pip": flex, f"{finger}_dip": 0.5 * flex}
    a = ctx.angles({**POSES["flat"], **pose})
    hand = ctx.hand
    thumb = [hand.q_index(j) - 7 for j in hand.joint_names if j.startswith("thumb_")]
    k = DIGITS.index(finger)

    def gap(x: np.ndarray) -> np.ndarray:
        b = a.copy()
        b[thumb] = x
        tips = hand.tip_positions(hand.configuration(b))
        return np.atleast_1d(np.linalg.norm(tips[0] - tips[k]) - _TOUCH_GAP_M)

    x0 = np.clip(np.radians([40.0, 25.0, 20.0, 20.0]), ctx.lo[thumb], ctx.hi[thumb])
    sol = least_squares(gap, x0, bounds=(ctx.lo[thumb], ctx.hi[thumb]), xtol=1e-6)
    a[thumb] = sol.x
    return a


def _calibration(ctx: _Context, t: np.ndarray) -> tuple:
    """The subject calibration sequence, 12.6 s (README: how to perform it)."""
    A = ctx.angles
    flat = A(POSES["flat"])
    spread = A({**POSES["flat"], **_SPREAD})
    fist = A(POSES["fist"])
    alone = [A({**POSES["flat"], **_fingers(80.0, 95.0, 60.0, (f,))}) for f in FINGERS]
    touches = [_touch_pose(ctx, f) for f in FINGERS]

    def circle(u: np.ndarray) -> np.ndarray:
        phi = 2 * np.pi * u[:, None]
        out = np.tile(flat, (len(u), 1))
        for name, centre, amp, ph in (
            ("thumb_cmc_abd", 35.0, 25.0, 0.0),
            ("thumb_cmc_flex", 15.0, 25.0, 0.5 * np.pi),
            ("thumb_mcp", 15.0, 10.0, 0.0),
        ):
            out[:, ctx.hand.q_index(name) - 7] = np.radians(centre + amp * np.sin(phi + ph))[:, 0]
        return np.clip(out, ctx.lo, ctx.hi)

    c0 = circle(np.zeros(1))[0]
    # (duration [s], angles at u in [0, 1] (n, 20), roll about the forearm [rad] at u)
    pieces: list[tuple[float, Callable, Callable]] = []

    def move(a: np.ndarray, b: np.ndarray, dur: float, r0: float = 0.0, r1: float = 0.0):
        pieces.append(
            (
                dur,
                lambda u: a + _min_jerk(u)[:, None] * (b - a),
                lambda u: r0 + _min_jerk(u) * (r1 - r0),
            )
        )

    move(flat, flat, 0.5)  # palm to the cameras
    move(flat, flat, 0.7, 0.0, np.pi)  # turn to the back
    move(flat, flat, 0.3, np.pi, np.pi)
    move(flat, flat, 0.7, np.pi, 0.0)  # and back
    move(flat, spread, 0.45)
    move(spread, flat, 0.45)
    move(flat, fist, 0.55)
    move(fist, fist, 0.15)
    move(fist, flat, 0.55)
    for pose in alone:  # each finger alone
        move(flat, pose, 0.45)
        move(pose, flat, 0.45)
    move(flat, c0, 0.35)
    pieces.append((1.3, circle, lambda u: np.zeros(len(u))))  # thumb circle
    move(c0, touches[0], 0.5)
    for a, b in itertools.pairwise(touches):  # thumb to each fingertip
        move(a, a, 0.12)
        move(a, b, 0.5)
    move(touches[-1], touches[-1], 0.12)
    move(touches[-1], flat, 0.5)

    ends = np.cumsum([p[0] for p in pieces])
    angles = np.tile(flat, (len(t), 1))
    roll = np.zeros(len(t))
    k = np.searchsorted(ends, t, side="right")
    for i, (dur, fa, fr) in enumerate(pieces):
        sel = k == i
        if np.any(sel):
            u = (t[sel] - (ends[i] - dur)) / dur
            angles[sel], roll[sel] = fa(u), fr(u)
    R_sway, shift = ctx.sway(t, amp_deg=4.0, amp_m=0.008)
    R = _R_PALM_TO_CAMERA @ _rot_y(roll) @ R_sway
    return angles, R, ctx.place.home + shift


#: Length of the calibration sequence [s]; later frames hold its last pose.
CALIBRATION_SECONDS = 12.6

_MOTIONS: dict[str, Callable[[_Context, np.ndarray], tuple]] = {
    "open_palm": _open(back=False),
    "open_back": _open(back=True),
    "wrist_rotation": _wrist_rotation,
    "fist": _fist,
    "pinch": _static("pinch"),
    "tripod": _static("tripod"),
    "power_sphere": _static("power_sphere"),
    "lateral": _static("lateral"),
    "point": _static("point"),
    "grasp_sequence": _grasp_sequence,
    "random": _random,
    "calibration": _calibration,
}
#: Names accepted by :func:`motion_q`.
MOTIONS: tuple[str, ...] = tuple(_MOTIONS)


@cache
def _default_hand() -> HandModel:
    return load_hand()


def motion_q(
    name: str,
    n_frames: int,
    *,
    fps: float = 30.0,
    seed: int = 0,
    hand: HandModel | None = None,
    rig: StereoRig | None = None,
) -> np.ndarray:
    """Configurations of a named motion sampled at ``fps``.

    Parameters
    ----------
    name : str
        One of :data:`MOTIONS`.
    n_frames : int
        Number of frames (>= 1); frame ``i`` is at time ``i / fps`` [s].
    fps : float
        Frame rate [Hz], in (0, 1000].
    seed : int
        Seed of the random parts (sway phases, random keyframes); same seed, same motion.
    hand : HandModel, optional
        Default: :func:`handmodel.load_hand` (the right hand). A left hand moves as the
        mirror image of the right one in the plane midway between the cameras.
    rig : StereoRig, optional
        Places the hand in front of both cameras. Default: :meth:`StereoRig.default`.

    Returns
    -------
    (F, 27) float64
        Pinocchio configurations, wrist pose in the left camera frame, within joint limits.

    Raises
    ------
    TakeError
        For an unknown motion name or a bad frame count or rate.
    """
    return stereo_motion_q(name, n_frames, fps=fps, seed=seed, hand=hand, rig=rig)[0]


def stereo_motion_q(
    name: str,
    n_frames: int,
    *,
    fps: float = 30.0,
    seed: int = 0,
    hand: HandModel | None = None,
    rig: StereoRig | None = None,
    right_delay_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Configurations seen by the left and the right camera of a desynchronised pair.

    The left camera's frame ``i`` is at ``i / fps``; the right camera exposes
    ``right_delay_s`` later, so it sees the motion at ``i / fps + right_delay_s``. Both
    come from one evaluation of the motion (same keyframes), and the left's are exactly
    :func:`motion_q`'s whatever the delay.

    Parameters
    ----------
    name, n_frames, fps, seed, hand, rig
        As for :func:`motion_q`.
    right_delay_s : float
        Delay of the right camera [s], in [-0.5, 0.5] (negative: the right is earlier).

    Returns
    -------
    q_left, q_right : (F, 27) float64
    """
    if name not in _MOTIONS:
        raise TakeError(f"unknown motion {name!r}; motions are: {', '.join(MOTIONS)}")
    if not isinstance(n_frames, int | np.integer) or isinstance(n_frames, bool) or n_frames < 1:
        raise TakeError(f"n_frames must be a positive integer, got {n_frames!r}")
    if not (isinstance(fps, int | float) and 0 < fps <= 1000):
        raise TakeError(f"fps must be a number in (0, 1000], got {fps!r}")
    if not (isinstance(right_delay_s, int | float) and abs(right_delay_s) <= 0.5):
        raise TakeError(f"right_delay_s must be a number in [-0.5, 0.5] s, got {right_delay_s!r}")
    hand = hand or _default_hand()
    ctx = _Context(hand, rig or StereoRig.default(), seed)
    t_left = np.arange(int(n_frames)) / float(fps)
    # One evaluation at both cameras' times: random keyframes and sway phases are shared,
    # and drawn for the left's frames only, so the left's motion does not depend on the
    # delay. (A negative delay before frame 0 is clamped to 0: motions start at t = 0.)
    t = t_left if right_delay_s == 0 else np.r_[t_left, np.maximum(t_left + right_delay_s, 0.0)]
    ctx.t_end_s = float(t_left[-1])
    Q = _evaluate(name, ctx, hand, t)
    n = len(t_left)
    return (Q[:n], Q[:n].copy()) if right_delay_s == 0 else (Q[:n], Q[n:])


def _evaluate(name: str, ctx: _Context, hand: HandModel, t: np.ndarray) -> np.ndarray:
    angles, R, centre = _MOTIONS[name](ctx, t)
    R = np.broadcast_to(R, (len(t), 3, 3))
    angles = np.clip(angles, ctx.lo, ctx.hi)
    return np.stack([ctx.place.q(hand, angles[i], R[i], centre[i]) for i in range(len(t))])
