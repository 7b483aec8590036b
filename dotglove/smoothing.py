"""The offline second pass: causal ``poses.jsonl`` + the filter's log → smoothed ``poses.jsonl``.

``dotglove track`` (offline, ``--smooth`` by default) tracks causally as always, then
smooths (:mod:`fitting.smooth`: the Rauch–Tung–Striebel backward pass, gap filling, a
re-fit where the smoothed pose and the dots disagree). The backward pass runs on the
filter's forward pass re-run (:mod:`fitting.refilter`) with each digit's measurement
weighted by its causal status (``SmoothOptions.uncertain_trust``, ``lost_trust``): a
finger the causal pass reported as a guess is carried by the frames around it instead
of spreading its pose over them.

Files of the output folder
--------------------------
``poses.jsonl``
    While tracking, the causal result, one flushed line per finished frame (as without
    smoothing). After the smoothing pass, the smoothed result: its header has
    ``"smoothing": {...}`` (method and settings, and ``"causal": "poses_causal.jsonl"``).
``poses_causal.jsonl``
    The causal result, kept when the smoothed one replaces it.
``filter_log.npy``
    The Kalman filter after every frame (:class:`fitting.smooth.FilterLog`, about 15 kB a
    frame), written as the causal pass goes so that ``--resume`` keeps it; deleted once
    the smoothed result is in place. A two-hand run (:func:`smooth_two_hands`) keeps one
    per hand, ``filter_log_right.npy`` and ``filter_log_left.npy``, and smooths each hand
    of its ``poses.jsonl`` with its own, into one smoothed file.

The pass never leaves ``poses.jsonl`` missing or torn: the smoothed file is written under
a temporary name, the causal one is linked (or copied) to ``poses_causal.jsonl``
atomically, and the temporary file then replaces ``poses.jsonl`` (``os.replace``). An
interruption anywhere leaves either the causal ``poses.jsonl`` with its log (``--resume``
finishes the track and smooths it) or the smoothed one (``--resume`` has nothing to do).
Frames tracked by a run that kept no log (``--no-smooth``, or a resumed run's frames from
before the log existed) keep their causal result.

What changes per frame
----------------------
* ``ok`` frames get the smoothed pose (or its re-fit to the dots of the palm and of the
  digits the causal pass tracked, :func:`fitting.smooth.refine_frame`),
  the RMS distance of their kept dots from it, and per-digit confidences from the
  smoothed covariance; their dots and labels are the causal ones.
* Frames without a measurement in a gap of at most ``max_gap_s`` between measured frames
  get status ``filled`` and the interpolated pose; ``message`` says what the frame was.
* A digit whose own dots were not seen in a frame, in such a gap of that digit inside
  one track, gets digit status ``filled``; so does every digit of a filled frame that the
  measured frames either side of the gap saw (the others are ``uncertain``: a guess).
  A fingertip unknown beyond ``DigitOptions.lost_sigma_mm`` stays ``lost``.
* Everything else (frames before the first or after the last measurement, longer gaps)
  keeps its causal line. Filled poses are never passed off as measured: C3D and TRC dots
  are the measured ones only; BVH, glTF and MOT carry the filled poses, and the NPZ and
  glTF list the frames' statuses.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import shutil
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dotglove.formats import (
    PoseRecord,
    PosesWriter,
    ResultFileError,
    TwoHandRecord,
    iter_poses,
    poses_file_header,
)
from dotglove.keypoints import with_keypoints21
from dotglove.pipeline import PipelineOptions
from fitting import FitError, HandFitter
from fitting.digits import DigitReport, digit_of_dots, digit_reports
from fitting.refilter import refilter
from fitting.smooth import (
    FilterLog,
    SmoothedTrack,
    SmoothOptions,
    filled_result,
    refine_frame,
    smooth_track,
)
from fitting.tracker import digit_axes
from handmodel import DIGITS, Glove, HandModel

log = logging.getLogger(__name__)

POSES = "poses.jsonl"
CAUSAL = "poses_causal.jsonl"
FILTER_LOG = "filter_log.npy"
_SMOOTHED_TMP = "smoothed.npy"
_TRUSTED_LOG = "filter_log_trusted.npy"


@dataclass
class SmoothSummary:
    """What the smoothing pass did."""

    frames: int = 0
    filled: int = 0
    refitted: int = 0
    digits_filled: int = 0
    seconds: float = 0.0
    statuses: dict[str, int] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "filled": self.filled,
            "refitted": self.refitted,
            "digits_filled": self.digits_filled,
            "seconds": round(self.seconds, 3),
        }


def is_smoothed(header: dict[str, Any]) -> bool:
    """Whether a ``poses.jsonl`` header is a smoothed result's."""
    return isinstance(header.get("smoothing"), dict)


def open_filter_log(out: Path, n_frames: int, resume: bool, side: str | None = None) -> FilterLog:
    """The filter log of a run in ``out`` (kept on ``resume``; a fresh one otherwise, and a
    stale ``poses_causal.jsonl`` of an earlier run removed). ``side``: the log of one hand
    of a two-hand run (``filter_log_right.npy``, ``filter_log_left.npy``)."""
    if not resume:
        (out / CAUSAL).unlink(missing_ok=True)
    path = out / _names(side)[0]
    try:
        return FilterLog(n_frames, path, resume=resume)
    except FitError as exc:  # a log of another take, or unreadable: start afresh
        log.warning("%s; starting a new filter log", exc)
        path.unlink(missing_ok=True)
        return FilterLog(n_frames, path)


def digits_seen(records: Iterable[PoseRecord]) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, whether each digit kept dots of its own in an ``ok`` frame, (F, 5), and
    the frame times [s], (F,): one pass over the records, little memory."""
    seen, times, _ = _digit_table(records)
    return seen, times


def _digit_table(records: Iterable[PoseRecord]) -> tuple[np.ndarray, np.ndarray, list[list[str]]]:
    seen, times, statuses = [], [], []
    for rec in records:
        ok = rec.status == "ok" and bool(rec.digits)
        seen.append([ok and int(rec.digits.get(d, {}).get("dots", 0)) > 0 for d in DIGITS])
        statuses.append([str((rec.digits or {}).get(d, {}).get("status", "lost")) for d in DIGITS])
        times.append(rec.time_s)
    return (
        np.array(seen, dtype=bool).reshape(-1, len(DIGITS)),
        np.array(times, dtype=float),
        statuses,
    )


def measurement_trust(
    hand: HandModel, statuses: list[list[str]], smooth: SmoothOptions
) -> np.ndarray:
    """(F, 26) trust in each frame's measurement per tangent axis (:func:`fitting.refilter.
    refilter`): the joints of a digit its causal report calls ``uncertain`` or ``lost`` get
    ``SmoothOptions.uncertain_trust`` or ``lost_trust``, the wrist and the rest 1."""
    w = np.ones((len(statuses), hand.model.nv))
    axes = [digit_axes(hand, [k]) for k in range(len(DIGITS))]
    trust = {"uncertain": smooth.uncertain_trust, "lost": smooth.lost_trust}
    for f, row in enumerate(statuses):
        for k, status in enumerate(row):
            w[f, axes[k]] = trust.get(status, 1.0)
    return w


def digit_gaps(
    times_s: np.ndarray, seen: np.ndarray, starts: np.ndarray, max_gap_s: float
) -> np.ndarray:
    """(F, 5) whether each digit's pose in each frame is interpolated across a gap of its
    own: the digit unseen there (``seen`` from :func:`digits_seen`), seen at frames either
    side at most ``max_gap_s`` apart, with no track restart in between (the smoother
    bridges whole frames across a restart, not one finger)."""
    t = np.asarray(times_s, dtype=float)
    out = np.zeros_like(seen)
    for k in range(seen.shape[1]):
        for a, b in itertools.pairwise(np.flatnonzero(seen[:, k])):
            if b - a > 1 and t[b] - t[a] <= max_gap_s + 1e-9 and not starts[a + 1 : b + 1].any():
                out[a + 1 : b, k] = True
    return out


def trusted_dots(glove: Glove, ids: np.ndarray, statuses: list[str]) -> np.ndarray:
    """(N,) the dots on the palm or on a digit the causal pass tracked (the re-fit's)."""
    digit = digit_of_dots(glove, ids)
    tracked = np.array([s == "tracked" for s in statuses] + [True])  # index -1: the palm
    return tracked[digit]


def _digits_json(reports: dict[str, DigitReport], filled: np.ndarray) -> dict[str, dict]:
    out = {}
    for k, name in enumerate(DIGITS):
        doc = reports[name].to_json()
        if filled[k] and doc["status"] != "lost":
            doc["status"] = "filled"
        out[name] = doc
    return out


def _names(side: str | None) -> tuple[str, str, str]:
    """The filter log, smoothed track and re-weighted log of a hand (``side``: one hand of
    a two-hand run, whose files carry its name)."""
    names = (FILTER_LOG, _SMOOTHED_TMP, _TRUSTED_LOG)
    return names if side is None else tuple(n.replace(".npy", f"_{side}.npy") for n in names)


def _smoothed_header(header: dict[str, Any], smooth: SmoothOptions) -> dict[str, Any]:
    new = {k: v for k, v in header.items() if k not in ("format", "version", "q_layout")}
    new["smoothing"] = {
        "method": "rts",
        "max_gap_s": smooth.max_gap_s,
        "refit": smooth.refit,
        "uncertain_trust": smooth.uncertain_trust,
        "lost_trust": smooth.lost_trust,
        "causal": CAUSAL,
    }
    return new


class _HandPass:
    """One hand's smoothing of the finished causal ``poses.jsonl`` in ``out``: the backward
    pass over its filter log at construction, then its smoothed records (:meth:`records`).
    ``side``: the hand of a two-hand file."""

    def __init__(
        self,
        out: Path,
        hand: HandModel,
        glove: Glove,
        options: PipelineOptions,
        smooth: SmoothOptions,
        side: str | None = None,
    ) -> None:
        self.out, self.hand, self.glove, self.side = out, hand, glove, side
        self.options, self.smooth = options, smooth
        self.names = _names(side)
        header, records = iter_poses(out / POSES, side)
        self.keypoints = bool(header.get("keypoints21"))
        # Two passes over the records, none held: what each frame's digits saw, then the rest.
        self.seen, times, self.statuses = _digit_table(records)
        n = len(times)
        log_path = out / self.names[0]
        if not log_path.is_file():
            raise ResultFileError(
                f"{str(out)!r} has no {self.names[0]}: it was tracked without smoothing"
            )
        self.flog = FilterLog(n, log_path, resume=True) if n else FilterLog(0)
        self.fitter = HandFitter(hand, glove, options.fit)
        self.weighted = refilter(
            self.flog,
            hand,
            measurement_trust(hand, self.statuses, smooth),
            options.tracker,
            out=FilterLog(n, out / self.names[2]) if n else FilterLog(0),
        )
        self.track = smooth_track(
            self.weighted,
            hand,
            options.tracker,
            smooth,
            out=SmoothedTrack(n, out / self.names[1]),
        )
        starts = np.array([self.flog.kind(f) == "start" for f in range(n)], dtype=bool)
        self.fill = digit_gaps(times, self.seen, starts, smooth.max_gap_s)
        # A filled frame's fingers: interpolated where the measured frames around the gap
        # saw them, a guess otherwise.
        self.measured = [f for f in range(n) if self.track.kind(f) == "measured"]
        self.before = np.searchsorted(self.measured, np.arange(n)) - 1
        self.summary = SmoothSummary(frames=n)

    def records(self) -> Iterator[PoseRecord]:
        """Each frame's smoothed record (module notes), in order."""
        hand, glove, smooth, summary = self.hand, self.glove, self.smooth, self.summary
        seen, measured = self.seen, self.measured
        _, records = iter_poses(self.out / POSES, self.side)
        for f, rec in enumerate(records):
            frame = self.track.read(f)
            new = rec
            if frame.kind == "measured" and rec.status == "ok":
                labelled = rec.dots[:, 0] >= 0
                ids = rec.dots[labelled, 0].astype(np.int64)
                xyz = rec.dots[labelled, 1:]
                trusted = trusted_dots(glove, ids, self.statuses[f])
                res, refitted = refine_frame(self.fitter, ids, xyz, frame, rec.q, smooth, trusted)
                summary.refitted += refitted
                reports = digit_reports(hand, glove, res, self.options.digits)
                new = replace(
                    rec,
                    q=res.q,
                    rms_mm=res.inlier_rms_m * 1e3 if len(ids) else None,
                    digits=_digits_json(reports, self.fill[f]),
                )
            elif frame.kind == "filled":
                a = int(self.before[f])  # measured[a] < f < measured[a + 1]
                res = filled_result(self.fitter, frame)
                reports = digit_reports(hand, glove, res, self.options.digits)
                was = rec.status + (f": {rec.message}" if rec.message else "")
                new = replace(
                    rec,
                    status="filled",
                    q=res.q,
                    outliers=np.zeros(0, dtype=np.int64),
                    rms_mm=None,
                    message=f"filled by the smoother (tracked as {was})",
                    digits=_digits_json(reports, seen[measured[a]] & seen[measured[a + 1]]),
                )
                summary.filled += 1
            if new is not rec:  # the fingertips (and keypoints) of the smoothed pose
                new = replace(new, tips_m=hand.tip_positions(new.q))
                if self.keypoints:
                    new = with_keypoints21(new, hand)
            if new.digits:
                summary.digits_filled += sum(d["status"] == "filled" for d in new.digits.values())
            summary.statuses[new.status] = summary.statuses.get(new.status, 0) + 1
            yield new

    def close(self) -> None:
        self.track.close()
        self.weighted.close()
        self.flog.close()

    def remove(self) -> None:
        """Delete the filter log and the pass's scratch files (the smoothed file is in place)."""
        for name in self.names:
            (self.out / name).unlink(missing_ok=True)


def smooth_poses(
    out_dir: str | Path,
    hand: HandModel,
    glove: Glove,
    options: PipelineOptions | None = None,
    smooth: SmoothOptions | None = None,
) -> SmoothSummary:
    """Smooth the finished causal ``poses.jsonl`` of ``out_dir`` with its filter log (module
    notes): afterwards ``poses.jsonl`` is the smoothed result and ``poses_causal.jsonl``
    the causal one.

    Raises
    ------
    ResultFileError
        No ``poses.jsonl`` or filter log, or a ``poses.jsonl`` that is smoothed already.
    """
    return _smooth(out_dir, {None: (hand, glove)}, options, smooth)[None]


def smooth_two_hands(
    out_dir: str | Path,
    hands: dict[str, tuple[HandModel, Glove]],
    options: PipelineOptions | None = None,
    smooth: SmoothOptions | None = None,
) -> dict[str, SmoothSummary]:
    """:func:`smooth_poses` of a two-hand ``poses.jsonl``: each hand (``hands``: ``{side:
    (hand, glove)}``) smoothed with its own filter log (``filter_log_right.npy``,
    ``filter_log_left.npy``), both written into one smoothed file; per hand its summary
    (``seconds``: the whole pass)."""
    return _smooth(out_dir, hands, options, smooth)


def _smooth(
    out_dir: str | Path,
    hands: dict[Any, tuple[HandModel, Glove]],
    options: PipelineOptions | None,
    smooth: SmoothOptions | None,
) -> dict[Any, SmoothSummary]:
    """The pass of :func:`smooth_poses` (``hands``: ``{None: (hand, glove)}``) or of
    :func:`smooth_two_hands` (``{side: (hand, glove)}``)."""
    t0 = time.perf_counter()
    options = options or PipelineOptions()
    smooth = smooth or SmoothOptions()
    out = Path(out_dir)
    header = poses_file_header(out / POSES)
    if is_smoothed(header):
        raise ResultFileError(f"{str(out / POSES)!r} is smoothed already")
    passes = {s: _HandPass(out, h, g, options, smooth, s) for s, (h, g) in hands.items()}
    tmp = out / (POSES + ".smooth.tmp")
    with PosesWriter(tmp, _smoothed_header(header, smooth)) as writer:
        for recs in zip(*(p.records() for p in passes.values()), strict=True):
            if None in passes:
                writer.write(recs[0])
            else:
                by_side = dict(zip(passes, recs, strict=True))
                writer.write(TwoHandRecord(recs[0].frame, recs[0].time_s, by_side))
    for p in passes.values():
        p.close()
    _replace_causal(out, tmp)
    for p in passes.values():
        p.remove()
        p.summary.seconds = time.perf_counter() - t0
    return {s: p.summary for s, p in passes.items()}


def _replace_causal(out: Path, tmp: Path) -> None:
    """Keep the causal ``poses.jsonl`` as ``poses_causal.jsonl``, then put ``tmp`` in its
    place; ``poses.jsonl`` is complete at every moment."""
    poses, causal = out / POSES, out / CAUSAL
    staged = out / (CAUSAL + ".tmp")
    staged.unlink(missing_ok=True)
    try:
        try:
            os.link(poses, staged)
        except OSError:
            shutil.copyfile(poses, staged)
        os.replace(staged, causal)
        os.replace(tmp, poses)
    except OSError as exc:
        raise ResultFileError(f"cannot replace {str(poses)!r}: {exc.strerror}") from exc


def prepare_resume(out: Path, header: dict[str, Any]) -> bool:
    """Before resuming in ``out`` the run ``header`` describes: whether its ``poses.jsonl``
    is a finished smoothed result of the take (nothing left to track).

    The file gets the checks of any resume first (:class:`PosesWriter`: the same run, no
    more frames than the take), so a file another run wrote is refused untouched. A
    smoothed ``poses.jsonl`` cut short (by hand: the pass itself replaces it whole) then
    gives way to ``poses_causal.jsonl``, which the resumed run continues (its frames
    without a filter log stay causal).
    """
    path = out / POSES
    if not path.is_file():
        return False
    try:
        with path.open(encoding="utf-8") as fh:
            old = json.loads(fh.readline())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False  # PosesWriter reports what is wrong with it
    if not isinstance(old, dict) or not is_smoothed(old):
        return False
    with PosesWriter(path, {**header, "smoothing": old["smoothing"]}, resume=True) as writer:
        done = writer.next_frame
    if done == header.get("n_frames"):
        return True
    causal = out / CAUSAL
    try:
        if causal.is_file():
            os.replace(causal, path)
        else:
            path.unlink()
    except OSError as exc:
        raise ResultFileError(f"cannot resume in {str(out)!r}: {exc.strerror}") from exc
    log.warning("%s was cut short: resuming from the causal result", path)
    return False


__all__ = [
    "CAUSAL",
    "FILTER_LOG",
    "SmoothSummary",
    "digit_gaps",
    "digits_seen",
    "is_smoothed",
    "measurement_trust",
    "open_filter_log",
    "prepare_resume",
    "smooth_poses",
    "smooth_two_hands",
    "trusted_dots",
]
