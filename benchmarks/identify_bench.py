"""Benchmark of the identify stage (method.md §2-§6) on rendered takes.

Runs extraction + stereo + data graph + identification on every frame of one take per
motion and prints, as its last line, one JSON object:

    {"overall": {...}, "open_palm": {...}, ..., "sigma_d_sweep": {...},
     "eq2_beats_eq1_every_motion": {...}, "data_source": ..., ...}

Each per-motion object (and ``overall``, pooled over all frames) holds
``eq1_wta``, ``eq2_wta``, ``eq2_optimal`` (eq. (2) at the chosen sigma_d) and
``eq2_wta_paper_sigma_d`` (sigma_d = 200 mm) as ``{"precision", "recall"}``, the dot
``detection`` precision/recall vs visible truth (both images pooled), the median
``triangulation_error_mm`` and ``ms_per_stereo_pair`` (median per stage and total).

Definitions: a detection matches the nearest visible truth dot within ``--tol-px`` [px]
of it (one-to-one). A 3-D dot's true id is the dot its left and right detections both
match (else it has none). A label is correct when its model id is that true id.
Identification precision = correct / labelled; recall = correct / truth dots visible in
both images.

Data: :func:`load_take` uses ``synth.record`` when it exists; otherwise it falls back
to a stand-in built here (the project's glove file, posed RIGIDLY per motion, dots facing
a camera drawn as discs) -- no articulation and no self-occlusion, so the "fist" and
"pinch" stand-ins are only oblique views. Adapt :func:`load_take` / :func:`load_model`
if the synth API differs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

# run from a checkout without (re)installing: the repository root comes first
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import identify as idf
from identify._testing import SimpleRig, project, render_view

MOTIONS = ("open_palm", "open_back", "wrist_rotation", "fist", "pinch")
SIGMA_D_SWEEP_M = (0.200, 0.050, 0.020, 0.010, 0.005, 0.003, 0.002, 0.001)
PAPER_SIGMA_D_M = 0.200


# --------------------------------------------------------------------------- data loading


@dataclass
class _Truth:
    dot_ids: np.ndarray
    xyz_cam_m: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray
    uv_left_px: np.ndarray
    uv_right_px: np.ndarray


class _FallbackTake:
    """Rigidly posed glove, rendered as discs (stand-in until synth.record exists)."""

    def __init__(self, motion: str, n_frames: int, seed: int) -> None:
        from handmodel.glove import load_glove

        self.glove = load_glove()
        self.rig = SimpleRig()
        self.n_frames = n_frames
        rng = np.random.default_rng(seed)
        g = self.glove
        c_right = -self.rig.R.T @ self.rig.T
        palm = np.diag([1.0, -1.0, -1.0])  # palmar side (glove side 0) faces the camera
        back = np.diag([-1.0, -1.0, 1.0])  # dorsal side (side 1) faces the camera
        m = len(g)
        xyz = np.zeros((n_frames, m, 3))
        vis_l = np.zeros((n_frames, m), bool)
        vis_r = np.zeros((n_frames, m), bool)
        for f in range(n_frames):
            s = f / max(n_frames - 1, 1)
            base = {"open_palm": palm, "open_back": back, "fist": palm, "pinch": back}.get(
                motion, palm
            )
            tilt = {"fist": 0.8, "pinch": 0.7}.get(motion, 0.25)
            rv = rng.normal(scale=tilt / 2, size=3) * [1, 1, 0.3]
            if motion == "wrist_rotation":
                rv = np.array([0.0, math.pi * s, 0.0]) + rng.normal(scale=0.05, size=3)
            Rm = base @ cv2.Rodrigues(rv)[0]
            t = np.array([0.0, 0.0, 0.42]) + rng.normal(scale=0.02, size=3)
            x = (g.p_rest_m - [0.02, 0.09, 0.0]) @ Rm.T + t
            n = g.n_rest @ Rm.T
            xyz[f] = x
            for vis, c in ((vis_l, np.zeros(3)), (vis_r, c_right)):
                v = c - x
                vis[f] = np.einsum("ij,ij->i", n, v) > 0.3 * np.linalg.norm(v, axis=1)
        uv_l = np.stack([project(x, self.rig.K_left, self.rig.dist_left) for x in xyz])
        x_r = xyz @ self.rig.R.T + self.rig.T
        uv_r = np.stack([project(x, self.rig.K_right, self.rig.dist_right) for x in x_r])
        self.truth = _Truth(g.ids, xyz, vis_l, vis_r, uv_l, uv_r)
        self._x_r = x_r

    def frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        t, g, out = self.truth, self.glove, []
        for uv, vis, z, K in (
            (t.uv_left_px[i], t.visible_left[i], t.xyz_cam_m[i, :, 2], self.rig.K_left),
            (t.uv_right_px[i], t.visible_right[i], self._x_r[i, :, 2], self.rig.K_right),
        ):
            r = K[0, 0] * g.dot_radius_m / z
            out.append(render_view(uv[vis], g.hue_deg[vis], r[vis], self.rig.image_size, 2.6))
        return out[0], out[1]


def load_take(motion: str, n_frames: int, seed: int) -> tuple[Any, str]:
    """A take with ``rig``, ``n_frames``, ``frame(i)`` and ``truth`` (see synth)."""
    try:
        from synth import record
    except ImportError:
        return _FallbackTake(motion, n_frames, seed), "fallback-rigid-glove"
    return record(motion, n_frames, seed=seed), "synth"


def load_model(take: Any, d_th_m: float) -> idf.ModelGraph:
    """The glove's model graph: rest positions, palm / back as components 0 / 1."""
    from handmodel.glove import load_glove

    g = getattr(take, "glove", None) or load_glove()
    return idf.ModelGraph.from_arrays(g.ids, g.p_rest_m, g.hue_deg, g.side, d_th_m=d_th_m)


# --------------------------------------------------------------------------- evaluation


def _match_to_truth(uv_det: np.ndarray, uv_true: np.ndarray, tol: float) -> np.ndarray:
    """One-to-one nearest matching; index into uv_true per detection, or -1."""
    out = np.full(len(uv_det), -1, dtype=np.int64)
    if len(uv_det) == 0 or len(uv_true) == 0:
        return out
    d = np.linalg.norm(uv_det[:, None] - uv_true[None], axis=2)
    di, ti = np.nonzero(d <= tol)
    order = np.argsort(d[di, ti])
    used_t = np.zeros(len(uv_true), bool)
    for k in order:
        if out[di[k]] < 0 and not used_t[ti[k]]:
            out[di[k]] = ti[k]
            used_t[ti[k]] = True
    return out


def _tally(
    store: dict[str, list[int]], name: str, lab: idf.Labels, true_id: np.ndarray, n_both: int
) -> None:
    """Add (correct, labelled, visible-in-both) of one frame to ``store[name]``."""
    got = lab.model_id >= 0
    c = store.setdefault(name, [0, 0, 0])
    c[0] += int(((lab.model_id == true_id) & got & (true_id >= 0)).sum())
    c[1] += int(got.sum())
    c[2] += n_both


def _pr(correct: int, labelled: int, total: int) -> dict[str, float]:
    return {
        "precision": correct / labelled if labelled else 0.0,
        "recall": correct / total if total else 0.0,
    }


def run(motions: tuple[str, ...], n_frames: int, seed: int, tol_px: float) -> dict[str, Any]:
    cv2.setNumThreads(1)
    d_th = 0.020
    chosen = idf.IdentifyParams.recommended()
    variants = {
        "eq1_wta": idf.IdentifyParams(score="eq1"),
        "eq2_wta": chosen,
        "eq2_optimal": idf.IdentifyParams.recommended(assignment="optimal"),
        "eq2_wta_paper_sigma_d": idf.IdentifyParams(sigma_d_m=PAPER_SIGMA_D_M),
    }
    sweep = {f"{s * 1000:g}mm": idf.IdentifyParams(sigma_d_m=s) for s in SIGMA_D_SWEEP_M}
    sweep_eq1 = idf.IdentifyParams(score="eq1")
    result: dict[str, Any] = {}
    pooled: dict[str, Any] = {"counts": {}, "ms": {k: [] for k in idf.STAGES}, "tri": []}
    sweep_counts: dict[str, dict[str, list[int]]] = {}
    source = "?"
    for motion in motions:
        take, source = load_take(motion, n_frames, seed)
        model = load_model(take, d_th)
        truth = take.truth
        counts: dict[str, list[int]] = {}
        ms: dict[str, list[float]] = {k: [] for k in idf.STAGES}
        tri: list[float] = []
        for f in range(take.n_frames):
            left, right = take.frame(f)
            if f == 0:  # warm-up (numba compile / caches), not timed
                idf.identify_stereo_pair(left, right, take.rig, model, chosen)
            dots, graph, labels, t = idf.identify_stereo_pair(left, right, take.rig, model, chosen)
            for k in idf.STAGES:
                ms[k].append(t[k])
            vl, vr = truth.visible_left[f], truth.visible_right[f]
            # detection precision / recall, both images pooled
            det_l = idf.extract_dots(left)
            det_r = idf.extract_dots(right)
            ml = _match_to_truth(det_l.uv_px, truth.uv_left_px[f][vl], tol_px)
            mr = _match_to_truth(det_r.uv_px, truth.uv_right_px[f][vr], tol_px)
            c = counts.setdefault("detection", [0, 0, 0])
            hits = int((ml >= 0).sum() + (mr >= 0).sum())
            c[0] += hits
            c[1] += len(det_l) + len(det_r)
            c[2] += int(vl.sum() + vr.sum())
            # true id of each 3-D dot
            idx_l = np.flatnonzero(vl)
            idx_r = np.flatnonzero(vr)
            tl = _match_to_truth(dots.uv_left_px, truth.uv_left_px[f][vl], tol_px)
            tr = _match_to_truth(dots.uv_right_px, truth.uv_right_px[f][vr], tol_px)
            gl = np.where(tl >= 0, idx_l[np.maximum(tl, 0)], -1)
            gr = np.where(tr >= 0, idx_r[np.maximum(tr, 0)], -2)
            true_idx = np.where(gl == gr, gl, -1)
            ok = true_idx >= 0
            tri.extend(
                (
                    np.linalg.norm(dots.xyz_cam_m[ok] - truth.xyz_cam_m[f][true_idx[ok]], axis=1)
                    * 1000.0
                ).tolist()
            )
            true_id = np.where(ok, truth.dot_ids[np.maximum(true_idx, 0)], -1)
            n_both = int((vl & vr).sum())

            for name, params in variants.items():
                lab = labels if params is chosen else idf.identify(graph, model, params)
                _tally(counts, name, lab, true_id, n_both)
            sc = sweep_counts.setdefault(motion, {})
            _tally(sc, "eq1_wta", idf.identify(graph, model, sweep_eq1), true_id, n_both)
            for name, params in sweep.items():
                _tally(sc, name, idf.identify(graph, model, params), true_id, n_both)
        result[motion] = _summary(counts, ms, tri)
        for k, v in counts.items():
            pc = pooled["counts"].setdefault(k, [0, 0, 0])
            for i in range(3):
                pc[i] += v[i]
        for k in idf.STAGES:
            pooled["ms"][k].extend(ms[k])
        pooled["tri"].extend(tri)
    result["overall"] = _summary(pooled["counts"], pooled["ms"], pooled["tri"])

    # sigma_d sweep (eq. (2) + WTA), per motion and pooled
    sweep_out: dict[str, Any] = {}
    for name in ("eq1_wta", *sweep):
        per = {m: _pr(*sweep_counts[m][name]) for m in motions}
        tot = [sum(sweep_counts[m][name][i] for m in motions) for i in range(3)]
        sweep_out[name] = {"overall": _pr(*tot), **per}
    best = max(sweep, key=lambda n: _f1(sweep_out[n]["overall"]))
    result["sigma_d_sweep"] = sweep_out
    result["sigma_d_best_f1"] = best
    result["sigma_d_chosen_m"] = chosen.sigma_d_m

    def beats(name: str) -> dict[str, Any]:
        per = {
            m: sweep_out[name][m]["recall"] > sweep_out["eq1_wta"][m]["recall"]
            and sweep_out[name][m]["precision"] >= sweep_out["eq1_wta"][m]["precision"]
            for m in motions
        }
        return {"every_motion": all(per.values()), **per}

    result["eq2_beats_eq1_every_motion"] = {
        "criterion": "eq2 recall > eq1 recall and eq2 precision >= eq1 precision (WTA)",
        "paper_sigma_d_200mm": beats(f"{PAPER_SIGMA_D_M * 1000:g}mm"),
        f"chosen_sigma_d_{chosen.sigma_d_m * 1000:g}mm": beats(f"{chosen.sigma_d_m * 1000:g}mm"),
    }
    result["data_source"] = source
    result["n_frames_per_motion"] = n_frames
    return result


def _f1(pr: dict[str, float]) -> float:
    p, r = pr["precision"], pr["recall"]
    return 2 * p * r / (p + r) if p + r else 0.0


def _summary(
    counts: dict[str, list[int]], ms: dict[str, list[float]], tri: list[float]
) -> dict[str, Any]:
    out: dict[str, Any] = {k: _pr(*v) for k, v in counts.items()}
    out["triangulation_error_median_mm"] = float(np.median(tri)) if tri else None
    out["ms_per_stereo_pair"] = {k: float(np.median(v)) if v else None for k, v in ms.items()}
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8, help="frames per motion")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--motions", nargs="*", default=list(MOTIONS), choices=MOTIONS)
    ap.add_argument("--tol-px", type=float, default=2.0, help="detection-to-truth tolerance")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = run(tuple(args.motions), args.frames, args.seed, args.tol_px)
    o = res["overall"]
    print(
        f"# {res['data_source']}: {args.frames} frames x {len(args.motions)} motions, "
        f"{time.perf_counter() - t0:.1f} s"
    )
    for m in (*args.motions, "overall"):
        r = res[m]
        print(
            f"# {m:15s} det P/R {r['detection']['precision']:.3f}/{r['detection']['recall']:.3f}"
            f"  tri {r['triangulation_error_median_mm']:.2f} mm"
            + "".join(
                f"  {k} {r[k]['precision']:.3f}/{r[k]['recall']:.3f}"
                for k in ("eq1_wta", "eq2_wta", "eq2_optimal", "eq2_wta_paper_sigma_d")
            )
            + f"  total {r['ms_per_stereo_pair']['total']:.1f} ms"
        )
    print(f"# ms per stage (overall median): {o['ms_per_stereo_pair']}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
