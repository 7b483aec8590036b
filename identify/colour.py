"""Colour that survives real cameras: white balance from the glove, dots found on luma,
hue pooled from each dot's interior, and hue classes learned from the take.

Not in the paper (method.md §2 assumes exact colours; every part here is a documented
deviation, measured by ``benchmarks/realism_bench.py``):

- **White balance from the glove.** The glove is white, so its bright, nearly grey
  pixels give per-channel gains that make it neutral (:func:`white_balance_gains`). A
  colour cast of 10-15 % per channel gives the white glove a saturation of 30-40 on
  OpenCV's 0..255 scale, above the paper's s_th = 30, so without it the glove itself
  turns into "dots". The same estimate lifts an under-exposed frame to the glove level
  the paper's v_th = 200 was set for.
- **Dots found on luma at full resolution** (:func:`luma_dot_regions`). USB cameras
  deliver chroma at half (YUYV 4:2:2) or quarter (MJPEG 4:2:0) resolution, and a 2.5 mm
  dot is 6-10 px across at 40 cm: its chroma bleeds a pixel or two onto the white glove,
  which joins neighbouring dots in the saturation map and breaks the paper's Canny
  contours. Luma keeps full resolution in every format, and on the white glove every
  dot hue is darker in luma than the glove (by 27 % for the brightest, 90 deg, up to 73 %
  for blue). A dot pixel is saturated (s > s_th) *and* darker in luma than its surround
  (a Gaussian of σ under half a dot radius) by ``dark_rel``: a centre-surround test that
  also cuts the bright gap of a pixel or less between two nearly touching dots.
  The surround's σ is 1.5 px (was 2): a tighter surround keeps the gap between dots
  that an oblique view or a camera's demosaicing (which blurs luma) squeezes together.
  On the tuning seeds 0-2 (20 frames a take), recall over the dots visible in both
  cameras, uncompressed: grasp_sequence 77.0 -> 78.2 %, fist 76.9 -> 78.4 %,
  wrist_rotation 77.4 -> 78.7 %, random 59.9 -> 61.6 %; webcam preset 70.5 -> 71.4,
  69.7 -> 71.1, 71.0 -> 72.0, 50.3 -> 51.8 %; precision within 0.1 point (99.3-99.7
  %); fingertip median uncompressed 0.37 -> 0.38, 0.42 -> 0.46, 0.29 -> 0.28, 0.84 ->
  0.80 mm, webcam 0.71 -> 0.66, 0.75 -> 0.75, 0.53 -> 0.49, 1.76 -> 1.33 mm. σ 1.25
  found more dots uncompressed (random 62.5 %) but fewer on the webcam (51.4 %).
  Growing the dots by one rim ring instead of two gave the webcam another 1-2 points
  (random 52.8 %) but cost the uncompressed fingertips 0.05-0.11 mm (the rim completes
  a dot's shape where its chroma is exact): not taken.
- **Hue from the interior.** The hue of a dot is the saturation-weighted circular mean
  over its pixels whose luma darkness is at least ``interior_frac`` of the dot's
  darkest: the rim, where chroma is mixed with the glove and the neighbours, is left out.
- **Hue classes learned from the take** (:class:`HueClasses`): a camera's (or an ink's)
  real hues differ from the printed ones; centres are re-estimated from confidently
  labelled dots (a running mean with a prior at the printed hue) and measured hues are
  mapped back onto the printed scale, so every later hue gate and eq. (1)/(2)'s c_ij
  compare like with like.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numba
import numpy as np

from ._errors import IdentifyError
from ._hue import PAPER_HUES_DEG
from ._kernels import neighbour_label

__all__ = ["HueClasses", "luma_dot_regions", "ringed_by_white", "white_balance_gains"]


def white_balance_gains(
    bgr: np.ndarray,
    *,
    max_chroma: float = 0.3,
    v_min: int = 60,
    white_level: float = 225.0,
    gain_range: tuple[float, float] = (0.6, 1.7),
    exposure_range: tuple[float, float] = (1.0, 2.0),
    min_pixels: int = 200,
    stride: int = 4,
) -> np.ndarray:
    """Per-channel gains (B, G, R) that make the glove's white neutral and bright enough.

    The white glove is the largest bright, nearly grey surface in view: its candidate
    pixels have max channel > ``v_min``, below 250 (not clipped) and chroma
    ``(max - min) / max < max_chroma`` (the dots have ~0.8, a 15 % cast gives ~0.3 at
    most). Of those, the brighter half (facing the light) gives the channel means m_c;
    the gains ``mean(m) / m_c`` make it grey, and an exposure factor lifts it to
    ``white_level`` when it is darker (never darkens: v_th is then exceeded anyway).

    Parameters
    ----------
    bgr : (H, W, 3) uint8
    max_chroma, v_min, white_level : see above ([0..1], [DN], [DN])
    gain_range : (float, float)
        Bounds of each colour gain (before the exposure factor).
    exposure_range : (float, float)
        Bounds of the exposure factor.
    min_pixels : int
        Fewer candidate pixels (in the strided sample) give gains of 1 (no glove seen).
    stride : int
        Every ``stride``-th row and column is sampled.

    Returns
    -------
    (3,) float64 gains in B, G, R order.
    """
    sample = np.ascontiguousarray(bgr[::stride, ::stride])
    if sample.size == 0:
        return np.ones(3)
    b, g, r = cv2.split(sample)
    hi = cv2.max(cv2.max(b, g), r)
    lo = cv2.min(cv2.min(b, g), r)
    # lo > hi * (1 - max_chroma), v_min < hi < 250
    cand = cv2.compare(lo, cv2.multiply(hi, 1.0 - max_chroma), cv2.CMP_GT)
    cand &= cv2.inRange(hi, v_min + 1, 249)
    n = cv2.countNonZero(cand)
    if n < min_pixels:
        return np.ones(3)
    # the brighter half of the candidates: above their median max channel
    hist = cv2.calcHist([hi], [0], cand, [256], [0, 256]).ravel()
    med = int(np.searchsorted(np.cumsum(hist), 0.5 * n))
    cand &= cv2.inRange(hi, med, 255)
    m = np.array(cv2.mean(sample, cand)[:3])
    gains = np.clip(m.mean() / np.maximum(m, 1.0), *gain_range)
    level = float((m * gains).max())
    e = float(np.clip(white_level / max(level, 1.0), *exposure_range))
    return gains * e


@numba.njit(cache=True, nogil=True, error_model="numpy")
def luma_dot_regions(
    labels: np.ndarray,
    n_lab: int,
    s: np.ndarray,
    v: np.ndarray,
    h: np.ndarray,
    dark: np.ndarray,
    depth: np.ndarray,
    s_th: int,
    v_min_dot: int,
    min_area: int,
    max_area: int,
    interior_frac: float,
    grow_rounds: int,
    cos_h: np.ndarray,
    sin_h: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dot nodes of the connected regions of the luma / saturation dot mask.

    ``labels`` (H, W) int32: connected dot-mask regions (0 = not a dot pixel). A region
    of ``min_area..max_area`` pixels is a dot. Saturated pixels outside every region
    (``s > s_th``, ``v > v_min_dot``: the dot's rim, which the luma test trims) then join
    the dot among their 8 neighbours (the highest dot number on ties), ``grow_rounds``
    times. The centroid is weighted by ``depth**2 + 1`` over the grown dot, ``depth``
    being how much darker in luma a pixel is than the brightest glove around it
    (sub-pixel; on the project's renders, weighted by ``depth + 1``: median error 0.21 px
    uncompressed and 0.24 px at JPEG 60, against 0.21 and 0.31 px weighted by
    ``s - s_th``, whose chroma JPEG quantises, and 0.34 px weighted by the centre-surround
    ``dark``, which neighbouring dots bias). Squared, the dot's dark core outweighs its
    rim, where a camera's chroma bleed and the neighbours' rims decide which pixels join:
    on webcam-preset images (tuning seed 0, grasp_sequence and random, both cameras)
    median error 0.235 -> 0.217 px, of triangulated true pairs 0.79 -> 0.73 mm
    (uncompressed 0.205 -> 0.203 px, 0.62 -> 0.60 mm); through the pipeline (tuning seeds
    0-2, 20 frames) recall over the visible dots +0.5 to +0.7 point on the webcam, within
    -0.1..+0.7 uncompressed, precision +0.1 point; ``depth - 0.5 max`` (the darker half)
    lost 0.6 point uncompressed on grasp_sequence. The
    hue is the circular mean of OpenCV hue ``h`` weighted by ``s - s_th`` over the
    region's *interior*: its pixels whose ``dark`` is at least ``interior_frac`` of the
    region's darkest.

    Returns
    -------
    u, v : (N,) float64 centroid [px] in the coordinates of ``labels``
    hue_deg : (N,) float64 in [0, 360)
    count : (N,) float64 number of pixels of the grown dot [px]
    """
    hh, ww = labels.shape
    area = np.zeros(n_lab, np.int64)
    dmax = np.zeros(n_lab, np.int64)
    n_rim = 0
    for y in range(hh):
        for x in range(ww):
            lab = labels[y, x]
            if lab > 0:
                area[lab] += 1
                d = dark[y, x]
                if d > dmax[lab]:
                    dmax[lab] = d
            elif s[y, x] > s_th and v[y, x] > v_min_dot:
                n_rim += 1
    lut = np.zeros(n_lab, np.int32)
    n = 0
    for lab in range(1, n_lab):
        if min_area <= area[lab] <= max_area:
            n += 1
            lut[lab] = n
    wsum = np.zeros(n)
    su = np.zeros(n)
    sv = np.zeros(n)
    sc = np.zeros(n)
    ss = np.zeros(n)
    cnt = np.zeros(n)
    pw = ww + 2
    dot = np.zeros((hh + 2) * pw, np.int32)  # dot number + 1 on a 1-px zero border
    rim = np.empty(n_rim, np.int64)
    pending = 0
    for y in range(hh):
        row = (y + 1) * pw + 1
        for x in range(ww):
            lab = labels[y, x]
            k = lut[lab]
            dot[row + x] = k
            if lab == 0:
                if s[y, x] > s_th and v[y, x] > v_min_dot:
                    rim[pending] = row + x
                    pending += 1
                continue
            if k == 0:
                continue
            k -= 1
            w = float(depth[y, x]) ** 2 + 1.0
            wsum[k] += w
            su[k] += w * x
            sv[k] += w * y
            cnt[k] += 1.0
            if dark[y, x] >= interior_frac * dmax[lab]:
                ws = float(s[y, x]) - s_th
                hp = h[y, x]
                sc[k] += ws * cos_h[hp]
                ss[k] += ws * sin_h[hp]
    best = np.empty(pending, np.int32)
    for _ in range(grow_rounds):
        if pending == 0:
            break
        for t in range(pending):
            best[t] = neighbour_label(dot, rim[t], pw)
        left = 0
        for t in range(pending):
            q = rim[t]
            k = best[t]
            if k > 0:
                dot[q] = k
                y = q // pw - 1
                x = q - (y + 1) * pw - 1
                w = float(depth[y, x]) ** 2 + 1.0
                wsum[k - 1] += w
                su[k - 1] += w * x
                sv[k - 1] += w * y
                cnt[k - 1] += 1.0
            else:
                rim[left] = q
                left += 1
        pending = left
    hue = np.empty(n)
    for k in range(n):
        su[k] /= max(wsum[k], 1e-9)
        sv[k] /= max(wsum[k], 1e-9)
        hue[k] = np.rad2deg(np.arctan2(ss[k], sc[k])) % 360.0
    return su, sv, hue, cnt


_RING_COS = np.cos(np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False))
_RING_SIN = np.sin(np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False))


def ringed_by_white(
    u: np.ndarray,
    v: np.ndarray,
    area: np.ndarray,
    sat: np.ndarray,
    val: np.ndarray,
    s_ring: int,
    v_ring: int,
    min_share: float,
) -> np.ndarray:
    """Mask of the dots with glove white around them.

    Not in the paper, whose glove is filmed against a dark background: on a coloured
    scene the glove region (any saturated pixel) and the centre-surround test fire on
    the scene's edges too. A dot printed on the glove has the white fabric around it:
    of 16 pixels on a circle just outside its rim, at least ``min_share`` are
    nearly unsaturated (s <= ``s_ring``) and lit (v > ``v_ring``). Two of 16 (chosen on
    tuning seed 0: fist, grasp_sequence, random) keep dots at the silhouette and between
    close neighbours: on a black background 0.2 % of true detections are lost, on a
    cluttered one the false detections fall from 4490 to 355 over 36 images.

    White up to s = 45, not the glove's s_th = 30: a camera's chroma bleeds past the
    rim (a Bayer mosaic demosaiced bilinearly, then 4:2:0 JPEG), so that with s <= 30
    the test dropped 7.5 % of the true dots of the webcam preset's images of ``random``
    (tuning seed 0, both cameras, 1 frame in 3; 0.5 % of the uncompressed ones) and
    kept 92.5 %; s <= 45 keeps 99.2 % (s <= 60: 99.96 %). On a cluttered scene (grasp,
    6 images) the false detections the ring lets through grow from 242 to 296 at 45
    (456 at 60). Through the pipeline on the tuning seeds 0-2 (20 frames, webcam
    preset), recall over the dots visible in both cameras: grasp_sequence 68.8 -> 70.5
    %, fist 68.0 -> 69.7 %, wrist_rotation 69.2 -> 71.0 %, random 46.7 -> 50.3 %,
    precision unchanged (99.3-99.6 %); uncompressed within +0.1 point; a clutter fist
    take (seed 0, 20 frames) keeps all frames ok and 99.8 % precision.

    Parameters
    ----------
    u, v : (N,) float
        Dot centroids in the image of ``sat`` [px].
    area : (N,) float
        Dot areas [px²].
    sat, val : (H, W) uint8
        HSV saturation and value.
    s_ring, v_ring : int
        White is s <= s_ring and v > v_ring (0..255).
    min_share : float
        Share of the ring's 16 pixels that must be white.

    Returns
    -------
    (N,) bool
    """
    if u.size == 0:
        return np.zeros(0, dtype=bool)
    r = np.sqrt(area / np.pi) + 2.0  # 2 px outside the rim of a disc of that area
    x = np.rint(u[:, None] + r[:, None] * _RING_COS).astype(np.intp)
    y = np.rint(v[:, None] + r[:, None] * _RING_SIN).astype(np.intp)
    inside = (x >= 0) & (x < sat.shape[1]) & (y >= 0) & (y < sat.shape[0])
    x, y = np.clip(x, 0, sat.shape[1] - 1), np.clip(y, 0, sat.shape[0] - 1)
    white = inside & (sat[y, x] <= s_ring) & (val[y, x] > v_ring)
    return white.mean(axis=1) >= min_share


def _offset(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed circular difference a - b [deg] in [-180, 180)."""
    return (np.asarray(a, dtype=np.float64) - b + 180.0) % 360.0 - 180.0


@dataclass
class HueClasses:
    """Hue classes learned from a take: the measured centre of each printed hue.

    A running estimate with a prior at the printed hue: class k's centre is
    ``printed_k + (prior_weight · 0 + Σ w · offset) / (prior_weight + Σ w)`` over the
    hue offsets of the dots labelled with class k, with old evidence decaying by
    ``forget`` per update (so a drifting camera is followed). :meth:`to_printed` maps a
    measured hue back onto the printed scale, piecewise linearly between neighbouring
    learned centres (monotone round the circle), so that downstream gates and scores use
    the printed hues unchanged.

    Attributes
    ----------
    printed_deg : (K,) tuple of float
        The printed (model) hues [deg], e.g. :data:`PAPER_HUES_DEG`.
    prior_weight : float
        Weight of the prior, in dots.
    forget : float
        Factor in (0, 1] applied to the accumulated evidence at each update.
    max_shift_deg : float
        A learned centre never moves farther than this from its printed hue, and never
        past the midpoint to a neighbour.
    min_dots : float
        Evidence (decayed dot count) a class needs before its centre moves at all.
    """

    printed_deg: tuple[float, ...] = PAPER_HUES_DEG
    prior_weight: float = 20.0
    forget: float = 0.98
    max_shift_deg: float = 12.0
    min_dots: float = 10.0
    _sum: np.ndarray = field(init=False, repr=False)
    _sum2: np.ndarray = field(init=False, repr=False)
    _w: np.ndarray = field(init=False, repr=False)
    _knots_cache: tuple | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        p = np.asarray(self.printed_deg, dtype=np.float64) % 360.0
        if p.size == 0 or np.unique(np.round(p, 6)).size != p.size:
            raise IdentifyError(
                f"HueClasses.printed_deg must be distinct hues; received {self.printed_deg!r}"
            )
        if not (self.prior_weight > 0 and 0 < self.forget <= 1 and self.max_shift_deg >= 0):
            raise IdentifyError(
                "HueClasses needs prior_weight > 0, 0 < forget <= 1, max_shift_deg >= 0; "
                f"received {self.prior_weight!r}, {self.forget!r}, {self.max_shift_deg!r}"
            )
        self.printed_deg = tuple(float(x) for x in p)
        self.reset()

    def reset(self) -> None:
        """Forget what was learned (centres back at the printed hues)."""
        k = len(self.printed_deg)
        self._sum = np.zeros(k)
        self._sum2 = np.zeros(k)
        self._w = np.zeros(k)
        self._knots_cache = None

    @property
    def evidence(self) -> np.ndarray:
        """(K,) decayed number of dots behind each centre."""
        return self._w.copy()

    @property
    def centres_deg(self) -> np.ndarray:
        """(K,) learned centre of each printed hue [deg] in [0, 360)."""
        p = np.asarray(self.printed_deg)
        shift = self._sum / (self.prior_weight + self._w)
        shift = np.where(self._w >= self.min_dots, shift, 0.0)
        # never past the midpoint to a neighbour, never farther than max_shift_deg
        order = np.argsort(p)
        ps = p[order]
        gap_up = (np.roll(ps, -1) - ps) % 360.0
        gap_dn = (ps - np.roll(ps, 1)) % 360.0
        lim_up = np.empty_like(p)
        lim_dn = np.empty_like(p)
        lim_up[order], lim_dn[order] = 0.45 * gap_up, 0.45 * gap_dn
        shift = np.clip(
            shift, -np.minimum(lim_dn, self.max_shift_deg), np.minimum(lim_up, self.max_shift_deg)
        )
        return (p + shift) % 360.0

    @property
    def spreads_deg(self) -> np.ndarray:
        """(K,) standard deviation of the labelled hues about each centre [deg] (nan: none)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self._sum / self._w
            return np.sqrt(np.maximum(self._sum2 / self._w - mean**2, 0.0))

    def update(self, measured_deg: np.ndarray, printed_deg: np.ndarray) -> None:
        """Add dots: their measured hues and the printed hue of the dot each was labelled.

        Both (N,) [deg]; ``printed_deg`` must be (close to) one of ``printed_deg`` of
        this object. Offsets beyond half the class spacing are ignored (a wrong label).
        """
        measured = np.asarray(measured_deg, dtype=np.float64).reshape(-1)
        printed = np.asarray(printed_deg, dtype=np.float64).reshape(-1)
        if measured.shape != printed.shape:
            raise IdentifyError(
                f"HueClasses.update needs equal shapes; received {measured.shape}, {printed.shape}"
            )
        self._knots_cache = None
        self._sum *= self.forget
        self._sum2 *= self.forget
        self._w *= self.forget
        if measured.size == 0:
            return
        p = np.asarray(self.printed_deg)
        d = np.abs(_offset(printed[:, None], p[None, :]))
        k = d.argmin(axis=1)
        known = d[np.arange(k.size), k] < 1.0
        off = _offset(measured, p[k])
        ok = known & (np.abs(off) < 15.0)
        np.add.at(self._sum, k[ok], off[ok])
        np.add.at(self._sum2, k[ok], off[ok] ** 2)
        np.add.at(self._w, k[ok], 1.0)

    def _knots(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(measured, printed) knots of the piecewise-linear map, None for the identity."""
        # the map changes only with update(): made once per update, used several times
        if self._knots_cache is None:
            self._knots_cache = (self._make_knots(),)
        return self._knots_cache[0]

    def _make_knots(self) -> tuple[np.ndarray, np.ndarray] | None:
        p = np.asarray(self.printed_deg)
        c = self.centres_deg
        if np.allclose(_offset(c, p), 0.0):
            return None
        order = np.argsort(c)
        cs = c[order]
        ps = cs + _offset(p[order], cs)  # printed hues unwrapped next to their centres
        return (
            np.concatenate([cs - 360.0, cs, cs + 360.0]),
            np.concatenate([ps - 360.0, ps, ps + 360.0]),
        )

    def to_measured(self, printed_deg: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`to_printed`."""
        h = np.asarray(printed_deg, dtype=np.float64)
        knots = self._knots()
        if knots is None or h.size == 0:
            return h % 360.0
        return np.interp(h % 360.0, knots[1], knots[0]) % 360.0

    def to_printed(self, measured_deg: np.ndarray) -> np.ndarray:
        """Measured hues [deg] mapped onto the printed scale (identity before learning)."""
        h = np.asarray(measured_deg, dtype=np.float64)
        knots = self._knots()
        if knots is None or h.size == 0:
            return h % 360.0
        return np.interp(h % 360.0, knots[0], knots[1]) % 360.0
