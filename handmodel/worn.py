"""A glove as worn: a printed glove stretched onto another hand, and shifted as it sits.

A glove is printed once (its file says where each dot sits on the hand it was made for)
and worn by many hands. Worn by a hand of other proportions, the fabric stretches: a dot
keeps its place *relative to the skin* — the same fraction along its phalanx, the same
angle around the digit, the same place on the palm between wrist and knuckles — so its
position on its link changes with the link's length and the digit's girth. And a glove
never sits exactly where it sat last time: each finger sleeve slides along its finger
(the fabric at the root moves, the glove's fingertip stays on the fingertip) and turns
about it by a little, and the palm part shifts.

:func:`stretch_glove` maps every dot through the skin parametrisation of
:mod:`handmodel.surface` (digit tubes: axial position piecewise linear between the joint
centres, angle about the axis kept, radius scaled with the tube; palm: fraction from the
wrist to the MCP row and angle about the palm's section kept), optionally moved as worn
(:class:`Worn`: the values; :class:`WornShift`: their spreads, to draw them). It is the
prior of the subject calibration (the dots of the printed glove on a hand of estimated
proportions, sitting as estimated) and the truth ``synth`` renders when a hand wears the
default glove.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from handmodel.errors import HandModelError
from handmodel.glove import Glove
from handmodel.hand import DIGITS, SKIN_LINKS, HandDimensions
from handmodel.surface import HandSurface

_PALM = "palm"


@dataclass(frozen=True)
class WornShift:
    """Standard deviations of how a glove sits differently on the hand each time.

    Attributes
    ----------
    along_m : float
        Each digit's sleeve slides along the digit at its root by a normal amount of this
        spread [m] (less toward the tip, none at it).
    roll_deg : float
        ... and turns about the digit's axis by this spread [deg].
    palm_m : float
        The palm part shifts in the palm plane (x and y) by this spread [m].
    """

    along_m: float = 0.0015
    roll_deg: float = 4.0
    palm_m: float = 0.0015

    def __post_init__(self) -> None:
        for name, hi in (("along_m", 0.01), ("roll_deg", 30.0), ("palm_m", 0.01)):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0.0 <= v <= hi):
                raise HandModelError(f"WornShift.{name} must be in [0, {hi}], got {v!r}")


@dataclass(frozen=True)
class Worn:
    """How a glove sits on the hand this time.

    Attributes
    ----------
    palm_m : (2,) float
        Shift of the palm part in the palm plane, wrist-frame ``(x, y)`` [m].
    slide_m : (5,) float
        Per digit (:data:`~handmodel.hand.DIGITS` order), slide of the sleeve along the
        digit at its root [m], positive distal; it tapers linearly to 0 at the fingertip.
    roll_rad : (5,) float
        Per digit, turn of the sleeve about the digit's axis [rad].
    """

    palm_m: np.ndarray = field(default_factory=lambda: np.zeros(2))
    slide_m: np.ndarray = field(default_factory=lambda: np.zeros(len(DIGITS)))
    roll_rad: np.ndarray = field(default_factory=lambda: np.zeros(len(DIGITS)))

    #: Length of :meth:`vector`.
    SIZE = 2 + 2 * len(DIGITS)

    def __post_init__(self) -> None:
        for name, n in (("palm_m", 2), ("slide_m", len(DIGITS)), ("roll_rad", len(DIGITS))):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise HandModelError(f"Worn.{name} must be {n} finite numbers, got {a!r}")
            object.__setattr__(self, name, a)

    def vector(self) -> np.ndarray:
        """``(palm x, palm y, slide × 5, roll × 5)`` as one (12,) array [m, rad]."""
        return np.concatenate([self.palm_m, self.slide_m, self.roll_rad])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> Worn:
        """Inverse of :meth:`vector`."""
        v = np.asarray(v, dtype=float)
        if v.shape != (cls.SIZE,):
            raise HandModelError(f"a worn vector has {cls.SIZE} numbers, got shape {v.shape}")
        n = len(DIGITS)
        return cls(v[:2], v[2 : 2 + n], v[2 + n :])

    @classmethod
    def random(cls, spread: WornShift, rng: np.random.Generator) -> Worn:
        """A draw of how the glove sits, with the spreads of ``spread``."""
        n = len(DIGITS)
        return cls(
            rng.normal(0.0, spread.palm_m, 2),
            rng.normal(0.0, spread.along_m, n),
            np.radians(rng.normal(0.0, spread.roll_deg, n)),
        )


def dot_parts(surface: HandSurface, p_rest_m: np.ndarray) -> np.ndarray:
    """(M,) index into ``("palm", *DIGITS)`` of the skin part each rest-pose dot lies on.

    The part whose surface is nearest (a dot owned by the palm link may lie on a finger
    tube's root, inside the palm's skinning band).
    """
    p = np.asarray(p_rest_m, dtype=float).reshape(-1, 3)
    err = np.full((len(p), 1 + len(DIGITS)), np.inf)
    t, _ = surface.palm._rho(p)
    err[:, 0] = np.where((t >= -0.05) & (t <= 1.05), surface.palm.surface_error(p), np.inf)
    for k, digit in enumerate(DIGITS):
        tube = surface.tubes[digit]
        s = tube.local(p)[:, 1]
        covered = (s >= tube.s0 - 1e-4) & (s <= tube.s_tip + 1e-4)
        err[:, 1 + k] = np.where(covered, tube.surface_error(p), np.inf)
    return np.argmin(err, axis=1)


def _tube_map(
    src: HandSurface, dst: HandSurface, digit: str, p: np.ndarray, slide: float, roll: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tube coordinates of ``p`` on ``src`` mapped onto ``dst``: points, (s, θ) on dst."""
    a, b = src.tubes[digit], dst.tubes[digit]
    loc = a.local(p)
    s = loc[:, 1]
    theta = np.arctan2(loc[:, 2], loc[:, 0])
    rho = np.hypot(loc[:, 0], loc[:, 2]) / np.maximum(a.radius(s), 1e-6)
    knots_a = np.array([a.s0, *a.joints_s, a.s_tip])
    knots_b = np.array([b.s0, *b.joints_s, b.s_tip])
    s_new = np.interp(s, knots_a, knots_b)
    # The sleeve slides at the root and not at the tip (the glove's fingertip sits on the
    # fingertip), so every dot stays on the skin.
    s_new = s_new + slide * (b.s_tip - s_new) / (b.s_tip - b.s0)
    s_new = np.clip(s_new, b.s0 + 1e-6, b.s_tip - 1e-6)
    theta = theta + roll
    r = b.radius(s_new) * np.where(np.isfinite(rho), np.clip(rho, 0.5, 1.5), 1.0)
    local = np.stack([r * np.cos(theta), s_new, r * np.sin(theta)], axis=-1)
    return local @ b.R0.T + b.base, s_new, theta


def _palm_coords(palm, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, rho = palm._rho(p)
    xc, a = palm._section(t)
    theta = np.arctan2((p[:, 2] - palm.zc) / palm.b, (p[:, 0] - xc) / a)
    return t, theta, rho


def _palm_point(palm, t: np.ndarray, theta: np.ndarray, rho: np.ndarray) -> np.ndarray:
    xc, a = palm._section(t)
    x = xc + rho * a * np.cos(theta)
    z = palm.zc + rho * palm.b * np.sin(theta)
    y = palm.y0 + t * (palm.y_end(x) - palm.y0)
    return np.stack([x, y, z], axis=-1)


def stretch_glove(glove: Glove, dims: HandDimensions, worn: Worn | None = None) -> Glove:
    """The glove ``glove`` as worn by a hand of size and shape ``dims``.

    Parameters
    ----------
    glove : Glove
        A printed glove (its ``dims`` is the hand it was made for).
    dims : HandDimensions
        The hand that wears it.
    worn : Worn, optional
        How the glove sits this time (e.g. ``Worn.random(WornShift(), rng)``). None: it
        sits exactly as printed.

    Returns
    -------
    Glove
        Same ids, hues, links and sides; rest positions, normals, link offsets and
        skinning weights on the new hand. ``glove.dims`` is ``dims``.
    """
    src, dst = HandSurface(glove.dims), HandSurface(dims)
    p = np.asarray(glove.p_rest_m, dtype=float)
    parts = dot_parts(src, p)
    p_new = np.empty_like(p)
    n_new = np.empty_like(p)
    W = np.zeros((len(p), len(SKIN_LINKS)))
    palm_shift = np.zeros(3)
    if worn is not None:
        palm_shift[:2] = worn.palm_m
    for k, part in enumerate((_PALM, *DIGITS)):
        sel = np.flatnonzero(parts == k)
        if sel.size == 0:
            continue
        if part == _PALM:
            t, theta, rho = _palm_coords(src.palm, p[sel])
            if worn is not None:
                moved = _palm_point(dst.palm, t, theta, rho) + palm_shift
                t, theta, _ = _palm_coords(dst.palm, moved)
            t = np.clip(t, 1e-6, 1.0 - 1e-6)
            p_new[sel] = _palm_point(dst.palm, t, theta, rho)
            n_new[sel] = dst._normal(_PALM, t, theta)
            _, W[sel] = dst._weights(_PALM, t)
        else:
            slide = roll = 0.0
            if worn is not None:
                slide, roll = float(worn.slide_m[k - 1]), float(worn.roll_rad[k - 1])
            p_new[sel], s_new, theta = _tube_map(src, dst, part, p[sel], slide, roll)
            n_new[sel] = dst._normal(part, s_new, theta)
            _, W[sel] = dst._weights(part, s_new)
    # A dot stays on the link the glove file puts it on: make sure its weights include it.
    link = np.asarray(glove.link)
    rows = np.arange(len(p))
    missing = W[rows, link] <= 0.0
    W[rows[missing], link[missing]] = 1e-3
    W /= W.sum(axis=1, keepdims=True)
    from handmodel.model import load_hand  # Pinocchio is the truth for the link frames

    hand = load_hand(dims=dims)
    T = hand.placements(hand.rest_q(), SKIN_LINKS)
    R = np.stack([T[n].rotation for n in SKIN_LINKS])[link]
    t_l = np.stack([T[n].translation for n in SKIN_LINKS])[link]
    p_link = np.einsum("nji,nj->ni", R, p_new - t_l)
    n_link = np.einsum("nji,nj->ni", R, n_new)
    return replace(
        glove,
        dims=dims,
        p_link_m=np.round(p_link, 9),
        n_link=np.round(n_link, 9),
        p_rest_m=np.round(p_new, 9),
        n_rest=np.round(n_new, 9),
        weights=np.round(W, 9),
        ids=glove.ids.copy(),
        hue_index=glove.hue_index.copy(),
        link=glove.link.copy(),
        side=glove.side.copy(),
    )
