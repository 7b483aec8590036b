"""Live benchmark: latency of the live loop, and tracking with desynchronised cameras.

Pinned to one core (it pins itself to CPU 0 unless ``taskset`` chose), capture threads
included.

**Latency** — a rendered 640×480 ``random`` take (test seed) written as one video per
camera is played through :class:`capture.StereoCapture` at 30 fps (videos as devices,
paced as cameras), tracked by the full pipeline and streamed to a WebSocket server with
a client connected. Per frame: latency from the pair's arrival to the message's hand-off
(``latency_ms``: p50, p99), capture skew between the cameras (``skew_ms.p99``, absolute),
and the share of pairs dropped because a newer one was there (``dropped_share``).

**Desync** — takes of :data:`seeds.TEST_MOTIONS` on :data:`seeds.TEST_SEEDS` rendered with
the right camera half a frame late (16.7 ms at 30 fps, ``synth --right-delay-ms``),
tracked three ways: with the delay estimated from the data and compensated (the
default of ``--estimate-delay``, starting from 0), without compensation, and — for
reference — the same motion rendered synchronised. Fingertip error against the truth
(the left camera's pose), pooled over all frames: ``desync.tip_mm_median``,
``desync.tip_mm_p95`` (compensated), ``desync.uncompensated.*``,
``desync.synchronised.*``; the delay estimated at the end of each take
(``desync.delay_ms``: per take and the largest error against the truth).

Usage: ``python benchmarks/live_bench.py [--frames 90] [--latency-frames 300]
[--motions a,b] [--seeds 101,102]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.seeds import TEST_MOTIONS, TEST_SEEDS
from capture import StereoCapture, write_take
from dotglove.desync import DesyncOptions
from dotglove.live import run_loop
from dotglove.pipeline import Pipeline, PipelineOptions
from dotglove.stream import Streamer
from handmodel import load_glove, load_hand
from synth import record

FPS = 30.0
DELAY_S = 0.5 / FPS


def latency(frames: int, seed: int) -> dict:
    """The live loop on a take played as two paced video devices."""
    from websockets.sync.client import connect

    take = record("random", frames, seed=seed, fps=FPS)
    hand, glove = load_hand(), load_glove()
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_take(Path(tmp) / "v", take.iter_frames(), take.rig, FPS, layout="video")
        pipeline = Pipeline(take.rig, hand=hand, glove=glove, fps=FPS)
        # Compile kernels and warm the solver before the clock starts.
        for i in range(3):
            pipeline.process(*take.frame(i), frame=i, time_s=i / FPS)
        pipeline.reset()
        devices = [str(folder / "left.mp4"), str(folder / "right.mp4")]
        with Streamer(["ws://127.0.0.1:0"]) as streamer, connect(streamer.sinks[0].url) as client:
            while streamer.sinks[0].clients < 1:
                time.sleep(0.01)
            with StereoCapture(devices, pace_fps=FPS) as cap:
                stats = run_loop(cap, pipeline, streamer)
            received = 0
            try:
                while received < stats.frames:
                    client.recv(timeout=2)
                    received += 1
            except TimeoutError:
                pass
    doc = stats.to_json()
    return {
        "frames_delivered": frames,
        "frames_tracked": stats.frames,
        "messages_received": received,
        "latency_ms": doc["latency_ms"],
        "process_ms": doc["process_ms"],
        "age_ms": doc["age_ms"],
        "skew_ms": doc["skew_ms"],
        "dropped_share": doc["dropped_share"],
    }


def track(take, hand, glove, options) -> tuple[np.ndarray, float]:
    """(q per frame (NaN without a pose), the compensated delay at the end [ms])."""
    pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options, fps=take.fps)
    q = np.full((take.n_frames, hand.nq), np.nan)
    for i in range(take.n_frames):
        res = pipeline.process(*take.frame(i), frame=i, time_s=i / take.fps)
        if res.q is not None:
            q[i] = res.q
    return q, pipeline.right_delay_s * 1e3


def tip_errors(hand, q: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """(frames × 5) fingertip errors [mm]; frames without a pose count as NaN."""
    out = np.full((len(q), 5), np.nan)
    for i, (qe, qt) in enumerate(zip(q, q_true, strict=True)):
        if np.all(np.isfinite(qe)):
            out[i] = np.linalg.norm(hand.tip_positions(qe) - hand.tip_positions(qt), axis=1) * 1e3
    return out


def stats(err: np.ndarray) -> dict:
    ok = err[np.isfinite(err)]
    return {
        "tip_mm_median": round(float(np.median(ok)), 3),
        "tip_mm_p95": round(float(np.percentile(ok, 95)), 3),
        "frames_without_pose": int(np.isnan(err[:, 0]).sum()),
    }


def desync(frames: int, motions: list[str], seeds: list[int]) -> dict:
    hand, glove = load_hand(), load_glove()
    estimate = PipelineOptions(desync=DesyncOptions(mode="estimate"))
    plain = PipelineOptions()
    errs = {"compensated": [], "uncompensated": [], "synchronised": []}
    per_take, delays = {}, []
    for motion in motions:
        for seed in seeds:
            late = record(motion, frames, seed=seed, fps=FPS, right_delay_s=DELAY_S)
            q_c, delay_ms = track(late, hand, glove, estimate)
            q_u, _ = track(late, hand, glove, plain)
            q_true = late.truth.q
            del late
            sync = record(motion, frames, seed=seed, fps=FPS)
            q_s, _ = track(sync, hand, glove, plain)
            assert np.array_equal(sync.truth.q, q_true)  # the same motion, seen in sync
            del sync
            e = {
                "compensated": tip_errors(hand, q_c, q_true),
                "uncompensated": tip_errors(hand, q_u, q_true),
                "synchronised": tip_errors(hand, q_s, q_true),
            }
            for k, v in e.items():
                errs[k].append(v)
            delays.append(delay_ms)
            per_take[f"{motion}/{seed}"] = {
                "delay_ms": round(delay_ms, 3),
                **{k: stats(v) for k, v in e.items()},
            }
            print(motion, seed, json.dumps(per_take[f"{motion}/{seed}"]), file=sys.stderr)
    pooled = {k: stats(np.vstack(v)) for k, v in errs.items()}
    truth_ms = DELAY_S * 1e3
    return {
        "right_delay_ms_true": round(truth_ms, 3),
        "tip_mm_median": pooled["compensated"]["tip_mm_median"],
        "tip_mm_p95": pooled["compensated"]["tip_mm_p95"],
        "frames_without_pose": pooled["compensated"]["frames_without_pose"],
        "uncompensated": pooled["uncompensated"],
        "synchronised": pooled["synchronised"],
        "delay_ms": {
            "median": round(float(np.median(delays)), 3),
            "max_error": round(float(np.max(np.abs(np.asarray(delays) - truth_ms))), 3),
        },
        "per_take": per_take,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=90, help="frames per desync take")
    ap.add_argument("--latency-frames", type=int, default=300)
    ap.add_argument("--motions", default=",".join(TEST_MOTIONS))
    ap.add_argument("--seeds", default=",".join(str(s) for s in TEST_SEEDS))
    ap.add_argument("--skip-desync", action="store_true")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    seeds = [int(s) for s in args.seeds.split(",")]
    out: dict = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "fps": FPS,
        "image_size": [640, 480],
    }
    lat = latency(args.latency_frames, seeds[0])
    print("latency", json.dumps(lat), file=sys.stderr)
    out.update(lat)
    if not args.skip_desync:
        out["desync"] = desync(args.frames, args.motions.split(","), seeds)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
