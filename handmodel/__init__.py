"""A parametric human right hand for Pinocchio, its skin and the dot glove printed on it."""

from handmodel.errors import DotGloveError, GloveFileError, HandModelError
from handmodel.glove import (
    GLOVE_VERSION,
    HUES_DEG,
    Glove,
    generate_glove,
    glove_stats,
    load_glove,
    save_glove,
)
from handmodel.hand import (
    DIGITS,
    FINGERS,
    JOINT_LIMITS,
    SKIN_LINKS,
    TIP_FRAMES,
    HandDimensions,
    build_urdf,
)
from handmodel.model import HandModel, load_hand
from handmodel.surface import HandSurface, SkinMesh

__all__ = [
    "DIGITS",
    "FINGERS",
    "GLOVE_VERSION",
    "HUES_DEG",
    "JOINT_LIMITS",
    "SKIN_LINKS",
    "TIP_FRAMES",
    "DotGloveError",
    "Glove",
    "GloveFileError",
    "HandDimensions",
    "HandModel",
    "HandModelError",
    "HandSurface",
    "SkinMesh",
    "build_urdf",
    "generate_glove",
    "glove_stats",
    "load_glove",
    "load_hand",
    "save_glove",
]
