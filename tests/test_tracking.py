"""Tracking-by-fitting: predicted dots, gated one-to-one labels, merging, loss detection."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from fitting.tracking import (
    PredictedDots,
    TrackingParams,
    facing_cameras,
    label_by_prediction,
    merge_labels,
    predict_dots,
)
from handmodel import DotGloveError


def pose(hand, rng):
    return hand.configuration(
        rng.uniform(hand.lower, hand.upper) * 0.5, p_world_wrist_m=[0.0, 0.0, 0.4]
    )


def detections(xyz, hue, rng, noise_m=0.0005):
    """(xyz_cam_m, hue_deg) of noisy detections."""
    return xyz + rng.normal(0.0, noise_m, (len(xyz), 3)), hue.copy()


def test_predicted_dots_are_the_rigidly_attached_glove(hand, glove):
    q = pose(hand, np.random.default_rng(0))
    pred = predict_dots(hand, glove, q)
    T = hand.placements(q)
    for k in (0, 7, 500, 999):
        M = T[glove.link_names[k]]
        np.testing.assert_allclose(pred.xyz_cam_m[k], M.act(glove.p_link_m[k]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pred.normal_cam, axis=1), 1.0, atol=1e-9)
    assert np.all(pred.sigma_m == 0.0)


def test_position_uncertainty_matches_sampling(hand, glove):
    rng = np.random.default_rng(1)
    q = pose(hand, rng)
    A = rng.normal(size=(26, 26))
    P = A @ A.T * 1e-6
    pred = predict_dots(hand, glove, q, P)
    picks = [0, 400, 999]
    samples = np.array(
        [
            predict_dots(hand, glove, pin.integrate(hand.model, q, dq)).xyz_cam_m[picks]
            for dq in rng.multivariate_normal(np.zeros(26), P, size=300)
        ]
    )
    empirical = np.sqrt(samples.var(axis=0).sum(axis=1) / 3.0)
    np.testing.assert_allclose(pred.sigma_m[picks], empirical, rtol=0.15)


def test_facing_the_camera(hand, glove):
    q = hand.configuration(p_world_wrist_m=[0.0, 0.0, 0.4])  # palm (+z) faces away
    pred = predict_dots(hand, glove, q)
    seen = facing_cameras(pred, np.zeros((1, 3)))
    palm = glove.link_names == "palm"
    assert np.mean(seen[palm & (glove.side == 1)]) > 0.9  # the back faces the camera
    assert np.mean(seen[palm & (glove.side == 0)]) < 0.1


def test_labels_from_prediction_are_exact_and_one_to_one(hand, glove):
    rng = np.random.default_rng(2)
    pred = predict_dots(hand, glove, pose(hand, rng))
    truth = rng.choice(len(glove), 300, replace=False)
    dots = detections(pred.xyz_cam_m[truth], glove.hue_deg[truth], rng)
    index, dist = label_by_prediction(
        *dots, pred, glove.hue_deg, np.ones(len(glove), bool), TrackingParams()
    )
    assert np.mean(index == truth) > 0.99
    assert np.all(dist[index >= 0] < TrackingParams().gate_m)
    got = index[index >= 0]
    assert got.size == np.unique(got).size


def test_labels_are_invariant_to_detection_order(hand, glove):
    rng = np.random.default_rng(3)
    pred = predict_dots(hand, glove, pose(hand, rng))
    truth = rng.choice(len(glove), 200, replace=False)
    dots = detections(pred.xyz_cam_m[truth], glove.hue_deg[truth], rng, noise_m=0.0015)
    cand = np.ones(len(glove), bool)
    index, _ = label_by_prediction(*dots, pred, glove.hue_deg, cand, TrackingParams())
    perm = rng.permutation(200)
    shuffled = (dots[0][perm], dots[1][perm])
    index2, _ = label_by_prediction(*shuffled, pred, glove.hue_deg, cand, TrackingParams())
    np.testing.assert_array_equal(index2, index[perm])


def test_gate_grows_with_uncertainty(hand, glove):
    rng = np.random.default_rng(4)
    pred = predict_dots(hand, glove, pose(hand, rng))
    k = np.array([10])
    far = detections(pred.xyz_cam_m[k] + [0.005, 0.0, 0.0], glove.hue_deg[k], rng, 0.0)
    cand = np.ones(len(glove), bool)
    certain, _ = label_by_prediction(*far, pred, glove.hue_deg, cand, TrackingParams())
    unsure = PredictedDots(pred.xyz_cam_m, pred.normal_cam, np.full(len(glove), 0.002))
    loose, _ = label_by_prediction(*far, unsure, glove.hue_deg, cand, TrackingParams())
    assert certain[0] == -1
    assert loose[0] == 10


def test_wrong_hue_is_never_taken(hand, glove):
    rng = np.random.default_rng(5)
    pred = predict_dots(hand, glove, pose(hand, rng))
    k = np.array([42])
    dots = detections(pred.xyz_cam_m[k], (glove.hue_deg[k] + 90.0) % 360.0, rng, 0.0)
    index, _ = label_by_prediction(
        *dots, pred, glove.hue_deg, np.ones(len(glove), bool), TrackingParams()
    )
    assert index[0] != 42


def test_empty_inputs(hand, glove):
    pred = predict_dots(hand, glove, pose(hand, np.random.default_rng(6)))
    index, dist = label_by_prediction(
        np.zeros((0, 3)),
        np.zeros(0),
        pred,
        glove.hue_deg,
        np.ones(len(glove), bool),
        TrackingParams(),
    )
    assert index.shape == (0,) and dist.shape == (0,)
    merged = merge_labels(index, np.zeros(0, int), np.zeros(0), glove.ids, TrackingParams())
    assert merged.model_id.shape == (0,) and not merged.lost


def labels(ids, conf):
    """(scratch_id, scratch_confidence) of from-scratch labels."""
    return np.asarray(ids), np.asarray(conf, dtype=float)


def test_merge_prefers_tracking_and_fills_gaps_without_duplicates(glove):
    track = np.array([5, -1, -1, 7, -1])
    scratch = labels([6, 9, 5, 8, 9], [0.99, 0.95, 0.99, 0.2, 0.6])
    m = merge_labels(track, *scratch, glove.ids, TrackingParams())
    # 0: tracked; 1: from scratch; 2: scratch says 5, already tracked; 3: tracked;
    # 4: scratch 9 again, less confident than detection 1.
    np.testing.assert_array_equal(m.model_id, [5, 9, -1, 7, -1])
    np.testing.assert_array_equal(m.source, [1, 2, 0, 1, 0])
    assert m.votes == 1 and m.disagreements == 1  # detection 0: scratch 6 vs track 5
    assert not m.lost  # one vote is too few to drop a track
    assert merge_labels(track, *scratch, glove.ids, TrackingParams(min_votes=1)).lost


def test_merge_declares_loss_when_confident_votes_disagree(glove):
    rng = np.random.default_rng(7)
    track = rng.permutation(100)
    agree = track.copy()
    agree[:30] = (agree[:30] + 500) % 1000  # 30 % disagree: still tracked
    kept = merge_labels(track, *labels(agree, np.ones(100)), glove.ids, TrackingParams())
    assert not kept.lost
    np.testing.assert_array_equal(kept.model_id, track)
    wrong = (track + 500) % 1000
    lost = merge_labels(track, *labels(wrong, np.ones(100)), glove.ids, TrackingParams())
    assert lost.lost
    np.testing.assert_array_equal(lost.model_id, wrong)
    assert np.all(lost.source == 2)


def test_merge_declares_loss_when_the_prediction_explains_too_little(glove):
    track = np.full(100, -1)
    track[:20] = np.arange(20)  # a jump: the prediction explains a fifth of the dots
    scratch = labels(np.arange(100, 200), np.full(100, 0.3))  # no confident votes
    m = merge_labels(track, *scratch, glove.ids, TrackingParams())
    assert m.lost
    np.testing.assert_array_equal(m.model_id, np.arange(100, 200))
    track[:60] = np.arange(60)
    assert not merge_labels(track, *scratch, glove.ids, TrackingParams()).lost


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("gate_m", 0.0),
        ("max_gate_m", 0.001),
        ("confident", 1.5),
        ("min_votes", 0),
        ("hue_gate_deg", -1.0),
    ],
)
def test_bad_tracking_params_are_refused(field, value):
    with pytest.raises(DotGloveError, match=f"TrackingParams.{field} must be in"):
        TrackingParams(**{field: value})
