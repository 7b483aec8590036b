"""Exports of a finished ``poses.jsonl``: NPZ, C3D and BVH, streamed frame by frame; glTF,
TRC and MOT from the poses (:func:`pose_exports`).

Each export is a stream (:class:`NpzStream`, :class:`C3dStream`, :class:`BvhStream`) fed
one :class:`~dotglove.formats.PoseRecord` at a time, so memory stays flat for any take
length, and is written under a temporary name and renamed into place when complete
(:func:`dotglove.outputs.atomic_path`): an interrupted export leaves no half file.

``dots.c3d``
    Markers ``D0000`` … by glove id [mm]; a dot not labelled in a frame is the format's
    invalid point (residual −1). When the poses carry fingertips (``tips_m``), the five
    tips of the fitted hand follow as ``thumb_tip`` … ``little_tip``. Both hands in one
    file (:class:`C3dStream` by side): each glove's dots (the ids are disjoint), then
    ``right_thumb_tip`` … ``left_little_tip``. Read with ezc3d.
``hand.bvh``
    One BVH joint per Pinocchio joint, ZXY Euler channels [deg], offsets [mm].
``poses.npz``
    ``q`` (F, 27) with NaN rows without a pose, ``status``, ``time_s``, ``rms_mm``,
    ``frame``, ``dots_xyz_cam_m`` (F, M, 3), ``dot_ids``, ``joint_names``; with
    fingertips, ``tips_m`` (F, 5, 3, NaN without a pose) and the hand's
    ``segment_names`` / ``segment_lengths_m`` [m] (the subject's when tracked with one).

World frame (``up``): ``"camera"`` is the left camera's (x right, y down, z forward);
``"y"`` is y up, x right, z toward the viewer (the camera frame turned 180° about x), as
BVH tools expect. NPZ stays in the camera frame.
"""

from __future__ import annotations

import contextlib
import io
import math
import tempfile
import warnings
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, TextIO

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from dotglove.c3d import C3dWriter
from dotglove.formats import PoseRecord, ResultFileError, dot_index, labelled_dots
from dotglove.gltf import export_glb
from dotglove.opensim import export_mot, export_trc
from dotglove.outputs import atomic_path
from handmodel import HandModel

#: World frames of the exports: rotation from the left-camera frame into the world.
#: ``camera``: the left camera's (x right, y down, z forward); ``y``: y up (x right, y up,
#: z toward the viewer: the camera frame turned 180° about its x axis), as BVH tools expect.
UP_FRAMES: dict[str, np.ndarray] = {
    "camera": np.eye(3),
    "y": np.diag([1.0, -1.0, -1.0]),
}


def _up(up: str) -> np.ndarray:
    if up not in UP_FRAMES:
        raise ResultFileError(f"up must be one of {', '.join(UP_FRAMES)}, got {up!r}")
    return UP_FRAMES[up]


def _count(records: Iterable[Any], n_frames: int | None) -> int:
    if n_frames is not None:
        return int(n_frames)
    if isinstance(records, Sequence):
        return len(records)
    raise ResultFileError("a streamed export needs n_frames")


#: C3D labels of the fitted hand's fingertips, thumb to little (:data:`handmodel.TIP_FRAMES`).
TIP_LABELS = ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "little_tip")


def has_tips(header: dict[str, Any]) -> bool:
    """Whether a ``poses.jsonl`` header announces fingertips in its frames (its hand's
    ``segment_lengths_m``: written since frames carry ``tips_m``)."""
    return isinstance(header.get("segment_lengths_m"), dict)


_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed, so that the same input gives the same bytes
_STATUS_DTYPE = np.dtype("<U16")


def _npy_header(shape: tuple[int, ...], dtype: np.dtype) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


class NpzStream:
    """``poses.npz`` written frame by frame (the arrays of :func:`export_npz`).

    The large member ``dots_xyz_cam_m`` streams straight into the zip; the per-frame rows
    of the small ones go to temporary files that are copied in at :meth:`close`, so memory
    stays flat for any take length.
    """

    def __init__(
        self, fh: BinaryIO, header: dict[str, Any], ids: np.ndarray, n_frames: int
    ) -> None:
        self.ids = np.asarray(ids, dtype=np.int64)
        self.index = dot_index(self.ids)
        self.nq = 7 + len(header["joint_names"])
        self.n, self.added = int(n_frames), 0
        self.zip = zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, allowZip64=True)
        self._tmp = tempfile.TemporaryDirectory(prefix="dotglove-npz-")
        self._small: dict[str, tuple[BinaryIO, np.dtype]] = {}
        members = [
            ("frame", np.dtype("<i8"), ()),
            ("time_s", np.dtype("<f8"), ()),
            ("status", _STATUS_DTYPE, ()),
            ("q", np.dtype("<f8"), (self.nq,)),
            ("rms_mm", np.dtype("<f8"), ()),
        ]
        if header.get("keypoints21"):  # tracked with --keypoints21 (NaN without a pose)
            members.append(("keypoints21_m", np.dtype("<f8"), (21, 3)))
        if has_tips(header):
            members.append(("tips_m", np.dtype("<f8"), (5, 3)))
        for name, dtype, tail in members:
            f = open(Path(self._tmp.name) / name, "w+b")  # closed in close()
            f.write(_npy_header((self.n, *tail), dtype))
            self._small[name] = (f, dtype)
        self._member("joint_names", np.array(header["joint_names"]))
        self._member("dot_ids", self.ids)
        if has_tips(header):
            lengths = header["segment_lengths_m"]
            self._member("segment_names", np.array(list(lengths), dtype=str))
            self._member("segment_lengths_m", np.array(list(lengths.values()), dtype=float))
        self._dots = self._open("dots_xyz_cam_m")
        self._dots.write(_npy_header((self.n, len(self.ids), 3), np.dtype("<f8")))

    def _open(self, name: str) -> Any:
        info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
        info.compress_type = zipfile.ZIP_DEFLATED
        return self.zip.open(info, "w", force_zip64=True)

    def _member(self, name: str, array: np.ndarray) -> None:
        with self._open(name) as f:
            np.lib.format.write_array(f, np.asanyarray(array), allow_pickle=False)

    def add(self, rec: PoseRecord) -> None:
        if len(rec.status) > _STATUS_DTYPE.itemsize // 4:
            raise ResultFileError(f"status {rec.status!r} is too long for poses.npz")
        q = np.full(self.nq, np.nan) if rec.q is None else np.asarray(rec.q, dtype="<f8")
        rows = {
            "frame": np.array(rec.frame, "<i8"),
            "time_s": np.array(rec.time_s, "<f8"),
            "status": np.array(rec.status, _STATUS_DTYPE),
            "q": q,
            "rms_mm": np.array(np.nan if rec.rms_mm is None else rec.rms_mm, "<f8"),
        }
        if "keypoints21_m" in self._small:
            kp = rec.keypoints21_m
            rows["keypoints21_m"] = np.full((21, 3), np.nan) if kp is None else np.asarray(kp)
        if "tips_m" in self._small:
            tips = rec.tips_m
            rows["tips_m"] = np.full((5, 3), np.nan) if tips is None else np.asarray(tips)
        for name, (f, dtype) in self._small.items():
            f.write(rows[name].astype(dtype).tobytes())
        self._dots.write(labelled_dots(rec, self.index, len(self.ids)).astype("<f8").tobytes())
        self.added += 1

    def close(self) -> None:
        """Finish the file (every announced frame must have been added)."""
        try:
            self._dots.close()
            if self.added != self.n:
                raise ResultFileError(f"poses.npz: {self.added} frames added, {self.n} announced")
            for name, (f, _) in self._small.items():
                f.seek(0)
                with self._open(name) as member:
                    while chunk := f.read(1 << 20):
                        member.write(chunk)
            self.zip.close()
        finally:
            self._release()

    def _release(self) -> None:
        for f, _ in self._small.values():
            f.close()
        self._tmp.cleanup()

    def abort(self) -> None:
        """Give up (an error or an interrupt): close everything, write nothing more."""
        for close in (self._dots.close, self.zip.close):
            with contextlib.suppress(Exception):
                close()
        self._release()

    def __enter__(self) -> NpzStream:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None:
            self.abort()


def export_npz(
    path: str | Path,
    header: dict[str, Any],
    records: Iterable[PoseRecord],
    ids: np.ndarray,
    n_frames: int | None = None,
) -> Path:
    """Arrays of a tracked take: q, status, time, RMS, labelled dots (F, M, 3) and, when
    the header announces them (:func:`has_tips`), fingertips and segment lengths.

    Streams: ``records`` may be any iterable (give ``n_frames`` when it has no length).
    """
    n = _count(records, n_frames)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh, NpzStream(fh, header, ids, n) as npz:
        for rec in records:
            npz.add(rec)
        npz.close()
    return Path(path)


class C3dStream:
    """``dots.c3d`` written frame by frame: markers ``D0000`` … by glove id [mm].

    A dot not labelled in a frame is the format's invalid point (residual −1); a labelled
    one carries the frame's inlier RMS [mm] as its residual (at least 0.01 mm: 0 would
    mean a modelled point; at most 2.55 mm, the format's range at this unit). With
    ``tips``, the fitted hand's fingertips follow as :data:`TIP_LABELS` (invalid without
    a pose).

    Both hands in one file: ``ids`` is ``{side: ids}`` (the gloves' ids are disjoint, so
    the labels are too: ``D0000`` … the right's, ``D1000`` … the left's), the markers are
    each hand's dots in turn, then with ``tips`` each hand's fingertips as
    ``right_thumb_tip`` …; :meth:`add` takes ``{side: PoseRecord}`` and each hand's dots
    carry its own frame's RMS.
    """

    def __init__(
        self,
        fh: BinaryIO,
        ids: np.ndarray | dict[str, np.ndarray],
        fps: float,
        n_frames: int,
        up: str = "camera",
        tips: bool = False,
    ) -> None:
        self.hands = isinstance(ids, dict)
        parts = ids if isinstance(ids, dict) else {"": ids}
        self.ids = {s: np.asarray(i, dtype=np.int64) for s, i in parts.items()}
        self.index = {s: dot_index(i) for s, i in self.ids.items()}
        self.R = _up(up)
        self.tips = bool(tips)
        screen = ("+X", "-Y") if up == "camera" else ("+X", "+Y")
        labels = [f"D{int(i):04d}" for i in np.concatenate(list(self.ids.values()))]
        if tips:
            labels += [f"{s}_{t}" if s else t for s in self.ids for t in TIP_LABELS]
        self.writer = C3dWriter(fh, labels, float(fps), int(n_frames), "mm", screen)

    def add(self, rec: PoseRecord | dict[str, PoseRecord]) -> None:
        recs = rec if isinstance(rec, dict) else {"": rec}
        if set(recs) != set(self.ids):
            raise ResultFileError(f"a C3D frame of hands {sorted(self.ids)}, got {sorted(recs)}")
        dots = [labelled_dots(recs[s], self.index[s], len(i)) for s, i in self.ids.items()]
        tips = [
            np.full((5, 3), np.nan) if recs[s].tips_m is None else np.asarray(recs[s].tips_m)
            for s in self.ids
        ]
        xyz = np.concatenate(dots + (tips if self.tips else [])) @ self.R.T * 1000.0
        rms = [
            r.rms_mm if r.rms_mm is not None and math.isfinite(r.rms_mm) else 0.0
            for r in (recs[s] for s in self.ids)
        ]
        if not self.hands:
            self.writer.write(xyz, float(rms[0]))
            return
        counts = [len(i) for i in self.ids.values()] + ([5] * len(self.ids) if self.tips else [])
        self.writer.write(xyz, np.repeat(np.array(rms + (rms if self.tips else [])), counts))

    def close(self) -> None:
        self.writer.close()


def export_c3d(
    path: str | Path,
    records: Iterable[PoseRecord] | Iterable[dict[str, PoseRecord]],
    ids: np.ndarray | dict[str, np.ndarray],
    fps: float,
    n_frames: int | None = None,
    up: str = "camera",
    tips: bool = False,
) -> Path:
    """Labelled dots as C3D markers (``D0000`` … by glove id, mm; with ``tips`` the
    fingertips after them; both hands: ``ids`` and each record by side; see
    :class:`C3dStream`)."""
    n = _count(records, n_frames)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        c3d = C3dStream(fh, ids, fps, n, up, tips)
        for rec in records:
            c3d.add(rec)
        c3d.close()
    return Path(path)


# -- BVH ---------------------------------------------------------------------------------
_EULER = "ZXY"  # BVH channel order Zrotation Xrotation Yrotation (intrinsic)


class BvhStream:
    """``hand.bvh`` written frame by frame (mm, degrees, ZXY Euler channels).

    One BVH joint per Pinocchio joint, with the joint's fixed placement folded into its
    rotation channels; fingertips are End Sites. Frames without a pose repeat the last
    pose (BVH has no gaps), or the rest pose before the first. ``Frame Time`` is
    ``1/fps`` to full double precision (six digits made 30 Hz read as 30.0003 Hz). The
    world frame is the left camera's (``up="camera"``: y down) or y-up (``up="y"``, see
    :data:`UP_FRAMES`).
    """

    def __init__(
        self, fh: TextIO, hand: HandModel, fps: float, n_frames: int, up: str = "camera"
    ) -> None:
        if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
            raise ResultFileError(f"BVH frame rate must be positive, got {fps!r}")
        self.fh, self.hand, self.R = fh, hand, _up(up)
        model = hand.model
        self.children: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
        for j in range(2, model.njoints):
            self.children[model.parents[j]].append(j)
        self.order = _bvh_order(self.children)
        tips = {
            model.frames[hand.frame_id(t)].parentJoint: t
            for t in ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "little_tip")
        }
        lines = ["HIERARCHY"]

        def emit(j: int, depth: int) -> None:
            pad = "  " * depth
            off = model.jointPlacements[j].translation * 1000.0
            head = "ROOT" if j == 1 else "JOINT"
            lines.append(f"{pad}{head} {model.names[j]}")
            lines.append(f"{pad}{{")
            lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
            if j == 1:
                lines.append(
                    f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
                )
            else:
                lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
            for c in self.children[j]:
                emit(c, depth + 1)
            if j in tips:
                t = model.frames[hand.frame_id(tips[j])].placement.translation * 1000.0
                lines.append(f"{pad}  End Site")
                lines.append(f"{pad}  {{")
                lines.append(f"{pad}    OFFSET {t[0]:.6f} {t[1]:.6f} {t[2]:.6f}")
                lines.append(f"{pad}  }}")
            lines.append(f"{pad}}}")

        emit(1, 0)
        lines += ["MOTION", f"Frames: {int(n_frames)}", f"Frame Time: {1.0 / float(fps)!r}"]
        fh.write("\n".join(lines) + "\n")
        self.data = model.createData()
        self.last = hand.rest_q()
        self.n, self.added = int(n_frames), 0

    def add(self, q: np.ndarray | None) -> None:
        if q is not None and np.all(np.isfinite(q)):
            self.last = np.asarray(q, dtype=float)
        pin.forwardKinematics(self.hand.model, self.data, self.last)
        values: list[float] = []
        for j in self.order:
            M = self.data.liMi[j]
            R = M.rotation
            if j == 1:
                values += list(self.R @ M.translation * 1000.0)
                R = self.R @ R
            with warnings.catch_warnings():
                # At ±90° the ZXY split is not unique; scipy's choice still reproduces R.
                warnings.filterwarnings("ignore", "Gimbal lock detected", UserWarning)
                euler = Rotation.from_matrix(R).as_euler(_EULER, degrees=True)
            values += list(euler)
        self.fh.write(" ".join(f"{v:.6f}" for v in values) + "\n")
        self.added += 1

    def close(self) -> None:
        if self.added != self.n:
            raise ResultFileError(f"hand.bvh: {self.added} frames added, {self.n} announced")


def export_bvh(
    path: str | Path,
    hand: HandModel,
    q: np.ndarray | Iterable[np.ndarray | None],
    fps: float,
    n_frames: int | None = None,
    up: str = "camera",
) -> Path:
    """The skeleton animation as BVH (see :class:`BvhStream`).

    ``q`` is an (F, nq) array with NaN rows where there is no pose, or any iterable of
    configurations (None where there is no pose; give ``n_frames`` then).
    """
    rows: Iterable[np.ndarray | None] = (
        np.atleast_2d(np.asarray(q, dtype=float)) if isinstance(q, np.ndarray) else q
    )
    n = _count(rows, n_frames) if not isinstance(rows, np.ndarray) else len(rows)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        bvh = BvhStream(fh, hand, fps, n, up)
        for row in rows:
            bvh.add(row)
        bvh.close()
    return Path(path)


def _bvh_order(children: dict[int, list[int]]) -> list[int]:
    order: list[int] = []

    def walk(j: int) -> None:
        order.append(j)
        for c in children[j]:
            walk(c)

    walk(1)
    return order


@dataclass(frozen=True)
class Bvh:
    """A parsed BVH file: joint names, parents, offsets [file units], channels, motion."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: dict[int, np.ndarray]
    frame_time_s: float
    motion: np.ndarray

    def world_positions(self, frame: int) -> np.ndarray:
        """(J, 3) joint positions of one frame, in file units."""
        R_w: list[np.ndarray] = []
        p_w: list[np.ndarray] = []
        col = 0
        row = self.motion[frame]
        for j, chans in enumerate(self.channels):
            vals = row[col : col + len(chans)]
            col += len(chans)
            t = self.offsets[j].copy()
            rot = [(c[0], v) for c, v in zip(chans, vals, strict=True) if c.endswith("rotation")]
            for c, v in zip(chans, vals, strict=True):
                if c.endswith("position"):
                    t["XYZ".index(c[0])] += v
            R = Rotation.from_euler(
                "".join(a for a, _ in rot), [v for _, v in rot], degrees=True
            ).as_matrix()
            if self.parents[j] < 0:
                R_w.append(R)
                p_w.append(t)
            else:
                pr, pp = R_w[self.parents[j]], p_w[self.parents[j]]
                R_w.append(pr @ R)
                p_w.append(pp + pr @ t)
        return np.array(p_w)


def read_bvh(path: str | Path) -> Bvh:
    """Parse a BVH file (enough of the format for the files :func:`export_bvh` writes)."""
    tokens = Path(path).read_text(encoding="utf-8").split()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    ends: dict[int, np.ndarray] = {}
    stack: list[int] = []
    i = 0
    in_end = False
    try:
        while tokens[i] != "MOTION":
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                names.append(tokens[i + 1])
                parents.append(stack[-1] if stack else -1)
                i += 2
            elif tok == "End":
                in_end = True
                i += 2
            elif tok == "{":
                if not in_end:
                    stack.append(len(names) - 1)
                i += 1
            elif tok == "}":
                if in_end:
                    in_end = False
                else:
                    stack.pop()
                i += 1
            elif tok == "OFFSET":
                off = [float(x) for x in tokens[i + 1 : i + 4]]
                if in_end:
                    ends[len(names) - 1] = np.array(off)
                else:
                    offsets.append(off)
                i += 4
            elif tok == "CHANNELS":
                n = int(tokens[i + 1])
                channels.append(tuple(tokens[i + 2 : i + 2 + n]))
                i += 2 + n
            else:
                i += 1
        n_frames = int(tokens[i + 2])
        frame_time = float(tokens[i + 5])
        values = np.array([float(x) for x in tokens[i + 6 :]])
    except (IndexError, ValueError) as exc:
        raise ResultFileError(f"{str(path)!r} is not a BVH file this reader understands") from exc
    width = sum(len(c) for c in channels)
    if values.size != n_frames * width:
        raise ResultFileError(
            f"{str(path)!r}: motion has {values.size} values, expected {n_frames} × {width}"
        )
    return Bvh(
        tuple(names),
        tuple(parents),
        np.array(offsets),
        tuple(channels),
        ends,
        frame_time,
        values.reshape(n_frames, width),
    )


def pose_exports(
    out: Path,
    hand: HandModel,
    q: np.ndarray,
    fps: float,
    statuses: Sequence[str],
    up: str = "camera",
) -> dict[str, Path]:
    """``hand.glb`` (y up by definition), ``hand.trc`` and ``hand.mot`` (in ``up``) of the
    poses ``q`` (F, 27) [m, quaternion, rad] with their frame ``statuses``, into ``out``;
    nothing for no frames."""
    if not len(q):
        return {}
    return {
        "glb": export_glb(out / "hand.glb", hand, q, fps, statuses=statuses),
        "trc": export_trc(out / "hand.trc", hand, q, fps, up=up),
        "mot": export_mot(out / "hand.mot", hand, q, fps, up=up),
    }


__all__ = [
    "TIP_LABELS",
    "UP_FRAMES",
    "Bvh",
    "BvhStream",
    "C3dStream",
    "NpzStream",
    "export_bvh",
    "export_c3d",
    "export_npz",
    "has_tips",
    "pose_exports",
    "read_bvh",
]
