"""Offline mocap benchmark: smoothing against the causal filter, gap filling, many takes at once.

Accuracy (pinned to one core). For every motion of ``TEST_MOTIONS`` and every seed of
``TEST_SEEDS`` (``benchmarks/seeds.py``: no setting was chosen on them) a take is rendered
with ``synth`` and tracked by ``dotglove.offline.track_take`` exactly as ``dotglove track``
runs it (causal pass, then the smoothing pass), and so are takes of the ``random`` motion
with a 0.3 s occlusion (frames blanked: the hand out of view). ``causal`` is scored from
``poses_causal.jsonl``, ``smooth`` from the smoothed ``poses.jsonl``, each over its frames
with a pose, pooled over all takes (fingertip errors over frames × 5 tips [mm], joint
errors over frames × 20 joints [deg]); ``filled`` over the frames the smoother filled,
with the causal result of the same frames beside it (its prediction, where it had one).

Many takes (two cores: this part unpins itself). Eight rendered takes on disk
(``--batch-frames`` each) are tracked one at a time (``dotglove.batch.run_job`` without a
lane: a cold child process per take, start-up included, as ``dotglove track`` runs) for
the sum of single-take wall times, then all eight by ``run_batch`` with two jobs, then
through a Dask ``LocalCluster`` of two single-threaded workers (its start-up not timed),
each ``--batch-repeats`` times (local first: a closed cluster slows the batches after it).
``speedup`` = sum of single-take times / median wall time. In a batch each take's child
is forked from a warm lane (``dotglove.lanes``: the imports paid once per lane, inside the
batch's wall time) and runs one thread (``Job.two_stage``); alone it runs two, as
``dotglove track`` does. ``cpu_projected_speedup`` puts the batch children's CPU times
(from their fork) on two lanes: what two idle cores would give, lane start-up aside.
Timings on a shared machine are contended: read them as provisional.

Last line: one JSON object with ``causal``, ``smooth`` (``tip_mm_median``, ``tip_mm_p95``,
``joint_deg_median``, ``joint_deg_p95``), ``reduction`` (1 − smooth / causal of the p95s),
``filled``, ``per_take``, ``batch`` (``speedup``, ``dask_speedup``, the times) and the
targets.

Usage: ``python benchmarks/offline_bench.py [--frames 90] [--batch-frames 90]
[--motions a,b] [--seeds 101,102,103] [--skip-batch | --only-batch]``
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
from capture import Take, write_take
from dotglove.batch import Job, run_batch, run_job
from dotglove.evaluate import pose_errors
from dotglove.formats import read_poses
from dotglove.offline import track_take
from handmodel import load_glove, load_hand
from synth import record

OCCLUSION_S = 0.3


def _occluded(take: Take, start: int, n: int) -> Take:
    frames = list(take.iter_frames())
    black = np.zeros_like(frames[0][0])
    left = [black if start <= i < start + n else f[0] for i, f in enumerate(frames)]
    right = [black if start <= i < start + n else f[1] for i, f in enumerate(frames)]
    return Take.from_arrays(take.rig, left, right, take.fps, take.truth, take.meta)


def _q(records) -> np.ndarray:
    q = np.full((len(records), 27), np.nan)
    for i, r in enumerate(records):
        if r.q is not None:
            q[i] = r.q
    return q


def _figures(hand, q, q_true) -> dict[str, float | int | None]:
    e = pose_errors(hand, q, q_true)
    return {
        "tip_mm_median": e["fingertip_mm"]["median"],
        "tip_mm_p95": e["fingertip_mm"]["p95"],
        "joint_deg_median": e["joint_deg"]["median"],
        "joint_deg_p95": e["joint_deg"]["p95"],
        "frames_posed": e["frames_posed"],
    }


def accuracy(args: argparse.Namespace, scratch: Path) -> dict:
    hand, glove = load_hand(), load_glove()
    takes = [(m, s, None) for m in args.motions for s in args.seeds]
    n_blank = round(OCCLUSION_S * 30.0)
    takes += [("random", s, (args.frames // 2, n_blank)) for s in args.seeds]
    pooled: dict[str, list] = {
        k: [] for k in ("causal", "smooth", "truth", "filled_s", "filled_c", "filled_t")
    }
    per_take, refits, seconds = {}, 0, 0.0
    for motion, seed, occlusion in takes:
        name = f"{motion}_{seed}" + ("_occluded" if occlusion else "")
        take = record(motion, args.frames, seed=seed)
        if occlusion:
            take = _occluded(take, *occlusion)
        out = scratch / name
        t0 = time.perf_counter()
        summary = track_take(take, out, hand=hand, glove=glove, progress=False, exports=False)
        seconds += time.perf_counter() - t0
        refits += summary.smoothing["refitted"]
        _, smooth = read_poses(out / "poses.jsonl")
        _, causal = read_poses(out / "poses_causal.jsonl")
        qs, qc, qt = _q(smooth), _q(causal), take.truth.q
        filled = np.array([r.status == "filled" for r in smooth])
        pooled["causal"].append(qc)
        pooled["smooth"].append(qs)
        pooled["truth"].append(qt)
        pooled["filled_s"].append(qs[filled])
        pooled["filled_c"].append(qc[filled])
        pooled["filled_t"].append(qt[filled])
        per_take[name] = {
            "causal": _figures(hand, qc, qt),
            "smooth": _figures(hand, qs, qt),
            "filled_frames": int(filled.sum()),
            "statuses": summary.statuses,
        }
        if filled.any():
            per_take[name]["filled"] = _figures(hand, qs[filled], qt[filled])
        print(name, json.dumps(per_take[name]), file=sys.stderr)
    T = np.concatenate(pooled["truth"])
    causal = _figures(hand, np.concatenate(pooled["causal"]), T)
    smooth = _figures(hand, np.concatenate(pooled["smooth"]), T)
    Tf = np.concatenate(pooled["filled_t"])
    filled = {
        "frames": len(Tf),
        "smooth": _figures(hand, np.concatenate(pooled["filled_s"]), Tf),
        "causal": _figures(hand, np.concatenate(pooled["filled_c"]), Tf),
    }
    reduction = {k: round(1.0 - smooth[k] / causal[k], 4) for k in ("tip_mm_p95", "joint_deg_p95")}
    return {
        "causal": causal,
        "smooth": smooth,
        "reduction": reduction,
        "filled": filled,
        "refitted_frames": refits,
        "frames": len(T),
        "takes": len(takes),
        "track_and_smooth_s": round(seconds, 1),
        "per_take": per_take,
    }


def batch(args: argparse.Namespace, scratch: Path) -> dict:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))  # children use every core
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    motions = [*TEST_MOTIONS, *TEST_MOTIONS][:8]
    paths = []
    for k, motion in enumerate(motions):
        seed = TEST_SEEDS[k % len(TEST_SEEDS)]
        path = scratch / "takes" / f"{motion}_{seed}_{k}"
        take = record(motion, args.batch_frames, seed=seed)
        write_take(path, take.iter_frames(), take.rig, take.fps, truth=take.truth)
        paths.append(str(path))
    single, single_cpu = [], []
    for k, p in enumerate(paths):
        row = run_job(Job(p, str(scratch / "single" / str(k)), options={}))
        if row.result != "ok":
            raise SystemExit(f"single-take run failed: {row.message}")
        single.append(row.wall_s)
        single_cpu.append(row.cpu_s)
    from distributed import LocalCluster

    walls, dask_walls, starts = [], [], []
    rows: list = []
    dask_rows: list = []
    # The local batches first, then the Dask ones, ``--batch-repeats`` times each; the
    # medians are reported. Not alternated: after a LocalCluster in this process has
    # closed, the next local batch took 36 s instead of 27-29 s (2026-12-22, quiet
    # machine; three local batches in a row without a cluster: 28.9, 27.8, 26.7 s).
    for r in range(args.batch_repeats):
        t0 = time.perf_counter()
        rows = run_batch(paths, scratch / f"local_{r}", jobs=2)
        walls.append(time.perf_counter() - t0)
    for r in range(args.batch_repeats):
        t0 = time.perf_counter()
        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            starts.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            dask_rows = run_batch(paths, scratch / f"dask_{r}", scheduler=cluster.scheduler_address)
            dask_walls.append(time.perf_counter() - t0)
    total = sum(single)
    wall, dask_wall, start_s = (float(np.median(v)) for v in (walls, dask_walls, starts))
    # What two idle cores would give: the children's CPU times put on two lanes in the
    # order the batch submits them (each to the first free lane).
    lanes = [0.0, 0.0]
    for c in (r.cpu_s for r in rows):
        lanes[lanes.index(min(lanes))] += c
    return {
        "takes": len(paths),
        "frames_per_take": args.batch_frames,
        "cores": cores,
        "jobs": 2,
        "single_take_s": [round(s, 2) for s in single],
        "sum_single_s": round(total, 2),
        "repeats": args.batch_repeats,
        "wall_s": round(wall, 2),
        "wall_s_runs": [round(w, 2) for w in walls],
        "speedup": round(total / wall, 3),
        "dask_workers": 2,
        "dask_cluster_start_s": round(start_s, 2),
        "dask_wall_s": round(dask_wall, 2),
        "dask_wall_s_runs": [round(w, 2) for w in dask_walls],
        "dask_speedup": round(total / dask_wall, 3),
        "all_ok": all(r.result == "ok" for r in rows + dask_rows),
        "single_take_cpu_s": [round(c, 2) for c in single_cpu],
        "batch_cpu_s": round(sum(r.cpu_s for r in rows), 2),
        "dask_cpu_s": round(sum(r.cpu_s for r in dask_rows), 2),
        "cpu_projected_speedup": round(sum(single_cpu) / max(lanes), 3),
        "session_cpu_share": _cpu_share(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def _cpu_share() -> dict[str, float]:
    """CPU this session gets: a spin loop's CPU / wall time, alone and two at once (on a
    quiet two-core machine: about 1.0, and 1.0 each)."""
    import subprocess

    code = (
        "import time\nt=time.perf_counter();c=time.process_time()\nx=0\n"
        "for i in range(5_000_000): x+=i\n"
        "print((time.process_time()-c)/(time.perf_counter()-t))"
    )
    one = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout)
    procs = [
        subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    two = [float(p.communicate()[0]) for p in procs]
    return {"one_process": round(one, 3), "two_processes_total": round(sum(two), 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--batch-frames", type=int, default=90)
    ap.add_argument("--batch-repeats", type=int, default=3, help="local and Dask batches each")
    ap.add_argument("--motions", default=",".join(TEST_MOTIONS))
    ap.add_argument("--seeds", default=",".join(str(s) for s in TEST_SEEDS))
    ap.add_argument("--skip-batch", action="store_true")
    ap.add_argument("--only-batch", action="store_true", help="the batch part alone")
    args = ap.parse_args()
    args.motions = args.motions.split(",")
    args.seeds = [int(s) for s in args.seeds.split(",")]
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # accuracy: one core
    out: dict = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
        "motions": args.motions,
        "seeds": args.seeds,
        "frames_per_take": args.frames,
        "occlusion_s": OCCLUSION_S,
    }
    with tempfile.TemporaryDirectory(prefix="offline_bench_") as tmp:
        scratch = Path(tmp)
        if not args.only_batch:
            out.update(accuracy(args, scratch))
        if not args.skip_batch:
            out["batch"] = batch(args, scratch)
    out["targets"] = {}
    if not args.only_batch:
        out["targets"] = _accuracy_targets(out)
    if "batch" in out:
        out["targets"]["batch_speedup_ge_1.6"] = out["batch"]["speedup"] >= 1.6
        out["targets"]["dask_speedup_ge_1.6"] = out["batch"]["dask_speedup"] >= 1.6
    print(json.dumps(out))


def _accuracy_targets(out: dict) -> dict[str, bool]:
    c, s = out["causal"], out["smooth"]
    return {
        "tip_p95_down_30pct": out["reduction"]["tip_mm_p95"] >= 0.30,
        "joint_p95_down_30pct": out["reduction"]["joint_deg_p95"] >= 0.30,
        "tip_median_no_worse": s["tip_mm_median"] <= c["tip_mm_median"],
        "joint_median_no_worse": s["joint_deg_median"] <= c["joint_deg_median"],
        "filled_tip_median_le_5mm": (out["filled"]["smooth"]["tip_mm_median"] or 99) <= 5.0,
    }


if __name__ == "__main__":
    main()
