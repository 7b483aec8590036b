"""The hand's skin: an analytic surface in the rest pose, its mesh and skinning weights.

The skin is a union of parametric parts in the wrist frame (see :mod:`handmodel.hand`):

* one *tube* per digit along its bones in the rest (flat) pose, radius interpolated
  linearly between the joint radii of method.md §7 and closed by a hemisphere at the tip;
* the *palm*, an elliptic tube from the wrist to the row of MCP joints whose distal end
  follows the MCP row, closed by flat caps.

A left hand's skin is the right one reflected by :data:`~handmodel.hand.MIRROR`: the
parts are built in right-hand coordinates (``palm``, ``tubes``) and every point that goes
in or out of the public methods is reflected, with the mesh's winding reversed so its
triangles still face outward.

The glove's dots are sampled on this surface (:mod:`handmodel.glove`) and ``synth``
renders its mesh with linear blend skinning. Skinning weights blend a link with its
parent over a band of about one skin radius around each joint, so that, as on a real
glove, skin near a joint stretches and folds instead of moving rigidly with one bone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handmodel.hand import (
    DIGITS,
    FINGERS,
    SKIN_LINKS,
    HandDimensions,
    check_side,
    digit_links,
    finger_base_rotation,
    thumb_base_rotation,
)

_FINGER_INSET_M = 0.008  # finger tubes reach this far back into the palm, hiding the seam
_BLEND_RADII = 0.6  # half-width of a joint's skinning band, in skin radii at that joint
_CAP_INSET = 0.15  # palm caps are set back by this fraction of the palm's thickness


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class _Tube:
    """A digit's skin: local frame ``R0`` at ``base``, axis ``y``, radius profile r(s)."""

    def __init__(self, dims: HandDimensions, digit: str) -> None:
        self.digit = digit
        self.base = dims.base_position(digit)
        self.R0 = thumb_base_rotation() if digit == "thumb" else finger_base_rotation(digit)
        lengths = dims.phalanx_lengths(digit)
        r_tip, r_j2, r_j1, r_base = dims.radii(digit)
        self.joints_s = np.array([0.0, lengths[0], lengths[0] + lengths[1]])
        self.s_tip = float(sum(lengths))
        self.r_tip = r_tip
        self.s0 = 0.0 if digit == "thumb" else -_FINGER_INSET_M
        self.knots_s = np.array([self.s0, *self.joints_s, self.s_tip - r_tip])
        self.knots_r = np.array([r_base, r_base, r_j1, r_j2, r_tip])
        self.links = digit_links(digit)

    def radius(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        r = np.interp(s, self.knots_s, self.knots_r)
        cap0 = self.s_tip - self.r_tip
        in_cap = s > cap0
        d = np.clip(s - cap0, 0.0, self.r_tip)
        return np.where(in_cap, np.sqrt(np.maximum(self.r_tip**2 - d**2, 0.0)), r)

    def point(self, s: np.ndarray, theta: np.ndarray) -> np.ndarray:
        r = self.radius(s)
        local = np.stack([r * np.cos(theta), s, r * np.sin(theta)], axis=-1)
        return local @ self.R0.T + self.base

    def local(self, p: np.ndarray) -> np.ndarray:
        return (np.asarray(p) - self.base) @ self.R0

    def inside(self, p: np.ndarray, margin: float) -> np.ndarray:
        loc = self.local(p)
        s = loc[:, 1]
        rad = np.hypot(loc[:, 0], loc[:, 2])
        within = (s >= self.s0) & (s <= self.s_tip)
        return within & (rad < self.radius(s) - margin)

    def surface_error(self, p: np.ndarray) -> np.ndarray:
        """|distance to axis − r(s)| [m], a first-order distance to the surface."""
        loc = self.local(p)
        return np.abs(np.hypot(loc[:, 0], loc[:, 2]) - self.radius(loc[:, 1]))

    def blend_weights(self, s: np.ndarray) -> np.ndarray:
        """(n, 4) skinning weights over (parent, link 0, link 1, link 2) at axial ``s``."""
        r_j = self.radius(self.joints_s)
        w_band = _BLEND_RADII * r_j
        sig = np.stack(
            [
                _smoothstep((s - sj) / (2 * wb) + 0.5)
                for sj, wb in zip(self.joints_s, w_band, strict=True)
            ],
            axis=-1,
        )
        w = np.stack(
            [1 - sig[:, 0], sig[:, 0] * (1 - sig[:, 1]), sig[:, 1] * (1 - sig[:, 2]), sig[:, 2]],
            axis=-1,
        )
        return w


class _Palm:
    """Elliptic tube from the wrist to the MCP row, in the wrist frame."""

    def __init__(self, dims: HandDimensions) -> None:
        mcp = np.array([dims.base_position(f) for f in FINGERS])
        order = np.argsort(mcp[:, 0])
        self.mcp_x, self.mcp_y = mcp[order, 0], mcp[order, 1]
        self.y0 = -0.015 * dims.sy  # the glove's cuff covers a little of the wrist
        self.xc1 = 0.5 * (mcp[:, 0].max() + mcp[:, 0].min())
        self.a0, self.a1 = 0.36 * dims.breadth_m, 0.5 * dims.breadth_m
        self.b = dims.palm_half_thickness_m
        self.zc = -0.003 * dims.sx

    def _section(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.xc1 * t, self.a0 + (self.a1 - self.a0) * t

    def y_end(self, x: np.ndarray) -> np.ndarray:
        return np.interp(x, self.mcp_x, self.mcp_y)

    def point(self, t: np.ndarray, theta: np.ndarray) -> np.ndarray:
        xc, a = self._section(t)
        x = xc + a * np.cos(theta)
        z = self.zc + self.b * np.sin(theta)
        y = self.y0 + t * (self.y_end(x) - self.y0)
        return np.stack([x, y, z], axis=-1)

    def _rho(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(p, dtype=float)
        t = (p[:, 1] - self.y0) / (self.y_end(p[:, 0]) - self.y0)
        xc, a = self._section(t)
        rho = np.hypot((p[:, 0] - xc) / a, (p[:, 2] - self.zc) / self.b)
        return t, rho

    def inside(self, p: np.ndarray, margin: float) -> np.ndarray:
        t, rho = self._rho(p)
        return (t >= 0) & (t <= 1) & (rho < 1.0 - margin / self.b)

    def surface_error(self, p: np.ndarray) -> np.ndarray:
        """|ρ − 1| × b [m]: exact on the flat faces, an upper bound at the edges."""
        _, rho = self._rho(p)
        return np.abs(rho - 1.0) * self.b

    def cap(self, t: float, n_theta: int) -> tuple[np.ndarray, np.ndarray]:
        """A flat fan closing the palm tube at parameter ``t`` (vertices, triangles)."""
        theta = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
        ring = self.point(np.full(n_theta, t), theta)
        centre = ring.mean(axis=0)
        verts = np.vstack([centre, ring])
        i = np.arange(n_theta)
        tris = np.stack([np.zeros(n_theta, int), 1 + i, 1 + (i + 1) % n_theta], axis=-1)
        return verts, tris


@dataclass(frozen=True)
class SkinMesh:
    """Triangle mesh of the skin in the rest pose.

    Attributes
    ----------
    vertices_m : (V, 3) float64
        Rest-pose positions in the wrist frame [m].
    normals : (V, 3) float64
        Outward unit normals.
    faces : (T, 3) int32
        Counter-clockwise seen from outside.
    weights : (V, L) float64
        Linear-blend-skinning weights over :data:`~handmodel.hand.SKIN_LINKS`; rows sum to 1.
    """

    vertices_m: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    weights: np.ndarray


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the skin in the rest pose.

    Attributes
    ----------
    p_wrist_m : (N, 3) float64
        Positions in the wrist frame [m].
    normal_wrist : (N, 3) float64
        Outward unit normals in the wrist frame.
    link : (N,) int64
        Index into :data:`~handmodel.hand.SKIN_LINKS` of the link each point sits on.
    weights : (N, L) float64
        Skinning weights over ``SKIN_LINKS``.
    """

    p_wrist_m: np.ndarray
    normal_wrist: np.ndarray
    link: np.ndarray
    weights: np.ndarray


class HandSurface:
    """The analytic skin of a hand of size ``dims`` and ``side`` (rest pose, wrist frame).

    ``palm`` and ``tubes`` are the right hand's parts; :meth:`to_right` takes a point of
    this hand there (the identity for a right hand, the reflection for a left one).
    """

    def __init__(self, dims: HandDimensions | None = None, side: str = "right") -> None:
        self.dims = dims or HandDimensions()
        self.side = check_side(side)
        self._flip = np.array([-1.0 if self.side == "left" else 1.0, 1.0, 1.0])
        self.palm = _Palm(self.dims)
        self.tubes = {d: _Tube(self.dims, d) for d in DIGITS}
        self._link_index = {name: i for i, name in enumerate(SKIN_LINKS)}

    def to_right(self, p: np.ndarray) -> np.ndarray:
        """Points or vectors (..., 3) of this hand in right-hand coordinates (self-inverse)."""
        p = np.asarray(p, dtype=float)
        return p if self.side == "right" else p * self._flip

    # -- parametrisation -------------------------------------------------------------
    def _param_grid(self, part: str, n_u: int, n_theta: int) -> tuple[np.ndarray, np.ndarray]:
        if part == "palm":
            u = np.linspace(0.0, 1.0, n_u)
        else:
            tube = self.tubes[part]
            u = np.linspace(tube.s0, tube.s_tip, n_u)
        theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
        return np.meshgrid(u, theta, indexing="ij")

    def _point(self, part: str, u: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return self.palm.point(u, theta) if part == "palm" else self.tubes[part].point(u, theta)

    def _normal(self, part: str, u: np.ndarray, theta: np.ndarray) -> np.ndarray:
        du = 1e-6 if part == "palm" else 1e-7
        dth = 1e-5
        pu = (self._point(part, u + du, theta) - self._point(part, u - du, theta)) / (2 * du)
        pt = (self._point(part, u, theta + dth) - self._point(part, u, theta - dth)) / (2 * dth)
        n = np.cross(pu, pt)
        p = self._point(part, u, theta)
        if part == "palm":
            xc, _ = self.palm._section(u)
            radial = np.stack([p[..., 0] - xc, np.zeros_like(u), p[..., 2] - self.palm.zc], -1)
        else:
            tube = self.tubes[part]
            loc = tube.local(p)
            loc[..., 1] = 0.0
            radial = loc @ tube.R0.T
            # At the very tip the radial direction vanishes: use the axis.
            tip = np.linalg.norm(radial, axis=-1) < 1e-9
            radial[tip] = tube.R0[:, 1]
        n = np.where((np.sum(n * radial, axis=-1) < 0)[..., None], -n, n)
        norm = np.linalg.norm(n, axis=-1, keepdims=True)
        bad = norm[..., 0] < 1e-12
        n = n / np.where(norm < 1e-12, 1.0, norm)
        if np.any(bad):
            n[bad] = radial[bad] / np.linalg.norm(radial[bad], axis=-1, keepdims=True)
        return n

    def _weights(self, part: str, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Owning link index and (n, L) skinning weights at parameter values ``u``."""
        u = np.ravel(u)
        W = np.zeros((u.size, len(SKIN_LINKS)))
        if part == "palm":
            W[:, self._link_index["palm"]] = 1.0
            return np.full(u.size, self._link_index["palm"]), W
        tube = self.tubes[part]
        cols = [self._link_index[n] for n in ("palm", *tube.links)]
        W[:, cols] = tube.blend_weights(u)
        # A point sits on the link that moves it most (the fit attaches it rigidly there).
        return np.argmax(W, axis=1), W

    # -- outputs ----------------------------------------------------------------------
    def mesh(self, n_theta: int = 32, segment_m: float = 0.002) -> SkinMesh:
        """Triangulate the skin: ``n_theta`` vertices around, about ``segment_m`` along."""
        verts, norms, faces, weights = [], [], [], []
        offset = 0
        for part in ("palm", *DIGITS):
            if part == "palm":
                length = self.palm.mcp_y.max() - self.palm.y0
            else:
                length = self.tubes[part].s_tip - self.tubes[part].s0
            n_u = max(8, int(np.ceil(length / segment_m)) + 1)
            U, TH = self._param_grid(part, n_u, n_theta)
            P = self._point(part, U, TH).reshape(-1, 3)
            N = self._normal(part, U, TH).reshape(-1, 3)
            _, W = self._weights(part, U)
            i = np.arange(n_u - 1)[:, None] * n_theta
            j = np.arange(n_theta)[None, :]
            a = (i + j).ravel()
            b = (i + (j + 1) % n_theta).ravel()
            c, d = a + n_theta, b + n_theta
            # With n = ∂u × ∂θ outward, (a, c, b) winds counter-clockwise from outside.
            quads = np.concatenate([np.stack([a, c, b], -1), np.stack([b, c, d], -1)])
            if self._outward_winding_flipped(part):
                quads = quads[:, [0, 2, 1]]
            verts.append(P)
            norms.append(N)
            weights.append(W)
            faces.append(quads + offset)
            offset += len(P)
        for t, sign in ((_CAP_INSET, -1.0), (1.0 - _CAP_INSET, 1.0)):
            cv, ct = self.palm.cap(t, n_theta)
            cn = np.tile([0.0, sign, 0.0], (len(cv), 1))
            # Orient the fan so it faces along ``sign * y``.
            e = np.cross(cv[ct[0, 1]] - cv[ct[0, 0]], cv[ct[0, 2]] - cv[ct[0, 0]])
            if np.dot(e, cn[0]) < 0:
                ct = ct[:, [0, 2, 1]]
            cw = np.zeros((len(cv), len(SKIN_LINKS)))
            cw[:, self._link_index["palm"]] = 1.0
            verts.append(cv)
            norms.append(cn)
            weights.append(cw)
            faces.append(ct + offset)
            offset += len(cv)
        V, F = np.vstack(verts), np.vstack(faces)
        # The tip ring collapses to a point: drop its zero-area triangles.
        area2 = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
        F = F[area2 > 1e-14]
        if self.side == "left":  # a reflection reverses the winding
            F = F[:, [0, 2, 1]]
        return SkinMesh(
            vertices_m=self.to_right(V),
            normals=self.to_right(np.vstack(norms)),
            faces=F.astype(np.int32),
            weights=np.vstack(weights),
        )

    def _outward_winding_flipped(self, part: str) -> bool:
        """Whether the raw ∂u × ∂θ of ``part`` points inward (then triangles are flipped)."""
        U, TH = self._param_grid(part, 5, 8)
        P = self._point(part, U, TH)
        raw = np.cross(P[3, 1] - P[2, 1], P[2, 2] - P[2, 1])
        return bool(np.dot(raw, self._normal(part, U[2, 1], TH[2, 1])) < 0)

    def sample(self, n: int, rng: np.random.Generator, margin_m: float = 0.0005) -> SurfaceSamples:
        """About ``n`` points uniform by area on the visible skin (not inside another part).

        Points where one part runs inside another (a finger's base inside the palm) are
        dropped, so fewer than ``n`` come back.
        """
        mesh_parts = ("palm", *DIGITS)
        # Area per part from a fine grid, to split ``n`` between parts.
        areas, grids = [], []
        for part in mesh_parts:
            U, TH = self._param_grid(part, 200, 64)
            P = self._point(part, U, TH)
            du = np.linalg.norm(np.diff(P, axis=0), axis=-1)[:, :-1]
            dt = np.linalg.norm(np.diff(P, axis=1), axis=-1)[:-1, :]
            cell = du * dt
            areas.append(cell)
            grids.append((U[:-1, :-1], U[1:, :-1], TH[:-1, :-1], TH[:-1, 1:]))
        total = sum(a.sum() for a in areas)
        pts, nrm, owner, wts = [], [], [], []
        for part, cell, (u0, u1, t0, t1) in zip(mesh_parts, areas, grids, strict=True):
            k = round(n * cell.sum() / total)
            flat = cell.ravel() / cell.sum()
            idx = rng.choice(flat.size, size=k, p=flat)
            fu, ft = rng.random(k), rng.random(k)
            u = u0.ravel()[idx] + fu * (u1.ravel()[idx] - u0.ravel()[idx])
            th = t0.ravel()[idx] + ft * (t1.ravel()[idx] - t0.ravel()[idx])
            P = self._point(part, u, th)
            keep = ~self._inside_other(part, P, margin_m)
            P, u, th = P[keep], u[keep], th[keep]
            N = self._normal(part, u, th)
            o, W = self._weights(part, u)
            pts.append(P)
            nrm.append(N)
            owner.append(o)
            wts.append(W)
        return SurfaceSamples(
            p_wrist_m=self.to_right(np.vstack(pts)),
            normal_wrist=self.to_right(np.vstack(nrm)),
            link=np.concatenate(owner).astype(np.int64),
            weights=np.vstack(wts),
        )

    def _inside_other(self, part: str, P: np.ndarray, margin: float) -> np.ndarray:
        inside = np.zeros(len(P), dtype=bool)
        if part != "palm":
            inside |= self.palm.inside(P, margin)
        for d, tube in self.tubes.items():
            if d != part:
                inside |= tube.inside(P, margin)
        return inside

    def contains(self, p_wrist_m: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """(n,) whether rest-pose points lie inside the hand, grown by ``margin_m`` [m]."""
        p = self.to_right(np.asarray(p_wrist_m, dtype=float).reshape(-1, 3))
        inside = self.palm.inside(p, -margin_m)
        for tube in self.tubes.values():
            inside |= tube.inside(p, -margin_m)
        return inside

    def segments_inside(
        self, p0_m: np.ndarray, p1_m: np.ndarray, margin_m: float = 0.001, samples: int = 9
    ) -> np.ndarray:
        """(n,) whether each rest-pose segment p0→p1 stays inside the hand grown by
        ``margin_m`` [m] (sampled at ``samples`` inner points): a segment between dots on
        two fingers that crosses the air between them does not."""
        p0 = np.asarray(p0_m, dtype=float).reshape(-1, 3)
        p1 = np.asarray(p1_m, dtype=float).reshape(-1, 3)
        inside = np.ones(len(p0), dtype=bool)
        for t in np.linspace(0.0, 1.0, samples + 2)[1:-1]:
            inside &= self.contains((1.0 - t) * p0 + t * p1, margin_m)
        return inside

    def surface_error(self, p_wrist_m: np.ndarray) -> np.ndarray:
        """Distance [m] of rest-pose points from the skin (the nearest part covering them)."""
        p = self.to_right(np.asarray(p_wrist_m, dtype=float))
        t, _ = self.palm._rho(p)
        out = np.where((t >= 0) & (t <= 1), self.palm.surface_error(p), np.inf)
        for tube in self.tubes.values():
            s = tube.local(p)[:, 1]
            covered = (s >= tube.s0) & (s <= tube.s_tip)
            out = np.where(covered, np.minimum(out, tube.surface_error(p)), out)
        return out
