"""Designed dot colours against today's glove, on rendered takes (issue 21).

Both gloves have the same 1000 dots at the same places (``generate_glove(seed=0)``); the
designed one (``models/glove_designed.json``, from ``dotglove glove design --seed 0``)
recolours them (:mod:`handmodel.design`). For each glove, each test seed and each test
motion (``benchmarks/seeds.py``: ``random`` among them) a take is rendered at 30 fps
with that glove and

* tracked with the full pipeline: ``eq2_wta`` scores its from-scratch labels (eq. (2) +
  winner-takes-all, no tracking), ``merged`` the labels it outputs (tracking merged with
  eq. (2)); ``eq1_wta`` identifies the same stereo pairs with eq. (1) (the paper's
  baseline, White et al.), from scratch;
* re-tracked after a loss: every ``--reset-every`` frames the pipeline forgets its track
  (:meth:`Pipeline.reset`) and we count the frames until the first ``ok`` frame whose
  pose is right (median fingertip error at most 5 mm): 1 means the reset frame itself.
  A reset not recovered within ``--window`` frames counts ``window + 1``.

Precision = correct / labelled; ``recall_visible`` = correct / dots both cameras see.
Pinned to one core. Last line: one JSON object, ``{"designed": {...}, "baseline":
{...}}`` with ``eq2_wta`` / ``merged`` (``precision``, ``recall_visible``), ``eq1_wta``
(``precision``) and ``frames_to_recover`` (``mean``, ``resets``, ``not_recovered``);
``eq2_precision_gain_points``, designed minus baseline from the unrounded counts.

Usage: ``python3 benchmarks/glove_design_bench.py [--frames 60] [--seeds 101,102,103]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from seeds import TEST_MOTIONS, TEST_SEEDS  # noqa: E402

from dotglove.evaluate import LabelCounts, frame_truth, true_dot_of_detections  # noqa: E402
from dotglove.focus import FocusOptions  # noqa: E402
from dotglove.pipeline import Pipeline, PipelineOptions, model_graph_from_glove  # noqa: E402
from handmodel import Glove, load_glove, load_hand  # noqa: E402
from handmodel.design import design_glove  # noqa: E402
from identify import IdentifyParams, identify_stereo_pair  # noqa: E402
from synth import record  # noqa: E402

DESIGNED = ROOT / "models" / "glove_designed.json"
FPS = 30.0
RECOVERED_TIP_MM = 5.0


def _tips_mm(hand, q, q_true) -> float:
    return float(
        np.median(np.linalg.norm(hand.tip_positions(q) - hand.tip_positions(q_true), axis=1)) * 1e3
    )


def run_glove(glove: Glove, args: argparse.Namespace) -> dict:
    hand = load_hand()
    model = model_graph_from_glove(glove)
    eq1 = IdentifyParams(score="eq1")
    counts = {k: LabelCounts() for k in ("eq1_wta", "eq2_wta", "merged")}
    recover: list[int] = []
    for seed in args.seeds:
        for motion in args.motions:
            take = record(motion, args.frames, seed=seed, fps=FPS, glove=glove)
            # eq. (2) on every dot every frame: scratch_id is eq. (2) alone
            options = PipelineOptions(focus=FocusOptions(identify_subset=False))
            pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options)
            for i in range(take.n_frames):
                left, right = take.frame(i)
                res = pipeline.process(left, right, frame=i, time_s=i / FPS)
                truth = frame_truth(take.truth, i)
                n_vis = int(np.count_nonzero(truth.visible))
                true_ids = true_dot_of_detections(res.dots.xyz_cam_m, truth)
                counts["eq2_wta"].add(res.scratch_id, true_ids, n_visible=n_vis)
                counts["merged"].add(res.model_id, true_ids, n_visible=n_vis)
                one = identify_stereo_pair(left, right, take.rig, model, eq1)
                true1 = true_dot_of_detections(one.dots.xyz_cam_m, truth)
                counts["eq1_wta"].add(one.labels.model_id, true1, n_visible=n_vis)
            for k in range(0, take.n_frames - args.window + 1, args.reset_every):
                pipeline.reset()
                took = args.window + 1
                for f in range(k, k + args.window):
                    left, right = take.frame(f)
                    res = pipeline.process(left, right, frame=f, time_s=f / FPS)
                    if res.status == "ok" and (
                        _tips_mm(hand, res.q, take.truth.q[f]) <= RECOVERED_TIP_MM
                    ):
                        took = f - k + 1
                        break
                recover.append(took)
            print(
                f"seed {seed} {motion}: eq2 {counts['eq2_wta'].scores()['precision']}",
                file=sys.stderr,
            )
    out: dict = {}
    for k in ("eq2_wta", "merged"):
        s = counts[k].scores()
        out[k] = {"precision": s["precision"], "recall_visible": s["recall_visible"]}
        # the counts behind the rounded scores: the +5-point bar is judged on them
        out[k] |= {"correct": counts[k].correct, "labelled": counts[k].labelled}
    out["eq1_wta"] = {"precision": counts["eq1_wta"].scores()["precision"]}
    r = np.asarray(recover)
    out["frames_to_recover"] = {
        "mean": round(float(r.mean()), 3) if r.size else None,
        "resets": int(r.size),
        "not_recovered": int(np.sum(r > args.window)),
    }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per take (30 fps)")
    ap.add_argument("--seeds", default=",".join(map(str, TEST_SEEDS)))
    ap.add_argument("--motions", default=",".join(TEST_MOTIONS))
    ap.add_argument("--reset-every", type=int, default=15, help="frames between resets")
    ap.add_argument("--window", type=int, default=15, help="frames allowed to recover")
    args = ap.parse_args()
    args.seeds = [int(s) for s in args.seeds.split(",")]
    args.motions = args.motions.split(",")
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    t0 = time.perf_counter()
    if DESIGNED.is_file():
        designed = load_glove(DESIGNED)
    else:
        print(f"{DESIGNED} missing: designing it (seed 0)", file=sys.stderr)
        designed, _ = design_glove(seed=0)
    result = {
        "designed": run_glove(designed, args),
        "baseline": run_glove(load_glove(), args),
    }
    d, b = result["designed"]["eq2_wta"], result["baseline"]["eq2_wta"]
    gain = d["correct"] / max(d["labelled"], 1) - b["correct"] / max(b["labelled"], 1)
    result |= {
        "eq2_precision_gain_points": round(100.0 * gain, 3),
        "seeds": args.seeds,
        "motions": args.motions,
        "frames_per_take": args.frames,
    }
    print(f"# {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
