"""The left hand against the right, end to end: rendered takes → the full pipeline → scores.

Runs on one core (it pins itself to CPU 0). For each hand, each motion of
``TEST_MOTIONS`` and each TEST seed (``benchmarks/seeds.py``) it renders a take with
``synth`` — the left hand makes the right's motion mirrored in the plane between the
cameras (same seed, same keyframes) and wears the left glove — tracks it with the full
pipeline (tracking-by-fitting merged with eq. (2)), and scores it against the truth as
``pipeline_bench.py`` does (same tallies: ``recall_visible`` over the dots both cameras
see, fingertip errors over the five tips of every frame). Rendering is not timed.

Last line: one JSON object with, for ``right`` and ``left`` (overall and per motion),
``precision``, ``recall_visible``, ``recall_triangulated``, ``fingertips`` (label
precision / recall), ``tip_mm_median``, ``tip_mm_p95``, ``joint_deg_median``,
``joint_deg_p95``, ``wrist_mm_median``, ``ok_share`` and ``fps``, and
``left_minus_right`` for the overall figures.

Usage: ``python benchmarks/left_hand_bench.py [--frames 60] [--motions a,b,...]
[--seeds 101,102,103]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.pipeline_bench import Tally, _pr, _round, run
from benchmarks.seeds import TEST_MOTIONS, TEST_SEEDS
from dotglove.evaluate import pose_errors
from dotglove.pipeline import PipelineOptions
from handmodel import SIDES, load_glove, load_hand
from synth import record

KEYS = (
    "precision",
    "recall_visible",
    "tip_mm_median",
    "tip_mm_p95",
    "joint_deg_median",
    "ok_share",
)


def figures(t: Tally, hand, frame_ms: list[float]) -> dict:
    """The JSON figures of one hand's tally."""
    pe = pose_errors(hand, np.array(t.q), np.array(t.q_true))
    errs = np.concatenate(t.tip_err) if t.tip_err else np.zeros(0)
    return {
        **_pr(t.labels["merged"]),
        "fingertips": _pr(t.tips["merged"]),
        "tip_mm_median": _round(np.median(errs)) if errs.size else None,
        "tip_mm_p95": _round(np.percentile(errs, 95)) if errs.size else None,
        "joint_deg_median": pe["joint_deg"]["median"],
        "joint_deg_p95": pe["joint_deg"]["p95"],
        "wrist_mm_median": pe["wrist_mm"]["median"],
        "ok_share": round(t.ok / max(t.frames, 1), 4),
        "fps": round(1e3 / float(np.mean(frame_ms)), 1) if frame_ms else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--motions", default=",".join(TEST_MOTIONS))
    ap.add_argument("--seeds", default=",".join(str(s) for s in TEST_SEEDS))
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    seeds = [int(s) for s in args.seeds.split(",")]
    motions = args.motions.split(",")
    options = PipelineOptions()
    out: dict = {"frames_per_take": args.frames, "seeds": seeds, "motions": motions}
    for side in SIDES:
        hand, glove = load_hand(side=side), load_glove(side=side)
        warm = record(motions[0], 2, seed=seeds[0] + 1000, hand=hand, glove=glove)
        run(warm, hand, glove, options, Tally())  # compile kernels outside the timing
        overall, frame_ms, per_motion = Tally(), [], {}
        for motion in motions:
            t, ms = Tally(), []
            for seed in seeds:
                take = record(motion, args.frames, seed=seed, hand=hand, glove=glove)
                ms += run(take, hand, glove, options, t)[1]
            per_motion[motion] = figures(t, hand, ms)
            print(side, motion, json.dumps(per_motion[motion]), file=sys.stderr)
            overall.merge(t)
            frame_ms += ms
        out[side] = {"overall": figures(overall, hand, frame_ms), **per_motion}
    out["left_minus_right"] = {
        k: _round(out["left"]["overall"][k] - out["right"]["overall"][k], 4) for k in KEYS
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
