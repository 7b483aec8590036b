"""Linear blend skinning of the glove's dots and the skin mesh (CPU, numpy).

Each point ``x_rest`` (wrist frame, flat rest pose) moves to

    x(q) = Σ_k w_k · T_k(q) · T_k(rest)⁻¹ · x_rest

with ``T_k`` the world placement of ``SKIN_LINKS[k]`` (world = left camera frame). Points
near a joint blend two links, so dot neighbourhoods stretch and fold as on a real glove;
the renderer's vertex shader applies the same transforms, so rendered dots and these
positions agree.
"""

from __future__ import annotations

import weakref

import numpy as np

from handmodel import SKIN_LINKS, Glove, HandModel, SkinMesh
from synth.errors import RenderError


def skin_transforms(hand: HandModel, q: np.ndarray) -> np.ndarray:
    """Per-link skinning transforms ``T_k(q) · T_k(rest)⁻¹``.

    Parameters
    ----------
    hand : HandModel
    q : (27,) array
        Configuration; the wrist pose is in the world (left camera) frame.

    Returns
    -------
    (16, 4, 4) float64
        Homogeneous transforms from the rest-pose wrist frame to the world frame, one per
        link in :data:`~handmodel.hand.SKIN_LINKS` order [m].
    """
    now = hand.placements(q, SKIN_LINKS)
    rest = _rest_inverse(hand)
    out = np.empty((len(SKIN_LINKS), 4, 4))
    for k, name in enumerate(SKIN_LINKS):
        out[k] = now[name].homogeneous @ rest[k]
    return out


# Rest-pose inverses per hand (hands are immutable; the cache dies with the hand).
_REST_CACHE: weakref.WeakKeyDictionary[HandModel, np.ndarray] = weakref.WeakKeyDictionary()


def _rest_inverse(hand: HandModel) -> np.ndarray:
    if hand not in _REST_CACHE:
        rest = hand.placements(hand.rest_q(), SKIN_LINKS)
        _REST_CACHE[hand] = np.stack([rest[n].inverse().homogeneous for n in SKIN_LINKS])
    return _REST_CACHE[hand]


def blend(
    transforms: np.ndarray, weights: np.ndarray, p_rest_m: np.ndarray, n_rest: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Apply linear blend skinning.

    Parameters
    ----------
    transforms : (16, 4, 4) array
        From :func:`skin_transforms`.
    weights : (N, 16) array
        Skinning weights; rows sum to 1.
    p_rest_m : (N, 3) array
        Rest-pose positions in the wrist frame [m].
    n_rest : (N, 3) array
        Rest-pose unit normals.

    Returns
    -------
    xyz : (N, 3) float64
        Positions in the world frame [m].
    normals : (N, 3) float64
        Unit normals in the world frame (blended rotation, renormalised).
    """
    W = np.asarray(weights, dtype=float)
    if W.ndim != 2 or W.shape[1] != transforms.shape[0] or len(W) != len(p_rest_m):
        raise RenderError(
            f"weights must have shape ({len(p_rest_m)}, {transforms.shape[0]}), got {W.shape}"
        )
    M = np.einsum("nk,kij->nij", W, transforms[:, :3, :])  # (N, 3, 4) blended affine
    xyz = np.einsum("nij,nj->ni", M[:, :, :3], p_rest_m) + M[:, :, 3]
    nrm = np.einsum("nij,nj->ni", M[:, :, :3], n_rest)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    return xyz, nrm


def skin_dots(hand: HandModel, glove: Glove, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dot centres and normals at configuration ``q``.

    Parameters
    ----------
    hand : HandModel
    glove : Glove
        Must be made for the same hand size (its rest positions are in that hand's
        wrist frame).
    q : (27,) array
        Configuration, wrist pose in the left camera frame.

    Returns
    -------
    xyz : (M, 3) float64
        Dot centres in the left camera frame [m], in ``glove.ids`` order.
    normals : (M, 3) float64
        Outward unit normals in the same frame.
    """
    _check_sizes(hand, glove)
    return blend(skin_transforms(hand, q), glove.weights, glove.p_rest_m, glove.n_rest)


def skin_mesh_vertices(
    hand: HandModel, mesh: SkinMesh, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Skin mesh vertices and normals at ``q``: ``(V, 3)`` positions [m] and unit normals.

    Frame: the world (left camera) frame, like :func:`skin_dots`.
    """
    return blend(skin_transforms(hand, q), mesh.weights, mesh.vertices_m, mesh.normals)


def _check_sizes(hand: HandModel, glove: Glove) -> None:
    a, b = hand.dims, glove.dims
    if abs(a.length_m - b.length_m) > 1e-6 or abs(a.breadth_m - b.breadth_m) > 1e-6:
        raise RenderError(
            f"the glove was made for a hand of {b.length_m * 1e3:.1f} x {b.breadth_m * 1e3:.1f}"
            f" mm but the hand is {a.length_m * 1e3:.1f} x {a.breadth_m * 1e3:.1f} mm "
            "(length x breadth); generate a glove for this hand or stretch one onto it"
        )
    shape_gap = max(
        np.abs(np.subtract(a.shape.segment_scale, b.shape.segment_scale)).max(),
        np.abs(np.subtract(a.shape.base_offset_m, b.shape.base_offset_m)).max() * 1e3,
    )
    if shape_gap > 1e-6:
        raise RenderError(
            "the glove was made for a hand of other proportions (HandShape) than the hand "
            "drawn; stretch the glove onto this hand (handmodel.stretch_glove)"
        )
    if hand.side != glove.hand_side:
        raise RenderError(
            f"the glove is for the {glove.hand_side} hand but the hand is the {hand.side} hand"
        )
