"""Benchmark of the identify stage (method.md §2-§6) on takes rendered by ``synth``.

Renders one take per motion with the project's renderer (``synth.render.Renderer``,
default options: black background, 10 deg hue jitter, noise, defocus) at 30 fps, runs
extraction + stereo + data graph + identification on every frame and prints, as its last
line, one JSON object:

    {"overall": {...}, "open_palm": {...}, ..., "sigma_d_sweep": {...},
     "eq2_beats_eq1_every_motion": {...}, "min_neighbours_sweep": {...},
     "model_grouping": {...}, ...}

Each per-motion object (and ``overall``, pooled over all frames) holds ``eq1_wta``,
``eq2_wta``, ``eq2_optimal`` (eq. (2) at the recommended sigma_d), ``eq2_wta_paper_sigma_d``
(sigma_d = 200 mm), ``eq2_wta_unpruned`` (no score pruning) as ``{"precision",
"recall"}``; the dot ``detection`` precision / recall vs visible truth (both images
pooled); ``triangulation_error_median_mm``; ``ms_per_stereo_pair`` (median per stage and
``total``, recommended parameters); ``paper_extraction`` (detection and eq. (2) WTA with
``ExtractParams(recover_small_dots=False)``); ``previous_defaults_eq2_wta`` (that
extraction with sigma_d = 5 mm and no pruning: the package's defaults before tuning);
and ``funnel``, where the visible dots get lost (mean per frame).

Ground truth: the renderer's per-pixel dot-index images. A detection is dot t when the
index image at its rounded centroid is t and t is visible in that camera (one detection
per dot; further ones on the same dot are false). A 3-D dot's true id is the dot of its
left and right detections when they agree, else none. A label is correct when its model
id is that true id. Identification precision = correct / labelled; recall = correct /
dots visible in both cameras.

Run with ``taskset -c 0`` for the one-core timing.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

# run from a checkout without (re)installing: the repository root comes first
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import identify as idf
from benchmarks.seeds import TEST_SEEDS
from capture import StereoRig
from dotglove.pipeline import MODEL_GROUPINGS, PipelineOptions, model_graph_from_glove
from handmodel import load_glove, load_hand
from synth.motions import motion_q
from synth.render import Renderer, RenderOptions

MOTIONS = ("open_palm", "open_back", "wrist_rotation", "fist", "pinch")
SIGMA_D_SWEEP_M = (0.200, 0.020, 0.005, 0.002, 0.001, 0.0007, 0.0005, 0.0003, 0.0002)
MIN_NEIGHBOURS_SWEEP = (0, 2, 3, 4, 5)
PAPER_SIGMA_D_M = 0.200


# --------------------------------------------------------------------------- truth


def _dot_at(ids_img: np.ndarray, uv_px: np.ndarray) -> np.ndarray:
    """Dot index under each rounded centroid (-1 off the dots or off the image)."""
    out = np.full(len(uv_px), -1, dtype=np.int64)
    if len(uv_px) == 0:
        return out
    u = np.rint(uv_px).astype(np.int64)
    h, w = ids_img.shape
    ok = (u[:, 0] >= 0) & (u[:, 0] < w) & (u[:, 1] >= 0) & (u[:, 1] < h)
    out[ok] = ids_img[u[ok, 1], u[ok, 0]]
    return out


def _first_hits(dot: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Detections that are the first on a visible dot (one detection per dot)."""
    ok = dot >= 0
    ok[ok] = visible[dot[ok]]
    first = np.zeros(len(dot), dtype=bool)
    idx = np.flatnonzero(ok)
    _, where = np.unique(dot[idx], return_index=True)
    first[idx[where]] = True
    return first


# --------------------------------------------------------------------------- tallies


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
        "precision": round(correct / labelled, 4) if labelled else 0.0,
        "recall": round(correct / total, 4) if total else 0.0,
    }


def _f1(pr: dict[str, float]) -> float:
    p, r = pr["precision"], pr["recall"]
    return 2 * p * r / (p + r) if p + r else 0.0


def _detection(frame: Any, left: idf.Dots2D, right: idf.Dots2D, c: dict[str, list[int]]) -> None:
    hits = det = vis = 0
    for d2, ids_img, visible in (
        (left, frame.ids_left, frame.visible_left),
        (right, frame.ids_right, frame.visible_right),
    ):
        hits += int(_first_hits(_dot_at(ids_img, d2.uv_px), visible).sum())
        det += len(d2)
        vis += int(visible.sum())
    t = c.setdefault("detection", [0, 0, 0])
    t[0] += hits
    t[1] += det
    t[2] += vis


def run(motions: tuple[str, ...], n_frames: int, seed: int) -> dict[str, Any]:
    cv2.setNumThreads(1)
    d_th = 0.020
    hand, glove, rig = load_hand(), load_glove(), StereoRig.default()
    models = {g: model_graph_from_glove(glove, g, d_th) for g in MODEL_GROUPINGS}
    # §4 as the paper enrolls: the edges between fingers that the glove mask would delete
    models["side_pruned"] = model_graph_from_glove(glove, "side", d_th, prune_gaps_m=0.001)
    model = models[PipelineOptions().model_grouping]
    chosen = idf.IdentifyParams.recommended()
    variants = {
        "eq1_wta": idf.IdentifyParams(score="eq1"),
        "eq2_wta": chosen,
        "eq2_optimal": replace(chosen, assignment="optimal"),
        "eq2_wta_paper_sigma_d": idf.IdentifyParams(sigma_d_m=PAPER_SIGMA_D_M),
        "eq2_wta_unpruned": replace(chosen, prune_log_margin=None),
    }
    sweep = {f"{s * 1000:g}mm": replace(chosen, sigma_d_m=s) for s in SIGMA_D_SWEEP_M}
    mn_sweep = {str(k): replace(chosen, min_neighbours=k) for k in MIN_NEIGHBOURS_SWEEP}
    paper_extract = idf.ExtractParams(recover_small_dots=False)
    # this package's defaults before the tuning (same code path, same results)
    before = idf.IdentifyParams(sigma_d_m=0.005, prune_log_margin=None)
    result: dict[str, Any] = {}
    pooled: dict[str, Any] = {"counts": {}, "ms": {k: [] for k in idf.STAGES}, "tri": []}
    pooled_funnel: dict[str, list[float]] = {}
    sweep_counts: dict[str, dict[str, list[int]]] = {}
    grouping_counts: dict[str, dict[str, list[int]]] = {}
    mn_counts: dict[str, dict[str, list[int]]] = {}
    with Renderer(hand, glove, rig, RenderOptions(seed=seed)) as renderer:
        warm = renderer.render(motion_q(motions[0], 1, seed=seed, hand=hand, rig=rig)[0])
        idf.identify_stereo_pair(warm.left_bgr, warm.right_bgr, rig, model, chosen)
        for motion in motions:
            counts: dict[str, list[int]] = {}
            ms: dict[str, list[float]] = {k: [] for k in idf.STAGES}
            tri: list[float] = []
            funnel: dict[str, list[float]] = {}
            qs = motion_q(motion, n_frames, seed=seed, hand=hand, rig=rig)
            for f, q in enumerate(qs):
                fr = renderer.render(q, frame_index=f, ids=True)
                found = idf.identify_stereo_pair(fr.left_bgr, fr.right_bgr, rig, model, chosen)
                dots = found.dots
                graph = found.graph
                labels = found.labels
                t = found.ms
                for k in idf.STAGES:
                    ms[k].append(t[k])
                left, right = idf.extract_dots(fr.left_bgr), idf.extract_dots(fr.right_bgr)
                _detection(fr, left, right, counts)
                tl = _dot_at(fr.ids_left, dots.uv_left_px)
                tr = _dot_at(fr.ids_right, dots.uv_right_px)
                true_idx = np.where((tl == tr) & (tl >= 0), tl, -1)
                ok = true_idx >= 0
                err = dots.xyz_cam_m[ok] - fr.xyz_cam_m[true_idx[ok]]
                tri.extend((np.linalg.norm(err, axis=1) * 1000.0).tolist())
                true_id = np.where(ok, glove.ids[np.maximum(true_idx, 0)], -1)
                both = fr.visible_left & fr.visible_right
                n_both = int(both.sum())

                for name, params in variants.items():
                    lab = labels if params is chosen else idf.identify(graph, model, params)
                    _tally(counts, name, lab, true_id, n_both)
                sc = sweep_counts.setdefault(motion, {})
                _tally(
                    sc, "eq1_wta", idf.identify(graph, model, variants["eq1_wta"]), true_id, n_both
                )
                for name, params in sweep.items():
                    _tally(sc, name, idf.identify(graph, model, params), true_id, n_both)
                gc = grouping_counts.setdefault(motion, {})
                for g, m in models.items():
                    _tally(gc, g, idf.identify(graph, m, chosen), true_id, n_both)
                mc = mn_counts.setdefault(motion, {})
                for name, params in mn_sweep.items():
                    _tally(mc, name, idf.identify(graph, model, params), true_id, n_both)

                # the paper's extraction (no small-dot recovery), for comparison
                pl = idf.extract_dots(fr.left_bgr, paper_extract)
                pr_ = idf.extract_dots(fr.right_bgr, paper_extract)
                pc: dict[str, list[int]] = {}
                _detection(fr, pl, pr_, pc)
                c = counts.setdefault("paper_extraction_detection", [0, 0, 0])
                for i in range(3):
                    c[i] += pc["detection"][i]
                found = idf.identify_stereo_pair(
                    fr.left_bgr, fr.right_bgr, rig, model, chosen, extract_params=paper_extract
                )
                pdots = found.dots
                pgraph = found.graph
                plab = found.labels
                ptl = _dot_at(fr.ids_left, pdots.uv_left_px)
                ptr = _dot_at(fr.ids_right, pdots.uv_right_px)
                pidx = np.where((ptl == ptr) & (ptl >= 0), ptl, -1)
                pid = np.where(pidx >= 0, glove.ids[np.maximum(pidx, 0)], -1)
                _tally(counts, "paper_extraction_eq2_wta", plab, pid, n_both)
                _tally(
                    counts,
                    "previous_defaults_eq2_wta",
                    idf.identify(pgraph, model, before),
                    pid,
                    n_both,
                )

                # where visible dots get lost
                det_l = np.zeros(len(glove), bool)
                det_r = np.zeros(len(glove), bool)
                hl = _dot_at(fr.ids_left, left.uv_px)
                hr = _dot_at(fr.ids_right, right.uv_px)
                det_l[hl[_first_hits(hl, fr.visible_left)]] = True
                det_r[hr[_first_hits(hr, fr.visible_right)]] = True
                area = np.bincount(fr.ids_left[fr.ids_left >= 0], minlength=len(glove))
                missed = both & ~det_l
                correct = (labels.model_id == true_id) & (true_id >= 0)
                for k, v in (
                    ("visible_both", n_both),
                    ("detected_both", int((both & det_l & det_r).sum())),
                    ("triangulated_true", int(ok.sum())),
                    ("labelled_correct_eq2_wta", int(correct.sum())),
                    ("missed_left_with_area_lt_10px", int((missed & (area < 10)).sum())),
                    ("missed_left", int(missed.sum())),
                    ("stereo_pairs_without_truth", int((~ok).sum())),
                ):
                    funnel.setdefault(k, []).append(v)
                    pooled_funnel.setdefault(k, []).append(v)
            result[motion] = _summary(counts, ms, tri, funnel)
            for k, v in counts.items():
                pc = pooled["counts"].setdefault(k, [0, 0, 0])
                for i in range(3):
                    pc[i] += v[i]
            for k in idf.STAGES:
                pooled["ms"][k].extend(ms[k])
            pooled["tri"].extend(tri)
    result["overall"] = _summary(pooled["counts"], pooled["ms"], pooled["tri"], pooled_funnel)

    def per_motion(store: dict[str, dict[str, list[int]]], names: list[str]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in names:
            per = {m: _pr(*store[m][name]) for m in motions}
            tot = [sum(store[m][name][i] for m in motions) for i in range(3)]
            out[name] = {"overall": _pr(*tot), **per}
        return out

    sweep_out = per_motion(sweep_counts, ["eq1_wta", *sweep])
    result["sigma_d_sweep"] = sweep_out
    result["sigma_d_best_f1"] = max(sweep, key=lambda n: _f1(sweep_out[n]["overall"]))
    result["sigma_d_chosen_m"] = chosen.sigma_d_m
    result["min_neighbours_sweep"] = per_motion(mn_counts, list(mn_sweep))
    result["model_grouping"] = per_motion(grouping_counts, list(models))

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
    result["data_source"] = "synth.render.Renderer (default RenderOptions), synth.motions"
    result["n_frames_per_motion"] = n_frames
    return result


def _summary(
    counts: dict[str, list[int]],
    ms: dict[str, list[float]],
    tri: list[float],
    funnel: dict[str, list[float]],
) -> dict[str, Any]:
    out: dict[str, Any] = {k: _pr(*v) for k, v in counts.items()}
    out["triangulation_error_median_mm"] = round(float(np.median(tri)), 4) if tri else None
    out["ms_per_stereo_pair"] = {
        k: round(float(np.median(v)), 3) if v else None for k, v in ms.items()
    }
    out["funnel"] = {k: round(float(np.mean(v)), 1) for k, v in funnel.items()}
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30, help="frames per motion (30 fps)")
    ap.add_argument(
        "--seed",
        type=int,
        default=TEST_SEEDS[0],
        help="seed of the takes (default: the first test seed; σ_d and the other settings "
        "were chosen on tuning seed 0, see benchmarks/seeds.py)",
    )
    ap.add_argument("--motions", nargs="*", default=list(MOTIONS), choices=MOTIONS)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = run(tuple(args.motions), args.frames, args.seed)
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
