"""Many takes at once: ``dotglove batch TAKES… --out DIR``.

Every take is tracked (and smoothed, and exported) exactly as ``dotglove track`` would, in
its own process, so a take that crashes its process costs that take only. The children
are forked from warm *lanes* (:mod:`dotglove.lanes`: a process per job slot that has
imported the tracking code once; a cold child spends ~2 s of CPU on that per take).
Locally up to ``--jobs`` lanes run at once (all cores by default); with ``--scheduler
ADDRESS`` the same jobs go to an existing Dask distributed cluster instead (each worker
thread runs its tasks through a lane of its own, stopped at the end of the batch; the
workers must see the takes and the output folder at the same paths). One result folder per take,
``DIR/NAME/`` (the take folder's name, ``_2``, ``_3`` … for repeats), and a summary table
of frames, statuses, frame rate, wall time and errors, printed and written as
``DIR/batch.csv``. A failed take is reported and the others go on.

Long takes (``--chunk-s``): a take longer than that is cut into chunks of ``--chunk-s``
seconds overlapping by ``--overlap-s``, each tracked and smoothed as a job of its own
(``DIR/NAME/chunks/NNN/``), so one long take uses every core; the tracks are then
stitched, each frame taken from the chunk where it lies farthest from a chunk edge (the
switch falls in the middle of each overlap, where both chunks have half the overlap of
context), into ``DIR/NAME/poses.jsonl`` (and ``poses_causal.jsonl``), with the exports
and scores of the stitched result.

Why one file (~670 lines): the parent and its child are one protocol — the job the parent
sends is what the child reads, the ``summary.json`` the child leaves is what the parent's
row and the stitching read; split, each side of it would live in a file that must agree
with another.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import queue
import resource
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from dotglove.lanes import Lane, run_cold
from handmodel import DotGloveError

log = logging.getLogger(__name__)

#: Statuses counted as columns of the summary table (``poses.jsonl`` frame statuses).
TABLE_STATUSES = ("ok", "filled", "predicted", "no_hand", "lost", "unreadable", "error")
_ERROR_TAIL = 400  # characters of a child's stderr kept as its error message


class BatchError(DotGloveError):
    """A batch that cannot start: no takes, a bad chunking, an unreachable scheduler."""


@dataclass(frozen=True)
class Job:
    """One child's work: frames ``[start, stop)`` of a take into a folder.

    Attributes
    ----------
    take : str
        Take folder.
    out : str
        Result folder.
    start, stop : int
        Frame range (``stop`` -1: to the end).
    options : dict
        The tracking flags of ``dotglove track`` (``glove``, ``subject``, ``no_kalman``,
        ``no_tracking``, ``dip_pip_prior``, ``right_delay_ms``, ``estimate_delay``, ``up``,
        ``keypoints21``, ``smooth``).
    two_stage : bool
        Extract frame n+1 in a second thread while frame n is fitted (as ``dotglove
        track`` does). The batch turns it off when it runs children side by side, whose
        own threads already keep the cores busy.
    """

    take: str
    out: str
    start: int = 0
    stop: int = -1
    options: dict[str, Any] = field(default_factory=dict)
    two_stage: bool = True


@dataclass
class Row:
    """A line of the summary table: one take (or one chunk)."""

    take: str
    out: str
    result: str = "ok"  # "ok", "failed" or "interrupted"
    frames: int = 0
    statuses: dict[str, int] = field(default_factory=dict)
    fps: float = 0.0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    message: str = ""

    def csv_row(self) -> dict[str, Any]:
        other = sum(v for k, v in self.statuses.items() if k not in TABLE_STATUSES)
        return {
            "take": self.take,
            "result": self.result,
            "frames": self.frames,
            **{s: self.statuses.get(s, 0) for s in TABLE_STATUSES},
            "other": other,
            "fps": round(self.fps, 2),
            "wall_s": round(self.wall_s, 2),
            "cpu_s": round(self.cpu_s, 2),
            "out": self.out,
            "message": self.message,
        }


def run_job(job: Job, env: dict[str, str] | None = None, lane: Lane | None = None) -> Row:
    """Run one job in a child process and read its result (never raises: a failure is the
    row's ``result`` and ``message``).

    The child is started cold (:func:`dotglove.lanes.run_cold`, with ``env``, default this
    process's environment) as ``dotglove track`` starts, or forked by ``lane``, a warm
    process with the tracking code already imported (:mod:`dotglove.lanes`; the batch's
    way: ~2 s of start-up CPU saved per take)."""
    t0 = time.perf_counter()
    row = Row(take=job.take, out=job.out)
    doc = json.dumps(asdict(job))
    done = lane.run([doc]) if lane is not None else run_cold(_ENTRY, [doc], env)
    code, stderr = done.returncode, done.stderr
    row.wall_s = time.perf_counter() - t0
    summary = Path(job.out) / "summary.json"
    if code == 0 and summary.is_file():
        doc_out = json.loads(summary.read_text(encoding="utf-8"))
        row.frames = int(doc_out.get("frames", 0))
        row.statuses = dict(doc_out.get("statuses", {}))
        row.fps = float(doc_out.get("fps", 0.0))
        row.cpu_s = float(doc_out.get("cpu_s", 0.0))
        return row
    row.result = "interrupted" if code == 130 else "failed"
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    if code < 0:
        lines.append(f"killed by signal {-code}")
    row.message = (lines[-1] if lines else f"exit status {code}")[-_ERROR_TAIL:]
    return row


def _job_main(doc: str) -> int:
    """The child: track one job as ``dotglove track`` does, leaving ``summary.json``."""
    from capture import read_take
    from dotglove.cli import EXIT_INTERRUPTED, _pipeline_options
    from dotglove.offline import track_take

    job = Job(**json.loads(doc))
    opts = argparse.Namespace(**job.options)
    take = read_take(job.take)
    if job.start or job.stop >= 0:
        take = take_window(take, job.start, job.stop if job.stop >= 0 else take.n_frames)
    summary = track_take(
        take,
        job.out,
        options=_pipeline_options(opts),
        **_hand_and_glove(job.options),
        progress=False,
        up=job.options.get("up") or "camera",
        keypoints21=bool(job.options.get("keypoints21")),
        smooth=job.options.get("smooth", True) is not False,
        two_stage=job.two_stage,
    )
    doc_out = summary.to_json()
    use = resource.getrusage(resource.RUSAGE_SELF)
    # The whole child: its start-up too when cold; from the fork when a lane started it.
    doc_out["cpu_s"] = round(use.ru_utime + use.ru_stime, 3)
    (Path(job.out) / "summary.json").write_text(json.dumps(doc_out, indent=2) + "\n")
    return EXIT_INTERRUPTED if summary.interrupted else 0


def _hand_and_glove(options: dict[str, Any]) -> dict[str, Any]:
    """``track_take``'s hand, glove and subject for the flags: the subject's, or the glove
    file's with the hand it was made for (as ``dotglove track`` chooses them)."""
    from handmodel import load_glove, load_hand, load_subject

    path = options.get("subject")
    if path:
        subject = load_subject(path)
        return {"hand": None, "glove": None, "subject": subject, "subject_path": path}
    glove = load_glove(options.get("glove"))
    return {"hand": load_hand(dims=glove.dims), "glove": glove}


class _Window(Sequence):
    """One camera's frames ``start + i`` of a take, read lazily (a pair at a time)."""

    def __init__(self, pairs: _Pairs, side: int) -> None:
        self.pairs, self.side = pairs, side

    def __len__(self) -> int:
        return self.pairs.n

    def __getitem__(self, i):  # type: ignore[override]
        return self.pairs.get(i)[self.side]


class _Pairs:
    def __init__(self, take: Any, start: int, stop: int) -> None:
        self.take, self.start, self.n = take, start, stop - start
        self._last: tuple[int, Any] | None = None

    def get(self, i: int) -> Any:
        if self._last is None or self._last[0] != i:
            self._last = (i, self.take.frame(self.start + i))
        return self._last[1]


def take_window(take: Any, start: int, stop: int) -> Any:
    """Frames ``[start, stop)`` of a take as a take (frames read lazily, truth sliced)."""
    from capture import Take, Truth

    if not (0 <= start < stop <= take.n_frames):
        raise BatchError(f"frames {start}:{stop} are not within the take's {take.n_frames}")
    truth = take.truth
    if truth is not None:
        cut = slice(start, stop)
        truth = Truth(
            truth.joint_names,
            truth.q[cut],
            truth.dot_ids,
            truth.xyz_cam_m[cut],
            truth.visible_left[cut],
            truth.visible_right[cut],
            truth.uv_left_px[cut],
            truth.uv_right_px[cut],
        )
    pairs = _Pairs(take, start, stop)
    meta = {**take.meta, "window": [start, stop]}
    out = Take.from_arrays(take.rig, _Window(pairs, 0), _Window(pairs, 1), take.fps, truth, meta)
    out.source = f"{take.source} frames {start}:{stop}"
    return out


def chunks(n_frames: int, fps: float, chunk_s: float, overlap_s: float) -> list[tuple[int, int]]:
    """Frame ranges ``[start, stop)`` of the chunks of a take (one range if it is short).

    Chunk ``i`` starts at ``i · chunk`` frames and runs ``chunk + overlap`` frames (the
    last to the end).
    """
    step = round(chunk_s * fps)
    over = round(overlap_s * fps)
    if step < 1 or over < 0:
        raise BatchError(f"--chunk-s must be at least a frame and --overlap-s >= 0, got {chunk_s}")
    if over >= step:
        raise BatchError("--overlap-s must be shorter than --chunk-s")
    if n_frames <= step + over:
        return [(0, n_frames)]
    out = []
    a = 0
    while a + step + over < n_frames:
        out.append((a, a + step + over))
        a += step
    out.append((a, n_frames))
    return out


def _owner(ranges: list[tuple[int, int]], frame: int) -> int:
    """The chunk whose range holds ``frame`` farthest from its edges (its switch points
    are the middles of the overlaps)."""
    for k in range(len(ranges) - 1):
        a_next, b = ranges[k + 1][0], ranges[k][1]
        if frame < (a_next + b) // 2:
            return k
    return len(ranges) - 1


def stitch(
    parts: list[Path], ranges: list[tuple[int, int]], out: Path, name: str, source: str
) -> Path:
    """Stitch the chunks' ``name`` (``poses.jsonl`` or ``poses_causal.jsonl``) into
    ``out/name``: frames renumbered to the take's, each from its owning chunk; ``source``
    is the take's (the header's ``take``). Streamed: a chunk at a time, a line at a time."""
    from dotglove.formats import PosesWriter, ResultFileError, iter_poses

    first, first_records = iter_poses(parts[0] / name)
    header = {k: v for k, v in first.items() if k not in ("format", "version", "q_layout")}
    header["take"] = source
    header["n_frames"] = n = ranges[-1][1]
    header["chunks"] = [list(r) for r in ranges]
    tmp = out / (name + ".tmp")
    with PosesWriter(tmp, header) as writer:
        for k, part in enumerate(parts):
            records = first_records if k == 0 else iter_poses(part / name)[1]
            for rec in records:  # a chunk's own frames are one run, after the last chunk's
                f = ranges[k][0] + rec.frame
                if _owner(ranges, f) == k:
                    writer.write(replace(rec, frame=f, time_s=f / header["fps"]))
    if writer.next_frame != n:
        raise ResultFileError(f"the chunks of {source!r} hold {writer.next_frame} of {n} frames")
    os.replace(tmp, out / name)
    return out / name


def _finish_chunked(
    take_path: str, out: Path, ranges: list[tuple[int, int]], options: dict[str, Any]
) -> dict[str, Any]:
    """Stitch a chunked take and write its exports (streamed from the stitched file, in
    the ``up`` of ``options``), scores and summary, with the glove of ``options``."""
    from capture import read_take
    from dotglove.formats import iter_poses
    from dotglove.offline import evaluate_records, finish_exports

    parts = [out / "chunks" / f"{k:03d}" for k in range(len(ranges))]
    take = read_take(take_path)
    poses = stitch(parts, ranges, out, "poses.jsonl", take.source)
    if all((p / "poses_causal.jsonl").is_file() for p in parts):
        stitch(parts, ranges, out, "poses_causal.jsonl", take.source)
    chosen = _hand_and_glove(options)
    if "subject" in chosen:
        hand, glove = chosen["subject"].hand(), chosen["subject"].glove
    else:
        hand, glove = chosen["hand"], chosen["glove"]
    n = ranges[-1][1]
    outputs, statuses = finish_exports(
        out, hand, glove, take.fps, poses, n, up=options.get("up") or "camera"
    )
    doc: dict[str, Any] = {"frames": n, "statuses": statuses, "chunks": len(ranges)}
    doc["outputs"] = {"poses": str(poses), **outputs}
    if take.truth is not None:
        _, records = iter_poses(poses)
        doc.update(evaluate_records(list(records), take.truth, hand, glove))
    (out / "summary.json").write_text(json.dumps(doc, indent=2) + "\n")
    return doc


def _names(takes: Sequence[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for t in takes:
        base = Path(t).resolve().name or "take"
        seen[base] = seen.get(base, 0) + 1
        out.append(base if seen[base] == 1 else f"{base}_{seen[base]}")
    return out


#: What a lane runs per job, and its warm-up (:mod:`dotglove.lanes`).
_ENTRY, _WARM = "dotglove.batch:_child", "dotglove.batch:_warm"
_worker_lanes: dict[int, Lane] = {}  # a Dask worker's lanes, one per worker thread
_worker_lock = threading.Lock()


def _run_job_on_worker(job: Job) -> Row:
    """:func:`run_job` as a Dask task, in a lane of this worker thread's own (kept for
    the rest of the batch). The lane runs without the ``MALLOC_TRIM_THRESHOLD_`` a nanny
    sets for its worker (distributed's ``pre-spawn-environ``, 64 kB): with it glibc hands
    the frame-sized buffers back to the OS and faults them in again every frame, which
    cost a tracking child ~20 % more CPU (measured on a 90-frame take: 6.1–6.4 s against
    5.1–5.4 s)."""
    with _worker_lock:
        lane = _worker_lanes.get(threading.get_ident())
        if lane is None:
            env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
            lane = _worker_lanes[threading.get_ident()] = Lane(_ENTRY, _WARM, env)
    return run_job(job, lane=lane)


def _close_worker_lanes() -> int:
    """Stop this Dask worker's lanes (``Client.run`` at the end of a batch)."""
    with _worker_lock:
        lanes = list(_worker_lanes.values())
        _worker_lanes.clear()
    for lane in lanes:
        lane.close()
    return len(lanes)


def _dask_map(address: str, jobs: list[Job]) -> Iterator[tuple[int, Row]]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise BatchError(
            "--scheduler needs the 'distributed' package (pip install distributed)"
        ) from exc
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise BatchError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from exc
    with client:
        try:
            futures = client.map(_run_job_on_worker, jobs, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in dask_completed(futures):
                i = index[fut.key]
                try:
                    yield i, fut.result()
                except Exception as exc:  # a lost worker (KilledWorker, …) fails that take only
                    yield i, Row(jobs[i].take, jobs[i].out, "failed", message=f"dask: {exc!r}")
        finally:
            try:
                client.run(_close_worker_lanes)
            except Exception as exc:  # a worker gone by now: its lanes went with it
                log.warning("could not stop the workers' lanes: %r", exc)


def _local_map(n_jobs: int, jobs: list[Job]) -> Iterator[tuple[int, Row]]:
    lanes = [Lane(_ENTRY, _WARM) for _ in range(min(n_jobs, len(jobs)))]
    free: queue.SimpleQueue[Lane] = queue.SimpleQueue()
    for lane in lanes:
        free.put(lane)

    def one(job: Job) -> Row:
        lane = free.get()
        try:
            return run_job(job, lane=lane)
        finally:
            free.put(lane)

    pool = ThreadPoolExecutor(max_workers=n_jobs)
    try:
        futures = {pool.submit(one, j): i for i, j in enumerate(jobs)}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        # Ctrl-C: the running children stop on the same signal; start no new ones.
        pool.shutdown(wait=True, cancel_futures=True)
        for lane in lanes:
            lane.close()


def default_jobs() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def run_batch(
    takes: Sequence[str],
    out_dir: str | Path,
    *,
    options: dict[str, Any] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    chunk_s: float | None = None,
    overlap_s: float = 2.0,
    on_row: Callable[[Row], None] | None = None,
) -> list[Row]:
    """Track every take (module notes); returns one :class:`Row` per take, in order.

    Parameters
    ----------
    takes : sequence of path
    out_dir : path
        Gets ``NAME/`` per take and ``batch.csv``.
    options : dict, optional
        Tracking flags as ``dotglove track`` takes them (see :class:`Job`).
    jobs : int, optional
        Children at once, locally (default: every core).
    scheduler : str, optional
        Address of a Dask distributed scheduler to send the jobs to instead.
    chunk_s, overlap_s : float, optional
        Cut takes longer than ``chunk_s`` [s] into chunks overlapping by ``overlap_s`` [s].
    on_row : callable, optional
        Called with each take's row as it finishes.
    """
    from capture import read_take

    if not takes:
        raise BatchError("batch needs at least one take")
    n_jobs = jobs or default_jobs()
    if n_jobs < 1:
        raise BatchError(f"--jobs must be at least 1, got {n_jobs}")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BatchError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from exc
    opts = dict(options or {})
    work: list[Job] = []
    owner: list[int] = []  # take index of each job
    split: dict[int, list[tuple[int, int]]] = {}
    for i, (take, name) in enumerate(zip(takes, _names(takes), strict=True)):
        ranges = [(0, -1)]
        if chunk_s is not None:
            try:
                t = read_take(take)
            except (DotGloveError, ValueError) as exc:  # reported as this take's failure
                log.warning("%s: %s", take, exc)
            else:
                ranges = chunks(t.n_frames, t.fps, chunk_s, overlap_s)
                if len(ranges) > 1:
                    split[i] = ranges
        for k, (a, b) in enumerate(ranges):
            folder = out / name if len(ranges) == 1 else out / name / "chunks" / f"{k:03d}"
            work.append(Job(str(take), str(folder), a, b, opts))
            owner.append(i)
    # Children side by side fill the cores; a second thread each would only share them. A
    # child that runs alone (one job slot, or one job) extracts ahead as ``track`` does.
    alone = scheduler is None and min(n_jobs, len(work)) == 1
    work = [replace(j, two_stage=alone) for j in work]
    rows: list[Row | None] = [None] * len(takes)
    parts: dict[int, list[Row]] = {i: [] for i in split}
    started = {i: time.perf_counter() for i in range(len(takes))}
    results = _dask_map(scheduler, work) if scheduler else _local_map(n_jobs, work)
    for j, row in results:
        i = owner[j]
        if i not in split:
            rows[i] = row
        else:
            parts[i].append(row)
            if len(parts[i]) < len(split[i]):
                continue
            rows[i] = _stitched_row(takes[i], out / _names(takes)[i], split[i], parts[i], opts)
            rows[i].wall_s = time.perf_counter() - started[i]
        if on_row is not None:
            on_row(rows[i])  # type: ignore[arg-type]
    final = [r for r in rows if r is not None]
    write_table(final, out / "batch.csv")
    return final


def _stitched_row(
    take: str,
    out: Path,
    ranges: list[tuple[int, int]],
    parts: list[Row],
    options: dict[str, Any],
) -> Row:
    row = Row(take=take, out=str(out))
    failed = [p for p in parts if p.result != "ok"]
    if failed:
        row.result = failed[0].result
        row.message = f"chunk {Path(failed[0].out).name}: {failed[0].message}"
        return row
    try:
        doc = _finish_chunked(take, out, ranges, options)
    except DotGloveError as exc:
        row.result, row.message = "failed", f"stitching: {exc}"
        return row
    row.frames = int(doc["frames"])
    row.statuses = doc["statuses"]
    frames = sum(p.frames for p in parts)
    seconds = sum(p.frames / p.fps for p in parts if p.fps > 0)
    row.fps = frames / seconds if seconds > 0 else 0.0
    return row


def write_table(rows: Sequence[Row], path: Path) -> Path:
    """The summary table as CSV (one row per take)."""
    fields = list(Row(take="", out="").csv_row())
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow(r.csv_row())
    os.replace(tmp, path)
    return path


def format_table(rows: Sequence[Row]) -> str:
    """The summary table for a person."""
    head = ("take", "result", "frames", "statuses", "fps", "wall s")
    body = []
    for r in rows:
        st = ", ".join(f"{k} {v}" for k, v in sorted(r.statuses.items())) or "-"
        body.append(
            (Path(r.out).name, r.result, str(r.frames), st, f"{r.fps:.1f}", f"{r.wall_s:.1f}")
        )
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)).rstrip()]
    for r, cells in zip(rows, body, strict=True):
        lines.append("  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip())
        if r.message:
            lines.append(f"    {r.result}: {r.message}")
    ok = sum(r.result == "ok" for r in rows)
    lines.append(f"{ok} of {len(rows)} takes tracked")
    return "\n".join(lines)


def _cmd_batch(args: argparse.Namespace) -> int:
    if args.subject is not None and args.glove is not None:
        raise BatchError("--subject brings its own glove: give --subject or --glove")
    options = {
        "glove": args.glove,
        "subject": args.subject,
        "no_kalman": args.no_kalman,
        "no_tracking": args.no_tracking,
        "dip_pip_prior": args.dip_pip_prior,
        "right_delay_ms": args.right_delay_ms,
        "estimate_delay": args.estimate_delay,
        "up": args.up,
        "keypoints21": args.keypoints21,
        "smooth": args.smooth,
    }
    rows = run_batch(
        args.takes,
        args.out,
        options=options,
        jobs=args.jobs,
        scheduler=args.scheduler,
        chunk_s=args.chunk_s,
        overlap_s=args.overlap_s,
    )
    sys.stdout.write(format_table(rows) + f"\nwrote {Path(args.out) / 'batch.csv'}\n")
    if any(r.result == "interrupted" for r in rows):
        return 130
    return 0 if all(r.result == "ok" for r in rows) else 1


def register(sub: Any) -> None:
    """The ``batch`` subcommand."""
    from dotglove.cli import add_tracking_flags, nonneg_float, positive_float, positive_int

    text = (
        "track many takes, each in its own process (all cores, or a Dask cluster); one "
        "result folder per take and a summary table; exit 1 when a take failed"
    )
    p = sub.add_parser("batch", help=text, description=text)
    p.add_argument("takes", nargs="+", metavar="TAKE", help="take folders")
    p.add_argument("--out", required=True, help="output folder (one sub-folder per take)")
    p.add_argument(
        "--jobs", type=positive_int, default=None, help="takes at once (default: every core)"
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="send the takes to this Dask distributed scheduler (e.g. tcp://host:8786)",
    )
    p.add_argument(
        "--chunk-s",
        type=positive_float,
        default=None,
        metavar="S",
        help="cut takes longer than this [s] into overlapping chunks tracked in parallel",
    )
    p.add_argument(
        "--overlap-s", type=nonneg_float, default=2.0, metavar="S", help="chunk overlap [s]"
    )
    # The tracking flags of ``dotglove track``, passed to every take's child.
    add_tracking_flags(p)
    p.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="smooth each track and fill short gaps (default)",
    )
    p.set_defaults(func=_cmd_batch)


def _warm() -> None:
    """A lane's warm-up: what every child would import, and Numba's type registries (the
    first kernel call of a process loads them: ~0.9 s), so a forked child starts at its
    take."""
    import numpy as np

    import capture  # noqa: F401
    import dotglove.cli
    import dotglove.offline  # noqa: F401
    from identify.graph import edges_to_csr

    edges_to_csr(np.array([[0, 1]]), np.array([0.01]), 2)


def _child(argv: list[str]) -> int:
    """A child of :func:`run_job`: the CLI's error policy (one line, exit 2)."""
    from capture import CaptureError
    from identify import IdentifyError

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return _job_main(argv[0])
    except (DotGloveError, IdentifyError, CaptureError) as exc:
        sys.stderr.write(f"dotglove: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("dotglove: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1:]))
