"""A tracked take as a meshcat animation, and its export as one static HTML file.

The export needs no server: a recording "window" collects the meshcat commands that the
live viewer would send, and the page replays them into meshcat's bundled viewer
(``main.min.js``), like meshcat's own static export. The hand's geometry is animated by
transform tracks; each frame's dots, model dots and lines are their own objects, shown
only during their frame by a ``visible`` track, because meshcat cannot animate geometry.
"""

from __future__ import annotations

import base64
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import umsgpack

from handmodel import HandModel
from viewer._meshcat import animation as ma
from viewer._meshcat import meshcat
from viewer.frame import FrameView, ViewerError
from viewer.scene import ROOT, HandScene, named_scenes

logger = logging.getLogger(__name__)

FRAMES = f"{ROOT}/frames"

_VIEWER_JS = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"

_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
<script>{viewer_js}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var commands = [{commands}];
for (const b64 of commands) {{
  viewer.handle_command_bytearray(Uint8Array.from(atob(b64), c => c.charCodeAt(0)));
}}
</script>
</body>
</html>
"""


class RecordingWindow:
    """A meshcat "window" that records commands instead of sending them to a server."""

    def __init__(self) -> None:
        self.commands: list[bytes] = []

    def send(self, command: Any) -> None:
        self.commands.append(umsgpack.packb(command.lower()))

    def get_scene(self, title: str = "dotglove") -> str:
        """A self-contained HTML page that replays the recorded commands in order."""
        try:
            viewer_js = _VIEWER_JS.read_text(encoding="utf-8")
        except OSError as exc:
            raise ViewerError(f"meshcat's viewer script {_VIEWER_JS} is unreadable: {exc}") from exc
        # Replayed synchronously and in order, unlike fetch()-ed data URLs.
        commands = ",\n".join(f'"{base64.b64encode(c).decode("ascii")}"' for c in self.commands)
        return _PAGE.format(title=title, viewer_js=viewer_js, commands=commands)


def recording_visualizer() -> tuple[meshcat.Visualizer, RecordingWindow]:
    """A ``meshcat.Visualizer`` that records into a :class:`RecordingWindow` (no server)."""
    window = RecordingWindow()
    return meshcat.Visualizer(window=window), window


def _check_frames(frames: Sequence[FrameView], fps: float) -> None:
    if len(frames) == 0:
        raise ViewerError("a replay needs at least one frame, got none")
    for i, f in enumerate(frames):
        if not isinstance(f, FrameView):
            raise ViewerError(f"frame {i} is a {type(f).__name__}, not a FrameView")
    if not fps > 0:
        raise ViewerError(f"fps must be > 0, got {fps}")


def _check_hand_frames(
    scenes: Sequence[HandScene], frames: Sequence[Mapping[str, FrameView | None]], fps: float
) -> None:
    names = [s.name for s in scenes]
    if not scenes or len(set(names)) != len(names) or (len(names) > 1 and "" in names):
        raise ViewerError(f"the hands of one view need distinct names, got {names}")
    if len(frames) == 0:
        raise ViewerError("a replay needs at least one frame, got none")
    for i, row in enumerate(frames):
        if not isinstance(row, Mapping) or not set(row) <= set(names):
            raise ViewerError(f"frame {i} must map hands {names} to FrameView or None, got {row!r}")
        views = [v for v in row.values() if v is not None]
        if not views or not all(isinstance(v, FrameView) for v in views):
            raise ViewerError(f"frame {i} must show at least one hand as a FrameView, got {row!r}")
    if not fps > 0:
        raise ViewerError(f"fps must be > 0, got {fps}")


def animate(
    vis: Any,
    scene: HandScene,
    frames: Sequence[FrameView],
    fps: float,
    *,
    play: bool = True,
    repetitions: int = 1,
) -> ma.Animation:
    """Draw a take into ``vis`` as a meshcat animation with a time slider.

    The static scene shows frame 0; playing (or scrubbing) steps through the frames at
    ``fps`` [frames/s]. Returns the animation (already sent with ``vis.set_animation``).
    """
    _check_frames(frames, fps)
    rows = [{scene.name: f} for f in frames]
    return animate_hands(vis, [scene], rows, fps, play=play, repetitions=repetitions)


def animate_hands(
    vis: Any,
    scenes: Sequence[HandScene],
    frames: Sequence[Mapping[str, FrameView | None]],
    fps: float,
    *,
    play: bool = True,
    repetitions: int = 1,
) -> ma.Animation:
    """Several hands in one view (two hands: a scene named ``"right"`` and one ``"left"``)
    as :func:`animate` draws one: per frame ``{scene name: FrameView or None}``; a hand
    without a view in a frame is hidden during it. The first scene draws the view and
    the cameras.
    """
    _check_hand_frames(scenes, frames, fps)
    scenes[0].setup(vis)
    for scene in scenes[1:]:
        scene.setup_hand(vis)
    anim = ma.Animation(default_framerate=fps)
    has_truth = [
        any(v.q_truth is not None for r in frames if (v := _view(r, s)) is not None) for s in scenes
    ]
    hides = [any(_view(r, s) is None for r in frames) for s in scenes]
    for i, row in enumerate(frames):
        node = f"{FRAMES}/{i:05d}"
        for scene in scenes:
            frame = _view(row, scene)
            if frame is not None:
                sub = f"{node}/{scene.name}" if scene.name else node
                for key, obj in scene.dot_objects(frame).items():
                    vis[f"{sub}/{key}"].set_object(obj)
        vis[node].set_property("visible", i == 0)
        with anim.at_frame(vis, i) as f:
            for scene, truth, hide in zip(scenes, has_truth, hides, strict=True):
                frame = _view(row, scene)
                if frame is not None:
                    scene.pose(f, frame.q, scene.hand_node)
                    if frame.q_truth is not None:
                        scene.pose(f, frame.q_truth, scene.ghost_node)
                if truth:
                    shown = frame is not None and frame.q_truth is not None
                    f[scene.ghost_node].set_property("visible", "boolean", shown)
                if hide:
                    f[scene.hand_node].set_property("visible", "boolean", frame is not None)
            f[node].set_property("visible", "boolean", True)
            if i > 0:
                f[f"{FRAMES}/{i - 1:05d}"].set_property("visible", "boolean", False)
        if i > 0:
            with anim.at_frame(vis, 0) as f:
                f[node].set_property("visible", "boolean", False)
    # The initial (static) state is frame 0.
    for scene in scenes:
        first = _view(frames[0], scene)
        if first is not None:
            scene.pose(vis, first.q, scene.hand_node)
            if first.q_truth is not None:
                scene.pose(vis, first.q_truth, scene.ghost_node)
        else:
            vis[scene.hand_node].set_property("visible", False)
        ghost = first is not None and first.q_truth is not None
        vis[scene.ghost_node].set_property("visible", ghost)
    vis.set_animation(anim, play=play, repetitions=repetitions)
    return anim


def _view(row: Mapping[str, FrameView | None], scene: HandScene) -> FrameView | None:
    return row.get(scene.name)


def replay_html(
    hand: HandModel,
    frames: Sequence[FrameView],
    fps: float = 30.0,
    *,
    glove: Any = None,
    rig: Any = None,
    color_mode: str = "hue",
    play: bool = True,
    title: str = "dotglove replay",
    **scene_options: Any,
) -> str:
    """The take as one self-contained HTML page (see :func:`export_html`)."""
    scene = HandScene(hand, glove, rig=rig, color_mode=color_mode, **scene_options)
    vis, window = recording_visualizer()
    animate(vis, scene, frames, fps, play=play)
    return window.get_scene(title=title)


def export_html(
    hand: HandModel,
    frames: Sequence[FrameView],
    path: str | os.PathLike[str],
    fps: float = 30.0,
    **options: Any,
) -> Path:
    """Write a tracked take as ONE static HTML file that opens in a browser, no server.

    Parameters
    ----------
    hand : HandModel
        The hand that was tracked.
    frames : sequence of FrameView
        The take, in order.
    path : path
        Output file (its directory must exist).
    fps : float
        Playback rate [frames/s].
    **options
        ``glove``, ``rig``, ``color_mode``, ``play`` (start playing on load, default
        True), ``title``, and :class:`viewer.scene.HandScene` options.

    Returns
    -------
    Path
        The written file. Size grows with the dots: about 30 kB per frame of 300 dots.
    """
    return _write_page(path, lambda: replay_html(hand, frames, fps, **options), len(frames))


def replay_hands_html(
    hands: Mapping[str, HandModel],
    frames: Sequence[Mapping[str, FrameView | None]],
    fps: float = 30.0,
    *,
    gloves: Mapping[str, Any] | None = None,
    rig: Any = None,
    color_mode: str = "hue",
    play: bool = True,
    title: str = "dotglove replay",
    **scene_options: Any,
) -> str:
    """Several hands in one page (see :func:`export_hands_html`)."""
    gloves = gloves or {}
    models = {name: (hand, gloves.get(name)) for name, hand in hands.items()}
    scenes = named_scenes(models, rig=rig, color_mode=color_mode, **scene_options)
    vis, window = recording_visualizer()
    animate_hands(vis, scenes, frames, fps, play=play)
    return window.get_scene(title=title)


def export_hands_html(
    hands: Mapping[str, HandModel],
    frames: Sequence[Mapping[str, FrameView | None]],
    path: str | os.PathLike[str],
    fps: float = 30.0,
    **options: Any,
) -> Path:
    """Write a take of several hands (two: ``{"right": …, "left": …}``) as ONE static HTML
    file, each hand its own mesh, dots and truth ghost, as :func:`export_html` writes one.

    ``frames``: per frame ``{hand name: FrameView or None}`` (None: the hand has no pose
    then and is hidden). ``options``: those of :func:`export_html`, with ``gloves``
    (``{name: Glove}``) for ``glove``; each hand's skin is :data:`viewer.scene.HAND_RGB`
    of its name.
    """
    return _write_page(path, lambda: replay_hands_html(hands, frames, fps, **options), len(frames))


def _write_page(path: str | os.PathLike[str], page: Callable[[], str], n_frames: int) -> Path:
    path = Path(path)
    if not path.parent.is_dir():  # before the page is made: that takes a while
        raise ViewerError(f"cannot write {str(path)!r}: directory {str(path.parent)!r} missing")
    html = page()
    try:
        path.write_text(html, encoding="utf-8")
    except OSError as exc:
        raise ViewerError(f"cannot write {str(path)!r}: {exc}") from exc
    logger.info("wrote %d frames to %s (%.1f MB)", n_frames, path, len(html) / 1e6)
    return path
