"""Result files: ``poses.jsonl`` (written as it goes), NPZ, C3D and BVH exports.

``poses.jsonl``
    Line 1 is a header object (``"format": "dotglove-poses"``, ``version``, ``joint_names``,
    ``q_layout``, ``fps``, ...). Every further line is one input frame, in order, none
    skipped::

        {"frame": 12, "time_s": 0.4, "status": "ok", "q": [27 numbers] | null,
         "wrist": {"p_m": [x, y, z], "quat_xyzw": [qx, qy, qz, qw]} | null,
         "dots": [[model_id, x, y, z], ...], "outliers": [model_id, ...],
         "rms_mm": 1.3, "message": ""}

    Positions are metres in the left-camera frame; ``model_id`` is the glove dot id or
    ``-1`` for a dot that was triangulated but not labelled (or whose label was withdrawn
    after the fit); ``outliers`` lists the withdrawn labels: dots that lie more than 2 mm
    from their fitted model point, most of them merged or displaced detections. Each line
    is flushed when written, so an interrupted run leaves a valid file up to its last
    finished frame; a torn last line (a kill during a write) is ignored by
    :func:`read_poses`. Timings are
    not in this file (they go to ``summary.json``), so the same input gives the same bytes.

    Tracked with ``--keypoints21`` (:mod:`dotglove.keypoints`), the header also has
    ``"keypoints21": {"names": [21 names], "frames": [21 hand-model frames], ...}`` and
    every frame ``"keypoints21_m": [[x, y, z] × 21] | null``: the fitted hand as MediaPipe's
    / OpenPose's 21 hand keypoints, metres in the left-camera frame, null without a pose.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from handmodel import DotGloveError, HandModel

log = logging.getLogger(__name__)

POSES_FORMAT = "dotglove-poses"
POSES_VERSION = 1
Q_LAYOUT = "x y z [m], qx qy qz qw (wrist in the left-camera frame), then joint_names [rad]"


class ResultFileError(DotGloveError):
    """A result file cannot be written, read or is not what it claims to be."""


@dataclass(frozen=True)
class PoseRecord:
    """One frame of ``poses.jsonl``.

    Attributes
    ----------
    frame : int
        Input frame index.
    time_s : float
        Frame time [s].
    status : str
        ``ok``, ``predicted``, ``lost``, ``no_hand``, ``unreadable`` or ``error``.
    q : (27,) float64 or None
        Fitted configuration (wrist in the left-camera frame).
    dots : (N, 4) float64
        ``[model_id, x, y, z]`` [m] per triangulated dot, ``model_id`` -1 if unlabelled.
    outliers : (K,) int64
        Model ids withdrawn after the fit (their dots lie too far from the fitted hand).
    rms_mm : float or None
        RMS distance of the inlier dots to their model points [mm].
    message : str
        Why a frame is not ``ok``, for a person.
    digits : dict or None
        Per digit (``thumb`` … ``little``): ``status`` (``tracked``, ``uncertain`` or
        ``lost``, :data:`fitting.digits.DIGIT_STATUSES`), ``tip_sigma_mm`` (posterior σ
        of the fingertip [mm], null without a pose), ``dots`` and ``outliers`` (the
        digit's labelled dots the fit kept and rejected) and ``rms_mm`` (the RMS distance
        of the kept ones [mm]). None in files written before
        per-digit confidence existed.
    keypoints21_m : (21, 3) float64 or None
        The pose as 21 keypoints [m] (:mod:`dotglove.keypoints`), when exported.
    """

    frame: int
    time_s: float
    status: str
    q: np.ndarray | None = None
    dots: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    outliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    rms_mm: float | None = None
    message: str = ""
    digits: dict[str, dict[str, Any]] | None = None
    keypoints21_m: np.ndarray | None = None

    def to_json(self) -> dict[str, Any]:
        wrist = None
        if self.q is not None:
            wrist = {"p_m": _r(self.q[:3]), "quat_xyzw": _r(self.q[3:7], 8)}
        return {
            "frame": int(self.frame),
            "time_s": round(float(self.time_s), 6),
            "status": self.status,
            "q": None if self.q is None else _r(self.q, 8),
            "wrist": wrist,
            "dots": [[int(d[0]), *_r(d[1:])] for d in self.dots],
            "outliers": [int(i) for i in self.outliers],
            "rms_mm": None if self.rms_mm is None else round(float(self.rms_mm), 4),
            "digits": self.digits,
            "message": self.message,
            **({} if self.keypoints21_m is None else {"keypoints21_m": _rows(self.keypoints21_m)}),
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> PoseRecord:
        dots = np.asarray(doc.get("dots") or np.zeros((0, 4)), dtype=float).reshape(-1, 4)
        q = doc.get("q")
        kp = doc.get("keypoints21_m")
        return cls(
            frame=int(doc["frame"]),
            time_s=float(doc["time_s"]),
            status=str(doc["status"]),
            q=None if q is None else np.asarray(q, dtype=float),
            dots=dots,
            outliers=np.asarray(doc.get("outliers", []), dtype=np.int64),
            rms_mm=doc.get("rms_mm"),
            message=str(doc.get("message", "")),
            digits=doc.get("digits"),
            keypoints21_m=None if kp is None else np.asarray(kp, dtype=float).reshape(21, 3),
        )


def _r(a: Iterable[float], digits: int = 7) -> list[float]:
    return [round(float(x), digits) for x in a]


def _rows(a: np.ndarray) -> list[list[float]]:
    return [_r(row) for row in np.asarray(a, dtype=float)]


class PosesWriter:
    """Append frames to ``poses.jsonl``, one flushed line each.

    Use as a context manager. With ``resume=True`` an existing file is kept (its header
    must match) and :attr:`next_frame` says where to continue.
    """

    def __init__(self, path: str | Path, header: dict[str, Any], resume: bool = False) -> None:
        self.path = Path(path)
        self.next_frame = 0
        self._keypoints21 = bool(header.get("keypoints21"))
        existing: list[PoseRecord] = []
        if resume and self.path.is_file():
            old_header, existing = read_poses(self.path)
            if old_header.get("joint_names") != header.get("joint_names"):
                raise ResultFileError(f"cannot resume {self.path}: it was written for other joints")
            if old_header.get("keypoints21") != header.get("keypoints21"):
                raise ResultFileError(
                    f"cannot resume {self.path}: it was written "
                    f"{'with' if old_header.get('keypoints21') else 'without'} keypoints21"
                )
            self.next_frame = existing[-1].frame + 1 if existing else 0
            # Rewrite without a torn last line, so appending continues cleanly.
            self._rewrite(old_header, existing)
            self._fh: TextIO = self._open("a")
        else:
            self._fh = self._open("w")
            self._line(
                {"format": POSES_FORMAT, "version": POSES_VERSION, "q_layout": Q_LAYOUT, **header}
            )

    def _open(self, mode: str) -> TextIO:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            return open(self.path, mode, encoding="utf-8")  # closed in close()
        except OSError as exc:
            raise ResultFileError(f"cannot write {str(self.path)!r}: {exc.strerror}") from exc

    def _rewrite(self, header: dict[str, Any], records: Sequence[PoseRecord]) -> None:
        tmp = self.path.with_suffix(".jsonl.tmp")
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(json.dumps(header) + "\n")
            for rec in records:
                fh.write(json.dumps(self._doc(rec)) + "\n")
        os.replace(tmp, self.path)

    def _doc(self, record: PoseRecord) -> dict[str, Any]:
        doc = record.to_json()
        if self._keypoints21:  # every frame has the key, null without a pose
            doc.setdefault("keypoints21_m", None)
        return doc

    def _line(self, doc: dict[str, Any]) -> None:
        self._fh.write(json.dumps(doc, allow_nan=False) + "\n")
        self._fh.flush()

    def write(self, record: PoseRecord) -> None:
        """Append one frame; frames must come in order without gaps."""
        if record.frame != self.next_frame:
            raise ResultFileError(
                f"frame {record.frame} written out of order; expected frame {self.next_frame}"
            )
        self._line(self._doc(record))
        self.next_frame += 1

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> PosesWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_poses(path: str | Path) -> tuple[dict[str, Any], list[PoseRecord]]:
    """Read ``poses.jsonl``: (header, records). A torn last line is dropped with a warning."""
    path = Path(path)
    if not path.is_file():
        raise ResultFileError(f"{str(path)!r} does not exist")
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines:
        raise ResultFileError(f"{str(path)!r} is empty")
    try:
        header = json.loads(lines[0])
    except json.JSONDecodeError as exc:
        raise ResultFileError(f"{str(path)!r}: the header line is not JSON") from exc
    if header.get("format") != POSES_FORMAT or header.get("version") != POSES_VERSION:
        raise ResultFileError(
            f"{str(path)!r} is not a {POSES_FORMAT} file of version {POSES_VERSION}"
        )
    records = []
    for k, line in enumerate(lines[1:], start=2):
        try:
            records.append(PoseRecord.from_json(json.loads(line)))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            if k == len(lines):
                log.warning("%s: ignoring a torn last line (%s)", path, exc)
                break
            raise ResultFileError(f"{str(path)!r}: line {k} is malformed: {exc}") from exc
    for a, b in itertools.pairwise(records):
        if b.frame != a.frame + 1:
            raise ResultFileError(f"{str(path)!r}: frame {b.frame} follows frame {a.frame}")
    return header, records


def poses_arrays(records: Sequence[PoseRecord], nq: int) -> dict[str, np.ndarray]:
    """Stack records: ``q`` (F, nq) with NaN where there is no pose, ``status`` (F,)."""
    q = np.full((len(records), nq), np.nan)
    for i, rec in enumerate(records):
        if rec.q is not None:
            q[i] = rec.q
    return {
        "frame": np.array([r.frame for r in records], dtype=np.int64),
        "time_s": np.array([r.time_s for r in records]),
        "status": np.array([r.status for r in records]),
        "q": q,
        "rms_mm": np.array([np.nan if r.rms_mm is None else r.rms_mm for r in records]),
    }


def labelled_dot_tracks(records: Sequence[PoseRecord], ids: np.ndarray) -> np.ndarray:
    """(F, M, 3) positions [m] of each glove dot per frame, NaN where not labelled."""
    index = {int(i): k for k, i in enumerate(ids)}
    out = np.full((len(records), len(ids), 3), np.nan)
    for f, rec in enumerate(records):
        for d in rec.dots:
            k = index.get(int(d[0]))
            if k is not None:
                out[f, k] = d[1:]
    return out


def export_npz(
    path: str | Path, header: dict[str, Any], records: Sequence[PoseRecord], ids: np.ndarray
) -> Path:
    """Arrays of a tracked take: q, status, time, RMS, labelled dots (F, M, 3), and the
    21 keypoints ``keypoints21_m`` (F, 21, 3) [m] (NaN without a pose) when tracked so."""
    nq = 7 + len(header["joint_names"])
    arrays = poses_arrays(records, nq)
    if header.get("keypoints21"):
        kp = np.full((len(records), 21, 3), np.nan)
        for i, rec in enumerate(records):
            if rec.keypoints21_m is not None:
                kp[i] = rec.keypoints21_m
        arrays["keypoints21_m"] = kp
    np.savez_compressed(
        path,
        joint_names=np.array(header["joint_names"]),
        dot_ids=np.asarray(ids),
        dots_xyz_cam_m=labelled_dot_tracks(records, ids),
        **arrays,
    )
    return Path(path)


def export_c3d(
    path: str | Path, records: Sequence[PoseRecord], ids: np.ndarray, fps: float
) -> Path:
    """Labelled dots as C3D markers (``D0000`` … by glove id, mm, NaN when unseen)."""
    import ezc3d

    tracks = labelled_dot_tracks(records, ids) * 1000.0
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(fps)]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(f"D{int(i):04d}" for i in ids)
    pts = np.ones((4, len(ids), len(records)))
    pts[:3] = np.transpose(tracks, (2, 1, 0))
    pts[:, np.isnan(pts[:3]).any(axis=0)] = np.nan
    c3d["data"]["points"] = pts
    c3d.write(str(path))
    return Path(path)


# -- BVH ---------------------------------------------------------------------------------
_EULER = "ZXY"  # BVH channel order Zrotation Xrotation Yrotation (intrinsic)


def export_bvh(path: str | Path, hand: HandModel, q: np.ndarray, fps: float) -> Path:
    """The skeleton animation as BVH (mm, degrees, ZXY Euler channels).

    One BVH joint per Pinocchio joint, with the joint's fixed placement folded into its
    rotation channels; fingertips are End Sites. Frames without a pose (NaN rows) repeat
    the last pose (BVH has no gaps), or the rest pose before the first.
    """
    model = hand.model
    q = np.atleast_2d(np.asarray(q, dtype=float))
    children: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for j in range(2, model.njoints):
        children[model.parents[j]].append(j)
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
        for c in children[j]:
            emit(c, depth + 1)
        if j in tips:
            t = model.frames[hand.frame_id(tips[j])].placement.translation * 1000.0
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {t[0]:.6f} {t[1]:.6f} {t[2]:.6f}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(1, 0)
    lines += ["MOTION", f"Frames: {len(q)}", f"Frame Time: {1.0 / fps:.6f}"]
    data = model.createData()
    last = hand.rest_q()
    for row in q:
        if np.all(np.isfinite(row)):
            last = row
        pin.forwardKinematics(model, data, last)
        values: list[float] = []
        for j in _bvh_order(children):
            M = data.liMi[j]
            if j == 1:
                values += list(M.translation * 1000.0)
            with warnings.catch_warnings():
                # At ±90° the ZXY split is not unique; scipy's choice still reproduces R.
                warnings.filterwarnings("ignore", "Gimbal lock detected", UserWarning)
                euler = Rotation.from_matrix(M.rotation).as_euler(_EULER, degrees=True)
            values += list(euler)
        lines.append(" ".join(f"{v:.6f}" for v in values))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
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


def angle_between_quats_deg(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle [deg] between unit quaternions (x, y, z, w), rowwise."""
    d = np.abs(np.sum(np.asarray(qa) * np.asarray(qb), axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(d, 0.0, 1.0)))


__all__ = [
    "POSES_FORMAT",
    "POSES_VERSION",
    "Bvh",
    "PoseRecord",
    "PosesWriter",
    "ResultFileError",
    "angle_between_quats_deg",
    "export_bvh",
    "export_c3d",
    "export_npz",
    "labelled_dot_tracks",
    "poses_arrays",
    "read_bvh",
    "read_poses",
]
