"""Is the glove in view? A cheap screen before a whole image is searched for dots.

Not in the paper, whose images always show the glove on black. A real camera also films
rooms without it, and there the detector (:func:`identify.extract_dots`) finds hundreds to
thousands of dot-like spots ringed by white (a flowered fabric, a keyboard, skin against a
wall), on which everything after it runs. The glove is the one region of an image where
dots of many of the 11 printed hues sit close together on white (nearly all 11 within
20 mm); a scene's spots are a few hues in any one place. So (:func:`hue_classes_in_view`):
the image is reduced 4× by area means (a dot of 6-10 px keeps its hue, diluted by the
white around it), scaled by the white-balance gains and converted to HSV; a reduced
pixel counts when it is coloured (s > 45: a scene's edges between colours mostly mix
below it) and touches glove white, in the bin of its hue (12 bins of 30 deg: the printed
spacing; the 60 deg bin, yellow, is not printed but mixtures reach it); the answer is the
most bins in one 13 × 13 window of reduced pixels (52 × 52 px of the image), windows on
every second reduced row and column.

Measured (``ExtractParams.min_hue_classes``): on the tuning seeds (0, 1: grasp_sequence,
random, fist on black, clutter, the real STB frames, the webcam and phone camera models;
360 images) the glove gives 12 (10-12 with half of it in view, 11-12 at 0.6× or 2× its
size); the real room gives at most 7 over all its 756 images and the STB fabric 7. The
application screens with :data:`SCREEN_MIN_HUE_CLASSES` = 9. It costs 0.5 ms at
640 × 480 and 0.9 ms at 720 × 720 (CPU, one core) against ~11 ms for the detector on
those scenes.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from ._errors import IdentifyError

__all__ = ["SCREEN_MIN_HUE_CLASSES", "gain_table", "hue_classes_in_view"]

#: ``ExtractParams.min_hue_classes`` of the application's pipeline (chosen on the tuning
#: seeds: see the module's docstring).
SCREEN_MIN_HUE_CLASSES = 9
_HALVINGS = 2  # the image is reduced by 2 ** _HALVINGS
_WINDOW = 13  # [reduced px]
_STEP = 2  # window centres on every _STEP-th reduced row and column
_S_MIN = 45  # a reduced pixel is coloured above this saturation (0..255)
_KERNEL3 = np.ones((3, 3), dtype=np.uint8)
# OpenCV's 8-bit hue (degrees / 2) -> 12 bins of 30 deg centred on 0, 30, ..., 330 deg
_HUE_BIN = np.array([((2 * h + 15) % 360) // 30 for h in range(256)], dtype=np.uint8)


def gain_table(gains_bgr: np.ndarray) -> np.ndarray:
    """(1, 256, 3) uint8 look-up table of ``cv2.multiply(level, gains)`` per channel."""
    ramp = np.repeat(np.arange(256, dtype=np.uint8), 3).reshape(1, 256, 3)
    return cv2.multiply(ramp, (*gains_bgr, 0.0))


def hue_classes_in_view(
    image_bgr: np.ndarray,
    gains_bgr: np.ndarray,
    s_th: int = 30,
    v_ring: int = 120,
    v_min_dot: int = 40,
) -> int:
    """The most hue classes that sit together on white anywhere in the image.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8
    gains_bgr : (3,) float
        White-balance gains (:func:`identify.colour.white_balance_gains`; ones without).
    s_th, v_ring : int
        Glove white is s <= s_th and v > v_ring (0..255; ``ExtractParams``').
    v_min_dot : int
        A coloured pixel also has v > v_min_dot (0..255).

    Returns
    -------
    int
        0..12 (see the module's docstring); 12 for an image too small to screen (fewer
        than a window of reduced pixels, 52 px, per side), so that it is never skipped.

    Raises
    ------
    IdentifyError
        For an image that is not (H, W, 3) uint8, or gains that are not 3 positive
        finite numbers.
    """
    if not (
        isinstance(image_bgr, np.ndarray)
        and image_bgr.dtype == np.uint8
        and image_bgr.ndim == 3
        and image_bgr.shape[2] == 3
    ):
        raise IdentifyError(
            "image_bgr must be a uint8 array (H, W, 3); received "
            f"{getattr(image_bgr, 'dtype', type(image_bgr).__name__)} "
            f"{getattr(image_bgr, 'shape', '')}"
        )
    gains = np.asarray(gains_bgr, dtype=np.float64)
    if gains.shape != (3,) or not np.all(np.isfinite(gains)) or np.any(gains <= 0):
        raise IdentifyError(
            f"gains_bgr must be 3 positive finite gains (B, G, R); received {gains_bgr!r}"
        )
    small = np.ascontiguousarray(image_bgr)
    for _ in range(_HALVINGS):
        hh, ww = small.shape[:2]
        if min(hh, ww) < 2 * _WINDOW:
            return 12
        small = cv2.resize(small, (ww // 2, hh // 2), interpolation=cv2.INTER_AREA)
    if np.any(np.abs(gains - 1.0) > 0.01):
        small = cv2.LUT(small, gain_table(gains))
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    white = cv2.inRange(hsv, (0, 0, v_ring + 1), (255, s_th, 255))
    coloured = cv2.inRange(hsv, (0, _S_MIN + 1, v_min_dot + 1), (255, 255, 255))
    coloured &= cv2.dilate(white, _KERNEL3)
    bins = cv2.LUT(np.ascontiguousarray(hsv[..., 0]), _HUE_BIN)
    bins[coloured == 0] = 255
    return int(most_hue_bins(bins, _WINDOW, _STEP))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def most_hue_bins(bins: np.ndarray, win: int, step: int) -> int:
    """The most distinct hue bins in a ``win`` × ``win`` window of ``bins``.

    ``bins`` (H, W) uint8 holds a hue bin 0..15 per pixel, or 255 for a pixel that counts
    for none. The windows are centred on every ``step``-th row and column (clipped at the
    border): each pixel becomes a bit, OR-ed along rows at the centres' columns, then down
    the columns at the centres' rows.
    """
    hh, ww = bins.shape
    r = win // 2
    nx = (ww + step - 1) // step
    rows = np.zeros((hh, nx), np.uint16)
    for y in range(hh):
        for j in range(nx):
            x = j * step
            m = 0
            for t in range(max(x - r, 0), min(x + r + 1, ww)):
                b = bins[y, t]
                if b < 16:
                    m |= 1 << b
            rows[y, j] = m
    best = 0
    for y in range(0, hh, step):
        for j in range(nx):
            m = 0
            for t in range(max(y - r, 0), min(y + r + 1, hh)):
                m |= rows[t, j]
            c = 0
            while m:
                m &= m - 1
                c += 1
            best = max(best, c)
    return best
