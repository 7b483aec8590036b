"""Two hands in one view: per hand accuracy against one hand alone, and the speed ratio.

Runs on one core (it pins itself to CPU 0). For each motion of ``TEST_MOTIONS`` and each
TEST seed (``benchmarks/seeds.py``):

- **apart**: both hands making the motion side by side, 16 cm apart
  (``synth.two_hands_q``; each hand moves on its own), rendered twice: both hands in one
  view (one depth buffer) and each hand alone at the same poses (the one-hand baseline).
  Both-in-view frames go through one ``dotglove.twohands.TwoHandPipeline`` (one
  extraction, stereo, graph and identification for both hands; each hand tracked and
  fitted on its own), alone frames through each hand's default one-hand ``Pipeline``.
  Both run one thread, frame by frame (``process``).
- **touching**: the same with the hand centres 8 cm apart, under a hand's breadth: the
  hands' sides touch and overlap in view. Two-hand pipeline only.
- **contact**: the two-hand motions of :data:`CONTACT_MOTIONS` (``synth.pairs``):
  ``clapping`` (palms meet and part), ``interlaced`` (fingers interleaved, palms
  facing) and ``pass`` (the hands meet and part, no object drawn), ``--contact-frames``
  frames a take (the contact starts 0.8 s in), per seed. Two-hand pipeline only; figures
  per motion and over all, of the frames in contact (the two gloves' nearest dots
  within ``CONTACT_MM``) and, beside, of the whole takes (``whole_takes``).

Figures per hand: ``precision`` and ``recall_visible`` of the labels against both
hands' truth, ``cross_hand_share`` (labels on a detection of the other glove's dot, of
all labels), fingertip median and p95 [mm], ``ok_share``; apart, the same one-hand
figures; touching and contact, the digit flags: ``uncertain_digit_share`` (digit-frames
reported uncertain or lost), ``wrong_digit_share`` (fingertip more than 10 mm off) and
``wrong_tracked_share`` (more than 10 mm off yet reported tracked: confidently wrong),
and ``tip_mm_median_seen``, the fingertip median of the digits the cameras see (5 or
more of their dots in both; ``seen_digit_share`` of the digit-frames): the fingers one
hand hides behind the other are not there to be tracked.
``speed`` (apart takes): frames per second of the two-hand step against one hand (one
hand's frames of both hands averaged), and CPU time per frame [ms] (provisional on a
shared machine: wall time is contended, CPU time less so).

Last line: one JSON object ``{"apart": {...}, "touching": {...}, "contact": {...},
"speed": {...}}`` (the sections ``--sections`` names; speed comes with apart).

Usage: ``python benchmarks/two_hands_bench.py [--frames 30] [--touching-frames 20]
[--contact-frames 60] [--motions a,b] [--contact-motions a,b] [--seeds ...]
[--sections apart,touching,contact]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.seeds import TEST_MOTIONS, TEST_SEEDS
from capture.rig import StereoRig
from dotglove.evaluate import FrameTruth, LabelCounts, true_dot_of_detections
from dotglove.pipeline import Pipeline
from dotglove.twohands import SIDES, TwoHandPipeline
from fitting.digits import LINK_DIGIT
from handmodel import DIGITS, load_glove, load_hand
from synth import CONTACT_MOTIONS, Renderer, RenderOptions, two_hands_q

APART_M = 0.16  # hands apart: centres 16 cm apart (synth.two_hands_q's default)
#: Hands touching: centres 8 cm apart, less than a hand's breadth (88 mm): the sides of
#: the hands touch or overlap in view as they sway.
TOUCHING_APART_M = 0.08


_WRONG_MM = 10.0  # a fingertip this far off is a wrong digit
_SEEN_DOTS = 5  # a digit with this many dots seen by both cameras is in view
#: Hands in contact: the two gloves' nearest dots within this [mm] (dots lie on the skin
#: about 5 mm apart, so the skins touch or nearly).
CONTACT_MM = 10.0


class _Hand:
    """One hand's label, fingertip and digit-flag counts over a benchmark."""

    def __init__(self) -> None:
        self.labels = LabelCounts()
        self.cross = 0
        self.ok = 0
        self.frames = 0
        self.tips: list[np.ndarray] = []
        self.digits = 0  # digit-frames with a pose
        self.wrong = 0  # of those, fingertip more than 10 mm off
        self.wrong_tracked = 0  # of those, reported tracked (confidently wrong)
        self.uncertain = 0  # digit-frames reported uncertain or lost
        self.tips_seen: list[np.ndarray] = []  # of the digits the cameras see

    def add(
        self, res, hand, glove, q_true, truth: FrameTruth, n_visible: int, seen: np.ndarray
    ) -> None:
        """One frame of one hand; ``seen`` (5,) bool: the digits with at least
        ``_SEEN_DOTS`` dots both cameras see."""
        true = true_dot_of_detections(res.dots.xyz_cam_m, truth)
        self.labels.add(res.model_id, true, n_visible=n_visible)
        lab = res.model_id >= 0
        self.cross += int(np.count_nonzero(lab & (true >= 0) & ~np.isin(true, glove.ids)))
        self.ok += res.status == "ok"
        self.frames += 1
        if res.q is not None:
            err = np.linalg.norm(hand.tip_positions(res.q) - hand.tip_positions(q_true), axis=1)
            self.tips.append(err * 1e3)
            self.tips_seen.append(err[seen] * 1e3)
            tracked = np.array([res.digits[d].status == "tracked" for d in DIGITS])
            wrong = err * 1e3 > _WRONG_MM
            self.digits += len(DIGITS)
            self.wrong += int(wrong.sum())
            self.wrong_tracked += int((wrong & tracked).sum())
            self.uncertain += int((~tracked).sum())

    def merge(self, other: _Hand) -> None:
        self.labels.merge(other.labels)
        self.tips += other.tips
        self.tips_seen += other.tips_seen
        for k in ("cross", "ok", "frames", "digits", "wrong", "wrong_tracked", "uncertain"):
            setattr(self, k, getattr(self, k) + getattr(other, k))

    def figures(self, flags: bool = False) -> dict:
        s = self.labels.scores()
        tips = np.concatenate(self.tips) if self.tips else np.zeros(0)
        out = {
            "precision": s["precision"],
            "recall_visible": s["recall_visible"],
            "cross_hand_share": round(self.cross / max(s["labelled"], 1), 5),
            "tip_mm_median": round(float(np.median(tips)), 3) if tips.size else None,
            "tip_mm_p95": round(float(np.percentile(tips, 95)), 2) if tips.size else None,
            "ok_share": round(self.ok / max(self.frames, 1), 4),
        }
        if flags:
            seen = np.concatenate(self.tips_seen) if self.tips_seen else np.zeros(0)
            out["tip_mm_median_seen"] = round(float(np.median(seen)), 3) if seen.size else None
            out["seen_digit_share"] = round(seen.size / max(tips.size, 1), 4)
            n = max(self.digits, 1)
            out["uncertain_digit_share"] = round(self.uncertain / n, 4)
            out["wrong_digit_share"] = round(self.wrong / n, 4)
            out["wrong_tracked_share"] = round(self.wrong_tracked / n, 4)
        return out


def _section(near: dict, whole: dict) -> dict:
    """The figures of the frames in contact, and the whole takes' beside."""
    return {
        "frames_in_contact": near["right"].frames,
        "cross_hand_share": _cross(near),
        **{s: near[s].figures(flags=True) for s in SIDES},
        "whole_takes": {
            "frames": whole["right"].frames,
            "cross_hand_share": _cross(whole),
            **{s: whole[s].figures(flags=True) for s in SIDES},
        },
    }


def _cross(hands: dict) -> float:
    """Labels on the other glove's dots, of all labels, over both hands."""
    n = sum(hands[s].labels.scores()["labelled"] for s in SIDES)
    return round(sum(hands[s].cross for s in SIDES) / max(n, 1), 5)


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, (time.perf_counter() - w) * 1e3, (time.process_time() - c) * 1e3


def _run(rig, hands, motions, seeds, frames, apart_m, alone_too, times) -> tuple[dict, ...]:
    """Both hands ``apart_m`` [m] apart through the two-hand pipeline (and, with
    ``alone_too``, each hand rendered alone through its one-hand pipeline). Returns the
    two-hand counts, the one-hand counts and the two-hand counts of the frames in contact
    (the gloves' nearest dots within ``CONTACT_MM``)."""
    options = RenderOptions()
    (R, GR), (L, GL) = hands["right"], hands["left"]
    two = {s: _Hand() for s in SIDES}
    alone = {s: _Hand() for s in SIDES}
    near = {s: _Hand() for s in SIDES}
    digit = {s: LINK_DIGIT[g.link] for s, (_, g) in hands.items()}
    for motion in motions:
        for seed in seeds:
            q_both = two_hands_q(motion, frames, seed=seed, apart_m=apart_m)
            Q = dict(zip(SIDES, q_both, strict=True))
            p_two = TwoHandPipeline(rig, hands=hands)
            p_one = {s: Pipeline(rig, hand=h, glove=g) for s, (h, g) in hands.items()}
            with (
                Renderer(R, GR, rig, options, second=(L, GL)) as r2,
                Renderer(R, GR, rig, options) as rr,
                Renderer(L, GL, rig, options) as rl,
            ):
                for i in range(frames):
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
                    seen = {
                        s: np.bincount(digit[s][v & (digit[s] >= 0)], minlength=5)[:5] >= _SEEN_DOTS
                        for s, v in (("right", vis_r), ("left", vis_l))
                    }
                    res, w_ms, c_ms = _timed(
                        lambda f=f, i=i, p=p_two: p.process(
                            f.left_bgr, f.right_bgr, frame=i, time_s=i / 30
                        )
                    )
                    times["two"].append((w_ms, c_ms))
                    touch = cKDTree(f.second.xyz_cam_m).query(f.xyz_cam_m)[0].min() * 1e3
                    for s, (h, g) in hands.items():
                        two[s].add(res.hands[s], h, g, Q[s][i], truth, n_vis[s], seen[s])
                        if touch <= CONTACT_MM:
                            near[s].add(res.hands[s], h, g, Q[s][i], truth, n_vis[s], seen[s])
                    if not alone_too:
                        continue
                    for s, ren in (("right", rr), ("left", rl)):
                        h, g = hands[s]
                        a = ren.render(Q[s][i], q_prev=prev[s], frame_index=i)
                        r1, w_ms, c_ms = _timed(
                            lambda a=a, i=i, p=p_one[s]: p.process(
                                a.left_bgr, a.right_bgr, frame=i, time_s=i / 30
                            )
                        )
                        times["one"].append((w_ms, c_ms))
                        vis = a.visible_left & a.visible_right
                        one_truth = FrameTruth(g.ids, a.xyz_cam_m, vis)
                        one_seen = np.bincount(digit[s][vis & (digit[s] >= 0)], minlength=5)[:5]
                        alone[s].add(
                            r1, h, g, Q[s][i], one_truth, int(vis.sum()), one_seen >= _SEEN_DOTS
                        )
            figs = {s: two[s].figures() for s in SIDES}
            print(apart_m, motion, seed, json.dumps(figs), file=sys.stderr, flush=True)
    return two, alone, near


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--touching-frames", type=int, default=20)
    ap.add_argument("--motions", default=",".join(TEST_MOTIONS))
    ap.add_argument("--seeds", default=",".join(str(s) for s in TEST_SEEDS))
    ap.add_argument("--touching-apart-m", type=float, default=TOUCHING_APART_M)
    ap.add_argument("--contact-frames", type=int, default=60)
    ap.add_argument("--contact-motions", default=",".join(CONTACT_MOTIONS))
    ap.add_argument("--sections", default="apart,touching,contact")
    args = ap.parse_args()
    sections = set(args.sections.split(","))
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    rig = StereoRig.default()
    hands = {s: (load_hand(side=s), load_glove(side=s)) for s in SIDES}
    (R, GR), (L, GL) = hands["right"], hands["left"]
    # Compile the kernels outside the timing (a throwaway frame through both kinds).
    qw = two_hands_q("fist", 1, seed=999)
    with Renderer(R, GR, rig, RenderOptions(), second=(L, GL)) as rw:
        w = rw.render(qw[0][0], q_second=qw[1][0])
    TwoHandPipeline(rig, hands=hands).process(w.left_bgr, w.right_bgr, frame=0, time_s=0)
    Pipeline(rig, hand=R, glove=GR).process(w.left_bgr, w.right_bgr, frame=0, time_s=0)
    seeds = [int(s) for s in args.seeds.split(",")]
    motions = args.motions.split(",")
    out: dict = {}
    if "apart" in sections:
        times: dict[str, list] = {"two": [], "one": []}
        two, alone, _ = _run(rig, hands, motions, seeds, args.frames, APART_M, True, times)
        wall_two, cpu_two = np.mean(times["two"], axis=0)
        wall_one, cpu_one = np.mean(times["one"], axis=0)
        out["apart"] = {
            "frames_per_take": args.frames,
            "apart_m": APART_M,
            "seeds": seeds,
            "motions": motions,
            **{s: {"two_hands": two[s].figures(), "one_hand": alone[s].figures()} for s in SIDES},
        }
    untimed = {"two": [], "one": []}  # speed is the apart takes'
    if "touching" in sections:
        close, _, _ = _run(
            rig, hands, motions, seeds, args.touching_frames, args.touching_apart_m, False, untimed
        )
        out["touching"] = {
            "frames_per_take": args.touching_frames,
            "apart_m": args.touching_apart_m,
            "cross_hand_share": _cross(close),
            **{s: close[s].figures(flags=True) for s in SIDES},
        }
    if "contact" in sections:
        contact_motions = args.contact_motions.split(",")
        out["contact"] = {
            "frames_per_take": args.contact_frames,
            "contact_mm": CONTACT_MM,
            "seeds": seeds,
        }
        both = {s: _Hand() for s in SIDES}
        both_near = {s: _Hand() for s in SIDES}
        for motion in contact_motions:
            per, _, near = _run(
                rig, hands, [motion], seeds, args.contact_frames, APART_M, False, untimed
            )
            for s in SIDES:
                both[s].merge(per[s])
                both_near[s].merge(near[s])
            out["contact"][motion] = _section(near, per)
        out["contact"]["all"] = _section(both_near, both)
    if "apart" in sections:
        out["speed"] = {
            "fps_two_hands": round(1e3 / wall_two, 2),
            "fps_one_hand": round(1e3 / wall_one, 2),
            "ratio": round(wall_one / wall_two, 3),
            "cpu_ms_two_hands": round(float(cpu_two), 1),
            "cpu_ms_one_hand": round(float(cpu_one), 1),
            "cpu_ratio": round(float(cpu_one / cpu_two), 3),
            "note": "provisional: measured on a machine shared by several engineers",
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
