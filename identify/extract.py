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

__all__ = ["Dots2D", "ExtractParams", "extract_dots", "glove_mask"]

_log = logging.getLogger(__name__)
_KERNEL3 = np.ones((3, 3), dtype=np.uint8)
# cos / sin of OpenCV's 8-bit hue (degrees / 2), indexed by hue 0..255
_COS_H = np.cos(np.arange(256) * (np.pi / 90.0))
_SIN_H = np.sin(np.arange(256) * (np.pi / 90.0))
_NEIGHBOURS8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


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
    min_area_px: int = 3
    max_area_px: int = 400
    min_saturated_fraction: float = 0.5
    glove_close_iterations: int = 2

    def __post_init__(self) -> None:
        for name in ("s_th", "v_th", "v_min_dot"):
            val = getattr(self, name)
            if not 0 <= val <= 255:
                raise IdentifyError(f"ExtractParams.{name} must be in 0..255; received {val!r}")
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


def glove_mask(s: np.ndarray, v: np.ndarray, params: ExtractParams) -> np.ndarray:
    """Glove region R_D u R_G from the S and V planes (method.md §2).

    Threshold ``(s > s_th and v > v_min_dot) or v > v_th``, then
    ``glove_close_iterations`` dilations and as many erosions.

    Parameters
    ----------
    s, v : (H, W) uint8
        Saturation and value planes (0..255).
    params : ExtractParams

    Returns
    -------
    (H, W) bool
    """
    bright = cv2.threshold(v, params.v_th, 1, cv2.THRESH_BINARY)[1]
    m = cv2.bitwise_or(_dot_pixels(s, v, params), bright)
    if params.glove_close_iterations:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _KERNEL3, iterations=params.glove_close_iterations)
    return m.view(bool)


def _dot_pixels(s: np.ndarray, v: np.ndarray, params: ExtractParams) -> np.ndarray:
    """uint8 0/1 mask of R_D pixels: s > s_th and v > v_min_dot."""
    return cv2.bitwise_and(
        cv2.threshold(s, params.s_th, 1, cv2.THRESH_BINARY)[1],
        cv2.threshold(v, params.v_min_dot, 1, cv2.THRESH_BINARY)[1],
    )


def extract_dots(image_bgr: np.ndarray, params: ExtractParams | None = None) -> Dots2D:
    """Detect the coloured dots of the glove in one BGR image (method.md §2).

    Steps, as in the paper: HSV; Canny edges on S (dot / glove borders) OR Canny edges
    on V (glove / background borders); close the edges by dilation then erosion; label
    the 4-connected regions enclosed by edges; keep the small regions whose pixels have
    s > s_th as dots. Each dot's node is its centroid with its mean colour: the centroid
    is weighted by ``s - s_th`` over the dot's saturated pixels, its own region grown by
    the edge ring (so it is sub-pixel), and the hue is the circular mean.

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
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    h, s, v = cv2.split(hsv)
    mask = glove_mask(s, v, p)
    # Dots lie inside the glove region: work on its bounding box only (pure speed-up).
    x0, y0, bw, bh = cv2.boundingRect(mask.view(np.uint8))
    if bw == 0 or bh == 0:
        return _empty_dots(mask)
    pad = 2 + p.close_iterations
    x0, y0 = max(x0 - pad, 0), max(y0 - pad, 0)
    x1, y1 = min(x0 + bw + 2 * pad, s.shape[1]), min(y0 + bh + 2 * pad, s.shape[0])
    h, s, v = h[y0:y1, x0:x1], s[y0:y1, x0:x1], v[y0:y1, x0:x1]

    edges = cv2.bitwise_or(
        cv2.Canny(s, p.canny_low, p.canny_high), cv2.Canny(v, p.canny_low, p.canny_high)
    )
    if p.close_iterations:
        edges = cv2.morphologyEx(edges, cv2.MORPH_CLOSE, _KERNEL3, iterations=p.close_iterations)
    # Regions enclosed by edges; label 0 is the edge pixels themselves.
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(
        cv2.bitwise_not(edges), connectivity=4, ltype=cv2.CV_32S
    )
    area = stats[:, cv2.CC_STAT_AREA]

    sat = _dot_pixels(s, v, p)
    nz = cv2.findNonZero(sat)
    if nz is None:
        return _empty_dots(mask)
    xs, ys = nz[:, 0, 0].astype(np.intp), nz[:, 0, 1].astype(np.intp)
    lab = labels[ys, xs]
    n_sat = np.bincount(lab, minlength=n_lab)
    keep = (
        (area >= p.min_area_px)
        & (area <= p.max_area_px)
        & (n_sat >= p.min_saturated_fraction * area)
    )
    keep[0] = False
    kept = np.flatnonzero(keep)
    n = kept.size
    if n == 0:
        _log.debug("extract_dots: no dot regions among %d regions", n_lab - 1)
        return _empty_dots(mask)

    # Grow each kept region over its edge ring: a saturated edge pixel joins the dot
    # found among its 8 neighbours (repeated once per closing iteration + 1).
    lut = np.zeros(n_lab, dtype=np.int64)
    lut[kept] = np.arange(1, n + 1)
    dot_of_px = lut[lab]
    _hh, ww = labels.shape
    # 1-px zero border so that neighbour look-ups need no bounds checks (flat indices).
    padded = cv2.copyMakeBorder(labels, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0).ravel()
    flat = (ys + 1) * (ww + 2) + (xs + 1)
    offsets = [dy * (ww + 2) + dx for dy, dx in _NEIGHBOURS8]
    for _ in range(p.close_iterations + 1):
        todo = np.flatnonzero((dot_of_px == 0) & (lab == 0))
        if todo.size == 0:
            break
        ft = flat[todo]
        best = np.zeros(todo.size, dtype=np.int64)
        for off in offsets:
            np.maximum(best, lut[padded[ft + off]], out=best)
        dot_of_px[todo] = best
        # pixels adopted in this round act as dot pixels in the next one
        adopted = best > 0
        padded[ft[adopted]] = kept[best[adopted] - 1]
        lab = lab.copy()
        lab[todo[adopted]] = kept[best[adopted] - 1]
    sel = dot_of_px > 0
    dot_of_px = dot_of_px[sel] - 1
    ys_d, xs_d = ys[sel], xs[sel]
    w = s[ys_d, xs_d].astype(np.float64) - p.s_th
    wsum = np.bincount(dot_of_px, weights=w, minlength=n)
    u = np.bincount(dot_of_px, weights=w * xs_d, minlength=n) / wsum + x0
    vv = np.bincount(dot_of_px, weights=w * ys_d, minlength=n) / wsum + y0
    hp = h[ys_d, xs_d]
    cs = np.bincount(dot_of_px, weights=w * _COS_H[hp], minlength=n)
    sn = np.bincount(dot_of_px, weights=w * _SIN_H[hp], minlength=n)
    hue = np.rad2deg(np.arctan2(sn, cs)) % 360.0
    cnt = np.bincount(dot_of_px, minlength=n).astype(np.float64)
    return Dots2D(
        uv_px=np.column_stack([u, vv]),
        hue_deg=hue,
        area_px=cnt,
        glove_mask=mask,
    )


def _empty_dots(mask: np.ndarray) -> Dots2D:
    return Dots2D(
        uv_px=np.zeros((0, 2)),
        hue_deg=np.zeros(0),
        area_px=np.zeros(0),
        glove_mask=mask,
    )
