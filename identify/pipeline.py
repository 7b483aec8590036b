"""The whole identification stage for one stereo pair (method.md §2-§5)."""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace

import numpy as np

from ._cameras import StereoCameras, check_cameras
from ._errors import IdentifyError
from .colour import HueClasses
from .extract import Dots2D, ExtractParams, _check_image, extract_dots
from .graph import DataGraph, ModelGraph, build_data_graph
from .identification import IdentifyParams, Labels, identify
from .stereo import Dots3D, StereoParams, match_stereo

__all__ = [
    "STAGES",
    "ExtractedPair",
    "StereoIdentification",
    "extract_pair",
    "identify_stereo_pair",
    "locate_pair",
]

Box = tuple[int, int, int, int]

#: Keys of the timings dict of :func:`identify_stereo_pair` (all in ms).
STAGES: tuple[str, ...] = ("extract", "stereo", "graph", "identify", "total")


@dataclass(frozen=True, eq=False)
class StereoIdentification:
    """Everything the identification of one stereo pair found, stage by stage.

    Attributes
    ----------
    left, right : Dots2D
        The dots extracted in each image (§2), before stereo matching.
    dots : Dots3D
        The matched and triangulated dots (§3), left-camera frame [m].
    graph : DataGraph
        Their neighbour graph (§3).
    labels : Labels
        Their model ids (§5), one per triangulated dot (-1 for those not identified).
    ms : dict
        Wall time [ms] per stage, keys :data:`STAGES`.
    identified : (N,) bool
        The dots eq. (1)/(2) was run on (all unless ``select`` chose fewer).
    rois : ((x0, y0, x1, y1) or None, same)
        The regions the dots were extracted from in each image [px] (None: the whole).
    """

    left: Dots2D
    right: Dots2D
    dots: Dots3D
    graph: DataGraph
    labels: Labels
    ms: dict[str, float]
    identified: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    rois: tuple[Box | None, Box | None] = (None, None)


@dataclass(frozen=True, eq=False)
class ExtractedPair:
    """The dots of both images of a pair (§2), before stereo matching.

    Attributes
    ----------
    left, right : Dots2D
        Measured hues (no hue classes applied yet).
    ms : float
        Wall time of the extraction [ms].
    rois : ((x0, y0, x1, y1) or None, same)
        The region each image was searched in [px] (None: the whole image).
    dots, graph : Dots3D, DataGraph, optional
        Set by :func:`locate_pair` (§3), with ``ms_located`` its times [ms] (``stereo``,
        ``graph``).
    """

    left: Dots2D
    right: Dots2D
    ms: float
    rois: tuple[Box | None, Box | None] = (None, None)
    dots: Dots3D | None = None
    graph: DataGraph | None = None
    ms_located: dict[str, float] = field(default_factory=dict)

    @property
    def located(self) -> bool:
        """Whether §3 ran too (:func:`locate_pair`): ``dots`` and ``graph`` are set and
        ``left``/``right`` hold the hues on the printed scale."""
        return self.dots is not None and self.graph is not None

    def stage_ms(self, identify_ms: float) -> dict[str, float]:
        """Times per stage [ms] with identification's: ``extract`` (with the hue classes
        applied), ``stereo``, ``graph``, ``identify``."""
        m = self.ms_located
        return {
            "extract": self.ms + m["hues"],
            "stereo": m["stereo"],
            "graph": m["graph"],
            "identify": identify_ms,
        }


def extract_pair(
    left_bgr: np.ndarray,
    right_bgr: np.ndarray,
    cams: StereoCameras,
    params: ExtractParams | None = None,
    *,
    rois: tuple[Box | None, Box | None] = (None, None),
    executor: Executor | None = None,
) -> ExtractedPair:
    """The dots of both images (§2), optionally inside a region of each.

    Parameters
    ----------
    left_bgr, right_bgr : (H, W, 3) uint8
        The stereo pair (BGR), of the rig's ``image_size``.
    cams : StereoCameras
    params : ExtractParams, optional
    rois : (box or None, box or None)
        Per image, the region ``(x0, y0, x1, y1)`` [px] to search (see
        :func:`extract_dots`); None searches the whole image.
    executor : concurrent.futures.Executor, optional
        Extract the right image there while this thread extracts the left one (OpenCV
        and the compiled kernels release the GIL, so two threads use two cores).

    Raises
    ------
    IdentifyError
        Bad images (see :func:`extract_dots`), or images that differ from each other or
        from the rig in shape.
    """
    t0 = time.perf_counter()
    cam = check_cameras(cams)
    left_bgr, right_bgr = _check_image(left_bgr), _check_image(right_bgr)
    if left_bgr.shape != right_bgr.shape:
        raise IdentifyError(
            f"left and right images differ in shape: {left_bgr.shape} vs {right_bgr.shape}"
        )
    cam.check_image_shape(left_bgr.shape, "the stereo pair")
    if executor is None:
        left = extract_dots(left_bgr, params, roi=rois[0])
        right = extract_dots(right_bgr, params, roi=rois[1])
    else:
        job = executor.submit(extract_dots, right_bgr, params, roi=rois[1])
        left = extract_dots(left_bgr, params, roi=rois[0])
        right = job.result()
    return ExtractedPair(left, right, (time.perf_counter() - t0) * 1e3, tuple(rois))


def locate_pair(
    extracted: ExtractedPair,
    cams: StereoCameras,
    d_th_m: float,
    stereo_params: StereoParams | None = None,
    hue_classes: HueClasses | None = None,
    *,
    right_shift: Callable[[np.ndarray], np.ndarray] | None = None,
) -> ExtractedPair:
    """§3 on an extracted pair: hues onto the printed scale, stereo matching,
    triangulation and the data graph (``d_th_m`` [m]); the pair with ``dots``/``graph``.

    Needs no model and no state but ``hue_classes`` (read only), so that a second
    thread can run it ahead of identification. ``right_shift``: as in
    :func:`identify_stereo_pair`.
    """
    t0 = time.perf_counter()
    cam = check_cameras(cams)
    left, right = extracted.left, extracted.right
    if hue_classes is not None:
        left = replace(left, hue_deg=hue_classes.to_printed(left.hue_deg))
        right = replace(right, hue_deg=hue_classes.to_printed(right.hue_deg))
    t1 = time.perf_counter()
    if right_shift is None:
        dots = match_stereo(left, right, cam, stereo_params)
    else:
        shifted = replace(right, uv_px=right.uv_px - right_shift(right.uv_px))
        dots = match_stereo(left, shifted, cam, stereo_params)
        dots = replace(dots, uv_right_px=right.uv_px[dots.index_right])
    t2 = time.perf_counter()
    graph = build_data_graph(dots, d_th_m, (left.glove_mask, right.glove_mask))
    t3 = time.perf_counter()
    ms = {"hues": (t1 - t0) * 1e3, "stereo": (t2 - t1) * 1e3, "graph": (t3 - t2) * 1e3}
    return replace(extracted, left=left, right=right, dots=dots, graph=graph, ms_located=ms)


def identify_stereo_pair(
    left_bgr: np.ndarray,
    right_bgr: np.ndarray,
    cams: StereoCameras,
    model: ModelGraph,
    params: IdentifyParams | None = None,
    *,
    extract_params: ExtractParams | None = None,
    stereo_params: StereoParams | None = None,
    hue_classes: HueClasses | None = None,
    right_shift: Callable[[np.ndarray], np.ndarray] | None = None,
    extracted: ExtractedPair | None = None,
    select: Callable[[Dots3D], np.ndarray | None] | None = None,
) -> StereoIdentification:
    """Extract, match, triangulate, link and identify the dots of one stereo pair.

    Parameters
    ----------
    left_bgr, right_bgr : (H, W, 3) uint8
        The stereo pair (BGR), of the rig's ``image_size``.
    cams : StereoCameras
    model : ModelGraph
    params : IdentifyParams, optional
        Its ``d_th_m`` is also the data graph's neighbour threshold.
    extract_params, stereo_params : optional
    hue_classes : HueClasses, optional
        Hue classes learned from the take: the dots' measured hues are mapped onto the
        printed scale (:meth:`HueClasses.to_printed`) before stereo matching, so every
        hue below (the returned dots' too) is on the printed scale.
    right_shift : callable, optional
        Right-image centroids (N, 2) [px] → displacement (N, 2) [px] subtracted from them
        before matching and triangulation: the image motion of a right camera that
        exposes later than the left, over its delay. ``Dots3D.uv_right_px`` keeps the
        detected centroids (the glove mask's frame).
    extracted : ExtractedPair, optional
        The pair's dots, already extracted (:func:`extract_pair`, e.g. in another thread
        while the previous pair was identified): §2 is skipped and its time is taken
        from there; also §3 when it is located (:func:`locate_pair`, whose hue classes
        and right shift then apply instead of ``hue_classes`` and ``right_shift``).
    select : callable, optional
        Called with the triangulated dots before §5; returns the (N,) bool mask of the
        dots to identify (None: all). The others get no label. The application uses it
        to score only what its tracked prediction does not explain.

    Returns
    -------
    StereoIdentification
    """
    p = IdentifyParams() if params is None else params
    cam = check_cameras(cams)
    if extracted is None:
        extracted = extract_pair(left_bgr, right_bgr, cam, extract_params)
    if not extracted.located:
        extracted = locate_pair(
            extracted, cam, p.d_th_m, stereo_params, hue_classes, right_shift=right_shift
        )
    left, right, dots, graph = extracted.left, extracted.right, extracted.dots, extracted.graph
    t3 = time.perf_counter()
    nodes = select(dots) if select is not None else None
    labels = identify(graph, model, p, nodes=nodes)
    t4 = time.perf_counter()
    timings = extracted.stage_ms((t4 - t3) * 1e3)
    timings["total"] = sum(timings.values())
    identified = np.ones(len(dots), dtype=bool) if nodes is None else np.asarray(nodes, bool)
    return StereoIdentification(
        left, right, dots, graph, labels, timings, identified, extracted.rois
    )
