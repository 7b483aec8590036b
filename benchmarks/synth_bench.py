"""Benchmark of synth: render speed and how much the skinned glove stretches in a fist.

Prints figures per stage, then ONE JSON object on the last line:
``ms_per_stereo_frame`` (median over frames of the fist and random motions, default
options, both cameras, truth included) and ``neighbour_distance_change_fist_pct``
(median and max over dot pairs within 20 mm in the open hand, between the open hand and
the full fist, plus the share of pairs that change by more than 5 %).
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from scipy.spatial import cKDTree

from capture import StereoRig
from handmodel import load_glove, load_hand
from synth import POSES, Renderer, RenderOptions, motion_q, skin_dots


def neighbour_change(hand, glove) -> dict:
    fist = hand.configuration({k: math.radians(v) for k, v in POSES["fist"].items()})
    a, _ = skin_dots(hand, glove, hand.configuration())
    b, _ = skin_dots(hand, glove, fist)
    pairs = cKDTree(a).query_pairs(0.020, output_type="ndarray")
    d0 = np.linalg.norm(a[pairs[:, 0]] - a[pairs[:, 1]], axis=1)
    d1 = np.linalg.norm(b[pairs[:, 0]] - b[pairs[:, 1]], axis=1)
    pct = 100.0 * np.abs(d1 / d0 - 1.0)
    same = glove.link[pairs[:, 0]] == glove.link[pairs[:, 1]]
    return {
        "pairs": len(pairs),
        "median": round(float(np.median(pct)), 2),
        "p95": round(float(np.percentile(pct, 95)), 2),
        "max": round(float(pct.max()), 2),
        "share_over_5pct": round(float(np.mean(pct > 5.0)), 3),
        "max_same_link": round(float(pct[same].max()), 2),
    }


def main() -> None:
    hand, glove, rig = load_hand(), load_glove(), StereoRig.default()
    change = neighbour_change(hand, glove)
    print("neighbour distance change, open -> fist [%]:", change)
    times = []
    t0 = time.perf_counter()
    with Renderer(hand, glove, rig, RenderOptions()) as r:
        init_s = time.perf_counter() - t0
        for motion in ("fist", "random"):
            Q = motion_q(motion, 60, hand=hand)
            r.render(Q[0])  # warm up the shaders
            for i, q in enumerate(Q):
                t = time.perf_counter()
                r.render(q, frame_index=i)
                times.append(time.perf_counter() - t)
        distorted = rig.with_distortion([-0.25, 0.08, 0, 0, 0], [-0.25, 0.08, 0, 0, 0])
    with Renderer(hand, glove, distorted, RenderOptions(background="clutter")) as r:
        Q = motion_q("grasp_sequence", 30, hand=hand)
        r.render(Q[0])
        t_dist = []
        for i, q in enumerate(Q):
            t = time.perf_counter()
            r.render(q, frame_index=i)
            t_dist.append(time.perf_counter() - t)
    ms = 1e3 * np.asarray(times)
    print(f"renderer set-up {init_s * 1e3:.0f} ms; {len(ms)} stereo frames")
    print(f"ms per stereo frame: median {np.median(ms):.1f}, p90 {np.percentile(ms, 90):.1f}")
    print(f"distorted rig + clutter: median {1e3 * np.median(t_dist):.1f} ms")
    print(
        json.dumps(
            {
                "ms_per_stereo_frame": round(float(np.median(ms)), 1),
                "ms_per_stereo_frame_p90": round(float(np.percentile(ms, 90)), 1),
                "ms_per_stereo_frame_distorted_clutter": round(1e3 * float(np.median(t_dist)), 1),
                "renderer_setup_ms": round(init_s * 1e3),
                "neighbour_distance_change_fist_pct": change,
                "image_size": list(rig.image_size),
                "triangles": 20416,
            }
        )
    )


if __name__ == "__main__":
    main()
