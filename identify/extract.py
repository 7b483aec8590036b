"""Dot extraction from one colour image (method.md §2).

Scales: OpenCV's 8-bit HSV has H in 0..179 (degrees / 2), S and V in 0..255. The paper's
thresholds s_th = 30 and v_th = 200 (method.md §6) are on 0..255 and are used unchanged
on OpenCV's S and V; hues are converted to degrees (H * 2) on output.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from ._errors import IdentifyError
from ._kernels import dot_regions

__all__ = ["Dots2D", "ExtractParams", "extract_dots"]

_log = logging.getLogger(__name__)
_KERNEL3 = np.ones((3, 3), dtype=np.uint8)
# cos / sin of OpenCV's 8-bit hue (degrees / 2), indexed by hue 0..255
_COS_H = np.cos(np.arange(256) * (np.pi / 90.0))
_SIN_H = np.sin(np.arange(256) * (np.pi / 90.0))
_NO_DOTS = np.zeros(0, dtype=np.int32)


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

    def __post_init__(self) -> None:
        for name in ("s_th", "v_th", "v_min_dot"):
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
    """

    uv_px: np.ndarray
    hue_deg: np.ndarray
    area_px: np.ndarray
    glove_mask: np.ndarray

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


def extract_dots(image_bgr: np.ndarray, params: ExtractParams | None = None) -> Dots2D:
    """Detect the coloured dots of the glove in one BGR image (method.md §2).

    Steps, as in the paper: HSV; Canny edges on S (dot / glove borders) OR Canny edges
    on V (glove / background borders); close the edges by dilation then erosion; label
    the 4-connected regions enclosed by edges; keep the small regions whose pixels have
    s > s_th as dots. Each dot's node is its centroid with its mean colour: the centroid
    is weighted by ``s - s_th`` over the dot's saturated pixels, its own region grown by
    the edge ring (so it is sub-pixel), and the hue is the circular mean. Small dots
    that the closing filled are recovered from the map closed on V only (see
    ``ExtractParams.recover_small_dots``); they follow the paper's dots in the output.

    Speed (same result as running every step on the whole image): the HSV image is
    converted once; everything after the glove mask runs only inside the glove's padded
    bounding box (no dot can lie outside it); the region statistics, the growth over the
    edge ring and the weighted means are one compiled pass (:func:`_kernels.dot_regions`).

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
        Colour image, OpenCV BGR channel order.
    params : ExtractParams, optional
        Defaults to ``ExtractParams()`` (the paper's thresholds).

    Returns
    -------
    Dots2D
        Empty (shapes (0, 2), (0,)) when nothing is found.

    Raises
    ------
    IdentifyError
        For a non-array, non-uint8, grey-scale or tiny image.
    """
    p = ExtractParams() if params is None else params
    img = _check_image(image_bgr)
    mask, box, hsv = _glove_region(img, p)
    if box is None:
        return _empty_dots(mask)
    x0, y0 = box[0], box[1]
    h, s, v = cv2.split(hsv)
    # Saturation is noise on the dark background (S = (max - min) / max of a few DN), and
    # Canny on it marked ~60 % of all S edges there: keep S only inside the glove region,
    # which is where R_D / R_G borders are. Same dots, half the Canny and labelling work.
    m_roi = mask.view(np.uint8)[y0 : y0 + s.shape[0], x0 : x0 + s.shape[1]]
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
    if u.size == 0:
        _log.debug("extract_dots: no dot regions")
        return _empty_dots(mask)
    return Dots2D(
        uv_px=np.column_stack([u + x0, vv + y0]),
        hue_deg=hue,
        area_px=cnt,
        glove_mask=mask,
    )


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


def _empty_dots(mask: np.ndarray) -> Dots2D:
    return Dots2D(
        uv_px=np.zeros((0, 2)),
        hue_deg=np.zeros(0),
        area_px=np.zeros(0),
        glove_mask=mask,
    )
