"""The result file ``poses.jsonl``: written as it goes, read back as a stream.

``poses.jsonl``
    Line 1 is a header object (``"format": "dotglove-poses"``, ``version``, ``joint_names``,
    ``q_layout``, ``fps``, ...). Every further line is one input frame, in order, none
    skipped::

        {"frame": 12, "time_s": 0.4, "status": "ok", "q": [27 numbers] | null,
         "wrist": {"p_m": [x, y, z], "quat_xyzw": [qx, qy, qz, qw]} | null,
         "tips_m": [[x, y, z] × 5] | null,
         "dots": [[model_id, x, y, z], ...], "outliers": [model_id, ...],
         "rms_mm": 1.3, "message": ""}

    Positions are metres in the left-camera frame; ``tips_m`` are the five fingertips
    (thumb to little) of the fitted hand, so a consumer needs no hand model; the header's
    ``segment_lengths_m`` and ``subject`` (null, or the subject file's name, digest and
    hand) say which hand they come from. ``model_id`` is the glove dot id or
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

    Tracked with ``--hands both`` (:mod:`dotglove.twohands`), the header has ``"hands":
    {"right": {...}, "left": {...}}`` (each hand's own header entries: ``hand``, glove,
    segment lengths) and every frame is ``{"frame": 12, "time_s": 0.4, "hands": {"right":
    {a one-hand frame}, "left": {a one-hand frame}}}``; each hand's frame lists the dots
    that hand labelled. Readers take one hand of such a file (``hand="left"``: its header
    entries over the shared ones, its frames), so every one-hand reader reads it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, TextIO

import numpy as np

from handmodel import DotGloveError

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
        digit's labelled dots the fit kept and rejected), ``rms_mm`` (the RMS distance
        of the kept ones [mm]), and the image evidence (:mod:`dotglove.evidence`):
        ``expected`` and ``missing`` (dots of its distal links the images should show
        at the pose, and of those the undetected), ``off_glove_px`` (the fingertip's
        distance from the glove silhouette [px], null when unknown), ``tip_expected``
        and ``tip_missing`` (the same counts for the fingertip's link alone). None in files
        written before per-digit confidence existed.
    keypoints21_m : (21, 3) float64 or None
        The pose as 21 keypoints [m] (:mod:`dotglove.keypoints`), when exported.
    tips_m : (5, 3) float64 or None
        Fingertips of the fitted hand, thumb to little [m] (None without a pose).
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
    tips_m: np.ndarray | None = None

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
            "tips_m": None if self.tips_m is None else _rows(self.tips_m),
            "dots": [[int(d[0]), *_r(d[1:])] for d in self.dots],
            "outliers": [int(i) for i in self.outliers],
            "rms_mm": None if self.rms_mm is None else round(float(self.rms_mm), 4),
            "digits": self.digits,
            "message": self.message,
            **({} if self.keypoints21_m is None else {"keypoints21_m": _rows(self.keypoints21_m)}),
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any], nq: int | None = None) -> PoseRecord:
        """A record from its JSON object; ``ValueError`` names what is wrong."""
        if not isinstance(doc, dict):
            raise ValueError(f"a frame is a JSON object, got {type(doc).__name__}")
        frame = doc["frame"]
        if not (isinstance(frame, int) and frame >= 0):
            raise ValueError(f"frame must be a non-negative integer, got {frame!r}")
        dots = np.asarray(doc.get("dots") or np.zeros((0, 4)), dtype=float).reshape(-1, 4)
        q = doc.get("q")
        if q is not None:
            q = np.asarray(q, dtype=float)
            if q.ndim != 1 or (nq is not None and q.size != nq) or not np.all(np.isfinite(q)):
                raise ValueError(f"q must be {nq or 'N'} finite numbers or null")
        rms = doc.get("rms_mm")
        kp = doc.get("keypoints21_m")
        tips = doc.get("tips_m")
        return cls(
            frame=frame,
            time_s=float(doc["time_s"]),
            status=str(doc["status"]),
            q=q,
            dots=dots,
            outliers=np.asarray(doc.get("outliers", []), dtype=np.int64).reshape(-1),
            rms_mm=None if rms is None else float(rms),
            message=str(doc.get("message", "")),
            digits=doc.get("digits"),
            keypoints21_m=None if kp is None else np.asarray(kp, dtype=float).reshape(21, 3),
            tips_m=None if tips is None else np.asarray(tips, dtype=float).reshape(5, 3),
        )


@dataclass(frozen=True)
class TwoHandRecord:
    """One frame of a two-hand ``poses.jsonl``: each hand's :class:`PoseRecord`."""

    frame: int
    time_s: float
    hands: dict[str, PoseRecord]

    def to_json(self) -> dict[str, Any]:
        return {
            "frame": int(self.frame),
            "time_s": round(float(self.time_s), 6),
            "hands": {side: rec.to_json() for side, rec in self.hands.items()},
        }


HAND_SIDES = ("right", "left")


def _r(a: Iterable[float], digits: int = 7) -> list[float]:
    return [round(float(x), digits) for x in a]


def _rows(a: np.ndarray) -> list[list[float]]:
    return [_r(row) for row in np.asarray(a, dtype=float)]


class PosesWriter:
    """Append frames to ``poses.jsonl``, one flushed line each.

    Use as a context manager. With ``resume=True`` an existing file is continued: its
    header must describe the same run (``header["run"]``, the run fingerprint: take,
    options, glove, hand, software), it may not hold more frames than the take, and a torn
    last line is cut off; the finished lines are never rewritten. :attr:`next_frame` says
    where to continue.
    """

    def __init__(self, path: str | Path, header: dict[str, Any], resume: bool = False) -> None:
        self.path = Path(path)
        self.next_frame = 0
        self._keypoints21 = bool(header.get("keypoints21"))
        if self.path.is_dir():
            raise ResultFileError(f"{str(self.path)!r} is a folder, not a poses file")
        if resume and self.path.is_file():
            scan = self._scan_same_run(header)
            if scan.header.get("keypoints21") != header.get("keypoints21"):
                raise ResultFileError(
                    f"cannot resume {self.path}: it was written "
                    f"{'with' if scan.header.get('keypoints21') else 'without'} keypoints21"
                )
            n_take = header.get("n_frames")
            if isinstance(n_take, int) and n_take >= 0 and scan.n_frames > n_take:
                raise ResultFileError(
                    f"cannot resume {str(self.path)!r}: it holds {scan.n_frames} frames but "
                    f"the take has {n_take}"
                )
            self.next_frame = scan.n_frames
            if scan.torn_bytes:
                log.warning(
                    "%s: cutting off a torn last line (%d bytes) before resuming",
                    self.path,
                    scan.torn_bytes,
                )
                try:
                    os.truncate(self.path, scan.end_offset)
                except OSError as exc:
                    raise ResultFileError(
                        f"cannot resume {str(self.path)!r}: {exc.strerror}"
                    ) from exc
            self._fh: TextIO = self._open("a")
            if scan.missing_newline:
                self._fh.write("\n")
        else:
            self._fh = self._open("w")
            self._line(
                {"format": POSES_FORMAT, "version": POSES_VERSION, "q_layout": Q_LAYOUT, **header}
            )

    def _scan_same_run(self, header: dict[str, Any]) -> PosesScan:
        """The file to resume, checked to be this run's (a two-hand file: each hand's)."""
        hands = header.get("hands")
        if not isinstance(hands, dict):
            scan = scan_poses(self.path)
            _check_same_run(self.path, scan.header, header)
            return scan
        if poses_hands(self.path) != HAND_SIDES:
            raise ResultFileError(f"cannot resume {str(self.path)!r}: it holds one hand, not two")
        shared = {k: v for k, v in header.items() if k != "hands"}
        for side in HAND_SIDES:
            scan = scan_poses(self.path, side)
            _check_same_run(self.path, scan.header, {**shared, **hands[side]})
        return scan

    def _open(self, mode: str) -> TextIO:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            return open(self.path, mode, encoding="utf-8")  # closed in close()
        except OSError as exc:
            raise ResultFileError(f"cannot write {str(self.path)!r}: {exc.strerror}") from exc

    def _line(self, doc: dict[str, Any]) -> None:
        try:
            self._fh.write(json.dumps(doc, allow_nan=False) + "\n")
            self._fh.flush()
        except OSError as exc:
            # The line may be half on disk (a torn last line, which readers drop); the
            # file is closed now: closing would only retry the failed write.
            with contextlib.suppress(OSError):
                self._fh.close()
            raise ResultFileError(f"cannot write {str(self.path)!r}: {exc.strerror}") from exc

    def write(self, record: PoseRecord | TwoHandRecord) -> None:
        """Append one frame; frames must come in order without gaps."""
        if record.frame != self.next_frame:
            raise ResultFileError(
                f"frame {record.frame} written out of order; expected frame {self.next_frame}"
            )
        self._line(self._doc(record))
        self.next_frame += 1

    def _doc(self, record: PoseRecord | TwoHandRecord) -> dict[str, Any]:
        doc = record.to_json()
        if self._keypoints21:  # every frame has the key, null without a pose
            for d in doc["hands"].values() if isinstance(record, TwoHandRecord) else (doc,):
                d.setdefault("keypoints21_m", None)
        return doc

    def close(self) -> None:
        if self._fh.closed:
            return
        try:
            self._fh.close()
        except OSError as exc:
            raise ResultFileError(f"cannot write {str(self.path)!r}: {exc.strerror}") from exc

    def __enter__(self) -> PosesWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_same_run(path: Path, old: dict[str, Any], new: dict[str, Any]) -> None:
    """Refuse to append to a file another run wrote (its run fingerprint differs)."""
    where = f"cannot resume {str(path)!r}"
    if old.get("joint_names") != new.get("joint_names"):
        raise ResultFileError(f"{where}: it was written for other joints")
    if "run" not in new:
        return
    if not isinstance(old.get("run"), dict):
        raise ResultFileError(
            f"{where}: it has no run fingerprint (an older dotglove wrote it), so it cannot "
            "be told apart from another run; track into another --out or pass --overwrite"
        )
    differ = sorted(k for k in new["run"] if old["run"].get(k) != new["run"][k])
    if differ:
        was, now = old["run"], new["run"]
        detail = "; ".join(f"{k}: {was.get(k)!r} then, {now[k]!r} now" for k in differ)
        raise ResultFileError(
            f"{where}: it was tracked with another {', '.join(differ)} ({detail}); track "
            "into another --out or pass --overwrite to start over"
        )


@dataclass(frozen=True)
class PosesScan:
    """What :func:`scan_poses` found: the header, the frame count and where they end.

    Attributes
    ----------
    header : dict
    n_frames : int
        Finished frames (complete, valid lines).
    end_offset : int
        Byte offset just after the last finished line.
    torn_bytes : int
        Bytes after it (a torn last line), 0 when the file ends cleanly.
    missing_newline : bool
        The last finished line lacks its newline (the write was cut right before it).
    """

    header: dict[str, Any]
    n_frames: int
    end_offset: int
    torn_bytes: int
    missing_newline: bool = False


class _PosesReader:
    """Line-by-line reader of ``poses.jsonl``: validates as it streams, never holds it all."""

    def __init__(self, path: str | Path, hand: str | None = None, raw: bool = False) -> None:
        self.path = Path(path)
        self.name = repr(str(self.path))
        self.hand = hand
        if self.path.is_dir():
            raise ResultFileError(f"{self.name} is a folder, not a poses.jsonl file")
        if not self.path.is_file():
            raise ResultFileError(f"{self.name} does not exist")
        try:
            self._fh: BinaryIO = open(self.path, "rb")  # closed in close()
        except OSError as exc:
            raise ResultFileError(f"cannot read {self.name}: {exc.strerror}") from exc
        first = self._fh.readline()
        if not first.strip():
            self.close()
            raise ResultFileError(f"{self.name} is empty")
        try:
            header = json.loads(first.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            self.close()
            raise ResultFileError(
                f"{self.name} is not a {POSES_FORMAT} file: its first line is not JSON"
            ) from exc
        if (
            not isinstance(header, dict)
            or header.get("format") != POSES_FORMAT
            or header.get("version") != POSES_VERSION
        ):
            self.close()
            raise ResultFileError(
                f"{self.name} is not a {POSES_FORMAT} file of version {POSES_VERSION}"
            )
        names = header.get("joint_names")
        if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
            self.close()
            raise ResultFileError(f"{self.name}: the header's joint_names is not a list of names")
        self.header: dict[str, Any] = header if raw else self._hand_header(header, hand)
        self.nq = 7 + len(names)
        self.end_offset = len(first)
        self.torn_bytes = 0
        self.n_frames = 0
        self.missing_newline = not first.endswith(b"\n")

    def _hand_header(self, header: dict[str, Any], hand: str | None) -> dict[str, Any]:
        """The header of the hand read: a two-hand file's hand entries over the shared."""
        hands = header.get("hands")
        if hands is None:
            if hand is not None and hand != poses_side(header):
                self.close()
                raise ResultFileError(f"{self.name} holds the {poses_side(header)} hand only")
            self.hand = None
            return header
        if not (isinstance(hands, dict) and set(hands) == set(HAND_SIDES)):
            self.close()
            raise ResultFileError(f"{self.name}: the header's hands is not right and left")
        if hand not in HAND_SIDES:
            self.close()
            raise ResultFileError(
                f"{self.name} holds two hands: read one of them (--hand right or left)"
            )
        return {**{k: v for k, v in header.items() if k != "hands"}, **hands[hand]}

    def records(self, parse: bool = True) -> Iterator[PoseRecord | None]:
        """Each finished frame in order (None for each when ``parse`` is False)."""
        fh, lineno = self._fh, 1
        line = fh.readline()
        while line:
            lineno += 1
            nxt = fh.readline()
            try:
                doc = json.loads(line.decode("utf-8"))
                if self.hand is not None:
                    doc = doc["hands"][self.hand]
                rec = PoseRecord.from_json(doc, self.nq)
            except (
                UnicodeDecodeError,
                json.JSONDecodeError,
                KeyError,
                TypeError,
                ValueError,
            ) as exc:
                if not nxt:  # the last line: torn by a kill during the write
                    log.warning("%s: ignoring a torn last line (%s)", self.path, exc)
                    self.torn_bytes = len(line)
                    return
                raise ResultFileError(f"{self.name}: line {lineno} is malformed: {exc}") from exc
            if rec.frame != self.n_frames:
                what = "starts at" if self.n_frames == 0 else f"after frame {self.n_frames - 1} has"
                raise ResultFileError(
                    f"{self.name}: line {lineno} {what} frame {rec.frame}; frames must run "
                    "0, 1, 2, … without gaps"
                )
            self.n_frames += 1
            self.end_offset += len(line)
            # Only the newline lost (a kill right before it): the frame itself is whole.
            self.missing_newline = not line.endswith(b"\n")
            yield rec if parse else None
            line = nxt

    def close(self) -> None:
        self._fh.close()


def scan_poses(path: str | Path, hand: str | None = None) -> PosesScan:
    """Validate ``poses.jsonl`` line by line without keeping it: header, count, end
    (``hand``: one hand of a two-hand file, its header and frames)."""
    reader = _PosesReader(path, hand)
    try:
        for _ in reader.records(parse=True):
            pass
    finally:
        reader.close()
    return PosesScan(
        reader.header,
        reader.n_frames,
        reader.end_offset,
        reader.torn_bytes,
        reader.missing_newline,
    )


def iter_poses(
    path: str | Path, hand: str | None = None
) -> tuple[dict[str, Any], Iterator[PoseRecord]]:
    """``(header, records)`` with the records read lazily, one line at a time.

    Memory stays flat for any length. Raises :class:`ResultFileError` for a file that is
    not a poses file, a malformed line (the line is named) or frames out of order; a torn
    last line is dropped with a warning. ``hand`` (``"right"``, ``"left"``): the hand
    to read of a two-hand file (required there; a one-hand file must be that hand).
    """
    reader = _PosesReader(path, hand)

    def gen() -> Iterator[PoseRecord]:
        try:
            for rec in reader.records():
                if rec is not None:
                    yield rec
        finally:
            reader.close()

    return reader.header, gen()


def read_poses(
    path: str | Path, hand: str | None = None
) -> tuple[dict[str, Any], list[PoseRecord]]:
    """Read ``poses.jsonl``: (header, records). A torn last line is dropped with a warning.
    ``hand``: as for :func:`iter_poses`."""
    header, records = iter_poses(path, hand)
    return header, list(records)


def poses_file_header(path: str | Path) -> dict[str, Any]:
    """The header line of ``poses.jsonl`` as written (a two-hand file's with its
    ``hands`` entries; :func:`iter_poses` gives one hand's view instead)."""
    reader = _PosesReader(path, raw=True)
    reader.close()
    return reader.header


def poses_hands(path: str | Path) -> tuple[str, ...]:
    """The hands a ``poses.jsonl`` holds: ``("right", "left")`` for a two-hand file, else
    the one it was tracked with."""
    header = poses_file_header(path)
    return HAND_SIDES if "hands" in header else (poses_side(header),)


def poses_side(header: dict[str, Any]) -> str:
    """The hand a ``poses.jsonl`` was tracked with: its header's ``hand.side`` (absent:
    right, as every file written before the left hand existed)."""
    hand = header.get("hand")
    side = hand.get("side", "right") if isinstance(hand, dict) else "right"
    if side not in ("right", "left"):
        raise ResultFileError(f"the poses header names hand side {side!r}: right or left")
    return str(side)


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


def dot_index(ids: np.ndarray) -> dict[int, int]:
    return {int(i): k for k, i in enumerate(np.asarray(ids))}


def labelled_dots(rec: PoseRecord, index: dict[int, int], m: int) -> np.ndarray:
    """(M, 3) position [m] of each glove dot in one frame, NaN where not labelled."""
    out = np.full((m, 3), np.nan)
    for d in rec.dots:
        k = index.get(int(d[0]))
        if k is not None:
            out[k] = d[1:]
    return out


def labelled_dot_tracks(records: Sequence[PoseRecord], ids: np.ndarray) -> np.ndarray:
    """(F, M, 3) positions [m] of each glove dot per frame, NaN where not labelled."""
    index = dot_index(ids)
    return np.stack([labelled_dots(r, index, len(ids)) for r in records]).reshape(
        len(records), len(ids), 3
    )


def angle_between_quats_deg(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle [deg] between unit quaternions (x, y, z, w), rowwise."""
    d = np.abs(np.sum(np.asarray(qa) * np.asarray(qb), axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(d, 0.0, 1.0)))


__all__ = [
    "POSES_FORMAT",
    "POSES_VERSION",
    "PoseRecord",
    "PosesScan",
    "PosesWriter",
    "ResultFileError",
    "angle_between_quats_deg",
    "dot_index",
    "iter_poses",
    "labelled_dot_tracks",
    "labelled_dots",
    "poses_arrays",
    "poses_file_header",
    "read_poses",
    "scan_poses",
]
