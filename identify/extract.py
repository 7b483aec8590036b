"""Dot extraction from one colour image (method.md §2).

Scales: OpenCV's 8-bit HSV has H in 0..179 (degrees / 2), S and V in 0..255. The paper's
thresholds s_th = 30 and v_th = 200 (method.md §6) are on 0..255 and are used unchanged
on OpenCV's S and V; hues are converted to degrees (H * 2) on output.

Two detectors: ``"edges"`` is the paper's (Canny on S or V, closed regions), with the
small-dot recovery below; ``"luma"`` (the default) finds dots as saturated regions that
are darker in luma than the glove around them, at full resolution, and pools each dot's
hue from its interior — the deviation that keeps dots and hues through chroma
subsampling, compression and colour casts (:mod:`identify.colour` says why); a region
that holds two darkness peaks is split between them (:mod:`identify.split`). Both run
on the image after the white balance from the glove (``ExtractParams.white_balance``).

Why one file: both detectors share the parameters, the glove region and the boxes that
keep every step to the glove's pixels (and to a region of interest), which is what
``extract_dots`` composes; the glove-presence screen before them is :mod:`identify.screen`,
the split of regions that hold two dots :mod:`identify.split`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from ._errors import IdentifyError
from ._kernels import dot_regions
from .colour import luma_dot_regions, ringed_by_white, white_balance_gains
from .screen import gain_table, hue_classes_in_view
from .split import split_regions

__all__ = ["Dots2D", "ExtractParams", "extract_dots"]

_log = logging.getLogger(__name__)
_KERNEL3 = np.ones((3, 3), dtype=np.uint8)
_KERNEL7 = np.ones((7, 7), dtype=np.uint8)
_KERNEL9 = np.ones((9, 9), dtype=np.uint8)
# cos / sin of OpenCV's 8-bit hue (degrees / 2), indexed by hue 0..255
_COS_H = np.cos(np.arange(256) * (np.pi / 90.0))
_SIN_H = np.sin(np.arange(256) * (np.pi / 90.0))
_NO_DOTS = np.zeros(0, dtype=np.int32)
_DETECTORS = ("luma", "edges")
#: Context [px] processed around a region of interest: more than a dot's extent plus
#: the reach of every neighbourhood operation (surround blur 3σ, 9×9 glove-white
#: dilation, closings, rim growth), so that a dot whose centroid lies inside the region
#: sees exactly the pixels it sees in the whole image.
ROI_PAD_PX = 32
_WB_STRIDE = 4


@dataclass(frozen=True)
class ExtractParams:
    """Parameters of :func:`extract_dots` (method.md §2, §6).

    Attributes
    ----------
    s_th : int
        Saturation threshold (0..255, the paper's scale = OpenCV's): dots have s > s_th.
    v_th : int
        Value threshold (0..255): the white glove has s <= s_th and v > v_th, the
        background v <= v_th.
    v_min_dot : int
        A dot pixel also needs v > v_min_dot. Not in the paper: saturation is unstable
        on dark (background) pixels, so this keeps sensor noise on black out of R_D.
    canny_low, canny_high : float
        Hysteresis thresholds of both Canny detectors (on S and on V).
    close_iterations : int
        Dilations followed by as many erosions (3x3) that close the edge contours.
    recover_small_dots : bool
        Not in the paper: also label the regions of the edge map closed only on V (glove
        / background borders), and add those dots that share no pixel with a dot of the
        paper's (fully closed) map. At 40 cm a 2.5 mm dot is only 5-7 px across, and the
        3x3 closing of its Canny ring fills its interior, so it has no region left; on
        the project's renders that lost a third of the visible dots (512 of 530 missed
        dots had no non-edge pixel). The closed map stays first, so dots it separates
        (touching dots, leaky contours) are kept as the paper finds them.
    min_area_px, max_area_px : int
        Allowed area of a closed region (interior of a dot contour) [px].
    min_saturated_fraction : float
        A closed region is a dot when at least this fraction of its pixels has
        s > s_th ("keep those with s > s_th", §2).
    glove_close_iterations : int
        Dilations followed by as many erosions of the thresholded glove region R_D u R_G.
    detector : {"luma", "edges"}
        ``"edges"``: the paper's Canny regions (with ``recover_small_dots``);
        ``"luma"``: not in the paper, a dot is a 4-connected region of pixels with
        s > s_th, v > v_min_dot, inside the glove region, and luma darker than the glove
        surround by ``dark_rel`` (see :mod:`identify.colour`): chroma may be
        subsampled or compressed, luma is at full resolution in every camera format.
    dark_rel : float
        ``"luma"``: a dot pixel's luma is below ``(1 - dark_rel)`` times its
        surround (luma blurred by ``surround_sigma_px``): a centre-surround (DoG)
        test, which also cuts the bright gap between two nearly touching dots (they are
        >= 5.3 mm apart, i.e. often < 1 px of glove between them at 40 cm).
    surround_sigma_px : float
        ``"luma"``: Gaussian radius of the surround [px], under half a dot's radius: 1.5
        (was 2, measured in :mod:`identify.colour`).
    interior_frac : float
        ``"luma"``: a dot's hue is pooled over its pixels at least this fraction as dark
        as its darkest (the interior, away from the rim mixed with the glove).
    cut_area_frac : float
        ``"luma"``: dots smaller than this fraction of the image's median dot area at
        the edge of the glove region are dropped (cut by the silhouette, see
        :func:`_not_cut_by_silhouette`); 0 keeps them.
    white_balance : bool
        Not in the paper: scale B, G, R by gains that make the glove's white neutral and
        lift an under-exposed glove to the level v_th was set for
        (:func:`identify.colour.white_balance_gains`), before anything else.
    min_white_ring : float
        ``"luma"``, not in the paper (whose background is dark): the share of 16 pixels
        on a circle 2 px outside a dot's rim that must be glove white (s <= ``s_ring``,
        v > ``v_ring``); it rejects a coloured scene's edges (see
        :func:`identify.colour.ringed_by_white`). 0 turns the test off.
    v_ring : int
        Value (0..255) above which a ring pixel counts as lit glove white; lower than
        ``v_th`` so that white in the shade of a curled finger counts.
    s_ring : int
        Saturation (0..255) up to which a ring pixel counts as glove white; above
        ``s_th``: a camera's chroma bleeds past the rim (measured there).
    min_hue_classes : int
        Not in the paper: a whole image (no ``roi``) is first screened for the glove
        (:func:`identify.screen.hue_classes_in_view`: the most of 12 hue bins whose
        coloured pixels touch white in a 52 px window); with fewer than this it has no
        dots and the full-resolution pass is skipped. The application's pipeline uses
        :data:`identify.screen.SCREEN_MIN_HUE_CLASSES` (9; the glove gives 10-12, real
        scenes at most 7). 0 (the default here) turns the screen off: the detector
        alone, for images that are not of the glove (scene features, tests).
    split_saddle : float
        ``"luma"``, not in the paper: a dot region holding two darkness peaks (dots
        squeezed together by an oblique view, their gap blurred by a camera) is split
        where the darkness between them dips to at most this fraction of the lesser peak
        (:func:`identify.split.split_regions`, measured there); 0 turns it off.
    split_sigma_px : float
        Gaussian radius [px] of the smoothing of the darkness (the local glove white
        minus luma) before its peaks are found: compression noise makes false peaks.
    split_min_sep_px : float
        Smallest distance [px] between the peaks of two dots of one split region.
    """

    s_th: int = 30
    v_th: int = 200
    v_min_dot: int = 40
    canny_low: float = 50.0
    canny_high: float = 150.0
    close_iterations: int = 1
    recover_small_dots: bool = True
    min_area_px: int = 3
    max_area_px: int = 400
    min_saturated_fraction: float = 0.5
    glove_close_iterations: int = 2
    detector: str = "luma"
    dark_rel: float = 0.03
    surround_sigma_px: float = 1.5
    interior_frac: float = 0.5
    cut_area_frac: float = 0.5
    white_balance: bool = True
    min_white_ring: float = 0.125
    v_ring: int = 120
    s_ring: int = 45
    min_hue_classes: int = 0
    split_saddle: float = 0.9
    split_sigma_px: float = 0.7
    split_min_sep_px: float = 2.0

    def __post_init__(self) -> None:
        for name in ("s_th", "v_th", "v_min_dot", "v_ring", "s_ring"):
            val = getattr(self, name)
            if not 0 <= val <= 255:
                raise IdentifyError(f"ExtractParams.{name} must be in 0..255; received {val!r}")
        if self.v_min_dot > self.v_th:
            raise IdentifyError(
                "ExtractParams needs v_min_dot <= v_th (a glove pixel is brighter than the "
                f"darkest dot pixel); received v_min_dot={self.v_min_dot!r}, v_th={self.v_th!r}"
            )
        if not 0 <= self.canny_low <= self.canny_high:
            raise IdentifyError(
                "ExtractParams needs 0 <= canny_low <= canny_high; received "
                f"{self.canny_low!r}, {self.canny_high!r}"
            )
        if not 1 <= self.min_area_px <= self.max_area_px:
            raise IdentifyError(
                "ExtractParams needs 1 <= min_area_px <= max_area_px; received "
                f"{self.min_area_px!r}, {self.max_area_px!r}"
            )
        if self.close_iterations < 0 or self.glove_close_iterations < 0:
            raise IdentifyError("ExtractParams iteration counts must be >= 0")
        if self.detector not in _DETECTORS:
            raise IdentifyError(
                f"ExtractParams.detector must be one of {_DETECTORS}; received {self.detector!r}"
            )
        if not 0.0 < self.dark_rel < 1.0 or not 0.0 <= self.interior_frac <= 1.0:
            raise IdentifyError(
                "ExtractParams needs 0 < dark_rel < 1 and 0 <= interior_frac <= 1; received "
                f"{self.dark_rel!r}, {self.interior_frac!r}"
            )
        if not 0.0 <= self.min_white_ring <= 1.0:
            raise IdentifyError(
                f"ExtractParams.min_white_ring must be in [0, 1]; received {self.min_white_ring!r}"
            )
        if not 0.3 <= self.surround_sigma_px <= 20.0:
            raise IdentifyError(
                "ExtractParams.surround_sigma_px must be in [0.3, 20]; received "
                f"{self.surround_sigma_px!r}"
            )
        if not (0.0 <= self.split_saddle <= 1.0 and 0.3 <= self.split_sigma_px <= 5.0):
            raise IdentifyError(
                "ExtractParams needs 0 <= split_saddle <= 1 and 0.3 <= split_sigma_px <= 5; "
                f"received {self.split_saddle!r}, {self.split_sigma_px!r}"
            )
        if not self.split_min_sep_px >= 0.0:
            raise IdentifyError(
                f"ExtractParams.split_min_sep_px must be >= 0; received {self.split_min_sep_px!r}"
            )
        if not (isinstance(self.min_hue_classes, int) and 0 <= self.min_hue_classes <= 12):
            raise IdentifyError(
                "ExtractParams.min_hue_classes must be an int in 0..12 (of 12 hue bins); "
                f"received {self.min_hue_classes!r}"
            )
        if not 0.0 < self.min_saturated_fraction <= 1.0:
            raise IdentifyError(
                "ExtractParams.min_saturated_fraction must be in (0, 1]; received "
                f"{self.min_saturated_fraction!r}"
            )


@dataclass(frozen=True)
class Dots2D:
    """Dots detected in one image.

    Attributes
    ----------
    uv_px : (N, 2) float64
        Sub-pixel centroids (u = column, v = row) [px], distorted image coordinates;
        pixel centres are at integer coordinates.
    hue_deg : (N,) float64
        Circular mean hue [deg] in [0, 360).
    area_px : (N,) float64
        Number of saturated pixels of the dot [px].
    glove_mask : (H, W) bool
        Glove region R_D u R_G of the image.
    wb_gains_bgr : (3,) float64
        Gains applied to B, G, R before extraction (ones without white balance).
    """

    uv_px: np.ndarray
    hue_deg: np.ndarray
    area_px: np.ndarray
    glove_mask: np.ndarray
    wb_gains_bgr: np.ndarray = field(default_factory=lambda: np.ones(3))

    def __post_init__(self) -> None:
        n = len(self.hue_deg)
        if self.uv_px.shape != (n, 2) or self.area_px.shape != (n,):
            raise IdentifyError(
                f"Dots2D needs uv_px (N, 2), hue_deg (N,), area_px (N,); received "
                f"{self.uv_px.shape}, {self.hue_deg.shape}, {self.area_px.shape}"
            )
        if self.glove_mask.ndim != 2 or self.glove_mask.dtype != bool:
            raise IdentifyError(
                f"Dots2D.glove_mask must be a 2-D bool array; received "
                f"{self.glove_mask.dtype} {self.glove_mask.shape}"
            )

    def __len__(self) -> int:
        return len(self.hue_deg)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) [px] of the image the dots came from."""
        return self.glove_mask.shape[1], self.glove_mask.shape[0]


def _check_image(image_bgr: object) -> np.ndarray:
    if not isinstance(image_bgr, np.ndarray):
        raise IdentifyError(
            f"image_bgr must be a numpy uint8 array (H, W, 3); received {type(image_bgr).__name__}"
        )
    if image_bgr.dtype != np.uint8:
        raise IdentifyError(f"image_bgr must have dtype uint8; received {image_bgr.dtype}")
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise IdentifyError(
            f"image_bgr must be a colour BGR image of shape (H, W, 3); received shape "
            f"{image_bgr.shape} (grey-scale or other channel counts are not allowed)"
        )
    if image_bgr.shape[0] < 3 or image_bgr.shape[1] < 3:
        raise IdentifyError(
            f"image_bgr must be at least 3x3 pixels; received shape {image_bgr.shape}"
        )
    return np.ascontiguousarray(image_bgr)


def _glove_region(
    img: np.ndarray, p: ExtractParams
) -> tuple[np.ndarray, tuple[int, int, int, int] | None, np.ndarray | None]:
    """Glove mask, the padded box around it and the HSV image inside that box.

    Returns
    -------
    mask : (H, W) bool
    box : (x0, y0, x1, y1) [px] or None when the mask is empty
    hsv : (y1 - y0, x1 - x0, 3) uint8 or None

    Same result as thresholding and closing the whole image, for less: every glove
    pixel has v > v_min_dot (both of its conditions imply it; ``ExtractParams`` keeps
    v_th >= v_min_dot), i.e. some channel > v_min_dot, so the HSV conversion and the
    thresholds run only inside the box of those pixels (found on the raw bytes), and
    the closing only inside the box of the thresholded region, padded by more than
    ``glove_close_iterations`` so that nothing outside it could change.
    """
    hh, ww = img.shape[:2]
    mask = np.zeros((hh, ww), dtype=np.uint8)
    pad = 2 + max(p.close_iterations, p.glove_close_iterations)
    any_bright = cv2.threshold(img.reshape(hh, ww * 3), p.v_min_dot, 255, cv2.THRESH_BINARY)[1]
    bx, by, bw, bh = cv2.boundingRect(any_bright)
    if bw == 0 or bh == 0:
        return mask.view(bool), None, None
    ox0, oy0 = max(bx // 3 - pad, 0), max(by - pad, 0)
    ox1, oy1 = min((bx + bw + 2) // 3 + pad, ww), min(by + bh + pad, hh)
    hsv = cv2.cvtColor(img[oy0:oy1, ox0:ox1], cv2.COLOR_BGR2HSV)
    dot_px = cv2.inRange(hsv, (0, p.s_th + 1, p.v_min_dot + 1), (255, 255, 255))
    if p.v_th < 255:
        dot_px = cv2.bitwise_or(dot_px, cv2.inRange(hsv, (0, 0, p.v_th + 1), (255, 255, 255)))
    x0, y0, bw, bh = cv2.boundingRect(dot_px)
    if bw == 0 or bh == 0:
        return mask.view(bool), None, None
    # the mask's box in image coordinates, padded (still inside the HSV box's padding
    # wherever the image allows)
    x1, y1 = min(ox0 + x0 + bw + pad, ww), min(oy0 + y0 + bh + pad, hh)
    x0, y0 = max(ox0 + x0 - pad, 0), max(oy0 + y0 - pad, 0)
    mask[oy0:oy1, ox0:ox1] = dot_px
    roi = mask[y0:y1, x0:x1]
    if p.glove_close_iterations:
        roi = cv2.morphologyEx(roi, cv2.MORPH_CLOSE, _KERNEL3, iterations=p.glove_close_iterations)
    # inRange gives 0 / 255: store 0 / 1 so that the uint8 buffer is a valid bool array
    np.minimum(roi, 1, out=mask[y0:y1, x0:x1])
    x0c, y0c = max(x0, ox0), max(y0, oy0)
    x1c, y1c = min(x1, ox1), min(y1, oy1)
    return mask.view(bool), (x0c, y0c, x1c, y1c), hsv[y0c - oy0 : y1c - oy0, x0c - ox0 : x1c - ox0]


def _check_roi(roi: object, width: int, height: int) -> tuple[int, int, int, int]:
    try:
        x0, y0, x1, y1 = (round(float(c)) for c in roi)  # type: ignore[union-attr]
    except (TypeError, ValueError) as exc:
        raise IdentifyError(f"roi must be (x0, y0, x1, y1) [px]; received {roi!r}") from exc
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    if x1 <= x0 or y1 <= y0:
        raise IdentifyError(
            f"roi {roi!r} does not overlap the {width}x{height} image (x0 < x1, y0 < y1)"
        )
    return x0, y0, x1, y1


def _apply_gains(
    img: np.ndarray, gains: np.ndarray, p: ExtractParams
) -> tuple[np.ndarray | None, tuple[int, int]]:
    """``cv2.multiply(img, gains)`` (rounded, saturated) where it matters, and its origin.

    A per-channel table look-up made by ``cv2.multiply`` itself (the same bytes), and only
    inside the box of the pixels that some channel lifts above ``v_min_dot``, padded
    beyond the reach of :func:`_glove_region`'s boxes: everything later runs inside those
    (on a 720p image the look-up of the whole image cost 1.5 ms, most of a frame's
    extraction when the glove fills a tenth of it).
    """
    table = gain_table(gains)
    # the raw levels each channel maps to at most v_min_dot (the table is monotone)
    raw_max = int(np.count_nonzero(table[0] <= p.v_min_dot, axis=0).min()) - 1
    hh, ww = img.shape[:2]
    if raw_max >= 0:
        bright = cv2.threshold(img.reshape(hh, ww * 3), raw_max, 255, cv2.THRESH_BINARY)[1]
        bx, by, bw, bh = cv2.boundingRect(bright)
        if bw == 0 or bh == 0:
            return None, (0, 0)  # nothing bright: no glove
        pad = 4 + 2 * max(p.close_iterations, p.glove_close_iterations)
        x0, y0 = max(bx // 3 - pad, 0), max(by - pad, 0)
        x1, y1 = min((bx + bw + 2) // 3 + pad, ww), min(by + bh + pad, hh)
        img = img[y0:y1, x0:x1]
        return cv2.LUT(img, table), (x0, y0)
    return cv2.LUT(img, table), (0, 0)


def extract_dots(
    image_bgr: np.ndarray,
    params: ExtractParams | None = None,
    *,
    roi: tuple[int, int, int, int] | None = None,
) -> Dots2D:
    """Detect the coloured dots of the glove in one BGR image (method.md §2).

    First (not in the paper, ``ExtractParams.white_balance``) the image is scaled by the
    white-balance gains the glove's own white gives (:func:`colour.white_balance_gains`).
    Then, as in the paper, HSV and the glove region R_D u R_G (a threshold on S and V
    plus closing). The dots:

    - ``detector="luma"`` (default, not in the paper): a dot is a 4-connected region of
      pixels that are saturated (s > s_th, v > v_min_dot), inside the glove region and
      darker in luma than their surround (:mod:`identify.colour`), split where it holds
      two darkness peaks (``ExtractParams.split_saddle``); its centroid is
      weighted by how much darker than the local glove white each pixel is, over the
      region grown by its saturated rim; its hue is pooled from its interior; small
      dots cut by the silhouette are dropped.
    - ``detector="edges"`` (the paper's): Canny edges on S (dot / glove borders) OR
      Canny edges on V (glove / background borders); close the edges by dilation then
      erosion; label the 4-connected regions enclosed by edges; keep the small regions
      whose pixels have s > s_th as dots. Each dot's node is its centroid with its mean
      colour: the centroid is weighted by ``s - s_th`` over the dot's saturated pixels,
      its own region grown by the edge ring (so it is sub-pixel), and the hue is the
      circular mean. Small dots that the closing filled are recovered from the map
      closed on V only (see ``ExtractParams.recover_small_dots``); they follow the
      paper's dots in the output.

    With ``ExtractParams.min_hue_classes`` (the application's pipeline sets it), a whole
    image (no ``roi``) is first screened for the glove
    (:func:`identify.screen.hue_classes_in_view`): one without it gives no dots, and
    the glove's image gives the same dots as without the screen.

    Speed (same result as running every step on the whole image): the HSV image is
    converted once; everything after the glove mask runs only inside the glove's padded
    bounding box (no dot can lie outside it); the region statistics and weighted means
    are one compiled pass (:func:`colour.luma_dot_regions`, :func:`_kernels.dot_regions`).

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        Colour image, OpenCV BGR channel order.
    params : ExtractParams, optional
        Defaults to ``ExtractParams()`` (the paper's thresholds).
    roi : (x0, y0, x1, y1), optional
        Look only here [px] (columns x0..x1-1, rows y0..y1-1; clipped to the image): not
        in the paper, for speed once the hand is tracked (the application predicts where
        it is). The image is processed ``ROI_PAD_PX`` beyond the region and the dots whose
        centroid lies inside it are returned: the same dots, to the bit, as the whole
        image gives inside it when the white balance comes out the same (it is estimated
        from the processed pixels, on the whole image's sampling grid: the same whenever
        the glove is inside and no other bright grey surface is outside the region) and,
        for the silhouette rule, the median dot area does (the region holds the whole
        glove). ``glove_mask`` is zero outside the processed part.

    Returns
    -------
    Dots2D
        Empty (shapes (0, 2), (0,)) when nothing is found.

    Raises
    ------
    IdentifyError
        For a non-array, non-uint8, grey-scale or tiny image, or a region outside it.
    """
    p = ExtractParams() if params is None else params
    full = _check_image(image_bgr)
    hh, ww = full.shape[:2]
    cx0 = cy0 = 0
    img = full
    if roi is not None:
        rx0, ry0, rx1, ry1 = _check_roi(roi, ww, hh)
        cx0, cy0 = max(rx0 - ROI_PAD_PX, 0), max(ry0 - ROI_PAD_PX, 0)
        cx1, cy1 = min(rx1 + ROI_PAD_PX, ww), min(ry1 + ROI_PAD_PX, hh)
        img = full[cy0:cy1, cx0:cx1]
    gains = np.ones(3)
    if p.white_balance:
        # sampled on the whole image's grid: rows and columns that are multiples of 4
        gains = white_balance_gains(
            img[(-cy0) % _WB_STRIDE :, (-cx0) % _WB_STRIDE :], stride=_WB_STRIDE
        )
    if roi is None and hue_classes_in_view(full, gains, p.s_th, p.v_ring, p.v_min_dot) < (
        p.min_hue_classes
    ):
        _log.debug("extract_dots: no glove in view (presence screen)")
        return _empty_dots(np.zeros((hh, ww), dtype=bool), gains)
    if np.any(np.abs(gains - 1.0) > 0.01):
        img, (bx, by) = _apply_gains(img, gains, p)
        if img is None:
            return _empty_dots(np.zeros((hh, ww), dtype=bool), gains)
        cx0, cy0 = cx0 + bx, cy0 + by
    dots = _extract_box(img, p, gains)
    if img.shape[:2] == (hh, ww):
        return dots
    mask = np.zeros((hh, ww), dtype=bool)
    mask[cy0 : cy0 + img.shape[0], cx0 : cx0 + img.shape[1]] = dots.glove_mask
    u, v = dots.uv_px[:, 0] + cx0, dots.uv_px[:, 1] + cy0
    if roi is None:
        rx0, ry0, rx1, ry1 = 0, 0, ww, hh
    inside = (u >= rx0 - 0.5) & (u < rx1 - 0.5) & (v >= ry0 - 0.5) & (v < ry1 - 0.5)
    return Dots2D(
        uv_px=np.column_stack([u[inside], v[inside]]),
        hue_deg=dots.hue_deg[inside],
        area_px=dots.area_px[inside],
        glove_mask=mask,
        wb_gains_bgr=gains,
    )


def _extract_box(img: np.ndarray, p: ExtractParams, gains: np.ndarray) -> Dots2D:
    """Everything of :func:`extract_dots` after the white balance, on ``img``."""
    mask, box, hsv = _glove_region(img, p)
    if box is None:
        return _empty_dots(mask, gains)
    x0, y0 = box[0], box[1]
    h, s, v = cv2.split(hsv)
    m_roi = mask.view(np.uint8)[y0 : y0 + s.shape[0], x0 : x0 + s.shape[1]]
    if p.detector == "luma":
        u, vv, hue, cnt = _luma_regions(
            img[y0 : y0 + s.shape[0], x0 : x0 + s.shape[1]], hsv, h, s, v, m_roi, p
        )
    else:
        u, vv, hue, cnt = _edge_regions(h, s, v, m_roi, p)
    if u.size == 0:
        _log.debug("extract_dots: no dot regions")
        return _empty_dots(mask, gains)
    return Dots2D(
        uv_px=np.column_stack([u + x0, vv + y0]),
        hue_deg=hue,
        area_px=cnt,
        glove_mask=mask,
        wb_gains_bgr=gains,
    )


def _luma_regions(
    box_bgr: np.ndarray,
    hsv: np.ndarray,
    h: np.ndarray,
    s: np.ndarray,
    v: np.ndarray,
    m_roi: np.ndarray,
    p: ExtractParams,
) -> tuple[np.ndarray, ...]:
    """Dots of the ``"luma"`` detector inside the glove's box (see ExtractParams)."""
    y = cv2.cvtColor(box_bgr, cv2.COLOR_BGR2GRAY)
    surround = cv2.GaussianBlur(y, (0, 0), p.surround_sigma_px)
    dark = cv2.subtract(surround, y)
    dot = cv2.compare(dark, cv2.multiply(surround, p.dark_rel), cv2.CMP_GT)
    dot &= cv2.inRange(hsv, (0, p.s_th + 1, p.v_min_dot + 1), (255, 255, 255))
    dot &= m_roi * np.uint8(255)
    n_lab, labels = cv2.connectedComponents(dot, connectivity=4, ltype=cv2.CV_32S)
    depth = cv2.subtract(cv2.dilate(y, _KERNEL9), y)  # below the local glove white
    if p.split_saddle > 0.0:
        smooth = cv2.GaussianBlur(depth.astype(np.float32), (0, 0), p.split_sigma_px)
        labels, n_lab = split_regions(labels, n_lab, smooth, p.split_saddle, p.split_min_sep_px)
    u, vv, hue, cnt = luma_dot_regions(
        labels,
        n_lab,
        s,
        v,
        h,
        dark,
        depth,
        p.s_th,
        p.v_min_dot,
        p.min_area_px,
        p.max_area_px,
        p.interior_frac,
        p.close_iterations + 1,
        _COS_H,
        _SIN_H,
    )
    keep = _not_cut_by_silhouette(u, vv, cnt, m_roi, p.cut_area_frac)
    if p.min_white_ring > 0:
        keep &= ringed_by_white(u, vv, cnt, s, v, p.s_ring, p.v_ring, p.min_white_ring)
    return u[keep], vv[keep], hue[keep], cnt[keep]


def _not_cut_by_silhouette(
    u: np.ndarray, v: np.ndarray, area: np.ndarray, mask: np.ndarray, frac: float
) -> np.ndarray:
    """Mask of the dots that are not small dots at the edge of the glove region.

    Not in the paper: a dot cut by the hand's silhouette (its centre hidden behind it)
    is still found by the luma test, but its centroid is that of its visible sliver. On
    the project's renders such dots had a median area of 14 px against 48 px for whole
    dots and triangulated 1.3 mm off (0.5 mm for whole dots). A dot smaller than
    ``frac`` of the image's median dot area with non-glove pixels within 3 px of its
    centroid is dropped.
    """
    keep = np.ones(u.size, dtype=bool)
    if u.size < 5 or frac <= 0.0:
        return keep
    small = np.flatnonzero(area < frac * np.median(area))
    if small.size == 0:
        return keep
    # a 7×7 window holds a non-glove pixel exactly where the eroded mask is 0 (the
    # replicated border is the clipped window); one erosion of the box, not n windows
    eroded = cv2.erode(mask, _KERNEL7, borderType=cv2.BORDER_REPLICATE)
    hh, ww = mask.shape
    x = np.clip(np.rint(u[small]).astype(np.int64), 0, ww - 1)
    y = np.clip(np.rint(v[small]).astype(np.int64), 0, hh - 1)
    keep[small[eroded[y, x] == 0]] = False
    return keep


def _edge_regions(
    h: np.ndarray, s: np.ndarray, v: np.ndarray, m_roi: np.ndarray, p: ExtractParams
) -> tuple[np.ndarray, ...]:
    """Dots of the paper's ``"edges"`` detector inside the glove's box."""
    # Saturation is noise on the dark background (S = (max - min) / max of a few DN), and
    # Canny on it marked ~60 % of all S edges there: keep S only inside the glove region,
    # which is where R_D / R_G borders are. Same dots, half the Canny and labelling work.
    edges_s = cv2.Canny(np.multiply(s, m_roi), p.canny_low, p.canny_high)
    edges_v = cv2.Canny(v, p.canny_low, p.canny_high)
    edges = cv2.bitwise_or(edges_s, edges_v)
    if p.close_iterations:
        edges = cv2.morphologyEx(edges, cv2.MORPH_CLOSE, _KERNEL3, iterations=p.close_iterations)
    u, vv, hue, cnt, taken = _regions(edges, s, v, h, p, _NO_DOTS)
    if p.recover_small_dots and p.close_iterations:
        edges_v = cv2.morphologyEx(
            edges_v, cv2.MORPH_CLOSE, _KERNEL3, iterations=p.close_iterations
        )
        extra = _regions(cv2.bitwise_or(edges_s, edges_v), s, v, h, p, taken)
        if extra[0].size:
            u, vv, hue, cnt = (
                np.concatenate([a, b]) for a, b in zip((u, vv, hue, cnt), extra[:4], strict=True)
            )
    return u, vv, hue, cnt


def _regions(
    edges: np.ndarray,
    s: np.ndarray,
    v: np.ndarray,
    h: np.ndarray,
    p: ExtractParams,
    taken: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """Dots of the regions enclosed by ``edges`` (label 0 = the edge pixels themselves)."""
    n_lab, labels = cv2.connectedComponents(
        cv2.bitwise_not(edges), connectivity=4, ltype=cv2.CV_32S
    )
    return dot_regions(
        labels,
        n_lab,
        s,
        v,
        h,
        p.s_th,
        p.v_min_dot,
        p.min_area_px,
        p.max_area_px,
        p.min_saturated_fraction,
        p.close_iterations + 1,
        _COS_H,
        _SIN_H,
        taken,
    )


def _empty_dots(mask: np.ndarray, gains: np.ndarray) -> Dots2D:
    return Dots2D(
        uv_px=np.zeros((0, 2)),
        hue_deg=np.zeros(0),
        area_px=np.zeros(0),
        glove_mask=mask,
        wb_gains_bgr=gains,
    )
