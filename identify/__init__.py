"""From a stereo pair to labelled 3-D glove dots (method.md §2-§5).

Stands alone: knows model graphs, not hands (no import of the hand model, fitting,
synthesis or application packages).

Pipeline: :func:`extract_dots` per image (§2) -> :func:`match_stereo` (§3) ->
:func:`build_data_graph` (§3) -> :func:`identify` against a :class:`ModelGraph` (§4, §5);
:func:`identify_stereo_pair` runs all of it and times each stage.
"""

from ._cameras import StereoCameras
from ._errors import IdentifyError
from ._hue import PAPER_HUES_DEG, hue_distance_deg
from .colour import HueClasses, white_balance_gains
from .extract import Dots2D, ExtractParams, extract_dots
from .graph import (
    DataGraph,
    ModelGraph,
    build_data_graph,
    combine_model_graphs,
    enroll_model_graph,
)
from .identification import IdentifyParams, Labels, identify
from .pipeline import (
    STAGES,
    ExtractedPair,
    StereoIdentification,
    extract_pair,
    identify_stereo_pair,
    locate_pair,
)
from .screen import SCREEN_MIN_HUE_CLASSES, hue_classes_in_view
from .stereo import Dots3D, StereoParams, match_stereo, triangulate

__all__ = [
    "PAPER_HUES_DEG",
    "SCREEN_MIN_HUE_CLASSES",
    "STAGES",
    "DataGraph",
    "Dots2D",
    "Dots3D",
    "ExtractParams",
    "ExtractedPair",
    "HueClasses",
    "IdentifyError",
    "IdentifyParams",
    "Labels",
    "ModelGraph",
    "StereoCameras",
    "StereoIdentification",
    "StereoParams",
    "build_data_graph",
    "combine_model_graphs",
    "enroll_model_graph",
    "extract_dots",
    "extract_pair",
    "hue_classes_in_view",
    "hue_distance_deg",
    "identify",
    "identify_stereo_pair",
    "locate_pair",
    "match_stereo",
    "triangulate",
    "white_balance_gains",
]
