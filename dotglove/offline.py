"""Offline tracking of a take: every frame through the pipeline, results on disk as they come.

``track_take`` holds the output folder's lock (:class:`dotglove.outputs.OutputLock`: one
writer at a time), writes ``poses.jsonl`` one flushed line per input frame (an unreadable
frame gets its own line with status ``unreadable``), stops cleanly on SIGINT/SIGTERM after
the frame in hand, can resume an interrupted run of the same take, options, glove, hand
and software (the run fingerprint in the header), smooths the track (:mod:`dotglove.smoothing`:
the causal file is kept as ``poses_causal.jsonl``) and at the end streams the exports (NPZ,
C3D, BVH, glTF, OpenSim TRC and MOT) from the finished file, each whole or not at all.
``evaluate_result`` scores a result against a take's truth.

Why one file: tracking a take, its run fingerprint, its exports and its scores share the
``poses.jsonl`` header and records; split, one run's bookkeeping would be read across
modules.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import signal
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import dotglove
from capture import Take, TakeError, Truth
from dotglove.evaluate import (
    count_detected,
    digit_scores,
    frame_truth,
    identification_scores,
    pose_errors,
)
from dotglove.exports import BvhStream, C3dStream, NpzStream, has_tips, pose_exports
from dotglove.formats import PoseRecord, PosesWriter, ResultFileError, iter_poses, poses_arrays
from dotglove.keypoints import keypoints21_header, with_keypoints21
from dotglove.outputs import OutputLock, atomic_path, digest
from dotglove.pipeline import STAGES, Pipeline, PipelineOptions
from dotglove.smoothing import open_filter_log, prepare_resume, smooth_poses
from dotglove.stages import Prefetch
from fitting.smooth import SmoothOptions
from handmodel import Glove, HandModel, Subject, load_glove, load_hand
from handmodel.glove import hand_document

log = logging.getLogger(__name__)


@dataclass
class TrackSummary:
    """What a tracking run did, for a person and as JSON."""

    frames: int = 0
    processed: int = 0
    statuses: dict[str, int] = field(default_factory=dict)
    pipeline_s: float = 0.0
    ms_per_stage: dict[str, float] = field(default_factory=dict)
    interrupted: bool = False
    resumed_from: int = 0
    outputs: dict[str, str] = field(default_factory=dict)
    scores: dict[str, Any] = field(default_factory=dict)
    smoothing: dict[str, Any] | None = None

    @property
    def fps(self) -> float:
        """Frames per second of the pipeline alone (reading, rendering and disk excluded)."""
        return self.processed / self.pipeline_s if self.pipeline_s > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "processed": self.processed,
            "statuses": self.statuses,
            "fps": round(self.fps, 2),
            "ms_per_stage": self.ms_per_stage,
            "interrupted": self.interrupted,
            "resumed_from": self.resumed_from,
            "outputs": self.outputs,
            **({"smoothing": self.smoothing} if self.smoothing is not None else {}),
            **self.scores,
        }


@contextmanager
def stop_on_signals() -> Iterator[dict[str, bool]]:
    """A flag set by SIGINT/SIGTERM, so the loop stops after the frame in hand."""
    flag = {"stop": False}

    def handler(signum: int, _frame: object) -> None:
        log.warning("received signal %d: stopping after this frame", signum)
        flag["stop"] = True

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class _Median:
    """Median of a stream of positive numbers in flat memory (log bins of 0.5 %)."""

    _STEP = math.log(1.005)

    def __init__(self) -> None:
        self.bins: dict[int, int] = {}
        self.n = 0

    def add(self, x: float) -> None:
        k = round(math.log(max(x, 1e-6)) / self._STEP)
        self.bins[k] = self.bins.get(k, 0) + 1
        self.n += 1

    def value(self) -> float:
        seen = 0
        for k in sorted(self.bins):
            seen += self.bins[k]
            if 2 * seen >= self.n:
                return math.exp(k * self._STEP)
        return math.nan


def take_identity(take: Take) -> str:
    """Digest of what makes a take this take: rig, metadata, length, rate, first frame."""
    rig = take.rig
    parts: list[Any] = [
        take.n_frames,
        take.fps,
        {k: v for k, v in take.meta.items() if k != "source_path"},
    ]
    for a in (rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, rig.R, rig.T):
        parts.append(np.asarray(a, dtype=np.float64).tobytes())
    try:
        left, right = take.frame(0)
        parts += [left.tobytes(), right.tobytes()]
    except TakeError:
        parts.append("frame 0 unreadable")
    return digest(*parts)


def run_fingerprint(
    take: Take,
    options: PipelineOptions,
    hand: HandModel,
    glove: Glove,
    subject: Subject | None = None,
) -> dict[str, str]:
    """What ``--resume`` must find unchanged: take, options, glove, hand, software (and
    the subject, when tracked with one)."""
    g = glove
    fp = {
        "take": take_identity(take),
        "options": digest(dataclasses.asdict(options)),
        "glove": digest(
            *(a.tobytes() for a in (g.ids, g.hue_index, g.link, g.side, g.p_link_m, g.n_link)),
            g.weights.tobytes(),
        ),
        "hand": digest(
            hand.dims.length_m, hand.dims.breadth_m, list(hand.joint_names), hand.lower.tobytes()
        ),
        "software": f"dotglove {dotglove.__version__}",
    }
    fp["hand"] = digest(fp["hand"], hand.side) if hand.side == "left" else fp["hand"]
    # Only beside the default hand's fields, so that runs without a subject keep theirs.
    if not hand.dims.shape.is_default:
        fp["shape"] = digest(hand.dims.shape.segment_scale, hand.dims.shape.base_offset_m)
    if subject is not None:
        fp["subject"] = subject.digest
    return fp


def poses_header(
    hand: HandModel,
    glove: Glove,
    *,
    fps: float,
    n_frames: int,
    source: str,
    run: dict[str, str] | None = None,
    keypoints21: bool = False,
    subject: Subject | None = None,
    subject_path: str | Path | None = None,
) -> dict[str, Any]:
    """The ``poses.jsonl`` header of a recording (``run``: :func:`run_fingerprint`;
    ``keypoints21``: frames carry the 21 keypoints; ``subject``: the subject tracked with,
    recorded with its file ``subject_path``)."""
    doc: dict[str, Any] = {
        "joint_names": list(hand.joint_names),
        "fps": fps,
        "n_frames": n_frames,
        "take": source,
        "hand": {**hand_document(hand.dims), **({"side": "left"} if hand.side == "left" else {})},
        "segment_lengths_m": {k: round(v, 9) for k, v in hand.segment_lengths().items()},
        "glove_dots": len(glove),
        "subject": None if subject is None else subject.header(subject_path),
    }
    if run is not None:
        doc["run"] = run
    if keypoints21:
        doc["keypoints21"] = keypoints21_header()
    return doc


def track_take(
    take: Take,
    out_dir: str | Path,
    *,
    options: PipelineOptions | None = None,
    hand: HandModel | None = None,
    glove: Glove | None = None,
    resume: bool = False,
    overwrite: bool = True,
    progress: bool = True,
    exports: bool = True,
    on_frame: Any = None,
    lock: bool = True,
    up: str = "camera",
    keypoints21: bool = False,
    subject: Subject | None = None,
    subject_path: str | Path | None = None,
    two_stage: bool = True,
    smooth: bool = True,
    smooth_options: SmoothOptions | None = None,
) -> TrackSummary:
    """Track every frame of ``take`` into ``out_dir``.

    Parameters
    ----------
    take : Take
    out_dir : path
        Created if needed; gets ``poses.jsonl`` and, unless interrupted, ``poses.npz``,
        ``dots.c3d``, ``hand.bvh``, ``hand.glb``, ``hand.trc`` and ``hand.mot`` (and
        ``poses_causal.jsonl`` when smoothing).
    options : PipelineOptions, optional
    hand, glove : optional
        Default: the committed ones.
    subject : Subject, optional
        Track with a wearer's calibrated hand and glove instead (``subject_path``, its
        file, is recorded in the header).
    resume : bool
        Continue an interrupted ``poses.jsonl`` of the same run (take, options, glove,
        hand and software: else :class:`ResultFileError`) instead of starting over; the
        track is re-initialised at the first new frame. Finished lines are never
        rewritten: resuming a complete file leaves its bytes as they are.
    overwrite : bool
        Without ``resume``, replace an existing ``poses.jsonl``; False refuses instead.
    progress : bool
        Show a tqdm progress bar on stderr.
    exports : bool
        Write the exports at the end.
    on_frame : callable, optional
        Called with ``(FrameResult, left_bgr, right_bgr)`` after each processed frame (for
        overlays or a live viewer); ``left_bgr`` is None for an unreadable frame.
    lock : bool
        Hold the output folder's lock (False when the caller already holds it).
    up : {"camera", "y"}
        World frame of the C3D, BVH, TRC and MOT exports
        (:data:`dotglove.exports.UP_FRAMES`; glTF is y up by definition).
    keypoints21 : bool
        Also write each pose as MediaPipe's / OpenPose's 21 hand keypoints
        (``keypoints21_m`` in ``poses.jsonl`` and ``poses.npz``; :mod:`dotglove.keypoints`).
    two_stage : bool
        Read and extract frame n+1 in a second thread while frame n is identified and
        fitted (:mod:`dotglove.stages`); False runs everything in this thread.
    smooth, smooth_options : bool, SmoothOptions (optional)
        Smooth the finished track (:mod:`dotglove.smoothing`); the exports and scores are
        then the smoothed result's.
    """
    if subject is not None:
        if hand is not None or glove is not None:
            raise ResultFileError("track with a subject or with a hand and a glove, not both")
        hand, glove = subject.hand(), subject.glove
    glove = glove or load_glove(side=hand.side if hand is not None else None)
    options = options or PipelineOptions()
    hand = hand or load_hand(dims=glove.dims, side=glove.hand_side)
    out = Path(out_dir)
    with ExitStack() as stack:
        if lock:
            stack.enter_context(OutputLock(out))
        else:
            try:
                out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ResultFileError(
                    f"cannot create output folder {str(out)!r}: {exc.strerror}"
                ) from exc
        summary = _track_locked(
            take,
            out,
            options,
            hand,
            glove,
            resume,
            overwrite,
            progress,
            exports,
            on_frame,
            up,
            keypoints21,
            subject,
            subject_path,
            two_stage,
            (smooth_options or SmoothOptions()) if smooth else None,
        )
    return summary


def _track_locked(
    take: Take,
    out: Path,
    options: PipelineOptions,
    hand: HandModel,
    glove: Glove,
    resume: bool,
    overwrite: bool,
    progress: bool,
    exports: bool,
    on_frame: Any,
    up: str,
    keypoints21: bool,
    subject: Subject | None,
    subject_path: str | Path | None,
    two_stage: bool,
    smoothing: SmoothOptions | None,
) -> TrackSummary:
    poses_path = out / "poses.jsonl"
    if poses_path.exists() and not resume and not overwrite:
        raise ResultFileError(
            f"{str(out)!r} already holds a poses.jsonl; pass --resume to continue that run "
            "or --overwrite to start over"
        )
    pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options, fps=take.fps)
    summary = TrackSummary(frames=take.n_frames)
    times = {s: _Median() for s in STAGES}
    header = poses_header(
        hand,
        glove,
        fps=take.fps,
        n_frames=take.n_frames,
        source=take.source,
        run=run_fingerprint(take, options, hand, glove, subject),
        keypoints21=keypoints21,
        subject=subject,
        subject_path=subject_path,
    )
    smooth = smoothing is not None and not (resume and prepare_resume(out, header))
    flog = open_filter_log(out, take.n_frames, resume) if smooth else None
    with PosesWriter(poses_path, header, resume=resume) as writer:
        start = writer.next_frame
        summary.resumed_from = start
        bar = tqdm(
            total=take.n_frames, initial=start, desc="track", unit="frame", disable=not progress
        )
        frames = Prefetch(pipeline, take.frame, take.fps, take.n_frames, two_stage)
        with stop_on_signals() as flag, frames:
            for i in range(start, take.n_frames):
                t_s = i / take.fps
                t0 = time.perf_counter()  # with the wait for stage 1 (two_stage)
                try:
                    left, right, extracted = frames.get(i)
                except TakeError as exc:
                    result = pipeline.skip(
                        frame=i, time_s=t_s, status="unreadable", message=str(exc)
                    )
                    left = right = None
                else:
                    result = pipeline.process_extracted(extracted, frame=i, time_s=t_s)
                    summary.pipeline_s += time.perf_counter() - t0
                    summary.processed += 1
                    for s in STAGES:
                        if s in result.ms:
                            times[s].add(result.ms[s])
                record = result.record()
                if flog is not None:
                    # Before the poses line: a frame on disk always has its filter state.
                    flog.write(i, t_s, result.filter)
                writer.write(with_keypoints21(record, hand) if keypoints21 else record)
                if on_frame is not None:
                    on_frame(result, left, right)
                bar.update(1)
                if flag["stop"]:
                    # Even after the last frame: the user asked to stop, so the smoothing
                    # and exports are left to --resume rather than run unasked.
                    summary.interrupted = True
                    break
        bar.close()
    summary.ms_per_stage = {s: round(m.value(), 3) for s, m in times.items() if m.n}
    summary.outputs["poses"] = str(poses_path)
    if flog is not None:
        flog.close()
    if summary.interrupted:
        counts = finish_exports(out, hand, glove, take.fps, poses_path, take.n_frames, False)
        summary.statuses = counts[1]
        return summary
    if smooth:
        done = smooth_poses(out, hand, glove, options, smoothing)
        summary.smoothing = done.to_json()
        summary.outputs["poses_causal"] = str(out / "poses_causal.jsonl")
    # The finished file is the record of the run (a resumed run's earlier frames
    # included): the exports and the scores stream from it.
    outputs, summary.statuses = finish_exports(
        out, hand, glove, take.fps, poses_path, take.n_frames, exports, up
    )
    summary.outputs.update(outputs)
    if take.has_truth:
        try:
            truth = take.truth
        except TakeError as exc:
            log.warning("not scoring: %s", exc)
        else:
            if truth is not None:
                _, records = iter_poses(poses_path)
                summary.scores = evaluate_records(list(records), truth, hand, glove)
    return summary


def finish_exports(
    out: Path,
    hand: HandModel,
    glove: Glove,
    fps: float,
    poses_path: Path,
    n_frames: int,
    exports: bool = True,
    up: str = "camera",
    side: str | None = None,
) -> tuple[dict[str, str], dict[str, int]]:
    """NPZ, C3D, BVH, glTF, TRC and MOT of a finished ``poses.jsonl``, streamed in one pass.

    Each is written under a temporary name and renamed when complete. Returns the written
    paths and the status counts of the whole file. ``side``: the hand of a two-hand file.
    """
    counts: dict[str, int] = {}
    header, records = iter_poses(poses_path, side)
    if not exports:
        for rec in records:
            counts[rec.status] = counts.get(rec.status, 0) + 1
        return {}, counts
    n = int(n_frames)
    paths = {"npz": out / "poses.npz", "c3d": out / "dots.c3d", "bvh": out / "hand.bvh"}
    with ExitStack() as stack:
        tmp = {k: stack.enter_context(atomic_path(p)) for k, p in paths.items()}
        npz_fh = stack.enter_context(open(tmp["npz"], "wb"))
        c3d_fh = stack.enter_context(open(tmp["c3d"], "wb"))
        bvh_fh = stack.enter_context(open(tmp["bvh"], "w", encoding="utf-8"))
        npz = stack.enter_context(NpzStream(npz_fh, header, glove.ids, n))
        c3d = C3dStream(c3d_fh, glove.ids, fps, n, up, tips=has_tips(header))
        bvh = BvhStream(bvh_fh, hand, fps, n, up)
        q = np.full((n, hand.nq), np.nan)  # for glTF, TRC and MOT: 27 numbers a frame
        statuses = []
        for k, rec in enumerate(records):
            counts[rec.status] = counts.get(rec.status, 0) + 1
            npz.add(rec)
            c3d.add(rec)
            bvh.add(rec.q)
            if rec.q is not None and k < n:
                q[k] = rec.q
            statuses.append(rec.status)
        npz.close()
        c3d.close()
        bvh.close()
    paths.update(pose_exports(out, hand, q[: len(statuses)], fps, statuses, up))
    return {k: str(p) for k, p in paths.items()}, counts


def detected_per_frame(take: Take) -> list[int]:
    """Per frame, the dots both cameras see that the paper's extraction (§2, default
    parameters) detects in both images: the funnel's ``detected`` stage."""
    from identify import extract_dots

    truth = take.truth
    if truth is None:
        raise TakeError("counting detected dots needs the take's truth.npz")
    out = []
    for f in range(take.n_frames):
        left, right = take.frame(f)
        out.append(
            count_detected(
                extract_dots(left).uv_px,
                extract_dots(right).uv_px,
                truth.uv_left_px[f],
                truth.uv_right_px[f],
                truth.visible_left[f] & truth.visible_right[f],
            )
        )
    return out


def evaluate_records(
    records: list[PoseRecord],
    truth: Truth,
    hand: HandModel,
    glove: Glove,
    detected: list[int] | None = None,
) -> dict[str, Any]:
    """Identification scores (both recalls, the funnel), pose errors and the per-digit
    flags of records against truth; ``detected`` from :func:`detected_per_frame`."""
    if len(records) != truth.n_frames:
        raise ResultFileError(
            f"the result has {len(records)} frames but the truth has {truth.n_frames}"
        )
    truths = [frame_truth(truth, f) for f in range(truth.n_frames)]
    q = poses_arrays(records, hand.nq)["q"]
    out: dict[str, Any] = {
        "pose": pose_errors(hand, q, truth.q),
        "digits": digit_scores(records, hand, truth.q),
    }
    # Labels can be scored only when the result's glove is the one the truth was made with
    # (an enrolled glove has ids of its own).
    if glove.seed >= 0 and np.array_equal(glove.ids, truth.dot_ids):
        tips = glove.fingertip_ids()
        out["identification"] = identification_scores(records, truths, tips, detected)
    return out


def evaluate_result(
    result: str | Path,
    truth: Truth,
    hand: HandModel | None = None,
    glove: Glove | None = None,
    take: Take | None = None,
    side: str | None = None,
) -> dict[str, Any]:
    """Scores of a ``poses.jsonl`` (or a folder holding one) against a take's truth; with
    the ``take``'s images, the funnel's detection stage too. ``side``: the hand of a
    two-hand result."""
    path = Path(result)
    if path.is_dir():
        path = path / "poses.jsonl"
    header, stream = iter_poses(path, side)
    records, detected = list(stream), detected_per_frame(take) if take is not None else None
    side = dotglove.formats.poses_side(header)  # the hand the result was tracked with
    hand, glove = hand or load_hand(side=side), glove or load_glove(side=side)
    return evaluate_records(records, truth, hand, glove, detected)


def format_summary(summary: dict[str, Any]) -> str:
    """A short table for a person."""
    lines = []
    if "frames" in summary:
        st = ", ".join(f"{k} {v}" for k, v in sorted(summary.get("statuses", {}).items()))
        lines.append(f"frames      {summary['frames']} ({st})")
    if summary.get("fps"):
        lines.append(f"speed       {summary['fps']:.1f} fps (pipeline only)")
    ident = summary.get("identification")
    if ident and ident.get("precision") is not None and ident.get("recall_visible") is not None:
        lines.append(
            f"labels      precision {ident['precision']:.1%}, recall "
            f"{ident['recall_visible']:.1%} of {ident['visible']} dots both cameras saw "
            f"({ident['recall_triangulated']:.1%} of {ident['matched']} triangulated)"
        )
        fn = ident.get("funnel")
        if fn:
            stages = ("visible", "detected", "matched", "labelled", "correct")
            lines.append(
                "funnel      "
                + " → ".join(f"{k} {fn[k]:g}" for k in stages if fn.get(k) is not None)
                + " (per frame)"
            )
        tips = ident.get("fingertips") or {}
        if tips.get("precision") is not None:
            lines.append(
                f"fingertips  precision {tips['precision']:.1%} (labels naming a fingertip "
                f"dot), recall {tips['recall_visible']:.1%} of those both cameras saw"
            )
    pose = summary.get("pose")
    if pose and pose["joint_deg"]["median"] is not None:
        lines.append(
            f"joints      median {pose['joint_deg']['median']:.2f}°, p95 "
            f"{pose['joint_deg']['p95']:.2f}°"
        )
        lines.append(
            f"fingertips  median {pose['fingertip_mm']['median']:.2f} mm, p95 "
            f"{pose['fingertip_mm']['p95']:.2f} mm"
        )
        lines.append(
            f"wrist       median {pose['wrist_mm']['median']:.2f} mm, "
            f"{pose['wrist_deg']['median']:.2f}°"
        )
    dg = summary.get("digits")
    if dg and dg.get("flagged") is not None and dg.get("tip_mm_p95_tracked") is not None:
        rec = "–" if dg["flag_recall"] is None else f"{dg['flag_recall']:.0%}"
        prec = "–" if dg["flag_precision"] is None else f"{dg['flag_precision']:.0%}"
        lines.append(
            f"digits      {dg['positives']} wrong by > 10 mm, {dg['flagged']} flagged "
            f"(recall {rec}, precision {prec}); p95 of tracked digits "
            f"{dg['tip_mm_p95_tracked']:.1f} mm"
        )
    for name, p in summary.get("outputs", {}).items():
        lines.append(f"{name:<11} {p}")
    return "\n".join(lines)


__all__ = [
    "TrackSummary",
    "evaluate_result",
    "finish_exports",
    "format_summary",
    "poses_header",
    "run_fingerprint",
    "track_take",
]
