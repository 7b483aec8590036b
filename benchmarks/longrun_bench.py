"""Long-run benchmark: peak memory of tracking *and* exports, 3 000 against 30 000 frames.

A take of 30 000 rendered frames would take hours to render, so the benchmark renders a
short clip once (``--cycle`` frames of the ``random`` motion, seed from ``TEST_SEEDS``,
written as a PNG take) and plays it back and forth (ping-pong: 0 … K−1, K−2 … 1, 0 …),
so the motion stays continuous, for as many frames as asked. Each length runs in a fresh
child process pinned to one core, through ``dotglove.offline.track_take`` exactly as
``dotglove track`` runs it: every frame through the pipeline into ``poses.jsonl``, then
the NPZ, C3D and BVH exports streamed from that file. The child reports its peak
resident memory (``VmHWM``, which covers tracking and exports), its resident memory at
frame 100 and at the end of tracking, the frame rate (pipeline only) and statuses.

``--replay`` (for a contended machine, where the real pipeline runs at a few frames per
second): the pipeline runs for real over one ping-pong period of the clip (2K−2 frames,
every distinct frame and its successor), then each later frame gets that period's result
for the same clip frame, re-stamped with its own index and time, and reads no image.
Everything after the pipeline is real for every frame — the ``poses.jsonl`` line, the
tracking loop, the streamed exports of the whole file — so the exports' memory is
measured on the full length, and the pipeline's own state is the real one after a
period (its memory was flat on the 3 000-frame real run and at frame 11 345 of a real
30 000-frame run that did not finish: see the closing note of issue 23).

Last line: one JSON object with ``rss_mb_peak_3000``, ``rss_mb_peak_30000`` (peak RSS
[MB] of the whole run, tracking and exports), their ratio, and per length the details.

Usage: ``python benchmarks/longrun_bench.py [--frames 3000 30000] [--cycle 300] [--replay]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.seeds import TEST_SEEDS


def _status_mb(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class PingPong(Sequence):
    """``n`` frames read lazily from ``files``, played back and forth.

    With ``replay_after`` frames beyond that index are a black image (the replayed
    pipeline does not look at them).
    """

    def __init__(self, files: list[Path], n: int, replay_after: int | None = None) -> None:
        self.files, self.n, self.replay_after = files, n, replay_after
        self._blank = None

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):  # type: ignore[override]
        import cv2
        import numpy as np

        if self.replay_after is not None and i >= self.replay_after and i > 0:
            if self._blank is None:
                self._blank = np.zeros_like(self[0])
            return self._blank
        k = len(self.files)
        j = i % (2 * k - 2)
        img = cv2.imread(str(self.files[j if j < k else 2 * k - 2 - j]), cv2.IMREAD_COLOR)
        return img


def replaying_pipeline(period: int):
    """A Pipeline whose results repeat with ``period`` after the first period."""
    import dataclasses

    from dotglove.pipeline import Pipeline

    class Replay(Pipeline):
        cache: dict = {}  # noqa: RUF012 (one pipeline per process)

        # the offline path's stage 2 (stage 1 sees black images beyond the period)
        def process_extracted(self, extracted, *, frame, time_s, **kwargs):
            if frame < period:
                res = super().process_extracted(extracted, frame=frame, time_s=time_s, **kwargs)
                self.cache[frame] = res
                return res
            return dataclasses.replace(self.cache[frame % period], frame=frame, time_s=time_s)

    return Replay


def child(n: int, take_dir: Path, out: Path, replay: bool) -> dict:
    from capture import Take, load_rig
    from dotglove import offline
    from dotglove.offline import track_take

    rig = load_rig(take_dir / "rig.yaml")
    left = sorted((take_dir / "left").glob("*.png"))
    right = sorted((take_dir / "right").glob("*.png"))
    period = 2 * len(left) - 2
    after = period if replay else None
    take = Take.from_arrays(rig, PingPong(left, n, after), PingPong(right, n, after), 30.0)
    if replay:
        offline.Pipeline = replaying_pipeline(period)
    rss: dict[str, float] = {}

    def on_frame(result, _left, _right) -> None:
        if result.frame + 1 in (100, n):
            rss[f"at_{result.frame + 1}"] = _status_mb("VmRSS")

    t0 = time.perf_counter()
    summary = track_take(take, out, progress=False, on_frame=on_frame)
    wall = time.perf_counter() - t0
    sizes = {p.name: round(p.stat().st_size / 2**20, 1) for p in out.iterdir() if p.is_file()}
    return {
        "frames": n,
        "rss_mb_peak": round(_status_mb("VmHWM"), 1),
        "rss_mb_at_100": round(rss.get("at_100", float("nan")), 1),
        "rss_mb_end_of_tracking": round(rss.get(f"at_{n}", float("nan")), 1),
        "rss_mb_after_exports": round(_status_mb("VmRSS"), 1),
        "fps": round(summary.fps, 1),
        "replay_after": after,
        "wall_s": round(wall, 1),
        "statuses": summary.statuses,
        "files_mb": sizes,
    }


def render_cycle(folder: Path, k: int, seed: int) -> None:
    from capture import write_take
    from synth import record

    take = record("random", k, seed=seed)
    write_take(folder, take.iter_frames(), take.rig, take.fps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, nargs="+", default=[3000, 30000])
    ap.add_argument("--cycle", type=int, default=300, help="rendered frames played back")
    ap.add_argument("--seed", type=int, default=TEST_SEEDS[0])
    ap.add_argument("--work", default=None, help="scratch folder (default: a temp dir)")
    ap.add_argument("--replay", action="store_true", help="replay the pipeline after a period")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--take", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, unless taskset chose
    if args.child is not None:
        print(json.dumps(child(args.child, Path(args.take), Path(args.out), args.replay)))
        return
    work = Path(args.work or tempfile.mkdtemp(prefix="dotglove-longrun-"))
    take_dir = work / "cycle"
    if not (take_dir / "rig.yaml").is_file():
        render_cycle(take_dir, args.cycle, args.seed)
    runs = {}
    for n in args.frames:
        out = work / f"out_{n}"
        argv = ["--child", str(n), "--take", str(take_dir), "--out", str(out)]
        argv += ["--replay"] if args.replay else []
        done = subprocess.run(
            [sys.executable, __file__, *argv],
            capture_output=True,
            text=True,
            check=False,
        )
        if done.returncode != 0:
            sys.stderr.write(done.stderr)
            raise SystemExit(f"the {n}-frame run failed with exit status {done.returncode}")
        runs[n] = json.loads(done.stdout.strip().splitlines()[-1])
        print(json.dumps(runs[n]), file=sys.stderr)
    doc = {f"rss_mb_peak_{n}": r["rss_mb_peak"] for n, r in runs.items()}
    peaks = [r["rss_mb_peak"] for r in runs.values()]
    doc["peak_ratio"] = round(max(peaks) / min(peaks), 3)
    doc["cycle_frames"] = args.cycle
    doc["replay"] = args.replay
    doc["seed"] = args.seed
    doc["runs"] = {str(n): r for n, r in runs.items()}
    print(json.dumps(doc))


if __name__ == "__main__":
    main()
