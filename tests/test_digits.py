"""Per-digit confidence (fitting/digits.py): fingertip σ, statuses, re-fits of wrong digits."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pinocchio as pin
import pytest

from dotglove.evaluate import LabelCounts
from dotglove.formats import PoseRecord
from fitting import FitError, HandFitter, KalmanPrior
from fitting.digits import (
    DigitOptions,
    digit_of_dots,
    digit_reports,
    digit_starts,
    refit_suspect_digits,
    suspect_digits,
    tip_sigmas_m,
)
from fitting.kinematics import points_world
from fitting.tracker import HandTracker
from handmodel import DIGITS
from viewer import CameraView, FrameView, ViewerError, draw_overlay


@pytest.fixture(scope="module")
def fitter(hand, glove):
    return HandFitter(hand, glove)


def _pose(hand, **deg):
    return hand.configuration(
        {k: math.radians(v) for k, v in deg.items()},
        R_world_wrist=pin.exp3(np.array([0.3, 0.2, 0.1])),
        p_world_wrist_m=[0.0, 0.0, 0.4],
    )


def _dots(fitter, glove, q, noise_m=0.0, rng=None):
    xyz = points_world(fitter.kin.poses(q), glove.link, glove.p_link_m)
    if noise_m:
        xyz = xyz + rng.normal(0.0, noise_m, xyz.shape)
    return glove.ids.copy(), xyz


def _tip_error_mm(hand, q, q_true):
    return np.linalg.norm(hand.tip_positions(q) - hand.tip_positions(q_true), axis=1) * 1e3


def test_tip_sigma_matches_sampling(hand):
    rng = np.random.default_rng(0)
    q = _pose(hand, index_mcp_flex=30, index_pip=40)
    A = rng.normal(size=(26, 26))
    cov = A @ A.T * 1e-5
    sigma = tip_sigmas_m(hand, q, cov)
    samples = np.array(
        [
            hand.tip_positions(pin.integrate(hand.model, q, dq))
            for dq in rng.multivariate_normal(np.zeros(26), cov, size=400)
        ]
    )
    empirical = np.sqrt(samples.var(axis=0).sum(axis=1))
    np.testing.assert_allclose(sigma, empirical, rtol=0.2)
    with pytest.raises(FitError, match="covariance"):
        tip_sigmas_m(hand, q, np.full((26, 26), np.nan))


def test_every_digit_seen_is_tracked(hand, glove, fitter):
    rng = np.random.default_rng(1)
    q = _pose(hand, middle_pip=45)
    ids, xyz = _dots(fitter, glove, q, 0.0005, rng)
    reports = digit_reports(hand, glove, fitter.fit(ids, xyz))
    assert list(reports) == list(DIGITS)
    for r in reports.values():
        assert r.status == "tracked" and r.tip_sigma_mm < 5.0 and r.dots > 20
        assert r.outliers == 0 and r.rms_mm < 1.5


def test_a_hidden_finger_grows_uncertain_then_lost(hand, glove):
    tracker = HandTracker(hand, glove)
    q = _pose(hand)
    ids, xyz = _dots(tracker.fitter, glove, q)
    ring = digit_of_dots(glove, ids) == DIGITS.index("ring")
    seen = []
    for k in range(40):
        keep = ~ring if k >= 3 else np.ones(len(ids), bool)
        res = tracker.step(ids[keep], xyz[keep], 1.0 / 30.0)
        seen.append(digit_reports(hand, glove, res)["ring"])
    assert seen[2].status == "tracked"
    sigmas = [r.tip_sigma_mm for r in seen[3:]]
    assert all(b >= a for a, b in itertools.pairwise(sigmas))
    assert seen[-1].status in ("uncertain", "lost") and seen[-1].dots == 0
    assert digit_reports(hand, glove, res)["index"].status == "tracked"


def test_dots_that_disagree_make_a_digit_uncertain(hand, glove, fitter):
    q = _pose(hand)
    ids, xyz = _dots(fitter, glove, q)
    little = digit_of_dots(glove, ids) == DIGITS.index("little")
    xyz = xyz.copy()
    xyz[little] += [0.03, 0.0, 0.0]  # the little finger's labels all point 3 cm away
    res = fitter.fit(ids, xyz, q_init=q)
    assert suspect_digits(glove, res) == [DIGITS.index("little")]
    assert digit_reports(hand, glove, res)["little"].status == "uncertain"


def test_no_pose_means_every_digit_lost(hand, glove):
    reports = digit_reports(hand, glove, None)
    assert {r.status for r in reports.values()} == {"lost"}
    assert all(math.isnan(r.tip_sigma_mm) for r in reports.values())
    assert reports["thumb"].to_json()["tip_sigma_mm"] is None


def test_a_finger_in_the_wrong_minimum_is_refitted(hand, glove, fitter):
    q_true = _pose(hand, index_mcp_flex=75, index_pip=80, index_dip=40)
    ids, xyz = _dots(fitter, glove, q_true)
    q_wrong = q_true.copy()
    for j in ("index_mcp_flex", "index_pip", "index_dip"):
        q_wrong[hand.q_index(j)] = 0.0
    prior = KalmanPrior(q_wrong, np.eye(26) * 1e4)  # a confident, wrong prediction
    stuck = fitter.fit(ids, xyz, prior=prior, q_init=q_wrong)
    assert _tip_error_mm(hand, stuck.q, q_true)[1] > 50.0
    fixed, moved = refit_suspect_digits(fitter, ids, xyz, stuck, prior)
    assert moved == [DIGITS.index("index")]
    assert _tip_error_mm(hand, fixed.q, q_true).max() < 0.5
    assert not fixed.outlier.any()
    # Nothing to do on a good fit; and re-fits can be switched off.
    assert refit_suspect_digits(fitter, ids, xyz, fixed, None)[1] == []
    assert (
        refit_suspect_digits(fitter, ids, xyz, stuck, prior, DigitOptions(refit=False))[0] is stuck
    )


def test_alternative_starts_stay_within_the_limits(hand):
    q = _pose(hand, thumb_cmc_abd=10, index_mcp_abd=12)
    for k in range(len(DIGITS)):
        for start in digit_starts(hand, q, k):
            hand.check_q(start)  # raises outside the limits
            changed = np.flatnonzero(start != q)
            assert all(hand.joint_names[i - 7].startswith(DIGITS[k]) for i in changed)


def test_bad_digit_options_are_refused():
    with pytest.raises(FitError, match="tracked_sigma_mm"):
        DigitOptions(tracked_sigma_mm=50.0, lost_sigma_mm=10.0)
    with pytest.raises(FitError, match="max_outlier_share"):
        DigitOptions(max_outlier_share=0.0)


def test_digits_round_trip_through_poses_jsonl(hand, glove, fitter):
    ids, xyz = _dots(fitter, glove, _pose(hand))
    digits = {d: r.to_json() for d, r in digit_reports(hand, glove, fitter.fit(ids, xyz)).items()}
    rec = PoseRecord(frame=3, time_s=0.1, status="ok", q=_pose(hand), digits=digits)
    back = PoseRecord.from_json(rec.to_json())
    assert back.digits == digits
    assert PoseRecord.from_json({**rec.to_json(), "digits": None}).digits is None


def test_fingertip_precision_counts_labels_that_name_a_fingertip(glove):
    tip, other = glove.fingertip_ids()[:2], glove.ids[~glove.on_fingertip][:2]
    counts = LabelCounts()
    # Detection 0: a palm dot wrongly labelled as a fingertip dot; 1: a fingertip right.
    counts.add(np.array([tip[0], tip[1]]), np.array([other[0], tip[1]]), glove.fingertip_ids(), 2)
    s = counts.scores()
    assert s["precision"] == 0.5 and s["recall_triangulated"] == 1.0 and s["recall_visible"] == 0.5


def test_overlay_and_viewer_colour_uncertain_digits(hand):
    q = _pose(hand)
    img = np.zeros((480, 640, 3), np.uint8)
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    cam = CameraView(K, np.zeros(5), np.zeros(3), np.zeros(3))
    plain = draw_overlay(img, hand=hand, q=q, camera=cam)
    warned = draw_overlay(img, hand=hand, q=q, camera=cam, digit_status={"index": "uncertain"})
    orange = (warned[..., 2] > 200) & (warned[..., 1] > 100) & (warned[..., 1] < 180)
    assert orange.sum() > 20 and not np.array_equal(plain, warned)
    view = FrameView(q, np.zeros((0, 3)), np.zeros(0), digit_status={"index": "lost"})
    assert view.digit_status == {"index": "lost"}
    with pytest.raises(ViewerError, match="digit_status"):
        FrameView(q, np.zeros((0, 3)), np.zeros(0), digit_status={"index": "fine"})


def test_a_finger_that_hides_while_flexing_stops_instead_of_flexing_on(hand, glove):
    """The index flexes at 3 rad/s for 8 frames, then its distal links vanish: with the
    hidden-velocity decay its DIP stays near where it was last seen, with constant
    velocity it runs on."""
    from fitting.tracker import TrackerOptions

    dip = hand.q_index("index_dip")
    distal = np.isin(glove.link, [hand_link("index_middle"), hand_link("index_distal")])
    out = {}
    for tau in (None, 0.05):
        tracker = HandTracker(hand, glove, options=TrackerOptions(hidden_velocity_tau_s=tau))
        for k in range(20):
            deg = 10.0 + 5.7 * min(k, 8)  # 3 rad/s at 30 Hz, then still
            q = _pose(hand, index_pip=1.5 * deg, index_dip=deg)
            ids, xyz = _dots(tracker.fitter, glove, q)
            keep = ~distal if k > 8 else np.ones(len(ids), bool)
            res = tracker.step(ids[keep], xyz[keep], 1.0 / 30.0)
        out[tau] = math.degrees(abs(res.q[dip] - q[dip]))
    # one frame of flexing on, then about v·τ: 12° against the joint running to its limit
    assert out[0.05] < 15.0 and out[None] > 30.0, out
    with pytest.raises(FitError, match="hidden_velocity_tau_s"):
        TrackerOptions(hidden_velocity_tau_s=0.0)


def hand_link(name: str) -> int:
    from handmodel import SKIN_LINKS

    return SKIN_LINKS.index(name)
