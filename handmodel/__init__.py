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
    SEGMENTS,
    SKIN_LINKS,
    TIP_FRAMES,
    HandDimensions,
    HandShape,
    build_urdf,
)
from handmodel.model import HandModel, load_hand
from handmodel.subject import (
    WIDEST_LIMITS_DEG,
    Subject,
    SubjectFileError,
    load_subject,
    save_subject,
    widen_limits,
)
from handmodel.surface import HandSurface, SkinMesh
from handmodel.worn import Worn, WornShift, stretch_glove

__all__ = [
    "DIGITS",
    "FINGERS",
    "GLOVE_VERSION",
    "HUES_DEG",
    "JOINT_LIMITS",
    "SEGMENTS",
    "SKIN_LINKS",
    "TIP_FRAMES",
    "WIDEST_LIMITS_DEG",
    "DotGloveError",
    "Glove",
    "GloveFileError",
    "HandDimensions",
    "HandModel",
    "HandModelError",
    "HandShape",
    "HandSurface",
    "SkinMesh",
    "Subject",
    "SubjectFileError",
    "Worn",
    "WornShift",
    "build_urdf",
    "generate_glove",
    "glove_stats",
    "load_glove",
    "load_hand",
    "load_subject",
    "save_glove",
    "save_subject",
    "stretch_glove",
    "widen_limits",
]
