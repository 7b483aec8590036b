"""``dotglove replay OUT --stream URL``: stream a recorded ``poses.jsonl`` at its own rate.

So AR developers can build against recordings: every record becomes the same message the
live loop sends (:func:`dotglove.stream.frame_message`; a two-hand recording's frames,
``"hands"`` in its header, :func:`dotglove.stream.hands_message` with both hands), sent
when its ``time_s`` comes (scaled by ``--speed``). ``capture_time_s`` is the record's
``time_s``; ``latency_ms`` is how late the message left against that schedule. ``--loop``
starts over at the end; ``--wait-clients N`` holds the first message until N WebSocket
clients are connected.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dotglove.formats import (
    HAND_SIDES,
    PoseRecord,
    ResultFileError,
    TwoHandRecord,
    poses_hands,
    poses_side,
    read_poses,
)
from dotglove.offline import stop_on_signals
from dotglove.stream import Mappers, Streamer, tracked_message
from dotglove.xrhand import XrHandMapper
from handmodel import DotGloveError, load_hand

log = logging.getLogger(__name__)


def replay_messages(
    records: Sequence[PoseRecord | TwoHandRecord], mapper: Mappers
) -> list[dict[str, Any]]:
    """The stream messages of recorded frames (without latency), in order: one-hand
    records with one mapper, :class:`TwoHandRecord` with ``{side: mapper}``."""
    return [tracked_message(r, mapper, frame=r.frame, capture_time_s=r.time_s) for r in records]


def default_mappers(records: Sequence[PoseRecord | TwoHandRecord]) -> Mappers:
    """The committed hands' mappers: right for one-hand records, both for two-hand."""
    if records and isinstance(records[0], TwoHandRecord):
        return {s: XrHandMapper(load_hand(side=s)) for s in HAND_SIDES}
    return XrHandMapper(load_hand())


def read_recording(path: str | Path) -> tuple[list[PoseRecord] | list[TwoHandRecord], Mappers]:
    """A ``poses.jsonl``'s frames and the mappers of the hands it was tracked with: a
    two-hand file's frames as :class:`TwoHandRecord` (both hands read, frame by frame)."""
    sides = poses_hands(path)
    if len(sides) == 1:
        header, records = read_poses(path)
        return records, XrHandMapper(load_hand(side=poses_side(header)))
    per_side = {s: read_poses(path, hand=s)[1] for s in sides}
    if len({len(r) for r in per_side.values()}) != 1:  # one torn last line drops both
        raise ResultFileError(f"{path}: the hands hold different numbers of frames")
    both = [
        TwoHandRecord(r.frame, r.time_s, {s: per_side[s][i] for s in sides})
        for i, r in enumerate(per_side[sides[0]])
    ]
    return both, {s: XrHandMapper(load_hand(side=s)) for s in sides}


def replay(
    records: Sequence[PoseRecord | TwoHandRecord],
    streamer: Streamer,
    *,
    speed: float = 1.0,
    loop: bool = False,
    stop: Any = None,
    mapper: Mappers | None = None,
) -> int:
    """Send ``records`` on their own schedule; returns the messages sent. ``mapper``:
    as for :func:`replay_messages` (default :func:`default_mappers`)."""
    if not records:
        return 0
    mapper = mapper or default_mappers(records)
    messages = replay_messages(records, mapper)
    times = [r.time_s for r in records]
    sent = 0
    while True:
        start = time.perf_counter()
        for t, message in zip(times, messages, strict=True):
            due = start + (t - times[0]) / speed
            while (wait := due - time.perf_counter()) > 0:
                if stop and stop():
                    return sent
                time.sleep(min(wait, 0.05))
            if stop and stop():
                return sent
            streamer.send(message, arrival_s=due)
            sent += 1
        if not loop:
            return sent


def _cmd_replay(args: argparse.Namespace) -> int:
    if not args.stream:
        raise DotGloveError("replay needs at least one --stream URL")
    if not args.speed > 0:
        raise DotGloveError(f"--speed must be positive, got {args.speed}")
    result = Path(args.result)
    path = result / "poses.jsonl" if result.is_dir() else result
    records, mapper = read_recording(path)  # the hands it was tracked with
    sides = tuple(mapper) if isinstance(mapper, Mapping) else (mapper.hand.side,)
    with Streamer(list(args.stream), hands=sides) as streamer:
        for sink in streamer.sinks:
            page = getattr(sink, "page_url", None)
            sys.stdout.write(
                f"streaming to {sink.url}" + (f" (page: {page})" if page else "") + "\n"
            )
        sys.stdout.flush()
        deadline = time.perf_counter() + args.wait_timeout
        while args.wait_clients and time.perf_counter() < deadline:
            clients = sum(getattr(s, "clients", 0) for s in streamer.sinks)
            if clients >= args.wait_clients:
                break
            time.sleep(0.05)
        with stop_on_signals() as flag:
            n = replay(
                records,
                streamer,
                speed=args.speed,
                loop=args.loop,
                stop=lambda: flag["stop"],
                mapper=mapper,
            )
    sys.stdout.write(f"replayed {n} frames of {path}\n")
    return 0


def register(sub: Any) -> None:
    """Add the ``replay`` subcommand."""
    text = "stream a recorded poses.jsonl to engines (WebSocket, OSC, LSL) at its own rate"
    p = sub.add_parser("replay", help=text, description=text)
    p.add_argument("result", help="poses.jsonl or the folder holding it")
    p.add_argument(
        "--stream", action="append", metavar="URL", help="ws://HOST:PORT, osc://HOST:PORT or lsl"
    )
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (1 = recorded rate)")
    p.add_argument("--loop", action="store_true", help="start over at the end (Ctrl-C stops)")
    p.add_argument(
        "--wait-clients", type=int, default=0, metavar="N", help="wait for N WebSocket clients"
    )
    p.add_argument(
        "--wait-timeout", type=float, default=30.0, help="longest wait for clients [s] (30)"
    )
    p.set_defaults(func=_cmd_replay)
