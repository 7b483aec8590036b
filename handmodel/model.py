"""The hand as a Pinocchio model: loading, joint names, limits and reference poses.

Configuration layout (Pinocchio's free-flyer root named ``wrist``)::

    q = [x, y, z, qx, qy, qz, qw, θ_1 … θ_20]    nq = 27, nv = 26

``x, y, z`` is the wrist position [m] and ``(qx, qy, qz, qw)`` the wrist orientation as a
unit quaternion (Pinocchio's order, scalar last), both of the wrist frame in the model's
world frame (in this project: the left camera frame). ``θ`` are the articulated joints
[rad] in :attr:`HandModel.joint_names` order, which is Pinocchio's order.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from handmodel.errors import HandModelError
from handmodel.hand import (
    DIGITS,
    FINGERS,
    JOINT_LIMITS,
    ROOT_JOINT,
    SEGMENTS,
    SKIN_LINKS,
    TIP_FRAMES,
    HandDimensions,
    build_urdf,
    check_side,
    digit_links,
)

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
DEFAULT_URDF = MODELS_DIR / "right_hand.urdf"


def default_urdf(side: str = "right") -> Path:
    """The committed URDF of one hand: ``models/<side>_hand.urdf``."""
    return MODELS_DIR / f"{check_side(side)}_hand.urdf"


# A relaxed hand [deg]: the neutral pose used to start a search.
_NEUTRAL_DEG: dict[str, float] = {
    **{f"{f}_mcp_flex": 20.0 for f in FINGERS},
    **{f"{f}_pip": 25.0 for f in FINGERS},
    **{f"{f}_dip": 15.0 for f in FINGERS},
    "thumb_cmc_abd": 20.0,
    "thumb_cmc_flex": 10.0,
    "thumb_mcp": 10.0,
    "thumb_ip": 10.0,
}


@dataclass(frozen=True, eq=False)
class HandModel:
    """A loaded hand, right or left.

    Attributes
    ----------
    model : pinocchio.Model
        Kinematic tree, root free-flyer ``wrist`` plus 20 revolute joints.
    collision, visual : pinocchio.GeometryModel
        Capsule-like geometry per phalanx (cylinder + spheres) and a box palm.
    dims : HandDimensions
        The size the model was generated for.
    side : {"right", "left"}
        Which hand (the left is the right mirrored, :mod:`handmodel.hand`); read from the
        kinematics (the side of the wrist frame's ``x`` the thumb sits on).
    """

    model: pin.Model
    collision: pin.GeometryModel
    visual: pin.GeometryModel
    dims: HandDimensions
    side: str = "right"

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        """Articulated joint names in configuration order (the root excluded)."""
        return tuple(self.model.names[2:])

    @property
    def nq(self) -> int:
        """Configuration size (27)."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Tangent size, the degrees of freedom (26)."""
        return int(self.model.nv)

    def q_index(self, joint: str) -> int:
        """Index of an articulated joint's angle in ``q``."""
        if not self.model.existJointName(joint) or joint == ROOT_JOINT:
            raise HandModelError(
                f"unknown joint {joint!r}; joints are: {', '.join(self.joint_names)}"
            )
        return int(self.model.joints[self.model.getJointId(joint)].idx_q)

    def frame_id(self, name: str) -> int:
        """Pinocchio frame id of a link or tip frame."""
        if not self.model.existFrame(name):
            links = ", ".join((*SKIN_LINKS, *TIP_FRAMES))
            raise HandModelError(f"unknown frame {name!r}; links and tips are: {links}")
        return int(self.model.getFrameId(name))

    @cached_property
    def lower(self) -> np.ndarray:
        """Lower limits of the articulated joints [rad], in :attr:`joint_names` order."""
        return np.array(self.model.lowerPositionLimit[7:], dtype=float)

    @cached_property
    def upper(self) -> np.ndarray:
        """Upper limits of the articulated joints [rad]."""
        return np.array(self.model.upperPositionLimit[7:], dtype=float)

    def configuration(
        self,
        angles: Mapping[str, float] | np.ndarray | None = None,
        *,
        R_world_wrist: np.ndarray | None = None,
        p_world_wrist_m: np.ndarray | None = None,
    ) -> np.ndarray:
        """Assemble ``q`` from joint angles [rad] and a wrist pose.

        Parameters
        ----------
        angles : mapping of joint name to angle [rad], or (20,) array, optional
            Missing joints are zero (the flat hand).
        R_world_wrist : (3, 3) array, optional
            Wrist orientation; identity by default.
        p_world_wrist_m : (3,) array, optional
            Wrist position [m]; the origin by default.
        """
        q = np.zeros(self.nq)
        q[6] = 1.0
        if R_world_wrist is not None:
            R = np.asarray(R_world_wrist, dtype=float)
            if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
                raise HandModelError(f"R_world_wrist must be a (3, 3) rotation, got {R!r}")
            q[3:7] = pin.Quaternion(R).normalized().coeffs()
        if p_world_wrist_m is not None:
            p = np.asarray(p_world_wrist_m, dtype=float)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise HandModelError(f"p_world_wrist_m must be 3 finite numbers, got {p!r}")
            q[:3] = p
        if angles is None:
            return q
        if isinstance(angles, Mapping):
            for name, value in angles.items():
                q[self.q_index(name)] = float(value)
        else:
            a = np.asarray(angles, dtype=float)
            if a.shape != (self.nq - 7,):
                raise HandModelError(f"angles must have shape ({self.nq - 7},), got {a.shape}")
            q[7:] = a
        return q

    def angles(self, q: np.ndarray) -> dict[str, float]:
        """Joint angles [rad] of ``q`` by name."""
        q = self.check_q(q, enforce_limits=False)
        return dict(zip(self.joint_names, q[7:].tolist(), strict=True))

    def check_q(
        self, q: np.ndarray, *, enforce_limits: bool = True, tol: float = 1e-9
    ) -> np.ndarray:
        """Validate a configuration: shape, finiteness, unit quaternion, joint limits.

        Raises
        ------
        HandModelError
            Naming the first offending joint with its value and its allowed range.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise HandModelError(f"q must have shape ({self.nq},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise HandModelError("q contains NaN or infinite values")
        if abs(np.linalg.norm(q[3:7]) - 1.0) > 1e-6:
            raise HandModelError(
                f"wrist quaternion must be unit length, got norm {np.linalg.norm(q[3:7]):.6g}"
            )
        if enforce_limits:
            bad = np.flatnonzero((q[7:] < self.lower - tol) | (q[7:] > self.upper + tol))
            if bad.size:
                i = int(bad[0])
                raise HandModelError(
                    f"joint {self.joint_names[i]} = {math.degrees(q[7 + i]):.2f}° is outside "
                    f"its range [{math.degrees(self.lower[i]):.1f}°, "
                    f"{math.degrees(self.upper[i]):.1f}°]"
                )
        return q

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """``q`` with the articulated joints clipped into their limits."""
        q = np.array(q, dtype=float)
        q[7:] = np.clip(q[7:], self.lower, self.upper)
        return q

    def rest_q(self) -> np.ndarray:
        """The flat hand (all joint angles zero) at the origin."""
        return self.configuration()

    def neutral_q(self) -> np.ndarray:
        """A relaxed, slightly flexed hand at the origin."""
        return self.configuration({k: math.radians(v) for k, v in _NEUTRAL_DEG.items()})

    def placements(self, q: np.ndarray, frames: tuple[str, ...] = SKIN_LINKS) -> dict[str, pin.SE3]:
        """World placements ``T_world_frame`` of the named frames at ``q``."""
        q = self.check_q(q, enforce_limits=False)
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        return {f: pin.SE3(data.oMf[self.frame_id(f)]) for f in frames}

    def tip_positions(self, q: np.ndarray) -> np.ndarray:
        """Fingertip positions (5, 3) [m] in :data:`~handmodel.hand.DIGITS` order."""
        T = self.placements(q, TIP_FRAMES)
        return np.array([T[f"{d}_tip"].translation for d in DIGITS])

    def segment_lengths(self) -> dict[str, float]:
        """Length of each link of :data:`~handmodel.hand.SEGMENTS` [m], read from the model.

        A link's length is the distance from its joint to the next joint of its digit (to
        the fingertip frame for a distal phalanx), as the Pinocchio model places them.
        """
        T = self.placements(self.rest_q(), (*SEGMENTS, *TIP_FRAMES))
        out = {}
        for digit in DIGITS:
            chain = [*digit_links(digit), f"{digit}_tip"]
            for a, b in itertools.pairwise(chain):
                out[a] = float(np.linalg.norm(T[b].translation - T[a].translation))
        return {k: out[k] for k in SEGMENTS}

    def limits(self) -> dict[str, tuple[float, float]]:
        """Joint limits [rad] by joint name, as the model holds them."""
        return {
            j: (float(lo), float(hi))
            for j, lo, hi in zip(self.joint_names, self.lower, self.upper, strict=True)
        }


def _check_joints(model: pin.Model, source: str) -> None:
    names = set(model.names[1:])
    missing = [j for j in (ROOT_JOINT, *JOINT_LIMITS) if j not in names]
    if missing:
        raise HandModelError(f"{source} is not a dotglove hand: missing joints {missing}")
    extra = sorted(names - {ROOT_JOINT, *JOINT_LIMITS})
    if extra:
        raise HandModelError(f"{source} has joints a dotglove hand does not have: {extra}")


def _side_of(model: pin.Model) -> str:
    """``"right"`` when the thumb's CMC lies on the wrist frame's ``+x``, else ``"left"``."""
    x = model.jointPlacements[model.getJointId("thumb_cmc_abd")].translation[0]
    return "right" if x > 0.0 else "left"


def hand_from_urdf_text(
    text: str, dims: HandDimensions, source: str = "URDF text", side: str | None = None
) -> HandModel:
    """Build a :class:`HandModel` from URDF text (the root free-flyer is added here).

    ``side``, when given, must be the side the kinematics describe (else an error).
    """
    try:
        model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer(), ROOT_JOINT)
        collision = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.COLLISION)
        visual = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.VISUAL)
    except (ValueError, RuntimeError) as exc:
        raise HandModelError(f"{source} is not a valid URDF: {exc}") from exc
    _check_joints(model, source)
    found = _side_of(model)
    if side is not None and check_side(side) != found:
        raise HandModelError(f"{source} is a {found} hand, not a {side} one")
    return HandModel(model=model, collision=collision, visual=visual, dims=dims, side=found)


def load_hand(
    path: str | Path | None = None,
    dims: HandDimensions | None = None,
    limits: Mapping[str, tuple[float, float]] | None = None,
    side: str | None = None,
) -> HandModel:
    """Load a hand model.

    Parameters
    ----------
    path : path, optional
        A URDF written by ``python -m handmodel.build``. Without it, the committed default
        (``models/<side>_hand.urdf``) is used for the default size and any other size is
        generated in memory from ``dims``.
    dims : HandDimensions, optional
        The size the file was generated for (recorded on the model; the file itself is the
        truth for the kinematics). Default: the ANSUR II adult male mean.
    limits : mapping of joint name to (lower, upper) [rad], optional
        Joint limits other than the anatomical defaults (a generated hand only).
    side : {"right", "left"}, optional
        Which hand; without a path the right by default. With a path the file decides,
        and a ``side`` that disagrees with it is an error.

    Raises
    ------
    HandModelError
        If the file does not exist, is not URDF, lacks the hand's joints, or is the other
        hand than ``side``.
    """
    dims = dims or HandDimensions()
    if path is None:
        side = check_side("right" if side is None else side)
        default = HandDimensions()
        # Files round sizes (0.19330000000000003): that is still the committed hand.
        same = all(
            math.isclose(a, b, abs_tol=1e-12)
            for a, b in ((dims.length_m, default.length_m), (dims.breadth_m, default.breadth_m))
        )
        if same and dims.shape.is_default and not limits and default_urdf(side).is_file():
            path = default_urdf(side)
        else:
            text = build_urdf(dims, limits=limits, side=side)
            return hand_from_urdf_text(text, dims, source=f"generated {side} {dims}", side=side)
    elif limits:
        raise HandModelError("limits apply to a generated hand, not to a URDF file")
    path = Path(path)
    if not path.is_file():
        raise HandModelError(f"hand model file {str(path)!r} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise HandModelError(f"cannot read hand model file {str(path)!r}: {exc}") from exc
    return hand_from_urdf_text(text, dims, source=f"hand model file {str(path)!r}", side=side)
