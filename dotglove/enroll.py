"""Enrollment: a glove file from two stereo pairs of the flat hand (method.md §4).

For a home-made glove whose dot layout nobody knows. The paper builds its model graph by
observing the flat hand from the palm side and from the back side; each pair is processed
like a data frame (``identify.enroll_model_graph``). The fit, however, needs every dot
attached to a link, so a registration step follows: the flat rest-pose hand's skin
(``handmodel.surface``) is aligned rigidly to each side's dots by ICP against the skin the
camera can see (started from the point cloud's principal axes, both finger directions
tried), and each dot is then attached to the link of the nearest skin point, with that
point's normal and skinning weights. The result is an ordinary glove file (the format of
``models/glove.json``).

Each view must be the side it claims: registered as the other side (its mirror image: the
thumb on the other side) it must fit clearly worse, else enrollment refuses (swapped
``--palm`` and ``--back``, or a left hand).

On rendered flat hands the registration lands within a few millimetres (about 1.5–6 mm
median by side) and attaches 95–97 % of the dots to their true link; the in-plane position
is what ICP pins least, since only the outline resists sliding along the palm.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from handmodel import HUES_DEG, SKIN_LINKS, DotGloveError, Glove, HandModel, HandSurface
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


class EnrollError(DotGloveError):
    """Enrollment could not build a glove (too few dots, a side not seen, a bad fit)."""


@dataclass(frozen=True)
class Registration:
    """Rigid alignment of one side's dots to the rest-pose skin.

    Attributes
    ----------
    R_wrist_cam, t_wrist_cam_m : (3, 3), (3,) [m]
        Maps camera-frame dots into the wrist frame of the flat rest pose.
    rms_m : float
        RMS distance to the skin of the dots within 3 medians of it [m].
    median_m : float
        Median distance of all dots to the skin [m].
    """

    R_wrist_cam: np.ndarray
    t_wrist_cam_m: np.ndarray
    rms_m: float
    median_m: float


def _kabsch(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising |R P + t − Q|."""
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    U, _, Vt = np.linalg.svd((P - cp).T @ (Q - cq))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cq - R @ cp


def register_side(
    xyz_cam_m: np.ndarray, skin_m: np.ndarray, skin_normal: np.ndarray, palm_side: bool
) -> Registration:
    """Align one side's dots (camera frame) to that side's skin samples (wrist frame).

    The camera looks at the side it enrolls, so the side's outward normal points back at
    the camera; the finger direction is the cloud's first principal axis, sign unknown.
    Each ICP step matches against the skin the camera can see from where it is (normals
    facing it), so the partial view is not pulled toward skin it never saw.
    """
    X = np.asarray(xyz_cam_m, dtype=float)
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
        t = skin_m.mean(axis=0) - R @ c
        for _ in range(_ICP_ITERATIONS):
            seen = np.sum(skin_normal * (t - skin_m), axis=1) > 0  # camera centre is at t
            target = skin_m[seen]
            Y = X @ R.T + t
            # Only gross outliers (bad stereo matches) are left out: the dots at the outline
            # are what stops the cloud sliding along the flat palm and the finger tubes.
            d, k = cKDTree(target).query(Y)
            keep = d <= max(3.0 * float(np.median(d)), 0.004)
            R_step, t_step = _kabsch(Y[keep], target[k[keep]])
            R, t = R_step @ R, R_step @ t + t_step
        d, _ = cKDTree(skin_m).query(X @ R.T + t)
        inl = d[d <= max(3.0 * float(np.median(d)), 0.004)]
        candidates.append(Registration(R, t, float(np.sqrt(np.mean(inl**2))), float(np.median(d))))
    return min(candidates, key=lambda r: r.rms_m)


def glove_from_model_graph(
    model: ModelGraph,
    hand: HandModel,
    dot_radius_m: float = 0.0025,
    min_dots_per_side: int = 30,
    max_skin_distance_m: float = 0.008,
) -> tuple[Glove, list[Registration]]:
    """Attach enrolled dots (component 0 palm side, 1 back side) to the hand's links."""
    surface = HandSurface(hand.dims)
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
    )
    return glove, regs


def enroll(
    palm_pair: tuple[np.ndarray, np.ndarray],
    back_pair: tuple[np.ndarray, np.ndarray],
    cams: StereoCameras,
    hand: HandModel,
) -> tuple[Glove, list[Registration]]:
    """A glove from a palm-side and a back-side stereo pair of the flat hand.

    Enrollment extracts with the paper's edge detector (white-balanced): the flat hand's
    registration to the skin slides in the plane of the hand and is held only by the
    dots at its outline, and the luma detector's different outline dots moved it by
    3.4 mm on the rendered flat hands (1.9 mm with the edge detector), enough to give
    a third of the dots their neighbour's hue. For the same reason the stereo matching
    is the one before real cameras' colours (mutual best by a margin, 15 deg hue gate).
    Enroll under steady light, uncompressed.
    """
    model = enroll_model_graph(
        [palm_pair, back_pair],
        cams,
        extract_params=ExtractParams(detector="edges"),
        stereo_params=StereoParams(hue_gate_deg=15.0, ambiguity_margin=0.05, assignment="mutual"),
    )
    return glove_from_model_graph(model, hand)
