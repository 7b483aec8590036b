"""The live viewer: one meshcat server process, updated once per tracked frame.

meshcat's own ``Visualizer()`` starts its server in a new session and only kills it at
interpreter exit, so a crashed or killed tracker leaves it running. Here the server is our
child: :class:`LiveViewer` terminates it on ``__exit__`` (also when the body raises or on
Ctrl-C), and the server itself exits when its parent process disappears (a watchdog thread
in the child), so not even ``kill -9`` of the tracker orphans it.

A frame is sent as one batch: all commands are written to the server's socket back to back
and the acknowledgements collected afterwards, instead of one round trip per command.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import selectors
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from types import TracebackType
from typing import IO, Any

import umsgpack
import zmq

from handmodel import HandModel
from viewer._meshcat import meshcat
from viewer.frame import FrameView, ViewerError
from viewer.scene import HandScene, named_scenes

logger = logging.getLogger(__name__)

# Runs in the child: exit as soon as the parent is gone (re-parented), then serve.
_BOOTSTRAP = """
import os, sys, threading, time
parent = int(sys.argv[1])
def _watch():
    while os.getppid() == parent:
        time.sleep(0.2)
    os._exit(0)
threading.Thread(target=_watch, daemon=True).start()
sys.argv = ["meshcat-server", *sys.argv[2:]]
from meshcat.servers.zmqserver import main
main()
"""


class _ServerWindow:
    """A meshcat "window" (what ``meshcat.Visualizer`` sends commands to) that owns its
    server process and can batch commands."""

    def __init__(self, startup_timeout_s: float, reply_timeout_s: float) -> None:
        self.reply_timeout_ms = int(1000 * reply_timeout_s)
        self._stderr: IO[bytes] = tempfile.TemporaryFile()
        self.process = subprocess.Popen(
            [sys.executable, "-u", "-c", _BOOTSTRAP, str(os.getpid())],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            # A new session keeps a terminal's Ctrl-C away from the server: we stop it.
            start_new_session=True,
        )
        self._socket: zmq.Socket | None = None
        self._queue: list[list[bytes]] | None = None
        try:
            self.zmq_url, self.web_url = self._read_urls(startup_timeout_s)
            self._socket = zmq.Context.instance().socket(zmq.DEALER)
            self._socket.setsockopt(zmq.LINGER, 0)
            self._socket.connect(self.zmq_url)
        except BaseException:
            self.close()
            raise

    def _read_urls(self, timeout_s: float) -> tuple[str, str]:
        stdout = self.process.stdout
        if stdout is None:
            raise ViewerError("the meshcat server was started without a stdout pipe")
        urls: dict[str, str] = {}
        buffer = b""
        deadline = time.monotonic() + timeout_s
        # Raw reads on the descriptor: a buffered readline() could swallow the second line
        # and leave select() waiting for bytes that already arrived.
        fd = stdout.fileno()
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while len(urls) < 2:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    raise ViewerError(
                        f"the meshcat server did not report its URLs within {timeout_s} s"
                        f"{self._stderr_tail()}"
                    )
                chunk = os.read(fd, 4096)
                if not chunk:
                    self.process.wait(timeout_s)
                    raise ViewerError(
                        f"the meshcat server exited with code {self.process.returncode}"
                        f"{self._stderr_tail()}"
                    )
                buffer += chunk
                *lines, buffer = buffer.split(b"\n")
                for line in lines:
                    m = re.match(
                        r"^(zmq_url|web_url)=(.*)$", line.decode("utf-8", "replace").strip()
                    )
                    if m:
                        urls[m.group(1)] = m.group(2)
        return urls["zmq_url"], urls["web_url"]

    def _stderr_tail(self) -> str:
        self._stderr.seek(0)
        tail = self._stderr.read()[-2000:].decode("utf-8", "replace").strip()
        return f"; its stderr ends with:\n{tail}" if tail else ""

    # -- the meshcat window protocol ------------------------------------------------------

    def send(self, command: Any) -> None:
        data = command.lower()
        frames = [data["type"].encode(), data["path"].encode(), umsgpack.packb(data)]
        if self._queue is not None:
            self._queue.append(frames)
        else:
            self._request(frames)

    def get_scene(self) -> str:
        """The server's static HTML of the current scene."""
        return self._request([b"get_scene"]).decode("utf-8")

    def _request(self, frames: list[bytes]) -> bytes:
        self._send(frames)
        return self._recv()

    def _send(self, frames: list[bytes]) -> None:
        if self._socket is None:
            raise ViewerError("the live viewer is closed")
        self._socket.send_multipart([b"", *frames])  # empty delimiter: the server is REP

    def _recv(self) -> bytes:
        if self._socket is None:
            raise ViewerError("the live viewer is closed")
        if not self._socket.poll(self.reply_timeout_ms):
            state = "exited" if self.process.poll() is not None else "is running but silent"
            raise ViewerError(
                f"no reply from the meshcat server within {self.reply_timeout_ms} ms; "
                f"the server {state}{self._stderr_tail()}"
            )
        return self._socket.recv_multipart()[-1]

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Queue every command sent inside, then send them back to back and collect the
        replies (the server answers them in order)."""
        self._queue = []
        try:
            yield
            queue, self._queue = self._queue, None
            for frames in queue:
                self._send(frames)
            for _ in queue:
                reply = self._recv()
                if reply != b"ok":
                    raise ViewerError(f"the meshcat server refused a command: {reply!r}")
        finally:
            self._queue = None

    def close(self, timeout_s: float = 5.0) -> None:
        """Close the socket and stop the server (terminate, then kill); idempotent."""
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()
        self._stderr.close()


class LiveViewer:
    """A live meshcat view of a tracked hand, as a context manager.

    ::

        with LiveViewer(hand, glove, rig=rig) as viewer:
            print("open", viewer.url)
            for frame_view in tracker:
                viewer.show(frame_view)

    Parameters
    ----------
    hand : HandModel
        The hand to draw.
    glove : handmodel.Glove, optional
        When given, frames with labels but without ``model_xyz`` get their model dots from
        the glove's rigid attachment at the fitted ``q``.
    rig : StereoRig or duck-typed object, optional
        The cameras, drawn as frusta.
    color_mode : {"hue", "correct", "outlier"}
        Dot colouring, see :func:`viewer.scene.dot_colors`.
    startup_timeout_s, reply_timeout_s : float
        How long [s] to wait for the server to start and to answer a batch.
    **scene_options
        Passed to :class:`viewer.scene.HandScene` (view target, offset, sizes, colours).

    Two hands in one view: :meth:`of_hands`, then :meth:`show` takes a frame per hand.
    """

    def __init__(
        self,
        hand: HandModel,
        glove: Any = None,
        *,
        rig: Any = None,
        color_mode: str = "hue",
        startup_timeout_s: float = 30.0,
        reply_timeout_s: float = 10.0,
        **scene_options: Any,
    ) -> None:
        self.scene = HandScene(hand, glove=glove, rig=rig, color_mode=color_mode, **scene_options)
        #: Every hand's scene; the first draws the view and the cameras.
        self.scenes: tuple[HandScene, ...] = (self.scene,)
        self.startup_timeout_s = float(startup_timeout_s)
        self.reply_timeout_s = float(reply_timeout_s)
        self._window: _ServerWindow | None = None
        self._vis: meshcat.Visualizer | None = None

    @classmethod
    def of_hands(
        cls,
        hands: Mapping[str, tuple[HandModel, Any]],
        *,
        rig: Any = None,
        color_mode: str = "hue",
        **options: Any,
    ) -> LiveViewer:
        """Several hands in one view: ``hands`` ``{name: (HandModel, glove or None)}``
        (two hands: ``"right"`` and ``"left"``), each under its own node and with its own
        skin colour (:func:`viewer.scene.named_scenes`); ``options`` as for the constructor."""
        if not hands:
            raise ViewerError("of_hands() needs at least one hand, got none")
        timeouts = {
            k: options.pop(k) for k in ("startup_timeout_s", "reply_timeout_s") if k in options
        }
        scenes = named_scenes(hands, rig=rig, color_mode=color_mode, **options)
        out = cls(scenes[0].hand, scenes[0].glove, rig=rig, color_mode=color_mode, **timeouts)
        out.scene, out.scenes = scenes[0], tuple(scenes)
        return out

    def __enter__(self) -> LiveViewer:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def open(self) -> None:
        """Start the server and draw the static scene (idempotent)."""
        if self._window is not None and self._window.process.poll() is None:
            return
        self._window = _ServerWindow(self.startup_timeout_s, self.reply_timeout_s)
        try:
            self._vis = meshcat.Visualizer(window=self._window)
            with self._window.batch():
                self.scenes[0].setup(self._vis)
                for scene in self.scenes[1:]:
                    scene.setup_hand(self._vis)
        except BaseException:
            self.close()
            raise
        logger.info("meshcat viewer: open %s", self.url)

    def close(self) -> None:
        """Stop the server (idempotent); the process is reaped before this returns."""
        if self._window is not None:
            self._window.close()
            logger.debug("meshcat server (pid %d) stopped", self._window.process.pid)
        self._vis = None

    @property
    def url(self) -> str:
        """The address to open in a browser."""
        return self._live_window().web_url

    @property
    def server_process(self) -> subprocess.Popen[bytes]:
        """The server's process (``poll()`` is ``None`` while it runs)."""
        if self._window is None:
            raise ViewerError("the live viewer was never opened")
        return self._window.process

    @property
    def visualizer(self) -> meshcat.Visualizer:
        """The underlying ``meshcat.Visualizer``, to draw extra things."""
        self._live_window()
        if self._vis is None:
            raise ViewerError("the live viewer is not running")
        return self._vis

    def _live_window(self) -> _ServerWindow:
        if self._window is None or self._window.process.poll() is not None:
            raise ViewerError(
                "the live viewer is not running; use it inside `with LiveViewer(...)`"
            )
        return self._window

    def show(self, frame: FrameView | Mapping[str, FrameView | None]) -> None:
        """Draw one frame, sent to the server as one batch: a :class:`FrameView`, or with
        several hands (:meth:`of_hands`) ``{name: FrameView or None}``, a hand without a
        view (no pose this frame) hidden."""
        if isinstance(frame, Mapping):
            views = dict(frame)
            unknown = sorted(set(views) - {s.name for s in self.scenes})
            if unknown:
                names = [s.name for s in self.scenes]
                raise ViewerError(f"show() got views of {unknown}; this viewer's hands: {names}")
        elif isinstance(frame, FrameView):
            views = {self.scene.name: frame}
        else:
            raise ViewerError(
                f"show() takes a FrameView or {{hand: FrameView}}, got {type(frame).__name__}"
            )
        for view in views.values():
            if view is not None and not isinstance(view, FrameView):
                raise ViewerError(f"show() takes FrameViews, got {type(view).__name__}")
        window = self._live_window()
        vis = self.visualizer
        with window.batch():
            for scene in self.scenes:
                if scene.name not in views:
                    continue
                view = views[scene.name]
                if view is not None:
                    scene.show(vis, view)
                if len(self.scenes) > 1:  # a hand without a pose disappears, then returns
                    vis[scene.hand_node].set_property("visible", view is not None)
                if view is None:
                    for node in (scene.dots_node, scene.model_node, scene.links_node):
                        vis[node].set_property("visible", False)
                    vis[scene.ghost_node].set_property("visible", False)

    def static_html(self) -> str:
        """The current scene as one self-contained HTML page (meshcat's static export)."""
        return self._live_window().get_scene()
