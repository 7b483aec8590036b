"""Enrollment: a glove file from two stereo pairs of the flat hand (method.md §4).

For a home-made glove whose dot layout nobody knows. The paper builds its model graph by
observing the flat hand from the palm side and from the back side; each pair is processed
like a data frame (``identify.enroll_model_graph``). The fit, however, needs every dot
attached to a link, so a registration step follows: the flat rest-pose hand's skin
(``handmodel.surface``) is aligned rigidly to each side's dots by ICP against the skin the
camera can see (started from the point cloud's principal axes, both finger directions
tried), and each dot is then attached to the link of the nearest skin point, with that
point's normal and skinning weights. The result is an ordinary glove file (the format of
``models/glove.json``). The other way round, :func:`model_graph_from_glove` makes the
model graph of a glove file.

Each view must be the side it claims: registered as the other side (its mirror image: the
thumb on the other side) it must fit clearly worse, else enrollment refuses (swapped
``--palm`` and ``--back``, or a left hand).

On rendered flat hands the registration lands within a few millimetres (about 1.5–6 mm
median by side) and attaches 95–97 % of the dots to their true link; the in-plane position
is what ICP pins least, since only the outline resists sliding along the palm.

The hand's overall size: before that, each side is registered with a scale as well
(similarity ICP, Umeyama's closed form in each step); the two sides' scales are averaged
and the glove is attached to the parametric hand of that size (recorded in the glove
file's ``hand``, which ``dotglove track --glove`` then uses), unless it is within 3 % of
the model's. On rendered flat hands of 172–210 mm the length comes out within 1.1 %. That
is the overall scale only; ``dotglove subject`` estimates every segment.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from handmodel import (
    DIGITS,
    HUES_DEG,
    SKIN_LINKS,
    DotGloveError,
    Glove,
    HandDimensions,
    HandModel,
    HandSurface,
    load_hand,
)
from identify import (
    ExtractParams,
    ModelGraph,
    StereoCameras,
    StereoParams,
    enroll_model_graph,
    hue_distance_deg,
)

log = logging.getLogger(__name__)

_SKIN_SAMPLES = 20_000
_ICP_ITERATIONS = 120
#: A view is refused when registering it as the other side fits this much better. On
#: rendered flat hands the right side fits with about 1.1 mm RMS, the wrong one 3.2–3.7 mm.
SIDE_MARGIN = 1.5
_SCALE_RANGE = (0.8, 1.25)  # hand sizes an enrollment may find, × the model's
_SCALE_MAX_RMS_M = 0.002
# Within 3 % of the model's size the hand is kept: the estimate errs by about 1 % on
# rendered flat hands (0.8 % on the model's own), and a rescaled hand lets the rigid
# registration slide by millimetres along the flat palm, more than 3 % would gain.
_SCALE_DEADBAND = 0.03
#: How the model graph is split into components (:func:`model_graph_from_glove`).
MODEL_GROUPINGS: tuple[str, ...] = ("side", "digit", "whole")


class EnrollError(DotGloveError):
    """Enrollment could not build a glove (too few dots, a side not seen, a bad fit)."""


@dataclass(frozen=True)
class Registration:
    """Rigid alignment of one side's dots to the rest-pose skin.

    Attributes
    ----------
    R_wrist_cam, t_wrist_cam_m : (3, 3), (3,) [m]
        Maps camera-frame dots into the wrist frame of the flat rest pose
        (``scale · R x + t``).
    rms_m : float
        RMS distance to the skin of the dots within 3 medians of it [m].
    median_m : float
        Median distance of all dots to the skin [m].
    scale : float
        The similarity's scale (1 for a rigid registration): the skin's size over the
        dots' (a hand 10 % larger than the skin gives about 0.91).
    """

    R_wrist_cam: np.ndarray
    t_wrist_cam_m: np.ndarray
    rms_m: float
    median_m: float
    scale: float = 1.0


def _kabsch(
    P: np.ndarray, Q: np.ndarray, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """R, t (and s, Umeyama) minimising |s R P + t − Q|."""
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    U, S, Vt = np.linalg.svd((P - cp).T @ (Q - cq))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    s = float(np.sum(S * np.diag(D)) / np.sum((P - cp) ** 2)) if with_scale else 1.0
    return R, cq - s * R @ cp, s


def register_side(
    xyz_cam_m: np.ndarray,
    skin_m: np.ndarray,
    skin_normal: np.ndarray,
    palm_side: bool,
    with_scale: bool = False,
) -> Registration:
    """Align one side's dots (camera frame) to that side's skin samples (wrist frame).

    The camera looks at the side it enrolls, so the side's outward normal points back at
    the camera; the finger direction is the cloud's first principal axis, sign unknown.
    Each ICP step matches against the skin the camera can see from where it is (normals
    facing it), so the partial view is not pulled toward skin it never saw. With
    ``with_scale`` the alignment is a similarity (the hand may be larger or smaller).
    """
    X = np.asarray(xyz_cam_m, dtype=float)
    # Gross stereo mismatches (dots triangulated far behind the hand) would pull the
    # principal axes and a scale: leave out what lies far from the cloud's median.
    r = np.linalg.norm(X - np.median(X, axis=0), axis=1)
    X = X[r <= 2.5 * np.median(r)] if len(X) >= 10 else X
    c = X.mean(axis=0)
    _, _, Vt = np.linalg.svd(X - c)
    long_axis, normal = Vt[0], Vt[2]
    if normal @ c > 0:  # point the normal toward the camera (at the origin)
        normal = -normal
    candidates = []
    for sign in (1.0, -1.0):
        y = sign * long_axis
        z = normal if palm_side else -normal  # wrist z is palmar
        x = np.cross(y, z)
        R = np.stack([x, y, z])  # rows: wrist axes in the camera frame → R_wrist_cam
        s = 1.0
        if with_scale:  # start from the spread of the skin that faces the camera
            facing = skin_m[skin_normal[:, 2] * (1.0 if palm_side else -1.0) > 0.5]
            spread = np.sqrt(np.trace(np.cov(facing.T)) / np.trace(np.cov(X.T)))
            s = float(np.clip(spread, 1.0 / _SCALE_RANGE[1], 1.0 / _SCALE_RANGE[0]))
            t = facing.mean(axis=0) - s * R @ c
        else:
            t = skin_m.mean(axis=0) - R @ c
        for _ in range(_ICP_ITERATIONS):
            seen = np.sum(skin_normal * (t - skin_m), axis=1) > 0  # camera centre is at t
            target = skin_m[seen]
            Y = s * X @ R.T + t
            # Only gross outliers (bad stereo matches) are left out: the dots at the outline
            # are what stops the cloud sliding along the flat palm and the finger tubes.
            d, k = cKDTree(target).query(Y)
            keep = d <= max(3.0 * float(np.median(d)), 0.004)
            R_step, t_step, s_step = _kabsch(Y[keep], target[k[keep]], with_scale)
            R, t, s = R_step @ R, s_step * R_step @ t + t_step, s * s_step
        d, _ = cKDTree(skin_m).query(s * X @ R.T + t)
        inl = d[d <= max(3.0 * float(np.median(d)), 0.004)]
        rms = float(np.sqrt(np.mean(inl**2)))
        candidates.append(Registration(R, t, rms, float(np.median(d)), s))
    return min(candidates, key=lambda r: r.rms_m)


def glove_from_model_graph(
    model: ModelGraph,
    hand: HandModel,
    dot_radius_m: float = 0.0025,
    min_dots_per_side: int = 30,
    max_skin_distance_m: float = 0.008,
) -> tuple[Glove, list[Registration]]:
    """Attach enrolled dots (component 0 palm side, 1 back side) to the hand's links."""
    surface = HandSurface(hand.dims, hand.side)
    samples = surface.sample(_SKIN_SAMPLES, np.random.default_rng(0))
    T = hand.placements(hand.rest_q())
    R_link = np.stack([T[n].rotation for n in SKIN_LINKS])[samples.link]
    t_link = np.stack([T[n].translation for n in SKIN_LINKS])[samples.link]
    n_link = np.einsum("nji,nj->ni", R_link, samples.normal_wrist)
    all_tree = cKDTree(samples.p_wrist_m)
    p_rest, sides, regs, kept = [], [], [], []
    for side in (0, 1):
        sel = model.component == side
        if np.count_nonzero(sel) < min_dots_per_side:
            what = "palm" if side == 0 else "back"
            raise EnrollError(
                f"the {what} side pair gave {np.count_nonzero(sel)} triangulated dots; "
                f"enrollment needs at least {min_dots_per_side} (is the hand in view of both "
                "cameras, flat, and lit?)"
            )
        # Match against all the skin the camera could see, not only the link-side labels:
        # the thumb's pulp faces sideways in the flat hand.
        reg = register_side(
            model.xyz_m[sel], samples.p_wrist_m, samples.normal_wrist, palm_side=side == 0
        )
        # Is this view the side it claims? A flat right hand seen from the other side is
        # its mirror image (the thumb on the other side of the fingers, the normals away
        # from the camera), so registering it as the other side must fit clearly worse.
        other = register_side(
            model.xyz_m[sel], samples.p_wrist_m, samples.normal_wrist, palm_side=side != 0
        )
        if other.rms_m * SIDE_MARGIN < reg.rms_m:
            what, not_what = ("palm", "back") if side == 0 else ("back", "palm")
            raise EnrollError(
                f"the --{what} pair looks like the {not_what} of the hand: its dots fit the "
                f"{not_what} side's skin with RMS {other.rms_m * 1e3:.1f} mm but the "
                f"{what} side's with {reg.rms_m * 1e3:.1f} mm (thumb on the wrong side for "
                f"a right hand's {what}); were --palm and --back swapped, or is this a "
                "left hand?"
            )
        log.info("enroll side %d: %d dots, skin RMS %.2f mm", side, sel.sum(), reg.rms_m * 1e3)
        regs.append(reg)
        P_side = model.xyz_m[sel] @ reg.R_wrist_cam.T + reg.t_wrist_cam_m
        d, _ = all_tree.query(P_side)
        on_skin = d <= max_skin_distance_m  # the rest are bad stereo matches or not glove
        if not np.all(on_skin):
            log.warning(
                "enroll side %d: dropping %d dots more than %.0f mm off the skin",
                side,
                np.count_nonzero(~on_skin),
                max_skin_distance_m * 1e3,
            )
        p_rest.append(P_side[on_skin])
        sides.append(np.full(np.count_nonzero(on_skin), side))
        kept.append(np.flatnonzero(sel)[on_skin])
    order = np.concatenate(kept)
    P = np.vstack(p_rest)
    _, k = all_tree.query(P)
    link = samples.link[k]
    # Project each dot onto the skin point it sits on; keep the enrolled positions' offsets
    # small by construction (ICP put them on the skin).
    p_link = np.einsum("nji,nj->ni", R_link[k], P - t_link[k])
    hue = model.hue_deg[order]
    hue_index = np.argmin(hue_distance_deg(hue[:, None], np.asarray(HUES_DEG)[None]), axis=1)
    glove = Glove(
        dims=hand.dims,
        dot_radius_m=dot_radius_m,
        ids=np.arange(P.shape[0], dtype=np.int64),
        hue_index=hue_index.astype(np.int64),
        link=link.astype(np.int64),
        side=np.concatenate(sides).astype(np.int64),
        p_link_m=p_link,
        n_link=n_link[k],
        p_rest_m=P,
        n_rest=samples.normal_wrist[k],
        weights=samples.weights[k],
        seed=-1,
        hand_side=hand.side,
    )
    return glove, regs


def estimate_hand_scale(model: ModelGraph, hand: HandModel) -> float:
    """The wearer's hand size over ``hand``'s, from both sides' similarity registrations."""
    surface = HandSurface(hand.dims, hand.side)
    samples = surface.sample(_SKIN_SAMPLES, np.random.default_rng(0))
    scales = []
    for side in (0, 1):
        sel = model.component == side
        if np.count_nonzero(sel) < 30:
            continue  # glove_from_model_graph says why
        reg = register_side(
            model.xyz_m[sel], samples.p_wrist_m, samples.normal_wrist, side == 0, with_scale=True
        )
        if reg.rms_m <= _SCALE_MAX_RMS_M and _SCALE_RANGE[0] <= 1.0 / reg.scale <= _SCALE_RANGE[1]:
            scales.append(1.0 / reg.scale)
        else:
            log.warning(
                "enroll side %d: no plausible scale (%.3f, skin RMS %.1f mm); not used",
                side,
                1.0 / reg.scale,
                reg.rms_m * 1e3,
            )
    return float(np.mean(scales)) if scales else 1.0


def scaled_dims(dims: HandDimensions, scale: float) -> HandDimensions:
    """``dims`` scaled as a whole (lengths, breadth and the shape's offsets)."""
    shape = dims.shape
    offsets = tuple(scale * v for v in shape.base_offset_m)
    return HandDimensions(
        dims.length_m * scale, dims.breadth_m * scale, type(shape)(shape.segment_scale, offsets)
    )


def enroll(
    palm_pair: tuple[np.ndarray, np.ndarray],
    back_pair: tuple[np.ndarray, np.ndarray],
    cams: StereoCameras,
    hand: HandModel,
    *,
    estimate_scale: bool = True,
) -> tuple[Glove, list[Registration]]:
    """A glove from a palm-side and a back-side stereo pair of the flat hand.

    Enrollment extracts with the paper's edge detector (white-balanced): the flat hand's
    registration to the skin slides in the plane of the hand and is held only by the
    dots at its outline, and the luma detector's different outline dots moved it by
    3.4 mm on the rendered flat hands (1.9 mm with the edge detector), enough to give
    a third of the dots their neighbour's hue. For the same reason the stereo matching
    is the one before real cameras' colours (mutual best by a margin, 15 deg hue gate).
    Enroll under steady light, uncompressed.

    With ``estimate_scale`` the hand's overall size is estimated first (module docstring)
    and the glove is attached to the parametric hand of that size (``glove.dims``).
    """
    model = enroll_model_graph(
        [palm_pair, back_pair],
        cams,
        extract_params=ExtractParams(detector="edges"),
        stereo_params=StereoParams(hue_gate_deg=15.0, ambiguity_margin=0.05, assignment="mutual"),
    )
    if estimate_scale:
        scale = estimate_hand_scale(model, hand)
        log.info("enroll: the hand is %.3f × the model's size", scale)
        if abs(scale - 1.0) > _SCALE_DEADBAND:
            hand = load_hand(dims=scaled_dims(hand.dims, scale), side=hand.side)
    return glove_from_model_graph(model, hand)


def model_graph_from_glove(
    glove: Glove,
    grouping: str = "whole",
    d_th_m: float = 0.020,
    prune_gaps_m: float | None = None,
) -> ModelGraph:
    """The paper's model graph from the glove's rest pose (method.md §4).

    ``grouping="side"`` keeps the palm side and the back side as two components (the
    paper's two enrollment views); ``"digit"`` splits each side further into palm and the
    five digits; ``"whole"`` is one graph of the whole rest-pose glove (edges across the
    rim of the hand between palm and back side kept).

    ``prune_gaps_m``: delete the edges whose straight segment leaves the hand (grown by
    this margin [m]) — the edges between fingers that the glove mask of the paper's
    enrollment views removes (§3-§4). Off by default: measured by
    ``benchmarks/identify_bench.py`` (``model_grouping.side_pruned``), the pruned graph
    labels fewer dots, and less precisely, than the full one, because a data graph keeps
    the edges between touching fingers whose distances the full model graph still has.
    """
    if grouping not in MODEL_GROUPINGS:
        raise DotGloveError(f"grouping must be one of {MODEL_GROUPINGS}, got {grouping!r}")
    component = glove.side.copy() if grouping != "whole" else np.zeros(len(glove), np.int64)
    if grouping == "digit":
        digit = np.array(
            [0 if n == "palm" else 1 + DIGITS.index(n.split("_")[0]) for n in glove.link_names]
        )
        component = component * 6 + digit
    graph = ModelGraph.from_arrays(glove.ids, glove.p_rest_m, glove.hue_deg, component, d_th_m)
    if prune_gaps_m is None:
        return graph
    P = glove.p_rest_m
    surface = HandSurface(glove.dims, glove.hand_side)
    return graph.with_edges(
        surface.segments_inside(P[graph.edges[:, 0]], P[graph.edges[:, 1]], prune_gaps_m)
    )
