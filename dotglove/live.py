"""``dotglove track --live``: track a real stereo camera as it streams, and stream the hand.

Two devices (``--camera 0 1``) or one side-by-side device (``--camera 0``, left half |
right half), captured by :class:`capture.StereoCapture` (a thread per device, arrival
times, always the freshest pair, stale pairs dropped and counted); any path OpenCV can
open (a video file) works as a device too, paced at its own rate (``--camera-fps``),
which is how this is tested. Each pair is tracked, sent to every ``--stream`` (WebSocket
with the browser page, OSC, LSL: :mod:`dotglove.stream`), then written to
``poses.jsonl`` as ``track`` does; ``--view`` shows it in the meshcat viewer.
Ctrl-C (or SIGTERM) stops after the frame in hand.

``--hands both`` tracks both gloves with :class:`dotglove.twohands.TwoHandPipeline` (the
per-image work once per pair, then each hand): every pair becomes one two-hand message
(:func:`dotglove.stream.hands_message`, a joint set per hand) and one two-hand line of
``poses.jsonl`` (``"hands"`` in the header and every frame, as ``track --hands both``
writes; ``--glove`` the right's glove, ``--glove-left`` the left's, ``--subject`` the
right's wearer, ``--keypoints21`` per hand; ``--view`` shows both hands in one scene).
Not built for two hands: the delay compensation (refused).

Per frame it measures (:class:`LiveStats`): the capture skew between the cameras, the
age of the pair when processing starts, the processing time, and the latency from the
pair's arrival to the message's hand-off to the transports; ``live.json`` in the output
folder keeps their percentiles and the dropped pairs.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from capture import StereoCapture, StereoFrame, load_rig
from dotglove.formats import PosesWriter, TwoHandRecord
from dotglove.keypoints import with_keypoints21
from dotglove.offline import poses_header, stop_on_signals
from dotglove.outputs import OutputLock, atomic_path
from dotglove.pipeline import FrameResult, Pipeline, PipelineOptions
from dotglove.present import view_of_result
from dotglove.stream import Mappers, Streamer, tracked_message
from dotglove.twohands import SIDES, TwoHandPipeline, TwoHandResult
from dotglove.xrhand import XrHandMapper
from handmodel import DotGloveError, load_glove, load_hand, load_subject

log = logging.getLogger(__name__)


def _percentiles(x: list[float]) -> dict[str, float | None]:
    if not x:
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(x)
    return {
        "p50": round(float(np.percentile(a, 50)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "max": round(float(a.max()), 3),
    }


@dataclass
class LiveStats:
    """Per-frame timings of the live loop [ms] and the pair counts.

    Attributes
    ----------
    skew_ms : list of float
        Right minus left image arrival.
    age_ms : list of float
        Pair arrival to the start of processing.
    process_ms : list of float
        The pipeline's time for the pair.
    latency_ms : list of float
        Pair arrival to the message handed to the transports (the added latency).
    frames, dropped : int
        Pairs tracked; pairs dropped because a newer one was there.
    """

    skew_ms: list[float] = field(default_factory=list)
    age_ms: list[float] = field(default_factory=list)
    process_ms: list[float] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)
    frames: int = 0
    dropped: int = 0

    @property
    def dropped_share(self) -> float:
        total = self.frames + self.dropped
        return self.dropped / total if total else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "dropped": self.dropped,
            "dropped_share": round(self.dropped_share, 4),
            "skew_ms": _percentiles([abs(s) for s in self.skew_ms]),
            "age_ms": _percentiles(self.age_ms),
            "process_ms": _percentiles(self.process_ms),
            "latency_ms": _percentiles(self.latency_ms),
        }


Tracker = Pipeline | TwoHandPipeline


def mappers_of(pipeline: Tracker) -> Mappers:
    """The OpenXR joint mapper of the pipeline's hand, or of each of its two hands."""
    if isinstance(pipeline, TwoHandPipeline):
        return {s: XrHandMapper(p.hand) for s, p in pipeline.hands.items()}
    return XrHandMapper(pipeline.hand)


def _right_delay_s(pipeline: Tracker) -> float:
    """The right camera's delay the pipeline compensates [s] (two hands: none)."""
    return float(getattr(pipeline, "right_delay_s", 0.0))


def track_pair(
    pipeline: Tracker,
    mapper: Mappers,
    streamer: Streamer | None,
    pair: StereoFrame,
    *,
    frame: int,
    start_s: float,
    stats: LiveStats,
) -> tuple[FrameResult | TwoHandResult, dict[str, Any]]:
    """Track one captured pair, stream its message and add its timings to ``stats``."""
    t0 = time.perf_counter()
    res = pipeline.process(pair.left, pair.right, frame=frame, time_s=pair.left_arrival_s - start_s)
    t1 = time.perf_counter()
    message = tracked_message(
        res,
        mapper,
        frame=frame,
        # Unix time of the left image's arrival: comparable across processes.
        capture_time_s=time.time() - (t1 - pair.left_arrival_s),
        skew_ms=pair.skew_s * 1e3,
        right_delay_ms=_right_delay_s(pipeline) * 1e3,
    )
    if streamer is not None:
        sent = streamer.send(message, arrival_s=pair.arrival_s, capture_s=pair.left_arrival_s)
    else:
        sent = time.perf_counter()
        message["latency_ms"] = round((sent - pair.arrival_s) * 1e3, 3)
    stats.frames += 1
    stats.dropped += pair.dropped
    stats.skew_ms.append(pair.skew_s * 1e3)
    stats.age_ms.append((t0 - pair.arrival_s) * 1e3)
    stats.process_ms.append((t1 - t0) * 1e3)
    stats.latency_ms.append((sent - pair.arrival_s) * 1e3)
    return res, message


def _check_image_size(image: np.ndarray, rig: Any) -> None:
    """A camera of another size than the rig's is a wrong set-up, not a frame status."""
    if image.shape[1::-1] != tuple(rig.image_size):
        w, h = rig.image_size
        raise DotGloveError(
            f"the camera delivers {image.shape[1]}x{image.shape[0]} px images but the rig is "
            f"for {w}x{h} px; is the rig the calibration of this camera?"
        )


def run_loop(
    capture: StereoCapture,
    pipeline: Tracker,
    streamer: Streamer | None,
    *,
    on_result: Callable[[Any], None] | None = None,
    stop: Callable[[], bool] | None = None,
    max_frames: int | None = None,
    report: Callable[[LiveStats, Any], None] | None = None,
) -> LiveStats:
    """Track the freshest pair of ``capture`` until its streams end (or ``stop()``);
    ``pipeline`` a :class:`Pipeline` or a :class:`TwoHandPipeline` (results and messages
    of both hands)."""
    mapper = mappers_of(pipeline)
    stats = LiveStats()
    t_report = time.perf_counter()
    while not (stop and stop()) and (max_frames is None or stats.frames < max_frames):
        pair = capture.latest()
        if pair is None:
            break
        if stats.frames == 0:
            _check_image_size(pair.left, pipeline.rig)
        res, _ = track_pair(
            pipeline, mapper, streamer, pair, frame=stats.frames, start_s=capture.start_s,
            stats=stats,
        )  # fmt: skip
        if on_result is not None:
            on_result(res)
        if report is not None and time.perf_counter() - t_report >= 1.0:
            t_report = time.perf_counter()
            report(stats, res)
    return stats


def _two_hands(
    args: argparse.Namespace, rig: Any, options: PipelineOptions
) -> tuple[TwoHandPipeline, dict]:
    """``--hands both``: the pipeline of each hand's glove (``--glove``, ``--glove-left``)
    or the right's wearer (``--subject``), and the header ``track --hands both`` writes."""
    from dotglove.track_both import two_hand_models, two_hands_header

    if options.desync.active:
        raise DotGloveError(
            "--right-delay-ms / --estimate-delay is not built for track --live --hands both yet"
        )
    subject_path = getattr(args, "subject", None)
    subject = None if subject_path is None else load_subject(subject_path)
    gloves = {"right": getattr(args, "glove", None), "left": getattr(args, "glove_left", None)}
    pipeline = TwoHandPipeline(rig, hands=two_hand_models(gloves, subject), options=options)
    header = two_hands_header(
        pipeline,
        None,
        None,
        source=f"live {args.camera}",
        keypoints21=bool(getattr(args, "keypoints21", False)),
        subject=subject,
        subject_path=subject_path,
    )
    return pipeline, header


def _status(res: FrameResult | TwoHandResult) -> str:
    if isinstance(res, TwoHandResult):
        return ", ".join(f"{s} {res.hands[s].status}" for s in SIDES)
    return res.status


def run_live(args: argparse.Namespace, options: PipelineOptions) -> int:
    """The ``track --live`` command (``options`` from the same flags as offline ``track``)."""
    if not args.camera:
        raise DotGloveError("track --live needs --camera DEVICE [DEVICE]")
    if not args.rig:
        raise DotGloveError("track --live needs --rig rig.yaml (see `dotglove calibrate`)")
    rig = load_rig(args.rig)
    side = getattr(args, "hands", "right")
    kp21 = bool(getattr(args, "keypoints21", False))
    pipeline: Tracker
    if side == "both":
        pipeline, header = _two_hands(args, rig, options)
        models = {s: p.hand for s, p in pipeline.hands.items()}
        hand = glove = None
    else:
        subject = load_subject(args.subject) if getattr(args, "subject", None) else None
        if subject is not None:
            hand, glove = subject.hand(), subject.glove
        else:
            glove = load_glove(args.glove, side=side)
            hand = load_hand(dims=glove.dims, side=side)
        pipeline = Pipeline(rig, hand=hand, glove=glove, options=options)
        header = poses_header(
            hand,
            glove,
            fps=0.0,
            n_frames=-1,
            source=f"live {args.camera}",
            keypoints21=kp21,
            subject=subject,
            subject_path=getattr(args, "subject", None),
        )
    out = Path(args.out)
    with ExitStack() as stack:
        stack.callback(pipeline.close)
        stack.enter_context(OutputLock(out))
        if (out / "poses.jsonl").exists() and not getattr(args, "overwrite", False):
            raise DotGloveError(
                f"{str(out)!r} already holds a poses.jsonl; pass --overwrite to replace it or "
                "choose another --out"
            )
        capture = stack.enter_context(StereoCapture(list(args.camera), args.camera_fps))
        sides = SIDES if hand is None else (hand.side,)
        streamer = stack.enter_context(Streamer(list(args.stream or []), hands=sides))
        for sink in streamer.sinks:
            page = getattr(sink, "page_url", None)
            sys.stdout.write(
                f"streaming to {sink.url}" + (f" (page: {page})" if page else "") + "\n"
            )
        sys.stdout.flush()
        viewer = None
        if getattr(args, "view", False):
            from viewer import LiveViewer

            if hand is None:
                both = {s: (p.hand, p.glove) for s, p in pipeline.hands.items()}
                viewer = stack.enter_context(LiveViewer.of_hands(both, rig=rig))
            else:
                viewer = stack.enter_context(LiveViewer(hand, glove, rig=rig))
            sys.stdout.write(f"viewer: {viewer.url}\n")
        writer = stack.enter_context(PosesWriter(out / "poses.jsonl", header))
        flag = stack.enter_context(stop_on_signals())

        def on_result(res: FrameResult | TwoHandResult) -> None:
            if isinstance(res, TwoHandResult):
                hands = {s: res.hands[s].record() for s in SIDES}
                if kp21:
                    hands = {s: with_keypoints21(r, models[s]) for s, r in hands.items()}
                writer.write(TwoHandRecord(res.frame, res.time_s, hands))
                if viewer is not None:
                    viewer.show({s: view_of_result(res.hands[s]) for s in SIDES})
                return
            writer.write(with_keypoints21(res.record(), hand) if kp21 else res.record())
            if viewer is not None and (view := view_of_result(res)) is not None:
                viewer.show(view)

        def report(stats: LiveStats, res: FrameResult | TwoHandResult) -> None:
            lat = stats.latency_ms[-30:]
            sys.stderr.write(
                f"\r{stats.frames} frames ({stats.dropped} dropped), latency "
                f"{np.median(lat):.1f} ms, {_status(res)}   "
            )

        stats = run_loop(
            capture, pipeline, streamer, on_result=on_result, stop=lambda: flag["stop"],
            report=report,
        )  # fmt: skip
    doc = {**stats.to_json(), "right_delay_ms": round(_right_delay_s(pipeline) * 1e3, 3)}
    with atomic_path(out / "live.json") as tmp:
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
    lat = doc["latency_ms"]
    p50 = "n/a" if lat["p50"] is None else f"{lat['p50']:.1f}"
    p99 = "n/a" if lat["p99"] is None else f"{lat['p99']:.1f}"
    delay = (
        ""
        if getattr(pipeline, "desync", None) is None
        else f"; right camera delay {doc['right_delay_ms']:.1f} ms"
    )
    sys.stdout.write(
        f"\ntracked {stats.frames} frames ({stats.dropped} dropped), latency p50 {p50} ms, "
        f"p99 {p99} ms{delay}; poses in {out / 'poses.jsonl'}\n"
    )
    return 0
