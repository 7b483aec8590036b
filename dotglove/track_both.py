"""``dotglove track --hands both``: a recorded take of both hands, tracked into one
``poses.jsonl`` with a ``hands`` entry per frame, each hand's exports and scores.

The result folder::

    out/
      poses.jsonl      header with "hands": {"right": {...}, "left": {...}}; every frame
                       {"frame", "time_s", "hands": {"right": {…}, "left": {…}}}, each hand
                       as a one-hand frame (dotglove.formats); smoothed with --smooth
      poses_causal.jsonl  with --smooth: the causal result the smoothed one replaced
      dots.c3d         both gloves' markers in one file: the right's D0000…, the left's
                       D1000…, then each hand's fingertips right_thumb_tip … left_little_tip
      right/, left/    that hand's exports (poses.npz, dots.c3d, hand.bvh, hand.glb,
                       hand.trc, hand.mot), as a one-hand run writes them
      summary.json     per hand: statuses, smoothing and (a take with truth) its scores

As for one hand (:func:`dotglove.offline.track_take`), per hand: the offline smoothing,
with ``--smooth`` (off by default for two hands, :data:`SMOOTH_BY_DEFAULT`;
:func:`dotglove.smoothing.smooth_two_hands`, each hand with its own filter log
``filter_log_right.npy`` / ``filter_log_left.npy`` while tracking), ``--resume`` (every
hand's run fingerprint must match; a one-hand file is not continued), ``--keypoints21``.
Gloves: ``--glove`` is the right's, ``--glove-left`` the left's; ``--subject`` is the right
hand's wearer (subject files are right hands), the left keeps its glove.

Each hand's truth: ``truth.npz`` the right's, ``truth_left.npz`` the left's
(:func:`synth.record_two_hands_to`). ``--live --hands both`` is :mod:`dotglove.live`'s
own loop. Not built for two hands (refused by the CLI): the right camera's delay
compensation (``--right-delay-ms``/``--estimate-delay``: :class:`TwoHandPipeline` shares
one stereo matching between the hands, where the compensation lives inside each one-hand
pipeline).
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
from dotglove.exports import export_c3d, has_tips
from dotglove.formats import PosesWriter, ResultFileError, TwoHandRecord, iter_poses
from dotglove.keypoints import with_keypoints21
from dotglove.offline import (
    evaluate_records,
    finish_exports,
    poses_header,
    run_fingerprint,
    stop_on_signals,
)
from dotglove.outputs import atomic_path
from dotglove.pipeline import PipelineOptions
from dotglove.smoothing import CAUSAL, open_filter_log, prepare_resume, smooth_two_hands
from dotglove.stages import Prefetch
from dotglove.twohands import SIDES, TwoHandPipeline
from fitting.smooth import SmoothOptions
from handmodel import DotGloveError, Glove, HandModel, Subject, load_glove, load_hand

log = logging.getLogger(__name__)

# The header entries that belong to one hand (the rest is shared by both).
_HAND_KEYS = ("hand", "segment_lengths_m", "glove_dots", "subject", "run")


#: Whether ``track --hands both`` smooths without ``--smooth``/``--no-smooth``: not yet.
#: Chosen on tuning seeds 0–2 (``clapping``, ``interlaced``, ``pass``: 60 frames;
#: ``grasp_sequence`` 16 cm apart: 30 frames; fingertips of both hands): smoothed, the
#: hands apart are better (median 0.41 → 0.30 mm, p95 1.53 → 1.17 mm, none > 10 mm off
#: either way), but in contact the digit-frames more than 10 mm off rise from 520 to 632
#: of 5400 and the p95 from 37.8 to 45.6 mm (the smoother carries a finger the track lost
#: into the frames before it, and through a long `uncertain` stretch it extrapolates the
#: digits it distrusts), though the median falls 0.51 → 0.43 mm.
SMOOTH_BY_DEFAULT = False


def two_hands_header(
    pipeline: TwoHandPipeline,
    take: Take | None,
    options: PipelineOptions | None,
    *,
    source: str | None = None,
    keypoints21: bool = False,
    subject: Subject | None = None,
    subject_path: str | Path | None = None,
) -> dict:
    """The ``poses.jsonl`` header of a two-hand run: shared entries, and per hand its own
    (``subject``: the right hand's, recorded with its file ``subject_path``). Without a
    ``take`` (a live run: ``source`` names the cameras) there is no frame rate, frame
    count or run fingerprint to record."""

    def fingerprint(p: Any, s: str) -> dict | None:
        if take is None:
            return None
        return run_fingerprint(take, options, p.hand, p.glove, subject if s == "right" else None)

    docs = {
        s: poses_header(
            p.hand,
            p.glove,
            fps=0.0 if take is None else take.fps,
            n_frames=-1 if take is None else take.n_frames,
            source=source if take is None else take.source,
            run=fingerprint(p, s),
            keypoints21=keypoints21,
            subject=subject if s == "right" else None,
            subject_path=subject_path if s == "right" else None,
        )
        for s, p in pipeline.hands.items()
    }
    shared = {k: v for k, v in docs["right"].items() if k not in _HAND_KEYS}
    hands = {s: {k: d[k] for k in _HAND_KEYS if k in d} for s, d in docs.items()}
    for s in SIDES:
        hands[s]["hand"] = {**hands[s]["hand"], "side": s}
    return {**shared, "hands": hands}


def two_hand_models(
    gloves: dict[str, str | Path | None] | None = None, subject: Subject | None = None
) -> dict[str, tuple[HandModel, Glove]]:
    """Each hand's ``(HandModel, Glove)``: a glove file per side (None or absent: the
    committed glove), the hand it was made or enrolled for; ``subject``, the right hand's
    wearer, brings the right's hand and glove instead (subject files are right hands)."""
    gloves = gloves or {}
    unknown = sorted(set(gloves) - set(SIDES))
    if unknown:
        raise DotGloveError(f"gloves are given per side {SIDES}, got {unknown}")
    if subject is not None and gloves.get("right") is not None:
        raise DotGloveError("--subject brings the right hand's glove: give --subject or --glove")
    out = {}
    for s in SIDES:
        if s == "right" and subject is not None:
            out[s] = (subject.hand(), subject.glove)
            continue
        glove = load_glove(gloves.get(s), side=s)
        out[s] = (load_hand(dims=glove.dims, side=s), glove)
    return out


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
    hands: dict[str, tuple[HandModel, Glove]] | None = None,
    subject: Subject | None = None,
    subject_path: str | Path | None = None,
    resume: bool = False,
    keypoints21: bool = False,
    smooth: bool = False,
    smooth_options: SmoothOptions | None = None,
    on_frame: Any = None,
) -> dict[str, Any]:
    """Track both hands through a take into ``out`` (see the module); the summary.
    ``truths``: ``{side: capture.Truth}`` to score each hand against
    (:func:`two_hand_truths`). ``hands``: ``{side: (HandModel, Glove)}``
    (:func:`two_hand_models`; default the committed ones), with ``subject`` the right
    hand's wearer it was made from (recorded in the header, from ``subject_path``).
    ``resume``, ``keypoints21``, ``smooth`` and ``smooth_options`` as for
    :func:`dotglove.offline.track_take`, per hand, except that the smoothing is off by
    default (:data:`SMOOTH_BY_DEFAULT`). ``on_frame``: called with
    ``(TwoHandResult, left_bgr, right_bgr)`` after each frame is written (the overlay); the
    images None when unreadable.

    Raises
    ------
    ResultFileError
        ``out`` holds a result already (without ``resume`` or ``overwrite``), a result of
        another run (with ``resume``), or cannot be written.
    """
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ResultFileError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from exc
    poses_path = out / "poses.jsonl"
    if poses_path.exists() and not resume and not overwrite:
        raise ResultFileError(
            f"{str(out)!r} already holds a poses.jsonl; pass --resume to continue that run "
            "or --overwrite to start over"
        )
    options = options or PipelineOptions()
    pipeline = TwoHandPipeline(take.rig, hands=hands, options=options, fps=take.fps)
    models = {s: p.hand for s, p in pipeline.hands.items()}
    header = two_hands_header(
        pipeline,
        take,
        options,
        keypoints21=keypoints21,
        subject=subject,
        subject_path=subject_path,
    )
    # A finished smoothed result to resume has nothing left to smooth (prepare_resume).
    smooth = smooth and not (resume and prepare_resume(out, header))
    smoothing = (smooth_options or SmoothOptions()) if smooth else None
    flogs = {s: open_filter_log(out, take.n_frames, resume, s) for s in SIDES} if smooth else {}
    processed, pipeline_s, interrupted = 0, 0.0, False
    with PosesWriter(poses_path, header, resume=resume) as writer:
        start = writer.next_frame
        bar = tqdm(
            total=take.n_frames,
            initial=start,
            desc="track both",
            unit="frame",
            disable=not progress,
        )
        frames = Prefetch(pipeline, take.frame, take.fps, take.n_frames, two_stage)
        with stop_on_signals() as flag, frames:
            for i in range(start, take.n_frames):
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
                for s, flog in flogs.items():  # before the poses line, as for one hand
                    flog.write(i, t_s, result.hands[s].filter)
                hands_done = {s: result.hands[s].record() for s in SIDES}
                if keypoints21:
                    hands_done = {s: with_keypoints21(r, models[s]) for s, r in hands_done.items()}
                writer.write(TwoHandRecord(i, t_s, hands_done))
                if on_frame is not None:
                    on_frame(result, left, right)
                bar.update(1)
                if flag["stop"]:
                    interrupted = True  # even after the last frame: the user asked to stop
                    break
        bar.close()
    pipeline.close()
    for flog in flogs.values():
        flog.close()
    summary: dict[str, Any] = {
        "frames": take.n_frames,
        "processed": processed,
        "fps": round(processed / pipeline_s, 2) if pipeline_s > 0 else 0.0,
        "interrupted": interrupted,
        "resumed_from": start,
        "outputs": {"poses": str(poses_path)},
        "hands": {},
    }
    # Interrupted, the smoothing and exports are left to --resume (as for one hand).
    if smoothing is not None and not interrupted:
        done = smooth_two_hands(
            out, {s: (p.hand, p.glove) for s, p in pipeline.hands.items()}, options, smoothing
        )
        summary["smoothing"] = {s: d.to_json() for s, d in done.items()}
        summary["outputs"]["poses_causal"] = str(out / CAUSAL)
    exports = exports and not interrupted
    if exports:
        summary["outputs"]["c3d"] = str(both_hands_c3d(out, pipeline, take, poses_path, up))
    truths = truths or {}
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


def both_hands_c3d(
    out: Path, pipeline: TwoHandPipeline, take: Take, poses_path: Path, up: str
) -> Path:
    """``out/dots.c3d``: both gloves' markers (and fingertips) in one file
    (:class:`dotglove.exports.C3dStream` by side), streamed from the finished file."""
    header, right = iter_poses(poses_path, "right")
    _, left = iter_poses(poses_path, "left")
    records = ({"right": r, "left": lf} for r, lf in zip(right, left, strict=True))
    ids = {s: p.glove.ids for s, p in pipeline.hands.items()}
    tips = has_tips(header)
    return export_c3d(out / "dots.c3d", records, ids, take.fps, take.n_frames, up, tips)


def format_two_hands(summary: dict[str, Any]) -> str:
    """A short table per hand for a person."""
    from dotglove.offline import format_summary

    lines = [f"speed       {summary['fps']:.1f} fps, both hands (pipeline only)"]
    for s, doc in summary["hands"].items():
        lines.append(f"[{s} hand]")
        lines.append(format_summary({"frames": summary["frames"], **doc}))
    for name, path in summary["outputs"].items():
        lines.append(f"{name:<11} {path}")
    smoothing = summary.get("smoothing")
    if not smoothing:
        lines.append("smoothing   off (two hands: --smooth smooths each hand)")
    if smoothing:
        lines.append(
            "smoothing   "
            + "; ".join(
                f"{s} {d['filled']} frames filled, {d['refitted']} re-fitted"
                for s, d in smoothing.items()
            )
        )
    return "\n".join(lines)


def cli_track_both(args: Any, take: Take, options: PipelineOptions) -> int:
    """``dotglove track TAKE --hands both`` (the CLI's parsed ``args``)."""
    from dotglove.outputs import OutputLock
    from dotglove.present import two_hand_overlay
    from handmodel import load_subject

    refused = {
        "--live": args.live,
        "--right-delay-ms / --estimate-delay": options.desync.active,
    }
    for flag, given in refused.items():
        if given:
            raise DotGloveError(f"{flag} is not built for --hands both yet")
    subject = None if args.subject is None else load_subject(args.subject)
    hands = two_hand_models({"right": args.glove, "left": args.glove_left}, subject)
    out = Path(args.out)
    drawn = {s: hand for s, (hand, _) in hands.items()}
    overlay = two_hand_overlay(out, take, args.overlay, drawn, keep=args.resume)
    with OutputLock(out), overlay as on_frame:
        summary = track_two_hands(
            take,
            out,
            options=options,
            overwrite=args.overwrite,
            progress=not args.quiet,
            up=args.up,
            truths=two_hand_truths(take, args.take),
            hands=hands,
            subject=subject,
            subject_path=args.subject,
            resume=args.resume,
            keypoints21=args.keypoints21,
            smooth=SMOOTH_BY_DEFAULT if args.smooth is None else args.smooth,
            on_frame=on_frame,
        )
    sys.stdout.write(format_two_hands(summary) + "\n")
    if summary["interrupted"]:  # the finished frames are on disk: one line and 130, as always
        raise KeyboardInterrupt
    return 0


__all__ = [
    "both_hands_c3d",
    "cli_track_both",
    "format_two_hands",
    "track_two_hands",
    "two_hand_models",
    "two_hand_truths",
    "two_hands_header",
]
