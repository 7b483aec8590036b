"""glTF 2.0 export: the skinned hand mesh with the take's animation, as one ``hand.glb``.

What the file holds (written with :mod:`pygltflib`, checked with the Khronos validator)
------------------------------------------------------------------------------------
* One node per Pinocchio joint, named as the joint (``wrist`` then the 20 articulated
  joints), in the model's tree; each node's translation is the joint's fixed placement
  and its rotation the placement's times the joint's own (what Pinocchio calls
  ``liMi``). The ``wrist`` node carries the wrist pose in the left-camera frame.
* Five fingertip nodes (``thumb_tip`` …) under the distal joints: the fingertip frames of
  the model, so a reader gets the fingertips without the kinematics.
* A root node ``left_camera`` turning the camera frame into glTF's y-up world (``up="y"``:
  180° about x, so x right, y up, z toward the viewer; ``up="camera"`` keeps the camera
  frame): with it, Blender and three.js show the hand as the left camera saw it.
* The skin of :class:`handmodel.HandSurface` (rest pose, wrist frame) as a skinned
  triangle mesh: every vertex bound to the joints that move its skin links with the
  surface's linear-blend weights (at most two per vertex), inverse bind matrices of the
  rest pose (the flat hand at the origin) — the same skinning ``synth`` renders with.
* One animation, ``take``: per frame (time = frame / fps) the rotation of every joint
  node and the wrist's translation, linear interpolation. Frames without a pose hold the
  last pose (the rest pose before the first), like the BVH export; the animation's
  ``extras`` list those frames (``no_pose_frames``) and the frames the smoother filled
  (``filled_frames``), so that nothing interpolated passes for measured.

Units are metres, as glTF requires.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
import pygltflib as gl

from dotglove.formats import ResultFileError
from handmodel import SKIN_LINKS, TIP_FRAMES, HandModel, HandSurface

#: Rotation from the left-camera frame into the file's world frame, per ``up``.
GLTF_UP: dict[str, np.ndarray] = {"camera": np.eye(3), "y": np.diag([1.0, -1.0, -1.0])}


class _Blob:
    """The GLB binary chunk: buffer views appended 4-byte aligned, with their accessors."""

    def __init__(self, doc: gl.GLTF2) -> None:
        self.doc = doc
        self.data = bytearray()

    def add(
        self,
        array: np.ndarray,
        kind: str,
        component: int,
        target: int | None = None,
        with_bounds: bool = False,
    ) -> int:
        raw = np.ascontiguousarray(array).tobytes()
        self.data.extend(b"\0" * (-len(self.data) % 4))
        view = gl.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw))
        if target is not None:
            view.target = target
        self.data.extend(raw)
        self.doc.bufferViews.append(view)
        count = len(array)
        acc = gl.Accessor(
            bufferView=len(self.doc.bufferViews) - 1,
            componentType=component,
            count=count,
            type=kind,
        )
        if with_bounds:
            flat = np.asarray(array, dtype=float).reshape(count, -1)
            acc.min = [float(v) for v in flat.min(axis=0)]
            acc.max = [float(v) for v in flat.max(axis=0)]
        self.doc.accessors.append(acc)
        return len(self.doc.accessors) - 1


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    return np.asarray(pin.Quaternion(R).normalized().coeffs(), dtype=float)


def joint_motion(hand: HandModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local joint transforms per frame, as the file animates them.

    Parameters
    ----------
    hand : HandModel
    q : (F, 27) float
        Configurations; NaN rows (no pose) hold the last pose (the rest pose before any).

    Returns
    -------
    rotations : (F, J, 4) float32
        Unit quaternions (x, y, z, w) of each joint node relative to its parent, J = 21 in
        the model's joint order, signs continuous over frames.
    wrist_m : (F, 3) float32
        The wrist node's translation (the wrist in the left-camera frame) [m].
    """
    model = hand.model
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    if Q.ndim != 2 or Q.shape[1] != hand.nq:
        raise ResultFileError(f"q must have shape (F, {hand.nq}), got {Q.shape}")
    data = model.createData()
    # float32, as the file stores them: a 30 000-frame take's rotations are 10 MB.
    rot = np.empty((len(Q), model.njoints - 1, 4), dtype=np.float32)
    wrist = np.empty((len(Q), 3), dtype=np.float32)
    last = hand.rest_q()
    for f, row in enumerate(Q):
        if np.all(np.isfinite(row)):
            last = row
        pin.forwardKinematics(model, data, last)
        for j in range(1, model.njoints):
            rot[f, j - 1] = _quat_xyzw(data.liMi[j].rotation)
        wrist[f] = data.liMi[1].translation
        # q and -q are one rotation: keep neighbours on the same side, so interpolation
        # between frames takes the short way.
        if f:
            rot[f, np.sum(rot[f] * rot[f - 1], axis=1) < 0] *= -1.0
    return rot, wrist


def export_glb(
    path: str | Path,
    hand: HandModel,
    q: np.ndarray,
    fps: float,
    *,
    statuses: Sequence[str] | None = None,
    up: str = "y",
    mesh_segment_m: float = 0.003,
) -> Path:
    """Write ``hand.glb``: the skinned hand and the take's animation (module notes).

    Parameters
    ----------
    path : path
        Written whole or not at all (a temporary name, renamed when complete).
    hand : HandModel
    q : (F, 27) float
        Configurations per frame (wrist in the left-camera frame [m]); NaN rows: no pose.
    fps : float
        Frame rate [Hz].
    statuses : sequence of str, optional
        Per-frame statuses of ``poses.jsonl``: frames ``filled`` are listed in the
        animation's extras.
    up : {"y", "camera"}
        World frame (:data:`GLTF_UP`).
    mesh_segment_m : float
        Skin mesh resolution along the digits [m].
    """
    if up not in GLTF_UP:
        raise ResultFileError(f"up must be one of {', '.join(GLTF_UP)}, got {up!r}")
    if not (isinstance(fps, int | float) and fps > 0):
        raise ResultFileError(f"fps must be a positive frame rate, got {fps!r}")
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    if len(Q) == 0:
        raise ResultFileError("a glTF animation needs at least one frame")
    model = hand.model
    rot, wrist = joint_motion(hand, Q)
    posed = np.all(np.isfinite(Q), axis=1)

    doc = gl.GLTF2(asset=gl.Asset(version="2.0", generator="dotglove"))
    blob = _Blob(doc)
    n_joints = model.njoints - 1
    # Nodes 0..J-1: the joints (node j-1 for Pinocchio joint j); then tips, camera, mesh.
    children: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for j in range(2, model.njoints):
        children[model.parents[j]].append(j - 1)
    for j in range(1, model.njoints):
        node = gl.Node(name=model.names[j], rotation=[float(v) for v in rot[0, j - 1]])
        node.translation = [
            float(v) for v in (wrist[0] if j == 1 else model.jointPlacements[j].translation)
        ]
        doc.nodes.append(node)
    for tip in TIP_FRAMES:
        frame = model.frames[hand.frame_id(tip)]
        doc.nodes.append(
            gl.Node(
                name=tip,
                translation=[float(v) for v in frame.placement.translation],
                rotation=[float(v) for v in _quat_xyzw(frame.placement.rotation)],
            )
        )
        children[frame.parentJoint].append(len(doc.nodes) - 1)
    for j in range(1, model.njoints):
        if children[j]:
            doc.nodes[j - 1].children = children[j]
    camera = len(doc.nodes)
    doc.nodes.append(
        gl.Node(name="left_camera", rotation=[float(v) for v in _quat_xyzw(GLTF_UP[up])])
    )
    doc.nodes[camera].children = [0]

    # The skin: vertices in the rest wrist frame, bound to the joints of their links.
    mesh = HandSurface(hand.dims).mesh(segment_m=mesh_segment_m)
    link_joint = np.array([model.frames[hand.frame_id(n)].parentJoint - 1 for n in SKIN_LINKS])
    W = np.asarray(mesh.weights, dtype=float)
    top = np.argsort(-W, axis=1)[:, :4]
    w4 = np.take_along_axis(W, top, axis=1)
    w4 /= w4.sum(axis=1, keepdims=True)
    j4 = np.where(w4 > 0, link_joint[top], 0).astype(np.uint8)
    data_rest = model.createData()
    pin.forwardKinematics(model, data_rest, hand.rest_q())
    ibm = np.stack(
        [data_rest.oMi[j].inverse().homogeneous.T for j in range(1, model.njoints)]
    )  # glTF matrices are column-major
    normals = mesh.normals / np.linalg.norm(mesh.normals, axis=1, keepdims=True)
    attributes = gl.Attributes(
        POSITION=blob.add(
            mesh.vertices_m.astype(np.float32), gl.VEC3, gl.FLOAT, gl.ARRAY_BUFFER, True
        ),
        NORMAL=blob.add(normals.astype(np.float32), gl.VEC3, gl.FLOAT, gl.ARRAY_BUFFER),
        JOINTS_0=blob.add(j4, gl.VEC4, gl.UNSIGNED_BYTE, gl.ARRAY_BUFFER),
        WEIGHTS_0=blob.add(w4.astype(np.float32), gl.VEC4, gl.FLOAT, gl.ARRAY_BUFFER),
    )
    faces = mesh.faces.astype(np.uint32 if len(mesh.vertices_m) > 65535 else np.uint16)
    index_type = gl.UNSIGNED_INT if faces.dtype == np.uint32 else gl.UNSIGNED_SHORT
    indices = blob.add(faces.reshape(-1), gl.SCALAR, index_type, gl.ELEMENT_ARRAY_BUFFER)
    doc.materials.append(
        gl.Material(
            name="glove",
            pbrMetallicRoughness=gl.PbrMetallicRoughness(
                baseColorFactor=[0.92, 0.92, 0.9, 1.0], metallicFactor=0.0, roughnessFactor=0.8
            ),
        )
    )
    doc.meshes.append(
        gl.Mesh(
            name="hand_skin",
            primitives=[gl.Primitive(attributes=attributes, indices=indices, material=0)],
        )
    )
    doc.skins.append(
        gl.Skin(
            name="hand",
            joints=list(range(n_joints)),
            skeleton=camera,
            inverseBindMatrices=blob.add(
                ibm.reshape(n_joints, 16).astype(np.float32), gl.MAT4, gl.FLOAT
            ),
        )
    )
    skinned = len(doc.nodes)
    doc.nodes.append(gl.Node(name="hand_skin", mesh=0, skin=0))

    # The animation: one time input shared by every channel.
    times = (np.arange(len(Q)) / float(fps)).astype(np.float32)
    t_in = blob.add(times, gl.SCALAR, gl.FLOAT, with_bounds=True)
    anim = gl.Animation(name="take")
    out = blob.add(wrist, gl.VEC3, gl.FLOAT)
    anim.samplers.append(gl.AnimationSampler(input=t_in, output=out, interpolation=gl.ANIM_LINEAR))
    anim.channels.append(
        gl.AnimationChannel(sampler=0, target=gl.AnimationChannelTarget(node=0, path="translation"))
    )
    for j in range(n_joints):
        out = blob.add(rot[:, j], gl.VEC4, gl.FLOAT)
        anim.samplers.append(
            gl.AnimationSampler(input=t_in, output=out, interpolation=gl.ANIM_LINEAR)
        )
        anim.channels.append(
            gl.AnimationChannel(
                sampler=len(anim.samplers) - 1,
                target=gl.AnimationChannelTarget(node=j, path="rotation"),
            )
        )
    filled = [i for i, s in enumerate(statuses or ()) if s == "filled"]
    anim.extras = {
        "fps": float(fps),
        "frames": len(Q),
        "no_pose_frames": [int(i) for i in np.flatnonzero(~posed)],
        "filled_frames": filled,
    }
    doc.animations.append(anim)
    doc.scenes.append(gl.Scene(name="take", nodes=[camera, skinned]))
    doc.scene = 0
    doc.buffers.append(gl.Buffer(byteLength=len(blob.data)))
    del rot, wrist
    # A view, not a copy: pygltflib copies the views into its GLB chunk once more as it
    # saves, so the file's binary part is held twice at the peak, never more.
    doc.set_binary_blob(memoryview(blob.data))

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        doc.save_binary(str(tmp))
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ResultFileError(f"cannot write {str(path)!r}: {exc.strerror}") from exc
    return path


__all__ = ["GLTF_UP", "export_glb", "joint_motion"]
