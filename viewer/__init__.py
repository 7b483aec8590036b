"""See tracked hands: a meshcat scene (live and as a static HTML replay) and 2D overlays.

``viewer`` depends only on ``handmodel``; results come in as plain arrays in a
:class:`FrameView`, cameras as a :class:`StereoRig` (or any object with its attributes).
"""

from viewer.frame import FrameView, StereoRig, ViewerError
from viewer.live import LiveViewer
from viewer.overlay import (
    BONES,
    CameraView,
    draw_overlay,
    skeleton_points,
    write_overlay_pngs,
    write_overlay_video,
)
from viewer.replay import (
    animate,
    animate_hands,
    export_hands_html,
    export_html,
    replay_hands_html,
    replay_html,
)
from viewer.scene import (
    COLOR_MODES,
    HAND_RGB,
    HandScene,
    dot_colors,
    glove_positions,
    hue_rgb,
    named_scenes,
    stand_in_frame,
)

__all__ = [
    "BONES",
    "COLOR_MODES",
    "HAND_RGB",
    "CameraView",
    "FrameView",
    "HandScene",
    "LiveViewer",
    "StereoRig",
    "ViewerError",
    "animate",
    "animate_hands",
    "dot_colors",
    "draw_overlay",
    "export_hands_html",
    "export_html",
    "glove_positions",
    "hue_rgb",
    "named_scenes",
    "replay_hands_html",
    "replay_html",
    "skeleton_points",
    "stand_in_frame",
    "write_overlay_pngs",
    "write_overlay_video",
]
