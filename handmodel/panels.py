"""The skin unrolled flat: panels to print the glove's dots on, and the way back.

The skin (:mod:`handmodel.surface`) is a tube per digit (radius linear between the joints,
a hemisphere at the tip) and an elliptic tube for the palm. Each is cut along its two
side seams into a front (palmar) and a back (dorsal) panel — 12 panels in all — and
unrolled by arc length:

* a digit panel's ``y`` is the arc length along the tube's meridian from the digit's
  first joint (MCP, or the thumb's CMC), ``x`` the arc length around the tube at that
  height from the panel's centre line (``r(s) · Δθ``). Both are exact along their own
  lines: a dot's height and its distance from the centre line on paper are its distances
  on the skin. The taper (a few percent) and the hemispherical tip, which are not
  developable, shear the panel slightly away from those lines;
* a palm panel's ``x`` is the arc length around the elliptic section from its centre
  line, its ``y`` the wrist-frame ``y`` (along the hand).

Panel frames are as seen from outside the glove: ``x`` to the right, ``y`` distal
(toward the fingertips), origin on the centre line at the digit's first joint (digits) or
at the wrist axis ``y = 0`` (palm). :func:`flatten` maps rest-pose points to panel coordinates,
:func:`unflatten` maps them back; :func:`panel_outline` and :func:`panel_marks` give what
a printed pattern draws around the dots. Lengths are metres.

A left hand's panels are the right hand's seen in a mirror: points are taken to the
right hand (:meth:`HandSurface.to_right`), unrolled there, and the panel ``x`` negated,
so panels stay as seen from outside the glove.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handmodel.errors import DotGloveError
from handmodel.hand import DIGITS
from handmodel.surface import HandSurface, _Palm, _Tube

#: Panel names: palm front and back, then each digit's front and back.
PANELS: tuple[str, ...] = (
    "palm",
    "back",
    *(f"{d}_{side}" for d in DIGITS for side in ("front", "back")),
)
_PALM_CENTRE = {"palm": 0.5 * math.pi, "back": -0.5 * math.pi}
_GL_NODES = 48  # Gauss-Legendre nodes of the palm section's arc length (smooth)
_JOINT_NAMES = {"thumb": ("CMC", "MCP", "IP")}


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles to [-π, π)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _panel_side(name: str) -> str:
    return "front" if name in ("palm",) or name.endswith("_front") else "back"


# --------------------------------------------------------------------------- digits


def _meridian(tube: _Tube) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Knot heights s, cumulative meridian length at them, cap start, length at cap start."""
    ks, kr = tube.knots_s, tube.knots_r
    seg = np.hypot(np.diff(ks), np.diff(kr))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    return ks, cum, float(ks[-1]), float(cum[-1])


def _tube_length(tube: _Tube, s: np.ndarray) -> np.ndarray:
    """Meridian arc length [m] from s0 to height s (exact: cone frusta, then the cap)."""
    ks, cum, cap0, l_cap = _meridian(tube)
    s = np.asarray(s, dtype=float)
    k = np.clip(np.searchsorted(ks, s, side="right") - 1, 0, len(ks) - 2)
    frac = (s - ks[k]) / (ks[k + 1] - ks[k])
    on_cone = cum[k] + frac * (cum[k + 1] - cum[k])
    on_cap = l_cap + tube.r_tip * np.arcsin(np.clip((s - cap0) / tube.r_tip, 0.0, 1.0))
    return np.where(s > cap0, on_cap, on_cone)


def _tube_height(tube: _Tube, length: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_tube_length`: the height s [m] at meridian length ``length``."""
    ks, cum, cap0, l_cap = _meridian(tube)
    length = np.asarray(length, dtype=float)
    k = np.clip(np.searchsorted(cum, length, side="right") - 1, 0, len(ks) - 2)
    frac = (length - cum[k]) / (cum[k + 1] - cum[k])
    on_cone = ks[k] + frac * (ks[k + 1] - ks[k])
    phi = np.clip((length - l_cap) / tube.r_tip, 0.0, 0.5 * math.pi)
    return np.where(length > l_cap, cap0 + tube.r_tip * np.sin(phi), on_cone)


def _tube_flat(tube: _Tube, p: np.ndarray, front: bool) -> np.ndarray:
    loc = tube.local(p)
    s, theta = loc[:, 1], np.arctan2(loc[:, 2], loc[:, 0])
    centre = 0.5 * math.pi if front else -0.5 * math.pi
    x = -tube.radius(s) * _wrap(theta - centre)
    y = _tube_length(tube, s) - _tube_length(tube, np.zeros(1))[0]
    return np.stack([x, y], axis=-1)


def _tube_unflat(tube: _Tube, xy: np.ndarray, front: bool) -> np.ndarray:
    s = _tube_height(tube, xy[:, 1] + _tube_length(tube, np.zeros(1))[0])
    r = tube.radius(s)
    centre = 0.5 * math.pi if front else -0.5 * math.pi
    theta = centre - np.divide(xy[:, 0], r, out=np.zeros_like(r), where=r > 1e-9)
    return tube.point(s, theta)


# --------------------------------------------------------------------------- palm


def _palm_params(palm: _Palm, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t, _ = palm._rho(p)
    xc, a = palm._section(t)
    theta = np.arctan2((p[:, 2] - palm.zc) / palm.b, (p[:, 0] - xc) / a)
    return t, theta


def _palm_flat_params(palm: _Palm, t: np.ndarray, theta: np.ndarray, centre: float) -> np.ndarray:
    """Panel coordinates of palm parameters: arc length around the section, wrist-frame y.

    The section at ``t`` is the ellipse (a(t) cos θ, b sin θ) in x-z; its arc length is a
    smooth integral (Gauss-Legendre). Using the wrist-frame ``y`` as the panel's ``y``
    leaves out the small slope of the skin along y (the palm widens by a quarter from
    wrist to knuckles, the knuckle row is slanted): about 1 % of stretch near the edges.
    """
    xi, w = np.polynomial.legendre.leggauss(_GL_NODES)
    u = 0.5 * (xi + 1.0)
    _, a = palm._section(t)
    dth = _wrap(theta - centre)
    th = centre + dth[:, None] * u[None, :]
    speed = np.hypot(a[:, None] * np.sin(th), palm.b * np.cos(th))
    x = -dth * 0.5 * (speed @ w)
    y = palm.point(t, theta)[:, 1]
    return np.stack([x, y], axis=-1)


def _palm_unflat(palm: _Palm, xy: np.ndarray, centre: float) -> np.ndarray:
    """Newton's method on (t, θ) from a linear first guess."""
    y_mid = 0.5 * (palm.y_end(np.array([palm.xc1]))[0] + palm.y0)
    r_mid = 0.5 * (palm.a0 + palm.a1)
    t = np.clip((xy[:, 1] - palm.y0) / (2 * (y_mid - palm.y0)), 0.0, 1.0)
    theta = centre - xy[:, 0] / r_mid
    h = 1e-7
    for _ in range(50):
        f = _palm_flat_params(palm, t, theta, centre) - xy
        if np.abs(f).max() < 1e-10:
            break
        ft = (_palm_flat_params(palm, t + h, theta, centre) - xy - f) / h
        fth = (_palm_flat_params(palm, t, theta + h, centre) - xy - f) / h
        det = ft[:, 0] * fth[:, 1] - ft[:, 1] * fth[:, 0]
        t = t - (f[:, 0] * fth[:, 1] - f[:, 1] * fth[:, 0]) / det
        theta = theta - (ft[:, 0] * f[:, 1] - ft[:, 1] * f[:, 0]) / det
    return palm.point(t, theta)


# --------------------------------------------------------------------------- public


@dataclass(frozen=True)
class FlatPoints:
    """Points on the unrolled skin.

    Attributes
    ----------
    panel : (N,) int64
        Index into :data:`PANELS`.
    xy_m : (N, 2) float64
        Position in the panel frame [m] (x right seen from outside, y distal).
    """

    panel: np.ndarray
    xy_m: np.ndarray


def _panel_x(surface: HandSurface) -> np.ndarray:
    """Panel-coordinate sign: ``x`` negated on a left hand's panels (the mirror image)."""
    return np.array([-1.0 if surface.side == "left" else 1.0, 1.0])


def _part_of(surface: HandSurface, p: np.ndarray) -> np.ndarray:
    """Index of the part each point lies on: 0 the palm, 1 + DIGITS index a digit's tube."""
    t, _ = surface.palm._rho(p)
    err = [np.where((t >= -1e-9) & (t <= 1 + 1e-9), surface.palm.surface_error(p), np.inf)]
    for d in DIGITS:
        tube = surface.tubes[d]
        s = tube.local(p)[:, 1]
        inside = (s >= tube.s0 - 1e-9) & (s <= tube.s_tip + 1e-9)
        err.append(np.where(inside, tube.surface_error(p), np.inf))
    return np.argmin(np.stack(err), axis=0)


def flatten(surface: HandSurface, p_wrist_m: np.ndarray) -> FlatPoints:
    """Panel and panel coordinates of rest-pose skin points.

    Parameters
    ----------
    surface : HandSurface
        The skin the points lie on (the glove's hand size).
    p_wrist_m : (N, 3)
        Points on the skin, wrist frame, rest pose [m].
    """
    p = np.asarray(p_wrist_m, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        return FlatPoints(np.zeros(0, dtype=np.int64), np.zeros((0, 2)))
    if not np.all(np.isfinite(p)):
        raise DotGloveError("flatten: points must be finite")
    p = surface.to_right(p)
    part = _part_of(surface, p)
    panel = np.zeros(len(p), dtype=np.int64)
    xy = np.zeros((len(p), 2))
    sel = part == 0
    if sel.any():
        t, theta = _palm_params(surface.palm, p[sel])
        front = np.sin(theta) >= 0
        for name, f in (("palm", front), ("back", ~front)):
            idx = np.flatnonzero(sel)[f]
            panel[idx] = PANELS.index(name)
            xy[idx] = _palm_flat_params(surface.palm, t[f], theta[f], _PALM_CENTRE[name])
    for k, d in enumerate(DIGITS):
        idx = np.flatnonzero(part == k + 1)
        if idx.size == 0:
            continue
        tube = surface.tubes[d]
        loc = tube.local(p[idx])
        front = loc[:, 2] >= 0
        for side, f in (("front", front), ("back", ~front)):
            panel[idx[f]] = PANELS.index(f"{d}_{side}")
            xy[idx[f]] = _tube_flat(tube, p[idx[f]], side == "front")
    return FlatPoints(panel, xy * _panel_x(surface))


def unflatten(surface: HandSurface, flat: FlatPoints) -> np.ndarray:
    """(N, 3) rest-pose skin points [m] of panel coordinates (inverse of :func:`flatten`)."""
    panel = np.asarray(flat.panel, dtype=np.int64).reshape(-1)
    xy = np.asarray(flat.xy_m, dtype=float).reshape(-1, 2) * _panel_x(surface)
    if len(panel) != len(xy):
        raise DotGloveError(f"unflatten: {len(panel)} panels for {len(xy)} points")
    if len(panel) and (panel.min() < 0 or panel.max() >= len(PANELS)):
        raise DotGloveError(f"unflatten: panel indices must lie in [0, {len(PANELS)})")
    out = np.zeros((len(xy), 3))
    for k, name in enumerate(PANELS):
        sel = panel == k
        if not sel.any():
            continue
        if name in _PALM_CENTRE:
            out[sel] = _palm_unflat(surface.palm, xy[sel], _PALM_CENTRE[name])
        else:
            digit, side = name.split("_")
            out[sel] = _tube_unflat(surface.tubes[digit], xy[sel], side == "front")
    return surface.to_right(out)


def panel_outline(surface: HandSurface, name: str, n: int = 64) -> np.ndarray:
    """(K, 2) closed outline of a panel [m]: its seams, base and tip edges."""
    if name not in PANELS:
        raise DotGloveError(f"unknown panel {name!r}; panels are {', '.join(PANELS)}")
    if name in _PALM_CENTRE:
        palm, c = surface.palm, _PALM_CENTRE[name]
        u = np.linspace(0.0, 1.0, n)
        th = np.linspace(c - 0.5 * math.pi, c + 0.5 * math.pi, n)
        t = np.concatenate([np.zeros(n), u, np.ones(n), u[::-1]])
        theta = np.concatenate([th, np.full(n, th[-1]), th[::-1], np.full(n, th[0])])
        return _palm_flat_params(palm, t, theta, c) * _panel_x(surface)
    digit, _side = name.split("_")
    tube = surface.tubes[digit]
    s = np.linspace(tube.s0, tube.s_tip, 4 * n)
    y = _tube_length(tube, s) - _tube_length(tube, np.zeros(1))[0]
    half = 0.5 * math.pi * tube.radius(s)
    return np.concatenate([np.stack([half, y], -1), np.stack([-half, y], -1)[::-1]])


@dataclass(frozen=True)
class PanelMarks:
    """Alignment marks of a panel (panel frame [m]).

    Attributes
    ----------
    lines : tuple of (str, (x0, y0), (x1, y1))
        Labelled segments: on a digit panel a line across it at each joint (MCP, PIP,
        DIP; thumb CMC, MCP, IP), on a palm panel a tick at its distal edge where each
        digit's first joint sits.
    seam_ticks : tuple of (int, (x0, y0), (x1, y1))
        Ticks pointing inward from both side seams every 10 mm of height, labelled in cm;
        the front and the back panel of a part have them at the same heights, so the two
        line up along the seam.
    """

    lines: tuple[tuple[str, tuple[float, float], tuple[float, float]], ...]
    seam_ticks: tuple[tuple[int, tuple[float, float], tuple[float, float]], ...]


_TICK_M = 0.003


def _seam_x(surface: HandSurface, name: str, y: np.ndarray) -> np.ndarray:
    """|x| [m] of a panel's side seams at heights y (both seams are mirror images)."""
    if name in _PALM_CENTRE:
        palm, c = surface.palm, _PALM_CENTRE[name]
        seam = c + 0.5 * math.pi
        t = np.linspace(0.0, 1.0, 2001)
        ys = palm.point(t, np.full_like(t, seam))[:, 1]
        tt = np.interp(y, ys, t)
        return np.abs(_palm_flat_params(palm, tt, np.full_like(tt, seam), c)[:, 0])
    tube = surface.tubes[name.split("_")[0]]
    s = _tube_height(tube, y + _tube_length(tube, np.zeros(1))[0])
    return 0.5 * math.pi * tube.radius(s)


def panel_marks(surface: HandSurface, name: str) -> PanelMarks:
    """Joint lines and seam ticks of a panel (see :class:`PanelMarks`)."""
    outline = panel_outline(surface, name)
    y_lo, y_hi = outline[:, 1].min(), outline[:, 1].max()
    cm = np.arange(math.ceil(y_lo / 0.01 + 1e-9), math.floor(y_hi / 0.01 - 0.3) + 1)
    xs = _seam_x(surface, name, cm * 0.01)
    ticks = []
    for k, x in zip(cm, xs, strict=True):
        y = float(k) * 0.01
        for sign in (-1.0, 1.0):
            ticks.append((int(k), (sign * float(x), y), (sign * (float(x) - _TICK_M), y)))
    lines = []
    if name in _PALM_CENTRE:
        c = _PALM_CENTRE[name]
        grid_t, grid_th = (
            g.ravel()
            for g in np.meshgrid(
                np.linspace(0, 1, 101), np.linspace(c - 0.5 * math.pi, c + 0.5 * math.pi, 181)
            )
        )
        pts = surface.palm.point(grid_t, grid_th)
        for d in DIGITS:
            # the point of this face nearest to the digit's first joint
            k = int(np.argmin(np.linalg.norm(pts - surface.dims.base_position(d), axis=1)))
            x, y = _palm_flat_params(surface.palm, grid_t[k : k + 1], grid_th[k : k + 1], c)[0]
            x *= _panel_x(surface)[0]
            lines.append((d, (float(x), float(y) - 0.004), (float(x), float(y))))
        return PanelMarks(tuple(lines), tuple(ticks))
    digit = name.split("_")[0]
    tube = surface.tubes[digit]
    labels = _JOINT_NAMES.get(digit, ("MCP", "PIP", "DIP"))
    l0 = _tube_length(tube, np.zeros(1))[0]
    for lab, s, r in zip(labels, tube.joints_s, tube.radius(tube.joints_s), strict=True):
        y = float(_tube_length(tube, np.array([s]))[0] - l0)
        half = float(0.5 * math.pi * r)
        lines.append((lab, (-half, y), (half, y)))
    return PanelMarks(tuple(lines), tuple(ticks))


def panel_side(name: str) -> str:
    """ "front" (palmar) or "back" (dorsal)."""
    if name not in PANELS:
        raise DotGloveError(f"unknown panel {name!r}; panels are {', '.join(PANELS)}")
    return _panel_side(name)
