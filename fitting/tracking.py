"""Tracking-by-fitting: label the next frame's dots from the predicted hand.

Part of the method (the paper's next step, method.md §6), so it lives beside the tracker:
plain arrays in and out, no knowledge of how the dots were detected.

The paper identifies every frame from scratch and fails where few neighbours are seen
(fingertips, self-occlusion, method.md §6). Once the hand is tracked, the Kalman
prediction says where every glove dot should be: a detected 3D dot takes the label of the
nearest predicted dot of compatible hue that faces the cameras, within a gate that grows
with the prediction's uncertainty; where gates overlap the assignment is one-to-one and
optimal. The from-scratch labels (eq. (2) + WTA) still run: they label what the
prediction does not explain, and when they confidently disagree with most tracking labels
the track is wrong and is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from handmodel import SKIN_LINKS, DotGloveError, Glove, HandModel

_K_NEAREST = 4  # candidates per detection: dots are ≥ 5.3 mm apart, gates ≤ 10 mm
_NO_EDGE = 1e6


def _hue_gap_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Circular hue distance [deg] in [0, 180] (fitting knows hues, not the identify package)."""
    return np.abs((np.asarray(a, float) - np.asarray(b, float) + 180.0) % 360.0 - 180.0)


@dataclass(frozen=True)
class TrackingParams:
    """Gates and rules of tracking-by-fitting.

    Attributes
    ----------
    gate_m : float
        Gate radius around a predicted dot when the prediction is certain [m]; dots are at
        least 5.3 mm apart, so a gate below half that cannot take a neighbour's label.
    gate_sigmas : float
        The gate grows by this many standard deviations of the dot's predicted position.
    max_gate_m : float
        Largest gate [m].
    hue_gate_deg : float
        A detection and a predicted dot must be this close in hue [deg].
    confident : float
        From-scratch labels at or above this confidence count as votes on the track.
    scratch_min_confidence : float
        From-scratch labels used for dots the prediction does not explain need this.
    scratch_gate_m : float
        ... and the dot they name must be predicted within this distance [m] of the
        detection: a wrong from-scratch label usually names a dot far away.
    lost_disagreement : float
        Share of confident from-scratch votes that disagree with the tracking labels above
        which the track is declared lost (needs ``min_votes`` votes).
    min_tracked_share : float
        The track is also lost when the prediction explains less than this share of the
        detections (a jump, a wrong track; needs ``min_votes`` detections).
    min_votes : int
    recover_min_votes : int
        A group of dots (a digit) that the prediction explains with at most
        ``recover_max_tracked`` detections takes the confident from-scratch labels that
        name it even beyond ``scratch_gate_m``, when there are at least this many: a
        finger the track lost can only come back through its own dots.
    recover_max_tracked : int
    """

    gate_m: float = 0.0025
    gate_sigmas: float = 3.0
    max_gate_m: float = 0.010
    hue_gate_deg: float = 20.0
    confident: float = 0.9
    scratch_min_confidence: float = 0.5
    scratch_gate_m: float = 0.010
    lost_disagreement: float = 0.5
    min_tracked_share: float = 0.5
    min_votes: int = 15
    recover_min_votes: int = 4
    recover_max_tracked: int = 2

    def __post_init__(self) -> None:
        ranges = {
            "gate_m": (1e-5, 0.05),
            "gate_sigmas": (0.0, 10.0),
            "max_gate_m": (self.gate_m, 0.05),
            "hue_gate_deg": (0.0, 180.0),
            "confident": (0.0, 1.0),
            "scratch_min_confidence": (0.0, 1.0),
            "scratch_gate_m": (1e-5, 0.1),
            "lost_disagreement": (0.0, 1.0),
            "min_tracked_share": (0.0, 1.0),
            "min_votes": (1, 10_000),
            "recover_min_votes": (1, 10_000),
            "recover_max_tracked": (0, 10_000),
        }
        for name, (lo, hi) in ranges.items():
            v = getattr(self, name)
            if not (isinstance(v, int | float) and lo <= v <= hi):
                raise DotGloveError(f"TrackingParams.{name} must be in [{lo}, {hi}], got {v!r}")


@dataclass(frozen=True)
class PredictedDots:
    """Glove dots at a predicted pose (rigidly attached, as the fit models them).

    Attributes
    ----------
    xyz_cam_m : (M, 3) [m], left-camera frame
    normal_cam : (M, 3) unit normals
    sigma_m : (M,) standard deviation of each predicted position [m]
    """

    xyz_cam_m: np.ndarray
    normal_cam: np.ndarray
    sigma_m: np.ndarray


def predict_dots(
    hand: HandModel, glove: Glove, q: np.ndarray, cov_tangent: np.ndarray | None = None
) -> PredictedDots:
    """Glove dots at ``q`` with position uncertainties from a tangent covariance (26×26)."""
    model = hand.model
    data = model.createData()
    if cov_tangent is None:
        pin.framesForwardKinematics(model, data, q)  # placements only
    else:
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
    fids = [hand.frame_id(name) for name in SKIN_LINKS]
    R = np.stack([data.oMf[f].rotation for f in fids])  # (L, 3, 3)
    t = np.stack([data.oMf[f].translation for f in fids])  # (L, 3)
    link = glove.link
    xyz = np.einsum("mij,mj->mi", R[link], glove.p_link_m) + t[link]
    nrm = np.einsum("mij,mj->mi", R[link], glove.n_link)
    sigma = np.zeros(len(glove))
    if cov_tangent is not None:
        # trace(Jp P Jpᵀ) per dot, with the point Jacobian Jp = Jv − [r]× Jω (r from the
        # link origin), expanded so that only link-level products are formed:
        # tr = tr(Jv P Jvᵀ) − 2 r·c + tr(S) |r|² − rᵀ S r, with S = Jω P Jωᵀ and
        # c_k = ε_kab (Jω P Jvᵀ)_ab: the cross terms of [r]×.
        J = np.stack([pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in fids])
        Jv, Jw = J[:, :3], J[:, 3:]
        P = np.asarray(cov_tangent, dtype=float)
        JwP = Jw @ P
        S = JwP @ np.swapaxes(Jw, 1, 2)  # (L, 3, 3)
        C = JwP @ np.swapaxes(Jv, 1, 2)  # (L, 3, 3): Jω P Jvᵀ
        tv = np.einsum("lij,jk,lik->l", Jv, P, Jv)
        c = np.stack([C[:, 1, 2] - C[:, 2, 1], C[:, 2, 0] - C[:, 0, 2], C[:, 0, 1] - C[:, 1, 0]], 1)
        r = xyz - t[link]
        Sl = S[link]
        tr = (
            tv[link]
            - 2.0 * np.sum(r * c[link], axis=1)
            + np.trace(Sl, axis1=1, axis2=2) * np.sum(r * r, axis=1)
            - np.einsum("mi,mij,mj->m", r, Sl, r)
        )
        sigma = np.sqrt(np.clip(tr / 3.0, 0.0, None))
    return PredictedDots(xyz, nrm, sigma)


def facing_cameras(pred: PredictedDots, centres_cam_m: np.ndarray) -> np.ndarray:
    """(M,) whether each predicted dot's normal faces at least one camera centre."""
    out = np.zeros(len(pred.xyz_cam_m), dtype=bool)
    for c in np.atleast_2d(centres_cam_m):
        out |= np.sum(pred.normal_cam * (c - pred.xyz_cam_m), axis=1) > 0.0
    return out


def label_by_prediction(
    xyz_cam_m: np.ndarray,
    dot_hue_deg: np.ndarray,
    pred: PredictedDots,
    hue_deg: np.ndarray,
    candidates: np.ndarray,
    params: TrackingParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Label detections by the nearest compatible predicted dot.

    Parameters
    ----------
    xyz_cam_m : (N, 3) float
        Detected 3D dots, left-camera frame [m].
    dot_hue_deg : (N,) float
        Their hues [deg].
    pred : PredictedDots
    hue_deg : (M,) glove dot hues [deg]
    candidates : (M,) bool, the predicted dots that may be seen (facing the cameras)
    params : TrackingParams

    Returns
    -------
    index : (N,) int64
        Index into the glove arrays per detection, -1 where none is within its gate.
    distance_m : (N,) float64
        Distance to the assigned predicted dot [m] (inf when unassigned).
    """
    xyz_cam_m = np.asarray(xyz_cam_m, dtype=float).reshape(-1, 3)
    dot_hue_deg = np.asarray(dot_hue_deg, dtype=float).reshape(-1)
    n = len(xyz_cam_m)
    index = np.full(n, -1, dtype=np.int64)
    dist = np.full(n, np.inf)
    cand = np.flatnonzero(candidates)
    if n == 0 or cand.size == 0:
        return index, dist
    gate = np.clip(params.gate_m + params.gate_sigmas * pred.sigma_m[cand], 0.0, params.max_gate_m)
    k = min(_K_NEAREST, cand.size)
    d, kk = cKDTree(pred.xyz_cam_m[cand]).query(
        xyz_cam_m, k=k, distance_upper_bound=float(gate.max())
    )
    d, kk = d.reshape(n, k), kk.reshape(n, k)
    found = kk < cand.size
    kk = np.where(found, kk, 0)
    ok = (
        found
        & (d <= gate[kk])
        & (_hue_gap_deg(hue_deg[cand[kk]], dot_hue_deg[:, None]) <= params.hue_gate_deg)
    )
    rows, slot = np.nonzero(ok)
    if rows.size == 0:
        return index, dist
    cols = kk[rows, slot]
    cost = (d[rows, slot] / gate[cols]) ** 2
    # Most detections have one candidate that nobody else wants: only the rest need the
    # optimal assignment.
    per_row = np.bincount(rows, minlength=n)
    per_col = np.bincount(cols, minlength=cand.size)
    simple = (per_row[rows] == 1) & (per_col[cols] == 1)
    index[rows[simple]] = cand[cols[simple]]
    hard = ~simple
    if np.any(hard):
        r, c, w = rows[hard], cols[hard], cost[hard]
        ur, ri = np.unique(r, return_inverse=True)
        uc, ci = np.unique(c, return_inverse=True)
        C = np.full((ur.size, uc.size), _NO_EDGE)
        C[ri, ci] = w
        a, b = linear_sum_assignment(C)
        keep = C[a, b] < _NO_EDGE
        index[ur[a[keep]]] = cand[uc[b[keep]]]
    got = index >= 0
    dist[got] = np.linalg.norm(pred.xyz_cam_m[index[got]] - xyz_cam_m[got], axis=1)
    return index, dist


@dataclass(frozen=True)
class MergedLabels:
    """Labels after merging tracking with from-scratch identification.

    Attributes
    ----------
    model_id : (N,) int64, glove id per detection or -1
    track_id : (N,) int64, the tracking-by-fitting label alone (-1 where none)
    source : (N,) int8, 0 none, 1 tracking, 2 from scratch
    votes : int, confident from-scratch labels on tracked detections
    disagreements : int, of those, how many name another dot
    lost : bool, the votes (or too few tracked detections) say the track is wrong
    """

    model_id: np.ndarray
    track_id: np.ndarray
    source: np.ndarray
    votes: int
    disagreements: int
    lost: bool


def merge_labels(
    track_index: np.ndarray,
    scratch_id: np.ndarray,
    scratch_confidence: np.ndarray,
    glove_ids: np.ndarray,
    params: TrackingParams,
    scratch_distance_m: np.ndarray | None = None,
    groups: np.ndarray | None = None,
) -> MergedLabels:
    """Tracking labels first; from-scratch labels for what tracking leaves unlabelled.

    ``scratch_id`` (N,) is the from-scratch (eq. (2) + WTA) glove id of each detection
    (-1 none) and ``scratch_confidence`` (N,) its confidence in [0, 1].
    ``scratch_distance_m`` (N,) is the distance from each detection to the predicted
    position of the dot its from-scratch label names (inf when unlabelled); labels beyond
    ``params.scratch_gate_m`` are not taken while the track holds, except for a group of
    ``groups`` (M,) (e.g. the digit of each glove dot, aligned with ``glove_ids``; -1 for
    none) that the prediction barely explains (``params.recover_*``).
    """
    scratch_id = np.asarray(scratch_id, dtype=np.int64)
    confidence = np.asarray(scratch_confidence, dtype=float)
    track_id = np.where(track_index >= 0, glove_ids[np.maximum(track_index, 0)], -1)
    both = (track_id >= 0) & (scratch_id >= 0) & (confidence >= params.confident)
    votes = int(np.count_nonzero(both))
    disagree = int(np.count_nonzero(both & (scratch_id != track_id)))
    tracked = int(np.count_nonzero(track_id >= 0))
    lost = (votes >= params.min_votes and disagree > params.lost_disagreement * votes) or (
        track_id.size >= params.min_votes and tracked < params.min_tracked_share * track_id.size
    )
    if lost:
        source = np.where(scratch_id >= 0, 2, 0).astype(np.int8)
        return MergedLabels(scratch_id.copy(), track_id, source, votes, disagree, True)
    merged = track_id.copy()
    source = np.where(track_id >= 0, 1, 0).astype(np.int8)
    free = (track_id < 0) & (scratch_id >= 0) & (confidence >= params.scratch_min_confidence)
    free &= ~np.isin(scratch_id, track_id[track_id >= 0])
    if scratch_distance_m is not None:
        near = scratch_distance_m <= params.scratch_gate_m
        if groups is not None:
            near |= _unsupported_group(
                track_index, scratch_id, confidence, glove_ids, groups, params
            )
        free &= near
    # Two detections must not share a label: keep the more confident from-scratch one.
    idx = np.flatnonzero(free)
    order = idx[np.argsort(-confidence[idx], kind="stable")]
    _, first = np.unique(scratch_id[order], return_index=True)
    take = order[first]
    merged[take] = scratch_id[take]
    source[take] = 2
    return MergedLabels(merged, track_id, source, votes, disagree, False)


def _unsupported_group(
    track_index: np.ndarray,
    scratch_id: np.ndarray,
    confidence: np.ndarray,
    glove_ids: np.ndarray,
    groups: np.ndarray,
    params: TrackingParams,
) -> np.ndarray:
    """(N,) confident from-scratch labels naming a group the prediction barely explains."""
    order = np.argsort(glove_ids, kind="stable")
    pos = np.clip(np.searchsorted(glove_ids[order], scratch_id), 0, len(order) - 1)
    named = np.where(scratch_id >= 0, groups[order[pos]], -1)
    tracked = groups[track_index[track_index >= 0]]
    votes = (scratch_id >= 0) & (confidence >= params.confident) & (named >= 0)
    out = np.zeros(len(scratch_id), dtype=bool)
    for g in np.unique(named[votes]):
        mine = votes & (named == g)
        if (
            np.count_nonzero(tracked == g) <= params.recover_max_tracked
            and np.count_nonzero(mine) >= params.recover_min_votes
        ):
            out |= mine
    return out


__all__ = [
    "MergedLabels",
    "PredictedDots",
    "TrackingParams",
    "facing_cameras",
    "label_by_prediction",
    "merge_labels",
    "predict_dots",
]
