"""``dotglove track --hands both``: a recorded take of both hands, tracked into one
``poses.jsonl`` with a ``hands`` entry per frame, each hand's exports and scores.

The result folder::

    out/
      poses.jsonl      header with "hands": {"right": {...}, "left": {...}}; every frame
                       {"frame", "time_s", "hands": {"right": {…}, "left": {…}}}, each hand
                       as a one-hand frame (dotglove.formats)
      right/, left/    that hand's exports (poses.npz, dots.c3d, hand.bvh, hand.glb,
                       hand.trc, hand.mot), as a one-hand run writes them
      summary.json     per hand: statuses and (a take with truth) its scores

Each hand's truth: ``truth.npz`` the right's, ``truth_left.npz`` the left's
(:func:`synth.record_two_hands_to`). Not built for two hands (refused by the CLI):
``--resume``, ``--live``, ``--subject``, ``--keypoints21``, the delay
compensation; the offline smoothing is skipped.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from capture import Take, TakeError, load_truth
from capture.take import LEFT_TRUTH_FILE
from dotglove.formats import PosesWriter, ResultFileError, TwoHandRecord, iter_poses
from dotglove.offline import (
    evaluate_records,
    finish_exports,
    poses_header,
    run_fingerprint,
    stop_on_signals,
)
from dotglove.outputs import atomic_path
from dotglove.pipeline import PipelineOptions
from dotglove.stages import Prefetch
from dotglove.twohands import SIDES, TwoHandPipeline
from handmodel import DotGloveError

log = logging.getLogger(__name__)

# The header entries that belong to one hand (the rest is shared by both).
_HAND_KEYS = ("hand", "segment_lengths_m", "glove_dots", "subject", "run")


def two_hands_header(pipeline: TwoHandPipeline, take: Take, options: PipelineOptions) -> dict:
    """The ``poses.jsonl`` header of a two-hand run: shared entries, and per hand its own."""
    docs = {
        s: poses_header(
            p.hand,
            p.glove,
            fps=take.fps,
            n_frames=take.n_frames,
            source=take.source,
            run=run_fingerprint(take, options, p.hand, p.glove),
        )
        for s, p in pipeline.hands.items()
    }
    shared = {k: v for k, v in docs["right"].items() if k not in _HAND_KEYS}
    hands = {s: {k: d[k] for k in _HAND_KEYS if k in d} for s, d in docs.items()}
    for s in SIDES:
        hands[s]["hand"] = {**hands[s]["hand"], "side": s}
    return {**shared, "hands": hands}


def two_hand_truths(take: Take, folder: str | Path) -> dict[str, Any]:
    """Each hand's truth of a two-hand take read from ``folder`` (``truth.npz`` the
    right's, ``truth_left.npz`` the left's); the hands without one are left out."""
    out: dict[str, Any] = {}
    try:
        if take.has_truth:
            out["right"] = take.truth
        path = Path(folder) / LEFT_TRUTH_FILE
        if path.is_file():
            out["left"] = load_truth(path)
    except TakeError as exc:
        log.warning("not scoring: %s", exc)
        return {}
    return out


def track_two_hands(
    take: Take,
    out: str | Path,
    *,
    options: PipelineOptions | None = None,
    overwrite: bool = False,
    progress: bool = True,
    exports: bool = True,
    up: str = "camera",
    two_stage: bool = True,
    truths: dict[str, Any] | None = None,
    on_frame: Any = None,
) -> dict[str, Any]:
    """Track both hands through a take into ``out`` (see the module); the summary.
    ``truths``: ``{side: capture.Truth}`` to score each hand against
    (:func:`two_hand_truths`). ``on_frame``: called with ``(TwoHandResult, left_bgr,
    right_bgr)`` after each frame is written (the overlay); the images None when unreadable.

    Raises
    ------
    ResultFileError
        ``out`` holds a result already (without ``overwrite``), or cannot be written.
    """
    out = Path(out)
    poses_path = out / "poses.jsonl"
    if poses_path.exists() and not overwrite:
        raise ResultFileError(
            f"{str(out)!r} already holds a poses.jsonl; pass --overwrite to start over"
        )
    options = options or PipelineOptions()
    pipeline = TwoHandPipeline(take.rig, options=options, fps=take.fps)
    header = two_hands_header(pipeline, take, options)
    processed, pipeline_s, interrupted = 0, 0.0, False
    with PosesWriter(poses_path, header) as writer:
        bar = tqdm(total=take.n_frames, desc="track both", unit="frame", disable=not progress)
        frames = Prefetch(pipeline, take.frame, take.fps, take.n_frames, two_stage)
        with stop_on_signals() as flag, frames:
            for i in range(take.n_frames):
                t_s = i / take.fps
                t0 = time.perf_counter()
                try:
                    left, right, extracted = frames.get(i)
                except TakeError as exc:
                    result = pipeline.skip(frame=i, time_s=t_s, message=str(exc))
                    left = right = None
                else:
                    result = pipeline.process_extracted(extracted, frame=i, time_s=t_s)
                    pipeline_s += time.perf_counter() - t0
                    processed += 1
                hands = {s: result.hands[s].record() for s in SIDES}
                writer.write(TwoHandRecord(i, t_s, hands))
                if on_frame is not None:
                    on_frame(result, left, right)
                bar.update(1)
                if flag["stop"]:
                    interrupted = True  # even after the last frame: the user asked to stop
                    break
        bar.close()
    pipeline.close()
    truths = truths or {}
    summary: dict[str, Any] = {
        "frames": take.n_frames,
        "processed": processed,
        "fps": round(processed / pipeline_s, 2) if pipeline_s > 0 else 0.0,
        "interrupted": interrupted,
        "outputs": {"poses": str(poses_path)},
        "hands": {},
    }
    for s, p in pipeline.hands.items():
        (out / s).mkdir(exist_ok=True)
        paths, counts = finish_exports(
            out / s, p.hand, p.glove, take.fps, poses_path, take.n_frames, exports, up, side=s
        )
        doc: dict[str, Any] = {"statuses": counts, "outputs": paths}
        if s in truths and not interrupted:
            records = list(iter_poses(poses_path, s)[1])
            doc.update(evaluate_records(records, truths[s], p.hand, p.glove))
        summary["hands"][s] = doc
    with atomic_path(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def format_two_hands(summary: dict[str, Any]) -> str:
    """A short table per hand for a person."""
    from dotglove.offline import format_summary

    lines = [f"speed       {summary['fps']:.1f} fps, both hands (pipeline only)"]
    for s, doc in summary["hands"].items():
        lines.append(f"[{s} hand]")
        lines.append(format_summary({"frames": summary["frames"], **doc}))
    lines.append(f"poses       {summary['outputs']['poses']}")
    # One-hand offline takes are smoothed by default: say that these are not.
    lines.append("smoothing   not built for two hands: the poses are the causal filter's")
    return "\n".join(lines)


def cli_track_both(args: Any, take: Take, options: PipelineOptions) -> int:
    """``dotglove track TAKE --hands both`` (the CLI's parsed ``args``)."""
    from dotglove.outputs import OutputLock
    from dotglove.present import two_hand_overlay

    refused = {
        "--resume": args.resume,
        "--live": args.live,
        "--subject": args.subject is not None,
        "--glove": args.glove is not None,
        "--keypoints21": args.keypoints21,
        "--smooth": args.smooth is True,
        "--right-delay-ms / --estimate-delay": options.desync.active,
    }
    for flag, given in refused.items():
        if given:
            raise DotGloveError(f"{flag} is not built for --hands both yet")
    out = Path(args.out)
    with OutputLock(out), two_hand_overlay(out, take, args.overlay, keep=args.resume) as on_frame:
        summary = track_two_hands(
            take,
            out,
            options=options,
            overwrite=args.overwrite,
            progress=not args.quiet,
            up=args.up,
            truths=two_hand_truths(take, args.take),
            on_frame=on_frame,
        )
    sys.stdout.write(format_two_hands(summary) + "\n")
    if summary["interrupted"]:  # the finished frames are on disk: one line and 130, as always
        raise KeyboardInterrupt
    return 0


__all__ = [
    "cli_track_both",
    "format_two_hands",
    "track_two_hands",
    "two_hand_truths",
    "two_hands_header",
]
