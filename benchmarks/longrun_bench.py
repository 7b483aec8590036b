"""Long-run benchmark: track ≥ 3000 rendered frames and watch memory.

Renders a long random smooth motion with ``synth`` frame by frame (streamed, never held in
memory), tracks every frame with the full pipeline, writes ``poses.jsonl`` as the CLI does,
and samples the process's resident memory at frame 100 and at the end. Pinned to one core.
Last line: one JSON object with ``frames``, ``rss_mb_at_100``, ``rss_mb_at_end``, ``fps``
(pipeline only) and the status counts.

Usage: ``python benchmarks/longrun_bench.py [--frames 3000] [--out DIR]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from capture import StereoRig
from dotglove.formats import PosesWriter, read_poses
from dotglove.offline import poses_header
from dotglove.pipeline import Pipeline
from handmodel import load_glove, load_hand
from synth import Renderer, RenderOptions, motion_q


def rss_mb() -> float:
    """Current resident set size [MB] (from /proc, falling back to the peak)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="folder for poses.jsonl (default: a temp dir)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    hand, glove, rig = load_hand(), load_glove(), StereoRig.default()
    q_all = motion_q("random", args.frames, seed=args.seed, hand=hand, rig=rig)
    renderer = Renderer(hand, glove, rig, RenderOptions(seed=args.seed))
    pipeline = Pipeline(rig, hand=hand, glove=glove)
    out = Path(args.out or tempfile.mkdtemp(prefix="dotglove-longrun-"))
    header = poses_header(hand, glove, fps=30.0, n_frames=args.frames, source="synth random")
    statuses: dict[str, int] = {}
    wall = 0.0
    rss_100 = None
    with PosesWriter(out / "poses.jsonl", header) as writer:
        for i, q in enumerate(q_all):
            frame = renderer.render(q, frame_index=i)
            t0 = time.perf_counter()
            res = pipeline.process(frame.left_bgr, frame.right_bgr, frame=i, time_s=i / 30.0)
            wall += time.perf_counter() - t0
            writer.write(res.record())
            statuses[res.status] = statuses.get(res.status, 0) + 1
            if i + 1 == 100:
                rss_100 = rss_mb()
            if (i + 1) % 500 == 0:
                print(
                    f"frame {i + 1}: rss {rss_mb():.0f} MB, {(i + 1) / wall:.1f} fps",
                    file=sys.stderr,
                )
    renderer.close()
    rss_end = rss_mb()  # before reading the result back, which holds it all in memory
    _, records = read_poses(out / "poses.jsonl")
    print(
        json.dumps(
            {
                "frames": len(records),
                "rss_mb_at_100": round(rss_100 or float("nan"), 1),
                "rss_mb_at_end": round(rss_end, 1),
                "fps": round(args.frames / wall, 1),
                "statuses": statuses,
                "poses_jsonl_mb": round((out / "poses.jsonl").stat().st_size / 2**20, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
