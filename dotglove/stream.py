"""The hands streamed to engines: one JSON message per frame over WebSocket, OSC and LSL.

Every message is a JSON object (schema: ``dotglove/schema/hand_frame.schema.json``).
One hand (``version`` 1, :func:`frame_message`): ``frame``, ``capture_time_s``,
``latency_ms``, ``space``, ``skew_ms`` and ``right_delay_ms`` (the right *camera*'s), and
the hand's own ``hand`` (``"right"`` or ``"left"``), ``status``, ``joints`` (the 26
OpenXR hand joints of :mod:`dotglove.xrhand` in that hand's convention, or null without a
pose), the raw ``q`` and ``digits`` (per-digit confidence, when the pipeline gives it).
Two hands (``version`` 2, :func:`hands_message`): the same frame entries once, and
``hands``: ``{"right": {status, joints, q, digits}, "left": {…}}`` — one joint set per
hand, keyed as OpenXR's ``XR_HAND_RIGHT_EXT`` / ``XR_HAND_LEFT_EXT`` and WebXR's
``handedness``, both keys always there. A client that knows only version 1 sees the
version and stops instead of misreading the other hand.

Transports (``--stream URL``, repeatable):

``ws://HOST:PORT``
    A WebSocket server (``websockets``); every connected client gets every message as a
    text frame. The same port serves the browser client over plain HTTP
    (``http://HOST:PORT/``): a page that draws the joints live. Port 0 picks a free one.
``osc://HOST:PORT``
    An OSC bundle (``python-osc``, UDP) per frame to that address. One hand:
    ``/dotglove/frame`` (frame, capture_time_s as a double, latency_ms, status),
    ``/dotglove/hand`` (``right`` or ``left``), ``/dotglove/joint/NAME`` (x, y, z, qx, qy,
    qz, qw, radius) per joint when there is a pose, ``/dotglove/q`` (27 floats),
    ``/dotglove/json`` (the whole message as a string). Two hands: a bundle per hand,
    the same under the hand's prefix — ``/dotglove/right/frame``,
    ``/dotglove/right/joint/NAME``, ``/dotglove/right/q``, ``/dotglove/right/json`` (that
    hand's one-hand message, :func:`one_hand_message`), ``/dotglove/left/…`` — so each
    datagram stays the size of a one-hand one (6–7.5 kB; both hands in one bundle, over
    12 kB, would pass the 8 kB python-osc's server reads).
``lsl`` (or ``lsl://NAME``)
    A Lab Streaming Layer outlet (``pylsl``; its wheel ships ``liblsl``): one string
    channel carrying the JSON, type ``HandPose``, name ``dotglove`` by default, each
    sample stamped with the capture time on LSL's clock, so recordings of other signals
    line up with the hand; the stream's description lists its hands.

Sending never blocks the tracking loop: the WebSocket server runs its own event loop in
a thread, OSC is one UDP datagram, LSL queues in its own threads.
"""

from __future__ import annotations

import asyncio
import contextlib
import http
import json
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from dotglove.formats import HAND_SIDES  # the hands a message names, in ``hands`` order
from dotglove.xrhand import SPACE, XR_JOINTS, HandJoints, XrHandMapper
from handmodel import DotGloveError

log = logging.getLogger(__name__)

MESSAGE_FORMAT = "dotglove-hand-frame"
#: One hand's message (adding ``hand`` kept it version 1: no reader of it breaks).
MESSAGE_VERSION = 1
#: Both hands' message (``hands``: a layout a version-1 reader cannot read).
HANDS_VERSION = 2
#: The JSON Schema every message validates against.
SCHEMA_PATH = Path(__file__).resolve().parent / "schema" / "hand_frame.schema.json"
#: The browser client the WebSocket server serves at ``/``.
PAGE_PATH = Path(__file__).resolve().parent / "web" / "hand.html"


class StreamError(DotGloveError):
    """A stream URL that cannot be parsed or opened, or a transport that is missing."""


def _round(x: Any, digits: int = 6) -> Any:
    return np.round(np.asarray(x, dtype=float), digits).tolist()


def _digits_json(digits: Any) -> dict | None:
    """Per-digit confidence as JSON (dicts or dataclasses per digit), or None."""
    if not digits:
        return None
    out = {}
    for name, d in dict(digits).items():
        # fitting.digits.DigitReport (live), or its JSON form (a recorded poses.jsonl)
        doc = d.to_json() if hasattr(d, "to_json") else asdict(d) if is_dataclass(d) else dict(d)
        out[str(name)] = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in doc.items()
        }
    return out


def _check_side(side: str) -> str:
    if side not in HAND_SIDES:
        raise StreamError(f"a message's hand is 'right' or 'left', got {side!r}")
    return side


def _frame_entries(
    frame: int,
    capture_time_s: float,
    latency_ms: float,
    skew_ms: float | None,
    right_delay_ms: float | None,
    version: int,
) -> dict[str, Any]:
    """The entries one frame's message has once, whatever its hands."""
    return {
        "format": MESSAGE_FORMAT,
        "version": version,
        "frame": int(frame),
        "capture_time_s": round(float(capture_time_s), 6),
        "latency_ms": round(max(float(latency_ms), 0.0), 3),
        "space": SPACE,
        "skew_ms": None if skew_ms is None else round(float(skew_ms), 3),
        "right_delay_ms": None if right_delay_ms is None else round(float(right_delay_ms), 3),
    }


def hand_entry(
    *, status: str, q: np.ndarray | None, joints: HandJoints | None, digits: Any = None
) -> dict[str, Any]:
    """One hand's entries: ``status``, ``digits``, ``joints`` and ``q`` (module docstring)."""
    return {
        "status": status,
        "digits": _digits_json(digits),
        "joints": None if joints is None else joints.as_json(),
        "q": None if q is None else _round(q, 8),
    }


def pose_args(pose: Any, mapper: XrHandMapper) -> dict[str, Any]:
    """A tracked frame's ``status``, ``q``, ``joints`` (mapped) and ``digits``: the
    arguments of :func:`hand_entry` and :func:`frame_message`. ``pose``: anything with
    ``status``, ``q`` and optionally ``digits`` (a ``FrameResult``, a ``PoseRecord``)."""
    q = pose.q
    return {
        "status": pose.status,
        "q": q,
        "joints": None if q is None else mapper.joints(q),
        "digits": getattr(pose, "digits", None),
    }


def frame_message(
    *,
    frame: int,
    capture_time_s: float,
    latency_ms: float,
    status: str,
    q: np.ndarray | None,
    joints: HandJoints | None,
    digits: Any = None,
    skew_ms: float | None = None,
    right_delay_ms: float | None = None,
    hand: str | None = None,
) -> dict[str, Any]:
    """One hand's message, version 1 (see the module docstring and the schema).
    ``hand``: the tracked hand's side (default: the side of ``joints``; right without
    joints)."""
    if hand is None:
        hand = "right" if joints is None else joints.side
    elif _check_side(hand) and joints is not None and joints.side != hand:
        raise StreamError(f"joints of the {joints.side} hand in a message of the {hand} hand")
    return {
        **_frame_entries(
            frame, capture_time_s, latency_ms, skew_ms, right_delay_ms, MESSAGE_VERSION
        ),
        "hand": _check_side(hand),
        **hand_entry(status=status, q=q, joints=joints, digits=digits),
    }


def hands_message(
    *,
    frame: int,
    capture_time_s: float,
    latency_ms: float,
    hands: dict[str, dict[str, Any]],
    skew_ms: float | None = None,
    right_delay_ms: float | None = None,
) -> dict[str, Any]:
    """Both hands' message, version 2: ``hands`` maps ``"right"`` and ``"left"`` to each
    hand's :func:`hand_entry` (its joints mapped with that hand's model)."""
    if set(hands) != set(HAND_SIDES):
        raise StreamError(f"a two-hand message needs the right and left hand, got {sorted(hands)}")
    return {
        **_frame_entries(frame, capture_time_s, latency_ms, skew_ms, right_delay_ms, HANDS_VERSION),
        "hands": {s: hands[s] for s in HAND_SIDES},
    }


#: One mapper (one hand) or one per side (two hands).
Mappers = XrHandMapper | Mapping[str, XrHandMapper]


def tracked_message(
    tracked: Any,
    mapper: Mappers,
    *,
    frame: int,
    capture_time_s: float,
    latency_ms: float = 0.0,
    skew_ms: float | None = None,
    right_delay_ms: float | None = None,
) -> dict[str, Any]:
    """The message of a tracked frame: one hand's (``tracked`` a ``FrameResult`` or a
    ``PoseRecord``, with its hand's ``mapper``) or both hands' (anything with ``hands``,
    ``{side: one hand's frame}``: a ``TwoHandResult``, a ``TwoHandRecord``; ``mapper``
    ``{side: XrHandMapper}``)."""
    frame_args = {
        "frame": frame,
        "capture_time_s": capture_time_s,
        "latency_ms": latency_ms,
        "skew_ms": skew_ms,
        "right_delay_ms": right_delay_ms,
    }
    hands = getattr(tracked, "hands", None)
    if hands is not None:
        if not isinstance(mapper, Mapping):
            raise StreamError("two-hand frames need a mapper per hand: {side: XrHandMapper}")
        entries = {s: hand_entry(**pose_args(hands[s], mapper[s])) for s in HAND_SIDES}
        return hands_message(hands=entries, **frame_args)
    if isinstance(mapper, Mapping):
        raise StreamError("one-hand frames need one XrHandMapper, got one per hand")
    return frame_message(hand=mapper.hand.side, **frame_args, **pose_args(tracked, mapper))


def one_hand_message(message: dict[str, Any], side: str) -> dict[str, Any]:
    """One hand of a two-hand message as that hand's one-hand message (version 1)."""
    if "hands" not in message:
        raise StreamError("one_hand_message takes a two-hand message (version 2)")
    shared = {k: v for k, v in message.items() if k != "hands" and not k.startswith("_")}
    return {
        **shared,
        "version": MESSAGE_VERSION,
        "hand": _check_side(side),
        **message["hands"][side],
    }


class WebSocketSink:
    """A WebSocket server broadcasting each message; serves the browser page over HTTP."""

    def __init__(self, host: str, port: int) -> None:
        try:
            from websockets.asyncio.server import broadcast, serve
        except ImportError as exc:  # pragma: no cover - the dependency is declared
            raise StreamError("ws:// streams need the 'websockets' package") from exc
        self._broadcast = broadcast
        self._page = PAGE_PATH.read_bytes()
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._server: Any = None
        self._stop: asyncio.Future | None = None

        async def handler(connection: Any) -> None:
            await connection.wait_closed()

        async def main() -> None:
            try:
                self._server = await serve(
                    handler, host, port, process_request=self._http, compression=None
                )
            except OSError as exc:
                self._error = exc
                self._ready.set()
                return
            self._stop = self._loop.create_future()
            self._ready.set()
            await self._stop
            self._server.close()
            await self._server.wait_closed()

        self._thread = threading.Thread(
            target=self._loop.run_until_complete, args=(main(),), name="ws stream", daemon=True
        )
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None or self._server is None:
            raise StreamError(f"cannot serve ws://{host}:{port}: {self._error}")
        sock = next(iter(self._server.sockets))
        self.host, self.port = sock.getsockname()[:2]
        self.url = f"ws://{self.host}:{self.port}"
        self.page_url = f"http://{self.host}:{self.port}/"

    def _http(self, connection: Any, request: Any) -> Any:
        """Plain HTTP GET: the browser page; a WebSocket upgrade goes on to the handler."""
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        if request.path.split("?")[0] not in ("/", "/index.html"):
            return connection.respond(http.HTTPStatus.NOT_FOUND, "not found\n")
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        headers = Headers(
            [
                ("Content-Type", "text/html; charset=utf-8"),
                ("Content-Length", str(len(self._page))),
                ("Cache-Control", "no-store"),
                ("Connection", "close"),
            ]
        )
        return Response(http.HTTPStatus.OK.value, "OK", headers, self._page)

    @property
    def clients(self) -> int:
        """Connected WebSocket clients."""
        return 0 if self._server is None else len(self._server.connections)

    def send(self, message: dict[str, Any], text: str) -> None:
        self._loop.call_soon_threadsafe(self._broadcast, self._server.connections, text)

    def close(self) -> None:
        if self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stop.set_result, None)
        self._thread.join(timeout=5.0)
        if not self._thread.is_alive():
            self._loop.close()


class OscSink:
    """OSC bundles over UDP to ``host:port``."""

    def __init__(self, host: str, port: int) -> None:
        from pythonosc.udp_client import SimpleUDPClient

        self.client = SimpleUDPClient(host, port)
        self.url = f"osc://{host}:{port}"

    @staticmethod
    def bundle(message: dict[str, Any], text: str, prefix: str = "/dotglove") -> Any:
        """The OSC bundle of a one-hand message (see the module docstring); under
        ``prefix`` ``/dotglove/SIDE`` it is that hand's bundle of a two-hand frame."""
        from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
        from pythonosc.osc_message_builder import OscMessageBuilder

        bundle = OscBundleBuilder(IMMEDIATELY)

        def add(address: str, args: list[tuple[Any, str]]) -> None:
            mb = OscMessageBuilder(address=address)
            for value, kind in args:
                mb.add_arg(value, kind)
            bundle.add_content(mb.build())

        add(
            f"{prefix}/frame",
            [
                (message["frame"], "i"),
                (message["capture_time_s"], "d"),
                (float(message["latency_ms"]), "f"),
                (message["status"], "s"),
            ],
        )
        if prefix == "/dotglove":  # which hand (absent in messages from before the left)
            add("/dotglove/hand", [(message.get("hand", "right"), "s")])
        for joint in message["joints"] or ():
            values = [*joint["position"], *joint["orientation"], joint["radius"]]
            add(f"{prefix}/joint/{joint['name']}", [(float(v), "f") for v in values])
        if message["q"] is not None:
            add(f"{prefix}/q", [(float(v), "f") for v in message["q"]])
        add(f"{prefix}/json", [(text, "s")])
        return bundle.build()

    @classmethod
    def bundles(cls, message: dict[str, Any], text: str) -> list[Any]:
        """The OSC bundles of one message: one, or a two-hand frame's one per hand."""
        if "hands" not in message:
            return [cls.bundle(message, text)]
        out = []
        for side in message["hands"]:
            doc = one_hand_message(message, side)
            out.append(cls.bundle(doc, json.dumps(doc, separators=(",", ":")), f"/dotglove/{side}"))
        return out

    def send(self, message: dict[str, Any], text: str) -> None:
        try:
            for bundle in self.bundles(message, text):
                self.client.send(bundle)
        except OSError as exc:  # nobody listening, a full buffer: drop this frame
            log.debug("osc send failed: %s", exc)

    def close(self) -> None:
        self.client._sock.close()


class LslSink:
    """A Lab Streaming Layer outlet: one string channel of JSON messages."""

    def __init__(
        self, name: str = "dotglove", fps: float = 0.0, hands: tuple[str, ...] = ("right",)
    ) -> None:
        try:
            import pylsl
        except (ImportError, RuntimeError, OSError) as exc:
            raise StreamError(f"lsl streams need pylsl with its liblsl: {exc}") from exc
        self._pylsl = pylsl
        info = pylsl.StreamInfo(
            name, "HandPose", 1, float(fps), pylsl.cf_string, f"dotglove-{name}"
        )
        desc = info.desc()
        desc.append_child_value("format", MESSAGE_FORMAT)
        desc.append_child_value("version", str(MESSAGE_VERSION))
        desc.append_child_value("space", SPACE)
        sides = desc.append_child("hands")  # one: version-1 messages; both: version 2
        for side in hands:
            sides.append_child_value("hand", _check_side(side))
        joints = desc.append_child("joints")
        for n in XR_JOINTS:
            joints.append_child_value("joint", n)
        self.outlet = pylsl.StreamOutlet(info)
        self.name = name
        self.url = f"lsl://{name}"

    def send(self, message: dict[str, Any], text: str) -> None:
        age = message.get("_age_s", 0.0)
        self.outlet.push_sample([text], self._pylsl.local_clock() - age)

    def close(self) -> None:
        del self.outlet


def open_sink(url: str, fps: float = 0.0, hands: tuple[str, ...] = ("right",)) -> Any:
    """The transport of a ``--stream`` URL (module docstring); ``hands``: the sides the
    messages carry (LSL's stream description names them)."""
    if url == "lsl":
        return LslSink(fps=fps, hands=hands)
    parts = urlsplit(url)
    if parts.scheme == "lsl":
        return LslSink(parts.netloc or "dotglove", fps=fps, hands=hands)
    if parts.scheme in ("ws", "osc"):
        try:
            host, port = parts.hostname, parts.port
        except ValueError as exc:
            raise StreamError(f"bad port in stream URL {url!r}") from exc
        if not host or port is None:
            raise StreamError(
                f"stream URL {url!r} needs HOST:PORT, e.g. {parts.scheme}://127.0.0.1:9000"
            )
        if parts.scheme == "ws":
            return WebSocketSink(host, port)
        if port == 0:
            raise StreamError(f"osc:// needs the receiver's port, got {url!r}")
        return OscSink(host, port)
    raise StreamError(
        f"unknown stream URL {url!r}: use ws://HOST:PORT, osc://HOST:PORT or lsl[://NAME]"
    )


class Streamer:
    """Fan-out of each message to every sink of a list of ``--stream`` URLs.

    Parameters
    ----------
    urls : list of str
    fps : float
        Nominal rate [Hz] given to LSL (0: irregular).
    hands : tuple of str
        The hands the messages carry: one side, or ``HAND_SIDES`` (two-hand messages).
    """

    def __init__(
        self, urls: list[str], fps: float = 0.0, hands: tuple[str, ...] = ("right",)
    ) -> None:
        self.sinks: list[Any] = []
        try:
            for url in urls:
                self.sinks.append(open_sink(url, fps, tuple(hands)))
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Streamer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(
        self,
        message: dict[str, Any],
        arrival_s: float | None = None,
        capture_s: float | None = None,
    ) -> float:
        """Send one message to every sink; returns when it was handed off [s, perf clock].

        Parameters
        ----------
        message : dict
            From :func:`frame_message` or :func:`hands_message`.
        arrival_s : float, optional
            When the pair arrived (``time.perf_counter`` clock) [s]: ``latency_ms`` is set
            to the time since, just before the message is serialised.
        capture_s : float, optional
            When the left image arrived (same clock) [s]: LSL stamps the sample with it.
        """
        if arrival_s is not None:
            message["latency_ms"] = round((time.perf_counter() - arrival_s) * 1e3, 3)
        text = json.dumps(message, separators=(",", ":"))
        age = 0.0 if capture_s is None else max(time.perf_counter() - capture_s, 0.0)
        stamped = {**message, "_age_s": age}
        for sink in self.sinks:
            sink.send(stamped, text)
        return time.perf_counter()

    def close(self) -> None:
        for sink in self.sinks:
            with contextlib.suppress(OSError, RuntimeError):  # must not mask the real error
                sink.close()
        self.sinks = []
