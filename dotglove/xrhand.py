"""The fitted hand as the OpenXR ``XR_EXT_hand_tracking`` / WebXR hand joint set.

26 joints in ``XrHandJointEXT`` order (the index of a joint in :data:`XR_JOINTS` is its
enum value): palm, wrist, then per digit metacarpal, proximal, intermediate, distal and
tip — the thumb has no intermediate. WebXR's ``XRHandJoint`` names the same joints but
the palm (:data:`WEBXR_NAMES`).

Where the joints sit (OpenXR's conventions, mapped onto the Pinocchio hand)
    - ``wrist``: the wrist frame's origin (the wrist joint centre).
    - ``{finger}_metacarpal``: the base of the metacarpal. The model's palm is rigid and
      has no metacarpal bones, so this point lies a Buchholz metacarpal length back
      from the MCP joint, toward the wrist centre.
    - ``palm``: the middle of the middle finger's metacarpal (that base and its MCP).
    - ``{finger}_proximal``, ``_intermediate``, ``_distal``: the MCP, PIP and DIP joint
      centres (origins of the ``*_proximal``, ``*_middle``, ``*_distal`` link frames);
      thumb ``metacarpal``, ``proximal``, ``distal``: the CMC, MCP and IP centres.
    - ``*_tip``: the ``*_tip`` frames (:data:`handmodel.TIP_FRAMES`).

Orientation (OpenXR): ``+Z`` along the bone, pointing away from the fingertip (toward
the wrist); ``+Y`` out of the back of the hand (dorsal); ``X = Y × Z``, a right-handed
frame on either hand — so ``+X`` points to the little finger (ulnar) on the right hand and
to the thumb (radial) on the left, as ``XR_EXT_hand_tracking`` defines each hand's joints.
The model's link frames have ``y`` distal, ``z`` palmar and ``x`` radial on the right hand,
ulnar on the left (its frames stay right-handed, :mod:`handmodel.hand`), so on both the
joint frame's axes are ``(−x, −z, −y)`` of the link's. Metacarpals and the palm take
``−Z`` along the metacarpal and ``Y`` the wrist frame's dorsal direction made orthogonal
to it. The left hand's joints at the mirror image of a right pose are the right's
mirrored: positions ``M p``, frames ``M R diag(−1, 1, 1)`` (``Y``, ``Z`` mirrored, ``X``
their cross product).

Radius: the skin radius at the joint (``HandDimensions.radii``, the radii of the skin
tubes of :mod:`handmodel.surface`); half the palm's thickness at the palm, the wrist and
the finger metacarpal bases.

Space (:data:`SPACE`): positions [m] and orientations in the **left camera's frame in
OpenXR's convention** — ``x`` right, ``y`` up, ``z`` toward the viewer (behind the
camera), i.e. the OpenCV camera frame turned 180° about ``x`` (``y`` and ``z`` negated).
That is OpenXR's VIEW space with the left camera as the eye; an engine places it with the
camera's pose in its world. Quaternions ``[x, y, z, w]`` (scalar last, as OpenXR's
``XrQuaternionf``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from handmodel import DIGITS, FINGERS, HandModel, side_mirror

#: Joint names in XrHandJointEXT order (enum value = index).
XR_JOINTS: tuple[str, ...] = (
    "palm",
    "wrist",
    "thumb_metacarpal",
    "thumb_proximal",
    "thumb_distal",
    "thumb_tip",
    *(
        f"{f}_{j}"
        for f in FINGERS
        for j in ("metacarpal", "proximal", "intermediate", "distal", "tip")
    ),
)

_WEBXR_DIGIT = {
    "thumb": "thumb",
    "index": "index-finger",
    "middle": "middle-finger",
    "ring": "ring-finger",
    "little": "pinky-finger",
}
_WEBXR_PART = {
    "metacarpal": "metacarpal",
    "proximal": "phalanx-proximal",
    "intermediate": "phalanx-intermediate",
    "distal": "phalanx-distal",
    "tip": "tip",
}
#: WebXR ``XRHandJoint`` name of each joint (the palm has none in WebXR).
WEBXR_NAMES: dict[str, str | None] = {
    name: (
        None
        if name == "palm"
        else "wrist"
        if name == "wrist"
        else f"{_WEBXR_DIGIT[name.split('_')[0]]}-{_WEBXR_PART[name.split('_')[1]]}"
    )
    for name in XR_JOINTS
}

#: The space joints are given in (see the module docstring).
SPACE = "left camera, OpenXR convention (x right, y up, z backward), metres"

#: OpenCV camera frame → OpenXR-convention camera frame (180° about x).
R_XR_CV = np.diag([1.0, -1.0, -1.0])
#: A link frame (x radial, y distal, z palmar) → the OpenXR joint frame's axes.
_LINK_TO_JOINT = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])

# Link frame of each phalanx joint.
_PHALANX_FRAMES: dict[str, str] = {
    "thumb_metacarpal": "thumb_metacarpal",
    "thumb_proximal": "thumb_proximal",
    "thumb_distal": "thumb_distal",
    "thumb_tip": "thumb_tip",
    **{
        f"{f}_{j}": f"{f}_{link}"
        for f in FINGERS
        for j, link in (
            ("proximal", "proximal"),
            ("intermediate", "middle"),
            ("distal", "distal"),
            ("tip", "tip"),
        )
    },
}


@dataclass(frozen=True)
class HandJoints:
    """The 26 OpenXR hand joints of one configuration, in :data:`SPACE`.

    Attributes
    ----------
    position_m : (26, 3) float64 [m]
    orientation_xyzw : (26, 4) float64, unit quaternions, scalar last
    radius_m : (26,) float64 [m]
    side : str
        ``"right"`` or ``"left"``: the hand, whose convention the orientations follow.
    """

    position_m: np.ndarray
    orientation_xyzw: np.ndarray
    radius_m: np.ndarray
    side: str = "right"

    def as_json(self, digits: int = 5) -> list[dict]:
        """Joints as JSON objects ``{name, position, orientation, radius}``, XR order."""
        p = np.round(self.position_m, digits).tolist()
        o = np.round(self.orientation_xyzw, digits).tolist()
        r = np.round(self.radius_m, digits).tolist()
        return [
            {"name": n, "position": p[i], "orientation": o[i], "radius": r[i]}
            for i, n in enumerate(XR_JOINTS)
        ]


def _frame_from_z_y(z_axis: np.ndarray, y_hint: np.ndarray) -> np.ndarray:
    """Rotation with columns (X, Y, Z): ``Z`` given, ``Y`` the hint made orthogonal."""
    z = z_axis / np.linalg.norm(z_axis)
    y = y_hint - np.dot(y_hint, z) * z
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    q = pin.Quaternion(R)
    q.normalize()
    return np.array([q.x, q.y, q.z, q.w])


class XrHandMapper:
    """Maps configurations of one hand model to :class:`HandJoints`.

    Parameters
    ----------
    hand : HandModel
    """

    def __init__(self, hand: HandModel) -> None:
        self.hand = hand
        self._data = hand.model.createData()
        self._fid = {name: hand.frame_id(link) for name, link in _PHALANX_FRAMES.items()}
        self._palm_id = hand.frame_id("palm")
        dims = hand.dims
        half = dims.palm_half_thickness_m
        # Metacarpal bases in the wrist frame, a metacarpal length back from each MCP.
        self._mc_base = {}
        for f in FINGERS:
            mcp = side_mirror(hand.side) @ dims.base_position(f)  # dims are the right hand's
            length = min(dims.segment_lengths(f)[0], 0.95 * float(np.linalg.norm(mcp)))
            self._mc_base[f] = mcp - length * mcp / np.linalg.norm(mcp)
        radius = {"palm": half, "wrist": half}
        for d in DIGITS:
            tip, r_dist, r_mid, r_base = dims.radii(d)
            if d == "thumb":
                parts = {"metacarpal": r_base, "proximal": r_mid, "distal": r_dist, "tip": tip}
            else:
                parts = {
                    "metacarpal": half,
                    "proximal": r_base,
                    "intermediate": r_mid,
                    "distal": r_dist,
                    "tip": tip,
                }
            radius.update({f"{d}_{k}": v for k, v in parts.items()})
        self.radius_m = np.array([radius[n] for n in XR_JOINTS])

    def joints(self, q: np.ndarray) -> HandJoints:
        """The 26 joints at configuration ``q`` (27,) (wrist in the left camera frame)."""
        model, data = self.hand.model, self._data
        pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
        pos = np.empty((len(XR_JOINTS), 3))
        rot = np.empty((len(XR_JOINTS), 3, 3))
        palm = data.oMf[self._palm_id]
        Rw, pw = palm.rotation, palm.translation
        dorsal = -Rw[:, 2]
        index = {n: i for i, n in enumerate(XR_JOINTS)}
        pos[index["wrist"]] = pw
        rot[index["wrist"]] = Rw @ _LINK_TO_JOINT
        for name, fid in self._fid.items():
            T = data.oMf[fid]
            pos[index[name]] = T.translation
            rot[index[name]] = T.rotation @ _LINK_TO_JOINT
        for f in FINGERS:
            base = pw + Rw @ self._mc_base[f]
            mcp = pos[index[f"{f}_proximal"]]
            pos[index[f"{f}_metacarpal"]] = base
            rot[index[f"{f}_metacarpal"]] = _frame_from_z_y(base - mcp, dorsal)
            if f == "middle":
                pos[index["palm"]] = 0.5 * (base + mcp)
                rot[index["palm"]] = rot[index[f"{f}_metacarpal"]]
        pos = pos @ R_XR_CV.T
        rot = np.einsum("ij,njk->nik", R_XR_CV, rot)
        quats = np.array([_quat_xyzw(R) for R in rot])
        return HandJoints(pos, quats, self.radius_m.copy(), self.hand.side)
