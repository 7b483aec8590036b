"""Parametric hand, right or left: dimensions, joint layout and the URDF Pinocchio loads.

Frames and conventions
----------------------
The root body is ``palm`` and its frame is the *wrist frame*: origin at the wrist joint
centre, ``x`` radial (toward the thumb), ``y`` distal (toward the fingertips), ``z``
palmar (out of the palm). It is right-handed; the MyoHand figures in method.md §7 use a
dorsal ``z``, so their ``z`` is negated here. All lengths are metres, angles radians.

Each finger's link frames have ``y`` along the bone (distal) and ``x`` the flexion axis,
so positive flexion curls the finger toward the palm (``+z``). Positive ``*_mcp_abd``
moves a finger toward the thumb. The thumb has its own base frame at the CMC joint (see
:func:`thumb_base_rotation`), with two non-orthogonal CMC axes 81° apart.

Segment lengths come from Buchholz, Armstrong & Goldstein 1992 (fractions of hand
length); palm joint centres from MyoHand (OpenSim MoBL-ARMS), scaled to the requested
hand length (``y``) and breadth (``x``, ``z``).

The left hand
-------------
The left hand is the right hand reflected in its sagittal plane, ``M = diag(−1, 1, 1)``
in the wrist frame, with the frames kept right-handed: its wrist frame has the same
``y`` (distal) and ``z`` (palmar), and its ``x`` points *ulnar* (away from the thumb).
Reflecting a revolute joint ``R(a, θ)`` gives ``M R(a, θ) M = R(−M a, θ)``, so every joint
keeps its name, angle and limits; placements become ``(M R M, M t)`` and axes ``−M a``.
Positive flexion still curls toward the palm and positive abduction still moves toward
the thumb. A right configuration ``q`` and the left configuration with the same angles
and the wrist pose ``(M_w R M, M_w p)`` put every point at its mirror image ``M_w x``
under a world reflection ``M_w`` (:func:`mirror_configuration`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

import numpy as np

from handmodel.errors import HandModelError

FINGERS: tuple[str, ...] = ("index", "middle", "ring", "little")
#: The two hands; ``"right"`` is the default everywhere.
SIDES: tuple[str, ...] = ("right", "left")
#: The sagittal reflection that turns the right hand into the left (wrist frame).
MIRROR = np.diag([-1.0, 1.0, 1.0])
DIGITS: tuple[str, ...] = ("thumb", *FINGERS)

# Buchholz 1992, segment length / hand length (method.md §7).
BUCHHOLZ: dict[str, tuple[float, ...]] = {
    "thumb": (0.251, 0.196, 0.158),  # metacarpal, proximal, distal
    "index": (0.374, 0.265, 0.143, 0.097),  # metacarpal, proximal, middle, distal
    "middle": (0.373, 0.277, 0.170, 0.108),
    "ring": (0.336, 0.259, 0.165, 0.107),
    "little": (0.295, 0.206, 0.117, 0.093),
}

# ANSUR II adult male means [mm] (method.md §7): the default hand.
DEFAULT_LENGTH_M = 0.1933
DEFAULT_BREADTH_M = 0.0883

# MyoHand joint centres [mm], method.md §7, converted to this module's frame (z negated).
_MYO_MCP_MM: dict[str, tuple[float, float, float]] = {
    "index": (22.2, 80.9, -11.0),
    "middle": (4.7, 80.6, -11.5),
    "ring": (-9.9, 79.3, -5.7),
    "little": (-19.5, 71.2, 3.4),
    "thumb": (26.5, 25.0, 10.5),  # CMC
}
# MyoHand's MCP row is narrow for an ANSUR-breadth hand; widen x so the default hand's
# fingers sit side by side across an 88 mm palm (index-little MCP span about 56 mm).
_PALM_X_WIDENING = 1.35

# Skin radius [mm] of one tracked adult hand at (tip, DIP, PIP, MCP); thumb (tip, IP, MCP,
# CMC). method.md §7. Scaled with breadth.
_RADII_MM: dict[str, tuple[float, float, float, float]] = {
    "index": (5.2, 5.9, 7.6, 8.4),
    "middle": (5.6, 5.7, 7.6, 7.7),
    "ring": (4.8, 5.0, 7.0, 7.3),
    "little": (4.2, 4.8, 6.2, 7.8),
    "thumb": (7.0, 7.3, 10.3, 15.7),
}
# 15.7 mm is the thenar eminence's girth; as a tube about the metacarpal it would bulge
# 15 mm out of the palm, so the thumb's skin tube narrows to this at the CMC and the palm
# carries the rest of the thenar.
_THUMB_CMC_TUBE_RADIUS_MM = 11.0
_RADIUS_SCALE = 1.3  # the tracked hand is slimmer than the ANSUR mean (ring sizes)

# Rest splay of each finger in the palm plane [deg], positive toward the thumb.
_SPLAY_DEG: dict[str, float] = {"index": 4.0, "middle": 0.0, "ring": -4.0, "little": -9.0}
_THUMB_SPLAY_DEG = 32.0  # thumb metacarpal direction from the y axis, toward the thumb
_THUMB_PRONATION_DEG = -70.0  # roll of the thumb about its own axis, nail facing radially
_THUMB_CMC_AXES_DEG = 81.0  # angle between the two CMC axes (method.md §7)

_D = math.radians
# Joint limits [rad] (method.md §7; clinical ranges used as hard limits).
_FINGER_LIMITS = {
    "mcp_abd": (_D(-20.0), _D(20.0)),
    "mcp_flex": (_D(-30.0), _D(90.0)),
    "pip": (_D(0.0), _D(110.0)),
    "dip": (_D(-10.0), _D(90.0)),
}
_THUMB_LIMITS = {
    "cmc_abd": (_D(0.0), _D(70.0)),
    "cmc_flex": (_D(-20.0), _D(50.0)),
    "mcp": (_D(0.0), _D(50.0)),
    "ip": (_D(-15.0), _D(80.0)),
}


def check_side(side: object) -> str:
    """Return ``side`` if it names a hand (``"right"`` or ``"left"``), else raise."""
    if not isinstance(side, str) or side not in SIDES:
        raise HandModelError(f"hand side must be one of {', '.join(SIDES)}, got {side!r}")
    return str(side)


def side_mirror(side: str) -> np.ndarray:
    """(3, 3) map from right-hand to ``side``-hand wrist coordinates: ``I`` or :data:`MIRROR`."""
    return MIRROR.copy() if check_side(side) == "left" else np.eye(3)


def finger_joint_names(digit: str) -> tuple[str, ...]:
    """Joint names of one digit, proximal to distal."""
    if digit == "thumb":
        return tuple(f"thumb_{j}" for j in _THUMB_LIMITS)
    if digit in FINGERS:
        return tuple(f"{digit}_{j}" for j in _FINGER_LIMITS)
    raise HandModelError(f"unknown digit {digit!r}; known digits: {', '.join(DIGITS)}")


def digit_links(digit: str) -> tuple[str, ...]:
    """Links of one digit that carry skin, proximal to distal."""
    if digit == "thumb":
        return ("thumb_metacarpal", "thumb_proximal", "thumb_distal")
    if digit in FINGERS:
        return (f"{digit}_proximal", f"{digit}_middle", f"{digit}_distal")
    raise HandModelError(f"unknown digit {digit!r}; known digits: {', '.join(DIGITS)}")


#: Articulated joints in model order (after the 6-DoF root ``wrist``).
JOINT_NAMES: tuple[str, ...] = tuple(j for d in DIGITS for j in finger_joint_names(d))
#: Links that carry skin and glove dots.
SKIN_LINKS: tuple[str, ...] = ("palm", *(lk for d in DIGITS for lk in digit_links(d)))
#: Fingertip frames (fixed frames at the end of each distal phalanx surface).
TIP_FRAMES: tuple[str, ...] = tuple(f"{d}_tip" for d in DIGITS)
ROOT_JOINT = "wrist"

JOINT_LIMITS: dict[str, tuple[float, float]] = {
    **{f"thumb_{k}": v for k, v in _THUMB_LIMITS.items()},
    **{f"{f}_{k}": v for f in FINGERS for k, v in _FINGER_LIMITS.items()},
}
#: Links that have a length (first joint to next joint, distal: to the tip), digit by digit
#: in :data:`DIGITS` order, proximal to distal: the order of :attr:`HandShape.segment_scale`.
SEGMENTS: tuple[str, ...] = tuple(lk for d in DIGITS for lk in digit_links(d))
_SHAPE_SCALE_RANGE = (0.7, 1.3)
_SHAPE_OFFSET_MAX_M = 0.02


@dataclass(frozen=True)
class HandShape:
    """How one hand departs from the proportions of the parametric hand (a small value).

    The default (all factors 1, all offsets 0) is the Buchholz/MyoHand hand of
    :class:`HandDimensions`. ``synth`` renders other hands with it, and a subject
    calibration (:mod:`handmodel.subject`) expresses the wearer's hand with it.

    Attributes
    ----------
    segment_scale : tuple of 15 float
        Factor on each link's length, :data:`SEGMENTS` order [1], in [0.7, 1.3].
    base_offset_m : tuple of 15 float
        ``(x, y, z)`` per digit (:data:`DIGITS` order) added to the centre of the digit's
        first joint (finger MCP, thumb CMC) in the wrist frame [m], each within ±20 mm.
    """

    segment_scale: tuple[float, ...] = (1.0,) * len(SEGMENTS)
    base_offset_m: tuple[float, ...] = (0.0,) * (3 * len(DIGITS))

    def __post_init__(self) -> None:
        for name, n, lo, hi in (
            ("segment_scale", len(SEGMENTS), *_SHAPE_SCALE_RANGE),
            ("base_offset_m", 3 * len(DIGITS), -_SHAPE_OFFSET_MAX_M, _SHAPE_OFFSET_MAX_M),
        ):
            try:
                values = tuple(float(v) for v in getattr(self, name))
            except (TypeError, ValueError) as exc:
                raise HandModelError(f"HandShape.{name} must be {n} numbers: {exc}") from exc
            if len(values) != n or not all(math.isfinite(v) and lo <= v <= hi for v in values):
                raise HandModelError(
                    f"HandShape.{name} must be {n} numbers in [{lo}, {hi}], got {values!r}"
                )
            object.__setattr__(self, name, values)

    @classmethod
    def from_digit_scale(cls, digit_scale: Mapping[str, float]) -> HandShape:
        """A shape that scales every link of each named digit by one factor."""
        unknown = sorted(set(digit_scale) - set(DIGITS))
        if unknown:
            raise HandModelError(f"unknown digits {unknown}; known digits: {', '.join(DIGITS)}")
        scale = [float(digit_scale.get(lk.split("_")[0], 1.0)) for lk in SEGMENTS]
        return cls(segment_scale=tuple(scale))

    @staticmethod
    def parse_digit_scale(text: str) -> dict[str, float]:
        """``"thumb=1.05,index=0.97"`` → ``{"thumb": 1.05, "index": 0.97}``."""
        out: dict[str, float] = {}
        for item in filter(None, (t.strip() for t in text.split(","))):
            name, sep, value = item.partition("=")
            try:
                if not sep:
                    raise ValueError("no '='")
                out[name.strip()] = float(value)
            except ValueError as exc:
                raise HandModelError(
                    f"a digit scale is DIGIT=FACTOR (e.g. thumb=1.05,index=0.97), got {item!r}"
                ) from exc
        return out

    @property
    def is_default(self) -> bool:
        """Whether this is the parametric hand's own shape."""
        return self == HandShape()

    def scale_of(self, link: str) -> float:
        """Length factor of one link of :data:`SEGMENTS`."""
        if link not in SEGMENTS:
            raise HandModelError(f"unknown segment {link!r}; segments are: {', '.join(SEGMENTS)}")
        return self.segment_scale[SEGMENTS.index(link)]

    def base_offset(self, digit: str) -> np.ndarray:
        """(3,) offset of a digit's first joint centre [m], wrist frame."""
        if digit not in DIGITS:
            raise HandModelError(f"unknown digit {digit!r}; known digits: {', '.join(DIGITS)}")
        k = DIGITS.index(digit)
        return np.array(self.base_offset_m[3 * k : 3 * k + 3])


@dataclass(frozen=True)
class HandDimensions:
    """Overall size of a hand.

    Attributes
    ----------
    length_m : float
        Hand length, wrist crease to the tip of the middle finger [m]: the scale of the
        Buchholz segment lengths and of the palm's length.
    breadth_m : float
        Hand breadth across the metacarpal heads [m].
    shape : HandShape
        Per-segment length factors and joint-centre offsets on top of the proportions
        (default: none). With a non-default shape the middle fingertip need not lie at
        ``length_m``.
    """

    length_m: float = DEFAULT_LENGTH_M
    breadth_m: float = DEFAULT_BREADTH_M
    shape: HandShape = field(default_factory=HandShape)

    def __post_init__(self) -> None:
        for name, value, lo, hi in (
            ("length_m", self.length_m, 0.10, 0.30),
            ("breadth_m", self.breadth_m, 0.04, 0.15),
        ):
            if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
                raise HandModelError(
                    f"hand {name} must be a number in [{lo}, {hi}] m, got {value!r}"
                )
        if not isinstance(self.shape, HandShape):
            raise HandModelError(f"hand shape must be a HandShape, got {type(self.shape)}")

    @property
    def sx(self) -> float:
        """Scale of breadth-like lengths relative to the default hand."""
        return self.breadth_m / DEFAULT_BREADTH_M

    @property
    def sy(self) -> float:
        """Scale of length-like lengths relative to the default hand."""
        return self.length_m / DEFAULT_LENGTH_M

    def segment_lengths(self, digit: str) -> tuple[float, ...]:
        """Buchholz segment lengths of ``digit`` [m]: metacarpal first, distal last."""
        if digit not in BUCHHOLZ:
            raise HandModelError(f"unknown digit {digit!r}; known digits: {', '.join(DIGITS)}")
        return tuple(c * self.length_m for c in BUCHHOLZ[digit])

    def phalanx_lengths(self, digit: str) -> tuple[float, ...]:
        """Lengths of the links in :func:`digit_links` order [m].

        For the thumb that is (metacarpal, proximal, distal); for a finger (proximal,
        middle, distal). Distal lengths run from the last joint to the fingertip. The
        shape's factors apply (:attr:`HandShape.segment_scale`).
        """
        seg = self.segment_lengths(digit)
        seg = seg if digit == "thumb" else seg[1:]
        return tuple(
            x * self.shape.scale_of(lk) for x, lk in zip(seg, digit_links(digit), strict=True)
        )

    def base_position(self, digit: str) -> np.ndarray:
        """Position of the digit's first joint (finger MCP, thumb CMC) in the wrist frame [m]."""
        if digit not in _MYO_MCP_MM:
            raise HandModelError(f"unknown digit {digit!r}; known digits: {', '.join(DIGITS)}")
        return self.nominal_base_position(digit) + self.shape.base_offset(digit)

    def nominal_base_position(self, digit: str) -> np.ndarray:
        """:meth:`base_position` without the shape's offset (MyoHand scaled to the size) [m]."""
        if digit not in _MYO_MCP_MM:
            raise HandModelError(f"unknown digit {digit!r}; known digits: {', '.join(DIGITS)}")
        x, y, z = _MYO_MCP_MM[digit]
        widen = 1.0 if digit == "thumb" else _PALM_X_WIDENING
        return 1e-3 * np.array([x * widen * self.sx, y * self.sy, z * self.sx])

    def radii(self, digit: str) -> tuple[float, float, float, float]:
        """Skin radius at the digit's joints, tip first, base last [m]."""
        if digit not in _RADII_MM:
            raise HandModelError(f"unknown digit {digit!r}; known digits: {', '.join(DIGITS)}")
        r = _RADII_MM[digit]
        base = _THUMB_CMC_TUBE_RADIUS_MM if digit == "thumb" else r[3]
        s = 1e-3 * _RADIUS_SCALE * self.sx
        return (r[0] * s, r[1] * s, r[2] * s, base * s)

    @property
    def palm_half_thickness_m(self) -> float:
        """Half the palm's thickness [m]."""
        return 0.0135 * self.sx


def rot_x(a: float) -> np.ndarray:
    """Rotation matrix about x by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation matrix about y by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation matrix about z by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def finger_base_rotation(digit: str) -> np.ndarray:
    """Orientation of a finger's MCP frame in the wrist frame (rest splay about ``-z``)."""
    return rot_z(-math.radians(_SPLAY_DEG[digit]))


def thumb_base_rotation() -> np.ndarray:
    """Orientation of the thumb's CMC frame in the wrist frame.

    ``y`` points along the thumb metacarpal, ``x`` is the flexion axis of the CMC, MCP and
    IP joints (flexion moves the thumb across the palm toward the little finger).
    """
    return rot_z(-math.radians(_THUMB_SPLAY_DEG)) @ rot_y(math.radians(_THUMB_PRONATION_DEG))


def thumb_cmc_abd_axis() -> np.ndarray:
    """Axis of ``thumb_cmc_abd`` in the thumb CMC frame, 81° from the flexion axis ``x``.

    Positive abduction lifts the thumb out of the palm plane (palmar abduction).
    """
    a = math.radians(_THUMB_CMC_AXES_DEG)
    axis = -np.array([math.cos(a), 0.0, math.sin(a)])
    return axis / np.linalg.norm(axis)


def mirror_configuration(q: np.ndarray, M_world: np.ndarray | None = None) -> np.ndarray:
    """The configuration of the other hand that is the mirror image of ``q``.

    Parameters
    ----------
    q : (27,) array
        A configuration of one hand (wrist pose, then 20 angles [rad]).
    M_world : (3, 3) array, optional
        The world reflection (det −1); :data:`MIRROR` (``x → −x``) by default.

    Returns
    -------
    (27,) array
        Same angles, wrist ``(M_w R M, M_w p)``: every point ``x`` of the hand at ``q``
        lies at ``M_w x`` on the other hand at the result. The map is its own inverse.
    """
    import pinocchio as pin  # the quaternion convention is Pinocchio's (scalar last)

    q = np.asarray(q, dtype=float)
    Mw = MIRROR if M_world is None else np.asarray(M_world, dtype=float)
    if q.shape != (27,) or Mw.shape != (3, 3) or not np.allclose(Mw @ Mw.T, np.eye(3)):
        raise HandModelError(
            f"need q of shape (27,) and an orthogonal (3, 3) reflection, got {q.shape}, {Mw.shape}"
        )
    if np.linalg.det(Mw) > 0:
        raise HandModelError("M_world must be a reflection (determinant -1)")
    out = q.copy()
    R = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
    out[:3] = Mw @ q[:3]
    out[3:7] = pin.Quaternion(Mw @ R @ MIRROR).normalized().coeffs()
    return out


def _mirror_joint(
    M: np.ndarray, t: np.ndarray, R: np.ndarray, axis: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A joint's placement and axis reflected by ``M`` (``I``: unchanged, bit for bit)."""
    if np.array_equal(M, np.eye(3)):
        return t, R, axis
    return M @ t, M @ R @ M, -(M @ axis)


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = math.asin(-max(-1.0, min(1.0, R[2, 0])))
    if abs(math.cos(pitch)) < 1e-9:  # gimbal lock: put everything into yaw
        return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def _fmt(v: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


Shape = tuple[str, dict[str, str], np.ndarray, np.ndarray]  # kind, attributes, xyz, R


class _Urdf:
    """Tiny URDF writer (URDF has no capsule: a phalanx is a cylinder and two spheres)."""

    def __init__(self, name: str) -> None:
        self.lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(name)}>"]

    def link(self, name: str, shapes: list[Shape], mass_kg: float = 0.0) -> None:
        self.lines.append(f"  <link name={quoteattr(name)}>")
        if mass_kg > 0.0:
            i = mass_kg * 1e-4  # nominal: the model is used for kinematics only
            self.lines.append(
                f'    <inertial><mass value="{mass_kg:.6g}"/><inertia ixx="{i:.3g}" ixy="0" '
                f'ixz="0" iyy="{i:.3g}" iyz="0" izz="{i:.3g}"/></inertial>'
            )
        for tag in ("visual", "collision"):
            for kind, attrs, xyz, R in shapes:
                a = " ".join(f"{k}={quoteattr(v)}" for k, v in attrs.items())
                self.lines.append(
                    f'    <{tag}><origin xyz="{_fmt(xyz)}" rpy="{_fmt(_rpy(R))}"/>'
                    f"<geometry><{kind} {a}/></geometry></{tag}>"
                )
        self.lines.append("  </link>")

    def joint(
        self,
        name: str,
        kind: str,
        parent: str,
        child: str,
        xyz: np.ndarray,
        R: np.ndarray,
        axis: np.ndarray | None = None,
        limit: tuple[float, float] | None = None,
    ) -> None:
        self.lines.append(f"  <joint name={quoteattr(name)} type={quoteattr(kind)}>")
        self.lines.append(f"    <parent link={quoteattr(parent)}/><child link={quoteattr(child)}/>")
        self.lines.append(f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(_rpy(R))}"/>')
        if axis is not None:
            self.lines.append(f'    <axis xyz="{_fmt(axis)}"/>')
        if limit is not None:
            self.lines.append(
                f'    <limit lower="{limit[0]:.9g}" upper="{limit[1]:.9g}" effort="10" '
                'velocity="20"/>'
            )
        self.lines.append("  </joint>")

    def text(self) -> str:
        return "\n".join([*self.lines, "</robot>", ""])


def _capsule(length: float, r0: float, r1: float) -> tuple[list[Shape], float]:
    """Shapes of a phalanx along +y and its mass [kg] (density of water)."""
    rm = 0.5 * (r0 + r1)
    along_y = rot_x(-math.pi / 2)  # URDF cylinders run along z
    shapes: list[Shape] = [
        (
            "cylinder",
            {"radius": f"{rm:.9g}", "length": f"{length:.9g}"},
            np.array([0.0, length / 2, 0.0]),
            along_y,
        ),
        ("sphere", {"radius": f"{r0:.9g}"}, np.zeros(3), np.eye(3)),
        ("sphere", {"radius": f"{r1:.9g}"}, np.array([0.0, length, 0.0]), np.eye(3)),
    ]
    return shapes, 1000.0 * math.pi * rm**2 * length


def check_limits(limits: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Validate joint limits [rad] by joint name: known joints, finite, ``lo < hi``."""
    out: dict[str, tuple[float, float]] = {}
    for joint, pair in limits.items():
        if joint not in JOINT_LIMITS:
            raise HandModelError(f"limits for unknown joint {joint!r}; joints are: {JOINT_NAMES}")
        try:
            lo, hi = (float(v) for v in pair)
        except (TypeError, ValueError) as exc:
            raise HandModelError(f"limits of {joint} must be (lower, upper) [rad]: {exc}") from exc
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise HandModelError(f"limits of {joint} must be finite with lower < upper: {pair!r}")
        out[joint] = (lo, hi)
    return out


def build_urdf(
    dims: HandDimensions | None = None,
    name: str | None = None,
    limits: Mapping[str, tuple[float, float]] | None = None,
    side: str = "right",
) -> str:
    """Write the URDF of a hand of the given size and side.

    Parameters
    ----------
    dims : HandDimensions, optional
        Hand size; the ANSUR II adult male mean (193.3 mm × 88.3 mm) by default.
    name : str, optional
        The robot name written into the file; ``dotglove_<side>_hand`` by default.
    limits : mapping of joint name to (lower, upper) [rad], optional
        Joint limits that replace :data:`JOINT_LIMITS` for the named joints (a subject's
        widened ranges, :mod:`handmodel.subject`).
    side : {"right", "left"}
        The left hand is the right one mirrored (module docstring): joint placements
        ``(M R M, M t)``, axes ``−M a``; the shapes lie on the link's ``y`` axis, so they
        are their own mirror images. Joint limits are the same for both hands.

    Returns
    -------
    str
        URDF text. The 6-DoF root (``wrist``) is not in the file: Pinocchio adds it as a
        free-flyer when loading (:func:`handmodel.model.load_hand`).
    """
    dims = dims or HandDimensions()
    limit = {**JOINT_LIMITS, **check_limits(limits or {})}
    M = side_mirror(side)
    u = _Urdf(name or f"dotglove_{side}_hand")
    y_mcp = float(np.mean([dims.base_position(f)[1] for f in FINGERS]))
    size = (0.8 * dims.breadth_m, y_mcp, 2.0 * dims.palm_half_thickness_m)
    u.link(
        "palm",
        [("box", {"size": _fmt(size)}, np.array([0.0, y_mcp / 2, 0.0]), np.eye(3))],
        mass_kg=1000.0 * size[0] * size[1] * size[2],
    )
    x_axis = np.array([1.0, 0.0, 0.0])  # −M x = x: the flexion axis is its own mirror
    for digit in DIGITS:
        lengths = dims.phalanx_lengths(digit)
        radii = dims.radii(digit)[::-1]  # base first
        links = digit_links(digit)
        joints = finger_joint_names(digit)
        # The first joint turns a massless intermediate body; the second carries link 0.
        if digit == "thumb":
            knuckle, R0, axis0 = "thumb_cmc", thumb_base_rotation(), thumb_cmc_abd_axis()
        else:
            knuckle, R0 = f"{digit}_mcp", finger_base_rotation(digit)
            axis0 = np.array([0.0, 0.0, -1.0])
        u.link(knuckle, [])
        u.joint(
            joints[0],
            "revolute",
            "palm",
            knuckle,
            *_mirror_joint(M, dims.base_position(digit), R0, axis0),
            limit[joints[0]],
        )
        parents = (knuckle, links[0], links[1])
        origins = (0.0, lengths[0], lengths[1])
        for k in range(3):
            shapes, mass = _capsule(lengths[k], radii[k], radii[k + 1])
            u.link(links[k], shapes, mass_kg=mass)
            u.joint(
                joints[k + 1],
                "revolute",
                parents[k],
                links[k],
                np.array([0.0, origins[k], 0.0]),
                np.eye(3),
                x_axis,
                limit[joints[k + 1]],
            )
        u.link(f"{digit}_tip", [])
        u.joint(
            f"{digit}_tip_fixed",
            "fixed",
            links[-1],
            f"{digit}_tip",
            np.array([0.0, lengths[-1], 0.0]),
            np.eye(3),
        )
    return u.text()
