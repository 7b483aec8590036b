"""Real recordings in the loop: the hand model on real motion, the vision on real scenes.

Reads the three small real recordings of ``shared/data/real`` (README, "Real recordings";
``--data`` or ``DOTGLOVE_REAL_DATA`` elsewhere) and pins itself to one core.

**Scenes** (no glove in them). The real bare-hand videos (handpose3d, 378 frames) and the
STB pair (one frame, processed ``--stb-repeats`` times as a still sequence) are imported as
takes with their own calibrations and tracked frame by frame with the full pipeline, in
the same process and interleaved with rendered glove frames (``synth``, the default rig
and black background, the ``TEST_SEEDS``), so that both see the same machine. Counted:
frames reporting a hand (status ``ok`` or ``predicted``: must be none), the dot candidates
each scene yields (2D per image, triangulated, labelled; after the pipeline's glove-presence
screen, and of the detector alone on 20 frames with the screen's most hue classes there:
``dots_2d_per_image_unscreened``, ``screen_hue_classes_max``), ``rig check``'s verdicts, and
wall and CPU time per frame, each scene against the glove frames interleaved with its own
(``*_ratio_to_glove``). Then the same glove motion is rendered through the STB rig twice —
on black and with the real STB frames behind it (``synth`` ``background="real"``) — and
tracked and scored (the real one also without the two-gloves check): what a real
background's false dots do.

**Hand model**. STB's 21 keypoints (a left hand: fitted mirrored) and the 13 glove markers
of the Qualisys recording are fitted with the project's tracker after the baseline
calibration of :mod:`dotglove.markerfit` (one hand size on a grid, offsets by
alternation) on one part of each recording, and evaluated on the rest: STB calibrates on
frames 750–1499 (every 5th) and is evaluated on 0–749; Qualisys calibrates on the first
20 s (every 10th frame) and is evaluated on the last 40 s. Reported per keypoint / marker
on the held-back frames fitted ``ok``: residual median and p95, the share of frames with a
joint within 0.5° of a limit (and which), the segment lengths, how the thumb tip's gaps
are bridged (real gaps counted; artificial gaps of the same lengths, where the marker was
seen, measure the bridged position's error) and STB's label jitter (see
:func:`label_jitter_mm`).

Last line: one JSON object with ``stb.keypoint_mm_median``, ``stb.keypoint_mm_p95``,
``stb.frames_at_limit_share``, ``qualisys.marker_mm_median``, ``qualisys.marker_mm_p95``,
``qualisys.gap_frames_bridged``, ``qualisys.frames_at_limit_share``,
``scenes.frames_with_hand`` and ``scenes.ms_per_frame`` (the slower scene's median wall
time per frame).

Usage: ``python benchmarks/real_bench.py [--data DIR] [--work DIR] [--figure PNG]
[--quick]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import itertools

from benchmarks.pipeline_bench import Tally, _pr, score, track
from benchmarks.seeds import TEST_SEEDS
from capture import MarkerRecording, check_rig, read_markers, read_take
from dotglove.calibration import _dots_of_image
from dotglove.imports import import_take
from dotglove.markerfit import (
    MarkerFit,
    calibrate,
    fit_recording,
    glove_marker_set,
    stb_marker_set,
)
from dotglove.pipeline import Pipeline, PipelineOptions
from handmodel import DIGITS, load_glove, load_hand
from handmodel.hand import digit_links
from identify import (
    SCREEN_MIN_HUE_CLASSES,
    ExtractParams,
    extract_dots,
    hue_classes_in_view,
    white_balance_gains,
)
from synth import RenderOptions, record

#: The 13 glove markers of the Qualisys recording (the others are on arm, back, object).
QUALISYS_GLOVE = (
    "hand_top",
    "hand_left",
    "hand_right",
    *(f"{d}_{k}" for d in DIGITS for k in ("middle", "tip")),
)
#: The handpose3d calibration is in board units the files do not state: 40 mm, from the
#: scene (a tenkeyless keyboard, about 36 × 13 cm, measures 9.2 × 3.1 units; the mouse
#: pad 8.9 × 5.7 units): good to about ±10 %.
ROOM_UNIT_M = 0.040
HAND_STATUSES = ("ok", "predicted")


def _find_data(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    if os.environ.get("DOTGLOVE_REAL_DATA"):
        return Path(os.environ["DOTGLOVE_REAL_DATA"])
    for parent in Path(__file__).resolve().parents:
        if (parent / "shared" / "data" / "real").is_dir():
            return parent / "shared" / "data" / "real"
    sys.exit("real_bench: no shared/data/real found; give --data")


def _r(x: float, digits: int = 3) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), digits)


# --------------------------------------------------------------------------- scenes


def scene_takes(data: Path, work: Path) -> dict[str, object]:
    """The two real scenes as takes (imported once into ``work``)."""
    stb, room = work / "stb_pair", work / "room"
    folder = data / "stb_b1counting"
    if not stb.exists():
        import_take(
            stb,
            folder / "camera_params.json",
            folder / "BB_left_0.png",
            folder / "BB_right_0.png",
            source="STB B1Counting frame 0",
        )
    media = data / "handpose3d_stereo" / "media"
    if not room.exists():
        import_take(
            room,
            data / "handpose3d_stereo" / "camera_parameters",
            media / "cam0_test.mp4",
            media / "cam1_test.mp4",
            unit_m=ROOM_UNIT_M,
            source="TemugeB/handpose3d",
        )
    return {"stb_pair": read_take(stb), "room": read_take(room)}


def run_scenes(takes: dict, glove_takes: list, stb_repeats: int) -> dict:
    """Track every scene frame, interleaved with rendered glove frames; time both."""
    hand, glove = load_hand(), load_glove()
    pipes = {name: Pipeline(t.rig, hand=hand, glove=glove, fps=t.fps) for name, t in takes.items()}
    ref = Pipeline(glove_takes[0].rig, hand=hand, glove=glove, fps=glove_takes[0].fps)
    glove_frames = [(t, i) for t in glove_takes for i in range(t.n_frames)]
    out: dict[str, dict] = {}
    ref_wall: dict[str, list[float]] = {}
    ref_cpu: dict[str, list[float]] = {}
    g = 0
    for name, take in takes.items():
        n = stb_repeats if take.n_frames == 1 else take.n_frames
        stats = {"status": {}, "wall": [], "cpu": [], "d2": [], "d3": [], "lab": []}
        ref_wall[name], ref_cpu[name] = [], []
        pipe = pipes[name]
        for i in range(n):
            left, right = take.frame(i % take.n_frames)
            t0, c0 = time.perf_counter(), time.process_time()
            res = pipe.process(left, right, frame=i, time_s=i / take.fps)
            stats["wall"].append((time.perf_counter() - t0) * 1e3)
            stats["cpu"].append((time.process_time() - c0) * 1e3)
            stats["status"][res.status] = stats["status"].get(res.status, 0) + 1
            stats["d2"].append(0.5 * (len(res.uv_left_px) + len(res.uv_right_px)))
            stats["d3"].append(len(res.dots))
            stats["lab"].append(int(np.count_nonzero(res.scratch_id >= 0)))
            # one rendered glove frame after each scene frame, on the same core
            gt, gi = glove_frames[g % len(glove_frames)]
            if gi == 0:
                ref.reset()
            gl, gr = gt.frame(gi)
            t0, c0 = time.perf_counter(), time.process_time()
            ref.process(gl, gr, frame=gi, time_s=gi / gt.fps)
            ref_wall[name].append((time.perf_counter() - t0) * 1e3)
            ref_cpu[name].append((time.process_time() - c0) * 1e3)
            g += 1
        check = check_rig(take, _dots_of_image, max_frames=10)
        # what the pipeline's presence screen saves: the detector alone on up to 20 frames
        sample = np.unique(np.linspace(0, take.n_frames - 1, 20).astype(int))
        images = [im for i in sample for im in take.frame(int(i))]
        unscreened = [len(extract_dots(im, ExtractParams())) for im in images]
        classes = [hue_classes_in_view(im, white_balance_gains(im)) for im in images]
        out[name] = {
            "frames": n,
            "statuses": stats["status"],
            "frames_with_hand": sum(stats["status"].get(s, 0) for s in HAND_STATUSES),
            "ms_wall_median": _r(np.median(stats["wall"]), 2),
            "ms_cpu_median": _r(np.median(stats["cpu"]), 2),
            "dots_2d_per_image": _r(np.mean(stats["d2"]), 1),
            "dots_3d_per_frame": _r(np.mean(stats["d3"]), 1),
            "eq2_labels_per_frame": _r(np.mean(stats["lab"]), 2),
            "dots_2d_per_image_unscreened": _r(np.mean(unscreened), 1),
            "screen_hue_classes_max": int(max(classes)),
            "screen_min_hue_classes": SCREEN_MIN_HUE_CLASSES,
            "rig_check": {
                "verdict": check.verdict,
                "median_px": _r(check.median_px),
                "matches": check.n_matches,
                "chance_matches": check.chance_matches,
                "chance_median_px": _r(check.chance_median_px),
            },
        }
    # Each scene against the glove frames interleaved with its own frames: the machine is
    # shared, and a burst of load during the 30 STB frames must not count against them.
    for name in takes:
        ref_w, ref_c = np.median(ref_wall[name]), np.median(ref_cpu[name])
        out[name]["glove_ms_wall_median"] = _r(ref_w, 2)
        out[name]["glove_ms_cpu_median"] = _r(ref_c, 2)
        out[name]["wall_ratio_to_glove"] = _r(out[name]["ms_wall_median"] / ref_w, 2)
        out[name]["cpu_ratio_to_glove"] = _r(out[name]["ms_cpu_median"] / ref_c, 2)
    ref_stats = {
        "ms_wall_median": _r(np.median(np.concatenate(list(ref_wall.values()))), 2),
        "ms_cpu_median": _r(np.median(np.concatenate(list(ref_cpu.values()))), 2),
    }
    return {"scenes": out, "rendered_glove": ref_stats}


def run_composite(stb_take_path: Path, rig, frames: int, seed: int) -> dict:
    """One glove motion through the STB rig, on black and over the real STB frames.

    Over the real frames also without the pipeline's two-gloves check
    (``max_unexplained_share`` = 1): the fabric's chance dots lie off the fitted hand
    (about 1 600 of an image's 2 100), so with the check every frame is lost.
    """
    hand, glove = load_hand(), load_glove()
    out = {}
    real = RenderOptions(seed=seed, background="real", background_take=str(stb_take_path))
    takes = {}
    for name, opt, pipe in (
        ("black", RenderOptions(seed=seed), None),
        ("real_stb", real, None),
        ("real_stb_no_two_glove_check", real, PipelineOptions(max_unexplained_share=1.0)),
    ):
        if opt not in takes:
            takes[opt] = record("grasp_sequence", frames, seed=seed, options=opt, rig=rig)
        take = takes[opt]
        tally = Tally()
        results, _, _ = track(take, hand, glove, pipe)
        score(take, hand, glove, results, tally, {"merged": "model_id"})
        labels = _pr(tally.labels["merged"])
        tips = np.concatenate(tally.tip_err) if tally.tip_err else np.zeros(0)
        out[name] = {
            "precision": labels["precision"],
            "recall_visible": labels["recall_visible"],
            "tip_mm_median": _r(np.median(tips), 2) if tips.size else None,
            "tip_mm_p95": _r(np.percentile(tips, 95), 2) if tips.size else None,
            "wrong_digit_frames": tally.positives,
            "ok_share": _r(tally.ok / max(tally.frames, 1), 3),
        }
    return out


# --------------------------------------------------------------------------- hand model


def label_jitter_mm(rec) -> dict[str, float]:
    """STB's label noise per keypoint (3D RMS) [mm], and why it is estimated in time.

    * ``bone_length_std``: the spread of each bone's length over the sequence. STB's
      keypoints come out of a fitted skeleton — every bone keeps its length to 1 µm
      (the index: 34.000 / 22.000 / 20.000 mm) and the palm points are rigid — so the
      labels' noise is in the joint angles, not along the bones, and this is ~0.
    * ``time``: the second difference ``x[t+1] − 2x[t] + x[t−1]`` of white noise of σ
      per axis has variance 6σ² per axis, so its squared norm has median 6σ² · 2.366
      (χ²₃); σ_3D = √3 σ. Real motion adds to it, so it is an upper bound, and a close
      one when ``ratio`` — median |Δ²x| / median |Δx| — is near √3 ≈ 1.73, its value for
      pure noise (for smooth motion sampled fast it is near 0).
    """
    p = {n: rec.xyz_m[:, i] * 1e3 for i, n in enumerate(rec.names)}
    bones = []
    for d in ("little", "ring", "middle", "index"):
        bones += list(itertools.pairwise([f"{d}_{j}" for j in ("mcp", "pip", "dip", "tip")]))
    bones += list(itertools.pairwise(["thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip"]))
    stds = [np.std(np.linalg.norm(p[a] - p[b], axis=1)) for a, b in bones]
    x = rec.xyz_m * 1e3
    d1 = np.linalg.norm(np.diff(x, axis=0), axis=2)
    d2 = np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=2)
    sigma_axis = np.sqrt(np.median(d2**2) / (6.0 * 2.366))
    return {
        "bone_length_std": round(float(np.max(stds)), 4),
        "time": round(float(np.sqrt(3.0) * sigma_axis), 2),
        "ratio": round(float(np.median(d2) / np.median(d1)), 2),
    }


def _fit_stats(fit: MarkerFit) -> dict:
    ok = fit.ok
    r = fit.residual_m[ok] * 1e3
    lim = fit.at_limit[ok]
    per = {
        n: {"median": _r(np.nanmedian(r[:, m]), 2), "p95": _r(np.nanpercentile(r[:, m], 95), 2)}
        for m, n in enumerate(fit.names)
        if np.isfinite(r[:, m]).any()
    }
    frame_max = np.nanmax(np.where(np.isfinite(r), r, -np.inf), axis=1)
    return {
        "frames": len(fit.status),
        "frames_ok": int(ok.sum()),
        "mm_median": _r(np.nanmedian(r), 2),
        "mm_p95": _r(np.nanpercentile(r, 95), 2),
        "ok_frames_over_10mm": int(np.count_nonzero(frame_max > 10.0)),
        "frame_max_mm_max": _r(np.max(frame_max), 1),
        "frames_at_limit_share": _r(lim.any(axis=1).mean(), 3),
        "joints_at_limit_share": {
            j: _r(lim[:, k].mean(), 3)
            for k, j in enumerate(fit.joint_names)
            if lim[:, k].mean() > 0.02
        },
        "per_marker": per,
    }


def _segments(hand) -> dict[str, list[float]]:
    return {d: [round(x * 1e3, 1) for x in hand.dims.phalanx_lengths(d)] for d in DIGITS}


def run_stb(data: Path, quick: bool) -> tuple[dict, tuple]:
    rec = read_markers(data / "stb_b1counting" / "B1Counting_BB.mat").mirrored()
    cal = rec.frames(750, 1500, 15 if quick else 5)
    held = rec.frames(0, 250 if quick else 750)
    lengths = [0.16] if quick else [0.15, 0.16, 0.17, 0.18]
    c = calibrate(stb_marker_set, cal, lengths_m=lengths, rounds=2 if quick else 4)
    hand = load_hand(dims=c.dims)
    fit = fit_recording(hand, c.markers, held)
    p = {n: rec.xyz_m[:, i] * 1e3 for i, n in enumerate(rec.names)}
    data_lengths = {}
    for d in DIGITS:
        chain = (
            ["thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip"]
            if d == "thumb"
            else [f"{d}_{j}" for j in ("mcp", "pip", "dip", "tip")]
        )
        data_lengths[d] = [
            round(float(np.median(np.linalg.norm(p[a] - p[b], axis=1))), 1)
            for a, b in itertools.pairwise(chain)
        ]
    out = {
        **_fit_stats(fit),
        "hand_length_mm": round(c.dims.length_m * 1e3, 1),
        "calibration_grid": [(round(L * 1e3), _r(m, 2)) for L, m in c.grid],
        "segments_model_mm": _segments(hand),
        "segments_data_mm": data_lengths,
        "label_jitter_mm": label_jitter_mm(rec),
    }
    return out, (rec, hand, c, fit)


def _artificial_gaps(rec, name: str, held_start: int, shift: int) -> np.ndarray:
    """Frames (of ``rec``) where ``name`` is hidden: its real gaps shifted by ``shift``
    frames, kept where the marker was seen throughout and inside the held-back part."""
    seen = rec.seen[:, rec.index(name)]
    hide = np.zeros(rec.n_frames, dtype=bool)
    for a, n in rec.gaps(name):
        b = a + shift
        if b >= held_start and b + n <= rec.n_frames and seen[b : b + n].all():
            hide[b : b + n] = True
    return hide


def run_qualisys(data: Path, quick: bool) -> tuple[dict, tuple]:
    rec = read_markers(data / "qualisys_glove" / "recording.tsv").select(QUALISYS_GLOVE)
    held_start = 2000
    cal = rec.frames(0, held_start, 40 if quick else 10)
    lengths = [0.19] if quick else [0.17, 0.18, 0.19, 0.20]
    options = ("proximal",) if quick else ("proximal", "middle")
    tried = {}
    for on in options:
        tried[on] = calibrate(
            lambda h, on=on: glove_marker_set(h, on),
            cal,
            lengths_m=lengths,
            rounds=2 if quick else 5,
        )
    middle_on = min(tried, key=lambda k: tried[k].residual_mm)
    c = tried[middle_on]
    hand = load_hand(dims=c.dims)
    stop = held_start + (600 if quick else 4000)
    held = rec.frames(held_start, stop)
    fit = fit_recording(hand, c.markers, held)
    tip = held.index("thumb_tip")
    gap = ~held.seen[:, tip]
    # artificial gaps where the thumb tip was seen: how far off is the bridged position?
    hide = _artificial_gaps(rec, "thumb_tip", held_start, 100)[held_start:stop]
    xyz = np.array(held.xyz_m)
    xyz[hide, tip] = np.nan
    hidden = MarkerRecording(held.names, xyz, held.fps, held.frame, held.source)
    fit_h = fit_recording(hand, c.markers, hidden)
    ok_h = fit_h.ok & hide
    err = np.linalg.norm(fit_h.model_m[ok_h, tip] - held.xyz_m[ok_h, tip], axis=1) * 1e3
    out = {
        **_fit_stats(fit),
        "hand_length_mm": round(c.dims.length_m * 1e3, 1),
        "middle_markers_on": middle_on,
        "calibration_residual_mm": {k: _r(v.residual_mm, 3) for k, v in tried.items()},
        "calibration_grid": [(round(L * 1e3), _r(m, 2)) for L, m in c.grid],
        "segments_model_mm": _segments(hand),
        "thumb_tip_gap_frames": int(gap.sum()),
        "gap_frames_bridged": int(np.count_nonzero(gap & fit.ok)),
        "bridged_thumb_tip_mm": {
            "frames": int(ok_h.sum()),
            "median": _r(np.median(err), 2) if err.size else None,
            "p95": _r(np.percentile(err, 95), 2) if err.size else None,
        },
    }
    return out, (held, hand, c, fit)


# --------------------------------------------------------------------------- figure


def write_figure(path: Path, data: Path, stb: tuple, qual: tuple) -> None:
    """The fitted hands over the data: STB frame 0 (held back) and a Qualisys frame."""
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from capture import read_stb_camera_params
    from handmodel import SKIN_LINKS

    def skeleton(hand, q):
        T = hand.placements(q, (*SKIN_LINKS, *(f"{d}_tip" for d in DIGITS)))
        chains = []
        for d in DIGITS:
            pts = [T["palm"].translation]
            pts += [T[lk].translation for lk in digit_links(d)]
            pts.append(T[f"{d}_tip"].translation)
            chains.append(np.array(pts))
        return chains

    fig = plt.figure(figsize=(12, 5.2))
    # STB: the left image of frame 0, keypoints and the fitted hand (mirrored back)
    rec, hand, _, fit = stb
    rig = read_stb_camera_params(data / "stb_b1counting" / "camera_params.json")
    img = cv2.imread(str(data / "stb_b1counting" / "BB_left_0.png"))[:, :, ::-1]
    ax = fig.add_subplot(1, 2, 1)
    ax.imshow(img)
    flip = np.array([-1.0, 1.0, 1.0])
    for chain in skeleton(hand, fit.q[0]):
        uv = rig.project(chain * flip, "left")
        ax.plot(uv[:, 0], uv[:, 1], "-", color="#ffd400", lw=2)
    uv = rig.project(rec.xyz_m[0] * flip, "left")
    ax.plot(
        uv[:, 0], uv[:, 1], "o", mfc="none", mec="#00e0ff", ms=7, mew=1.5, label="STB keypoints"
    )
    uvm = rig.project(fit.model_m[0] * flip, "left")
    ax.plot(uvm[:, 0], uvm[:, 1], "+", color="#ff3050", ms=7, mew=1.5, label="fitted keypoints")
    r0 = np.nanmedian(fit.residual_m[0]) * 1e3
    ax.set_xlim(330, 570)
    ax.set_ylim(420, 150)
    ax.set_title(f"STB B1Counting frame 0 (held back): median {r0:.1f} mm", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    ax.axis("off")
    # Qualisys: a held-back frame in 3D
    held, hand, _, fit = qual
    f = int(np.flatnonzero(fit.ok)[len(np.flatnonzero(fit.ok)) // 2])
    ax = fig.add_subplot(1, 2, 2, projection="3d")
    for chain in skeleton(hand, fit.q[f]):
        ax.plot(*(chain * 1e3).T, "-", color="#d08000", lw=2)
    ax.plot(
        *(held.xyz_m[f] * 1e3).T, "o", mfc="none", mec="#0070c0", ms=7, label="Qualisys markers"
    )
    ax.plot(*(fit.model_m[f] * 1e3).T, "+", color="#d00030", ms=8, label="fitted markers")
    c = np.nanmean(held.xyz_m[f], axis=0) * 1e3
    for k, set_lim in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        set_lim(c[k] - 90, c[k] + 90)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    r = np.nanmedian(fit.residual_m[f]) * 1e3
    ax.set_title(f"Qualisys glove, held-back frame {2000 + f}: median {r:.1f} mm", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# --------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="the real recordings (shared/data/real)")
    ap.add_argument("--work", default=None, help="scratch folder for the imported takes")
    ap.add_argument("--figure", default=None, help="write the fitted-hand picture here (PNG)")
    ap.add_argument("--stb-repeats", type=int, default=30, help="times the STB pair is processed")
    ap.add_argument("--glove-frames", type=int, default=60, help="frames per rendered glove take")
    ap.add_argument("--quick", action="store_true", help="small calibrations (a smoke run)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    data = _find_data(args.data)
    work = Path(args.work or tempfile.mkdtemp(prefix="real_bench_"))
    work.mkdir(parents=True, exist_ok=True)
    report: dict = {}

    takes = scene_takes(data, work)
    glove_takes = [record("grasp_sequence", args.glove_frames, seed=s) for s in TEST_SEEDS[:2]]
    report.update(run_scenes(takes, glove_takes, args.stb_repeats))
    report["composite"] = run_composite(
        work / "stb_pair", takes["stb_pair"].rig, 20 if args.quick else 60, TEST_SEEDS[0]
    )
    stb, stb_fit = run_stb(data, args.quick)
    report["stb"] = stb
    qual, qual_fit = run_qualisys(data, args.quick)
    report["qualisys"] = qual
    if args.figure:
        write_figure(Path(args.figure), data, stb_fit, qual_fit)
    print(json.dumps(report, indent=1))
    scenes = report["scenes"]
    print(
        json.dumps(
            {
                "stb.keypoint_mm_median": stb["mm_median"],
                "stb.keypoint_mm_p95": stb["mm_p95"],
                "stb.frames_at_limit_share": stb["frames_at_limit_share"],
                "qualisys.marker_mm_median": qual["mm_median"],
                "qualisys.marker_mm_p95": qual["mm_p95"],
                "qualisys.gap_frames_bridged": qual["gap_frames_bridged"],
                "qualisys.frames_at_limit_share": qual["frames_at_limit_share"],
                "scenes.frames_with_hand": sum(s["frames_with_hand"] for s in scenes.values()),
                "scenes.ms_per_frame": max(s["ms_wall_median"] for s in scenes.values()),
            }
        )
    )


if __name__ == "__main__":
    main()
