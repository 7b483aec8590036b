"""Two hands in one view: per hand accuracy against one hand alone, and the speed ratio.

Runs on one core (it pins itself to CPU 0). For each motion of ``TEST_MOTIONS`` and each
TEST seed (``benchmarks/seeds.py``) the "both apart" motion (``synth.two_hands_q``: the
right and the left hand side by side, 16 cm apart, each making the motion on its own) is
rendered twice: both hands in one view (one depth buffer), and each hand alone at the
same poses (the one-hand baseline). Both-in-view frames go through one
``dotglove.twohands.TwoHandPipeline`` (one extraction, stereo, graph and identification
for both hands; each hand tracked and fitted on its own), alone frames through the
default one-hand ``Pipeline`` of each hand. Both run one thread, frame by frame
(``process``).

Figures per hand: ``precision`` and ``recall_visible`` of the labels against both
hands' truth, ``cross_hand_share`` (labels on a detection of the other glove's dot, of
all labels), fingertip median and p95 [mm], ``ok_share``; and the same one-hand figures.
``speed``: frames per second of the two-hand step against one hand (one hand's frames
of both hands averaged), wall and CPU time per frame [ms] (provisional on a shared
machine: wall time is contended, CPU time less so).

Last line: one JSON object ``{"apart": {...}, "touching": null, "speed": {...}}`` —
``touching`` (clapping, interlaced fingers) needs two-hand motions that touch, which
synth does not have yet.

Usage: ``python benchmarks/two_hands_bench.py [--frames 30] [--motions a,b] [--seeds ...]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.seeds import TEST_MOTIONS, TEST_SEEDS
from capture.rig import StereoRig
from dotglove.evaluate import FrameTruth, LabelCounts, true_dot_of_detections
from dotglove.pipeline import Pipeline
from dotglove.twohands import SIDES, TwoHandPipeline
from handmodel import load_glove, load_hand
from synth import Renderer, RenderOptions, two_hands_q


class _Hand:
    """One hand's label and fingertip counts over a benchmark."""

    def __init__(self) -> None:
        self.labels = LabelCounts()
        self.cross = 0
        self.ok = 0
        self.frames = 0
        self.tips: list[np.ndarray] = []

    def add(self, res, hand, glove, q_true, truth: FrameTruth, n_visible: int) -> None:
        true = true_dot_of_detections(res.dots.xyz_cam_m, truth)
        self.labels.add(res.model_id, true, n_visible=n_visible)
        lab = res.model_id >= 0
        self.cross += int(np.count_nonzero(lab & (true >= 0) & ~np.isin(true, glove.ids)))
        self.ok += res.status == "ok"
        self.frames += 1
        if res.q is not None:
            err = hand.tip_positions(res.q) - hand.tip_positions(q_true)
            self.tips.append(np.linalg.norm(err, axis=1) * 1e3)

    def figures(self) -> dict:
        s = self.labels.scores()
        tips = np.concatenate(self.tips) if self.tips else np.zeros(0)
        return {
            "precision": s["precision"],
            "recall_visible": s["recall_visible"],
            "cross_hand_share": round(self.cross / max(s["labelled"], 1), 5),
            "tip_mm_median": round(float(np.median(tips)), 3) if tips.size else None,
            "tip_mm_p95": round(float(np.percentile(tips, 95)), 2) if tips.size else None,
            "ok_share": round(self.ok / max(self.frames, 1), 4),
        }


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, (time.perf_counter() - w) * 1e3, (time.process_time() - c) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--motions", default=",".join(TEST_MOTIONS))
    ap.add_argument("--seeds", default=",".join(str(s) for s in TEST_SEEDS))
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    rig = StereoRig.default()
    hands = {s: (load_hand(side=s), load_glove(side=s)) for s in SIDES}
    two = {s: _Hand() for s in SIDES}
    alone = {s: _Hand() for s in SIDES}
    wall_two, cpu_two, wall_one, cpu_one = [], [], [], []
    options = RenderOptions()
    (R, GR), (L, GL) = hands["right"], hands["left"]
    # Compile the kernels outside the timing (a throwaway frame through both kinds).
    qw = two_hands_q("fist", 1, seed=999)
    with Renderer(R, GR, rig, options, second=(L, GL)) as rw:
        w = rw.render(qw[0][0], q_second=qw[1][0])
    TwoHandPipeline(rig, hands=hands).process(w.left_bgr, w.right_bgr, frame=0, time_s=0)
    Pipeline(rig, hand=R, glove=GR).process(w.left_bgr, w.right_bgr, frame=0, time_s=0)
    seeds = [int(s) for s in args.seeds.split(",")]
    for motion in args.motions.split(","):
        for seed in seeds:
            Q = dict(zip(SIDES, two_hands_q(motion, args.frames, seed=seed), strict=True))
            p_two = TwoHandPipeline(rig, hands=hands)
            p_one = {s: Pipeline(rig, hand=h, glove=g) for s, (h, g) in hands.items()}
            with (
                Renderer(R, GR, rig, options, second=(L, GL)) as r2,
                Renderer(R, GR, rig, options) as rr,
                Renderer(L, GL, rig, options) as rl,
            ):
                for i in range(args.frames):
                    prev = {s: Q[s][i - 1] if i else None for s in SIDES}
                    f = r2.render(
                        Q["right"][i],
                        q_prev=prev["right"],
                        q_second=Q["left"][i],
                        q_second_prev=prev["left"],
                        frame_index=i,
                    )
                    vis_r = f.visible_left & f.visible_right
                    vis_l = f.second.visible_left & f.second.visible_right
                    truth = FrameTruth(
                        np.r_[GR.ids, GL.ids],
                        np.r_[f.xyz_cam_m, f.second.xyz_cam_m],
                        np.r_[vis_r, vis_l],
                    )
                    n_vis = {"right": int(vis_r.sum()), "left": int(vis_l.sum())}
                    res, w_ms, c_ms = _timed(
                        lambda f=f, i=i: p_two.process(
                            f.left_bgr, f.right_bgr, frame=i, time_s=i / 30
                        )
                    )
                    wall_two.append(w_ms)
                    cpu_two.append(c_ms)
                    for s, (h, g) in hands.items():
                        two[s].add(res.hands[s], h, g, Q[s][i], truth, n_vis[s])
                    for s, ren in (("right", rr), ("left", rl)):
                        h, g = hands[s]
                        a = ren.render(Q[s][i], q_prev=prev[s], frame_index=i)
                        r1, w_ms, c_ms = _timed(
                            lambda a=a, i=i, s=s: p_one[s].process(
                                a.left_bgr, a.right_bgr, frame=i, time_s=i / 30
                            )
                        )
                        wall_one.append(w_ms)
                        cpu_one.append(c_ms)
                        vis = a.visible_left & a.visible_right
                        one_truth = FrameTruth(g.ids, a.xyz_cam_m, vis)
                        alone[s].add(r1, h, g, Q[s][i], one_truth, int(vis.sum()))
            figs = {s: two[s].figures() for s in SIDES}
            print(motion, seed, json.dumps(figs), file=sys.stderr, flush=True)
    fps_two, fps_one = 1e3 / float(np.mean(wall_two)), 1e3 / float(np.mean(wall_one))
    out = {
        "apart": {
            "frames_per_take": args.frames,
            "seeds": seeds,
            "motions": args.motions.split(","),
            **{s: {"two_hands": two[s].figures(), "one_hand": alone[s].figures()} for s in SIDES},
        },
        "touching": None,
        "speed": {
            "fps_two_hands": round(fps_two, 2),
            "fps_one_hand": round(fps_one, 2),
            "ratio": round(fps_two / fps_one, 3),
            "cpu_ms_two_hands": round(float(np.mean(cpu_two)), 1),
            "cpu_ms_one_hand": round(float(np.mean(cpu_one)), 1),
            "cpu_ratio": round(float(np.mean(cpu_one)) / float(np.mean(cpu_two)), 3),
            "note": "provisional: measured on a machine shared by several engineers",
        },
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
