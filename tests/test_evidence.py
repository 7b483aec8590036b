"""Image evidence per digit (dotglove/evidence.py) and the statuses it gives
(fitting/digits.py): a right digit explains its images, a wrong one does not."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from dotglove.evidence import (
    EvidenceParams,
    digit_image_evidence,
    hidden_dots,
    off_silhouette_px,
)
from dotglove.pipeline import Pipeline
from fitting import FitError, HandFitter
from fitting.digits import (
    DigitEvidence,
    DigitOptions,
    coupled_alternative,
    digit_data_costs,
    digit_of_dots,
    digit_reports,
    explained_alternative_mm,
)
from fitting.kinematics import points_world
from fitting.solve import KalmanPrior
from fitting.tracking import predict_dots
from handmodel import DIGITS, DotGloveError
from identify import extract_pair
from synth import record


def test_a_nearer_dot_hides_a_farther_one_in_its_cell_only():
    p = EvidenceParams(occlusion_px=4.0, occlusion_depth_m=0.008)
    uv = np.array([[100.0, 100.0], [101.0, 100.5], [140.0, 100.0], [104.5, 100.0], [0, np.nan]])
    z = np.array([0.50, 0.52, 0.52, 0.505, 0.5])
    hidden = hidden_dots(uv, z, p)
    # 1 is behind 0 (2 cm, same cell); 2 is far away; 3 is only 5 mm behind; NaN is hidden
    assert hidden.tolist() == [False, True, False, False, True]
    assert hidden_dots(np.zeros((0, 2)), np.zeros(0), p).shape == (0,)


def test_distance_to_the_silhouette():
    mask = np.zeros((60, 80), dtype=bool)
    mask[20:40, 20:40] = True
    uv = np.array([[30.0, 30.0], [45.0, 30.0], [70.0, 5.0], [-3.0, 10.0], [30.0, 30.0]])
    d = off_silhouette_px(uv, mask, None, 10.0)
    np.testing.assert_allclose(d[:2], [0.0, 6.0])
    assert d[2] == 10.0 and math.isnan(d[3])  # nothing within the cap; outside the image
    # outside the box the mask was computed in, nothing can be told
    assert math.isnan(off_silhouette_px(uv[:1], mask, (50, 0, 80, 60), 10.0)[0])


@pytest.fixture(scope="module")
def scene(hand, glove):
    take = record("open_palm", 1, seed=11)
    left, right = take.frame(0)
    pair = extract_pair(left, right, take.rig)
    pipe = Pipeline(take.rig, hand=hand, glove=glove)
    return take, pair, pipe


def _evidence(hand, glove, scene, q, **kw):
    take, pair, pipe = scene
    at = predict_dots(hand, glove, q)
    return digit_image_evidence(
        at.xyz_cam_m,
        at.normal_cam,
        pipe._evidence_digit,
        hand.tip_positions(q),
        pipe.focus.cameras,
        tuple(take.rig.image_size),
        [pair.left.uv_px, pair.right.uv_px],
        [pair.left.glove_mask, pair.right.glove_mask],
        list(pair.rois),
        **kw,
    )


@pytest.fixture(scope="module")
def posed(hand, glove):
    """A fitter, a pose with every dot in view, and the glove's dots at it."""
    fitter = HandFitter(hand, glove)
    q = hand.configuration({"middle_pip": math.radians(30.0)}, p_world_wrist_m=[0.0, 0.0, 0.4])
    return fitter, q, points_world(fitter.kin.poses(q), glove.link, glove.p_link_m)


def test_the_true_pose_explains_the_images_and_a_wrong_finger_does_not(hand, glove, scene):
    take = scene[0]
    q = take.truth.q[0]
    ev = _evidence(hand, glove, scene, q)
    assert np.all(ev.expected >= 10)
    assert np.all(ev.missing <= 0.3 * ev.expected)  # about 16 % on the tuning seeds
    assert np.nanmax(ev.off_glove_px) <= 3.0
    wrong = q.copy()
    index = DIGITS.index("index")
    for joint, deg in (("index_mcp_flex", 70.0), ("index_pip", 80.0)):
        wrong[hand.q_index(joint)] = math.radians(deg)
    bad = _evidence(hand, glove, scene, wrong)
    assert bad.missing[index] > 0.5 * bad.expected[index] or bad.off_glove_px[index] > 3.0
    others = [k for k in range(len(DIGITS)) if k != index]
    np.testing.assert_array_equal(bad.off_glove_px[others], ev.off_glove_px[others])


def test_evidence_sets_the_statuses(hand, glove, posed):
    fitter, _, xyz = posed
    res = fitter.fit(glove.ids, xyz)
    sigma = [r.tip_sigma_mm for r in digit_reports(hand, glove, res).values()]
    # thresholds around the measured σ: "vague" without evidence, "sure" beyond
    opt = DigitOptions(tracked_sigma_mm=min(sigma) / 2, uncertain_sigma_mm=max(sigma) * 2)
    n = len(DIGITS)
    assert {r.status for r in digit_reports(hand, glove, res, opt).values()} == {"uncertain"}
    agree = DigitEvidence(np.full(n, 20), np.full(n, 2), np.zeros(n))
    got = digit_reports(hand, glove, res, opt, agree)
    assert {r.status for r in got.values()} == {"tracked"}
    assert got["ring"].to_json()["missing"] == 2 and got["ring"].expected == 20
    missing = agree.missing.copy()
    missing[1] = 10
    off = np.zeros(n)
    off[3] = 8.0
    got = digit_reports(hand, glove, res, opt, DigitEvidence(agree.expected, missing, off))
    assert [got[d].status for d in DIGITS] == [
        "tracked",
        "uncertain",
        "tracked",
        "uncertain",
        "tracked",
    ]
    # too few dots expected: the images cannot vouch for a digit ...
    few = DigitEvidence(np.full(n, opt.min_expected_dots - 1), np.zeros(n), np.zeros(n))
    assert {r.status for r in digit_reports(hand, glove, res, opt, few).values()} == {"uncertain"}
    # ... nor beyond uncertain_sigma_mm
    opt = DigitOptions(tracked_sigma_mm=min(sigma) / 4, uncertain_sigma_mm=min(sigma) / 2)
    assert {r.status for r in digit_reports(hand, glove, res, opt, agree).values()} == {"uncertain"}
    with pytest.raises(FitError, match="shape"):
        DigitEvidence(np.zeros(3), np.zeros(5), np.zeros(5))
    with pytest.raises(FitError, match="uncertain_sigma_mm"):
        DigitOptions(tracked_sigma_mm=6.0, uncertain_sigma_mm=5.0)
    with pytest.raises(DotGloveError, match="found_px"):
        EvidenceParams(found_px=0.0)


def test_a_fingertip_link_the_images_do_not_show_makes_its_digit_uncertain(hand, glove, posed):
    fitter, _, xyz = posed
    res = fitter.fit(glove.ids, xyz)
    sigma = min(r.tip_sigma_mm for r in digit_reports(hand, glove, res).values())
    opt = DigitOptions(
        tracked_sigma_mm=50.0,
        uncertain_sigma_mm=60.0,
        min_tip_expected=6,
        min_tip_missing=4,
        max_tip_missing_share=0.45,
        tip_min_sigma_mm=sigma / 2,
    )
    n = len(DIGITS)
    # thumb: 0 of 8 missing; index: 5 of 8; middle: 3 of 6 (half, but fewer than 4);
    # ring: 5 of 5 (too few expected to tell); little: 4 of 8 (half, 4)
    tip_expected = np.array([8, 8, 6, 5, 8])
    tip_missing = np.array([0, 5, 3, 5, 4])
    # the two distal links together confirm every digit (2 of 40 missing)
    ev = DigitEvidence(np.full(n, 40), np.full(n, 2), np.zeros(n), tip_expected, tip_missing)
    got = digit_reports(hand, glove, res, opt, ev)
    assert [got[d].status for d in DIGITS] == [
        "tracked",
        "uncertain",
        "tracked",
        "tracked",
        "uncertain",
    ]
    assert got["index"].to_json()["tip_missing"] == 5 and got["index"].tip_expected == 8
    # without fingertip counts nothing changes; nor for a digit its dots pin down well
    plain = DigitEvidence(ev.expected, ev.missing, ev.off_glove_px)
    assert {r.status for r in digit_reports(hand, glove, res, opt, plain).values()} == {"tracked"}
    sure = replace(opt, tip_min_sigma_mm=2 * max(r.tip_sigma_mm for r in got.values()))
    assert {r.status for r in digit_reports(hand, glove, res, sure, ev).values()} == {"tracked"}
    with pytest.raises(FitError, match="max_tip_missing_share"):
        DigitOptions(max_tip_missing_share=1.5)
    with pytest.raises(FitError, match="min_tip_missing"):
        DigitOptions(min_tip_missing=0)


def test_a_digit_the_images_cannot_see_keeps_its_prediction_up_to_uncertain_sigma(
    hand, glove, posed
):
    fitter, q, xyz = posed
    ring = DIGITS.index("ring")
    keep = np.flatnonzero(digit_of_dots(glove, glove.ids) != ring)  # the ring finger's dots hidden
    # a prediction holds the hidden finger (0.1 rad on every axis)
    prior = KalmanPrior(q, np.eye(hand.nv) / 0.1**2)
    res = fitter.fit(glove.ids[keep], xyz[keep], prior=prior, q_init=q)
    s = digit_reports(hand, glove, res)["ring"].tip_sigma_mm
    assert 0 < s < 100
    opt = DigitOptions(tracked_sigma_mm=s / 2, uncertain_sigma_mm=2 * s, lost_sigma_mm=4 * s)
    n = len(DIGITS)
    expected = np.full(n, 40)
    expected[ring] = opt.min_expected_dots - 1  # the images cannot see it either
    ev = DigitEvidence(expected, np.full(n, 2), np.zeros(n))
    got = digit_reports(hand, glove, res, opt, ev)
    assert got["ring"].dots == 0 and got["ring"].status == "tracked"
    off = digit_reports(hand, glove, res, replace(opt, trust_hidden=False), ev)
    assert off["ring"].status == "uncertain"
    # beyond uncertain_sigma_mm it is a guess
    vague = replace(opt, uncertain_sigma_mm=s * 0.9, tracked_sigma_mm=s / 2)
    assert digit_reports(hand, glove, res, vague, ev)["ring"].status == "uncertain"


def test_a_drifted_distal_joint_leaves_its_fingertip_dots_unseen(hand, glove, scene):
    take, _, pipe = scene
    q = take.truth.q[0]
    index = DIGITS.index("index")
    right = _evidence(hand, glove, scene, q, tip_dot=pipe._tip_dot)
    assert np.all(right.tip_expected >= 6)
    assert np.all(right.tip_missing <= 0.5 * right.tip_expected)
    assert np.all(right.tip_expected < right.expected)  # the fingertip link is one of two
    wrong = q.copy()
    wrong[hand.q_index("index_dip")] = math.radians(60.0)
    bad = _evidence(hand, glove, scene, wrong, tip_dot=pipe._tip_dot)
    assert bad.tip_missing[index] > 0.5 * bad.tip_expected[index]
    others = [k for k in range(len(DIGITS)) if k != index]
    np.testing.assert_array_equal(bad.tip_missing[others], right.tip_missing[others])
    # without the fingertip dots named, nothing is counted for them
    assert not np.any(_evidence(hand, glove, scene, wrong).tip_expected)
    with pytest.raises(DotGloveError, match="tip_dot"):
        _evidence(hand, glove, scene, q, tip_dot=np.zeros(3, dtype=bool))


# -- an alternative pose the evidence cannot rule out (fitting.digits.coupled_alternative) --


def _held_fit(pipe, take, f, q):
    """A fit to frame ``f``'s truly visible dots, held at ``q`` by a confident prediction
    (as a track holds a finger whose distal phalanx is hidden)."""
    vis = take.truth.visible_left[f] & take.truth.visible_right[f]
    ids, xyz = take.truth.dot_ids[vis], take.truth.xyz_cam_m[f][vis]
    prior = KalmanPrior(q, np.eye(pipe.hand.nv) / 0.02**2)
    return pipe.fitter.fit(ids, xyz, prior=prior, q_init=q), xyz


def _statuses(pipe, fit, xyz, pair, alternative: bool):
    pipe.options = replace(
        pipe.options,
        digits=replace(pipe.options.digits, max_alternative_tip_mm=10.0 if alternative else None),
    )
    at = predict_dots(pipe.hand, pipe.glove, fit.q)
    return pipe._with_evidence(fit, at, pair, xyz)


@pytest.fixture(scope="module")
def curled(hand, glove):
    """A fist (seed 11, frame 33): the fingers' distal phalanges hidden against the palm."""
    take = record("fist", 34, seed=11)
    left, right = take.frame(33)
    return take, extract_pair(left, right, take.rig), Pipeline(take.rig, hand=hand, glove=glove)


def test_a_distal_joint_the_evidence_leaves_open_makes_its_digit_uncertain(hand, curled):
    take, pair, pipe = curled
    f, index = 33, DIGITS.index("index")
    q_true = take.truth.q[f]
    # the distal joint drifted 40° open while hidden (the true pose: PIP 100°, DIP 60°)
    q = q_true.copy()
    q[hand.q_index("index_dip")] = math.radians(20.0)
    fit, xyz = _held_fit(pipe, take, f, q)
    assert fit.ok and abs(math.degrees(fit.q[hand.q_index("index_dip")]) - 20.0) < 2.0
    tip_err_mm = np.linalg.norm(hand.tip_positions(fit.q) - hand.tip_positions(q_true), axis=1)
    assert tip_err_mm[index] * 1e3 > 10.0  # a wrong finger
    plain = _statuses(pipe, fit, xyz, pair, alternative=False)
    assert plain["index"].status == "tracked"  # σ, residuals and images all look fine
    got = _statuses(pipe, fit, xyz, pair, alternative=True)
    # DIP = ⅔ PIP (67°) explains the dots and images as well, the fingertip 10+ mm away
    assert got["index"].status == "uncertain"
    assert got["index"].alternative_tip_mm > 10.0
    assert got["index"].to_json()["alternative_tip_mm"] == round(got["index"].alternative_tip_mm, 1)
    others = [d for d in DIGITS if d != "index"]
    assert [got[d].status for d in others] == [plain[d].status for d in others]
    # at the true pose the coupled alternative is within a few mm: nothing to doubt
    fit, xyz = _held_fit(pipe, take, f, q_true)
    got = _statuses(pipe, fit, xyz, pair, alternative=True)
    assert all(got[d].alternative_tip_mm == 0.0 for d in DIGITS)
    assert [got[d].status for d in DIGITS] == [
        r.status for r in _statuses(pipe, fit, xyz, pair, alternative=False).values()
    ]


def _track_without_the_dip(fitter, take, f, q, hide=DIGITS):
    """A fit to frame ``f``'s truly visible dots but those on the distal phalanges of the
    digits ``hide``, from a track at ``q`` that is sure of every joint but the distal
    ones (a track that lost them behind the palm)."""
    hand, glove = fitter.hand, fitter.glove
    vis = take.truth.visible_left[f] & take.truth.visible_right[f]
    vis &= ~np.isin(glove.link_names[take.truth.dot_ids], [f"{d}_distal" for d in hide])
    ids, xyz = take.truth.dot_ids[vis], take.truth.xyz_cam_m[f][vis]
    info = np.eye(hand.nv) / 0.02**2
    for d in DIGITS[1:]:
        i = hand.q_index(f"{d}_dip") - 1
        info[i, i] = 1.0 / math.radians(60.0) ** 2
    fit = fitter.fit(ids, xyz, prior=KalmanPrior(q, info), q_init=q)
    return fit, ids


def test_the_dip_pip_coupling_brings_a_drifted_distal_joint_back(hand, glove, curled):
    take, _, pipe = curled
    f, index = 33, DIGITS.index("index")
    q_true = take.truth.q[f]
    dip = hand.q_index("index_dip")
    q = q_true.copy()
    q[dip] = math.radians(20.0)  # drifted 40° open while hidden (truth: PIP 100°, DIP 60°)
    fit, _ = _track_without_the_dip(pipe.fitter, take, f, q, hide=("index",))
    assert fit.ok

    def tip_mm(res):
        return np.linalg.norm(hand.tip_positions(res.q) - hand.tip_positions(q_true), axis=1) * 1e3

    assert tip_mm(fit)[index] < 5.0
    assert abs(math.degrees(fit.q[dip] - q_true[dip])) < 10.0
    # without the coupling the dots leave it where the track had it
    free = HandFitter(hand, glove, replace(pipe.options.fit, dip_pip_sigma_rad=None))
    assert tip_mm(_track_without_the_dip(free, take, f, q)[0])[index] > 10.0


def test_the_dip_pip_coupling_leaves_an_open_hands_unseen_distal_joints(hand, scene):
    take, _, pipe = scene
    q_true = take.truth.q[0]
    fit, _ = _track_without_the_dip(pipe.fitter, take, 0, q_true)
    dips = [hand.q_index(f"{d}_dip") for d in DIGITS[1:]]
    assert fit.ok
    assert np.degrees(np.abs(fit.q[dips] - q_true[dips])).max() < 3.0
    tip_mm = np.linalg.norm(hand.tip_positions(fit.q) - hand.tip_positions(q_true), axis=1) * 1e3
    assert tip_mm.max() < 3.0


def test_an_alternative_its_dots_rule_out_leaves_the_digit_tracked(hand, glove):
    # random seed 11, frame 15: the ring finger's DIP 56°, its PIP 21°, its distal
    # phalanx in view
    take = record("random", 16, seed=11)
    left, right = take.frame(15)
    pair = extract_pair(left, right, take.rig)
    pipe = Pipeline(take.rig, hand=hand, glove=glove)
    q = take.truth.q[15]
    q_alt, moved = coupled_alternative(hand, q, pipe.options.fit.dip_pip_ratio)
    shift_mm = np.linalg.norm(hand.tip_positions(q_alt) - hand.tip_positions(q), axis=1) * 1e3
    far = [DIGITS.index("ring")]
    assert np.all(shift_mm[far] > 10.0) and moved[far].all()
    fit, xyz = _held_fit(pipe, take, 15, q)
    got = _statuses(pipe, fit, xyz, pair, alternative=True)
    assert all(got[DIGITS[k]].alternative_tip_mm == 0.0 for k in far)
    plain = _statuses(pipe, fit, xyz, pair, alternative=False)
    assert [got[d].status for d in DIGITS] == [plain[d].status for d in DIGITS]
    # what rules it out: its few labelled dots would not, the images do (dots the
    # alternative's fingertip link shows where the images have none)
    alt = pipe.fitter.evaluate(fit.model_ids, xyz, q_alt, status="ok")
    cost = digit_data_costs(pipe.fitter, glove, fit.model_ids, fit.residuals_m)
    cost_alt = digit_data_costs(pipe.fitter, glove, fit.model_ids, alt.residuals_m)
    assert np.all(cost_alt[far] - cost[far] <= pipe.options.digits.alternative_cost_margin)
    at, at_alt = predict_dots(hand, glove, q), predict_dots(hand, glove, q_alt)
    ev = pipe._image_evidence(at, hand.tip_positions(q), pair)
    ev_alt = pipe._image_evidence(at_alt, hand.tip_positions(q_alt), pair)
    assert np.all(ev_alt.tip_missing[far] > ev.tip_missing[far])


def test_which_alternatives_explain_the_evidence(hand, glove, posed):
    n = len(DIGITS)
    q = hand.configuration(
        {"index_pip": math.radians(90.0), "index_dip": 0.0, "thumb_mcp": math.radians(40.0)},
        p_world_wrist_m=[0.0, 0.0, 0.4],
    )
    q_alt, moved = coupled_alternative(hand, q, 2.0 / 3.0)
    assert math.isclose(q_alt[hand.q_index("index_dip")], math.radians(60.0))
    assert moved.tolist() == [False, True, False, False, False]  # the others: 0 = ⅔ · 0
    assert np.array_equal(
        np.delete(q_alt, hand.q_index("index_dip")), np.delete(q, hand.q_index("index_dip"))
    )
    q_far, _ = coupled_alternative(hand, q, 5.0)  # clamped to the joint's upper limit
    assert math.isclose(q_far[hand.q_index("index_dip")], hand.upper[hand.q_index("index_dip") - 7])
    only, m = coupled_alternative(hand, q, 2.0 / 3.0, np.zeros(n, dtype=bool))
    assert not m.any() and np.array_equal(only, q)
    with pytest.raises(FitError, match="digits"):
        coupled_alternative(hand, q, 2.0 / 3.0, np.ones(3, dtype=bool))
    # five digits, each alternative 20 mm away: the cost, missing dots and silhouette decide
    tips = np.zeros((n, 3))
    tips_alt = tips + np.array([0.02, 0.0, 0.0])
    opt = DigitOptions(alternative_cost_margin=8.0, max_off_glove_px=5.0)
    ev = DigitEvidence(np.full(n, 20), np.full(n, 2), np.zeros(n), np.full(n, 8), np.full(n, 2))
    ev_alt = DigitEvidence(
        np.full(n, 20),
        np.full(n, 2),
        np.array([0.0, 0.0, 0.0, 9.0, np.nan]),  # ring's tip off the glove; little: unknown
        np.full(n, 8),
        np.array([2, 2, 3, 2, 2]),  # middle: one more fingertip dot missing
    )
    cost = np.zeros(n)
    cost_alt = np.array([8.0, 8.5, 0.0, 0.0, 0.0])  # index: worse by more than the margin
    every = np.ones(n, dtype=bool)
    mm = explained_alternative_mm(tips, tips_alt, every, cost, cost_alt, ev, ev_alt, opt)
    np.testing.assert_allclose(mm, [20.0, 0.0, 0.0, 0.0, 20.0])
    mm = explained_alternative_mm(tips, tips_alt, ~every, cost, cost_alt, ev, ev_alt, opt)
    assert not mm.any()  # nothing moved, nothing to doubt
    # statuses: more than max_alternative_tip_mm away makes a digit uncertain
    fitter, _, xyz = posed
    res = fitter.fit(glove.ids, xyz)
    loose = DigitOptions(tracked_sigma_mm=50.0, uncertain_sigma_mm=60.0)
    alt_mm = np.array([0.0, 12.0, 9.0, 0.0, 0.0])
    with_alt = DigitEvidence(ev.expected, ev.missing, ev.off_glove_px, alternative_tip_mm=alt_mm)
    got = digit_reports(hand, glove, res, loose, with_alt)
    assert [d for d in DIGITS if got[d].status != "tracked"] == ["index"]
    assert got["index"].alternative_tip_mm == 12.0
    off = replace(loose, max_alternative_tip_mm=None)
    assert {r.status for r in digit_reports(hand, glove, res, off, with_alt).values()} == {
        "tracked"
    }
    with pytest.raises(FitError, match="max_alternative_tip_mm"):
        DigitOptions(max_alternative_tip_mm=0.0)
    with pytest.raises(FitError, match="alternative_cost_margin"):
        DigitOptions(alternative_cost_margin=-1.0)
    with pytest.raises(FitError, match="alternative_tip_mm"):
        DigitEvidence(np.zeros(n), np.zeros(n), np.zeros(n), alternative_tip_mm=np.zeros(3))


def test_data_terms_are_the_fits_robust_cost(hand, glove):
    fitter = HandFitter(hand, glove)
    o = fitter.options
    e = np.array([0.0, 1e-5, o.robust_scale_m, 10 * o.robust_scale_m])
    t = fitter.data_terms(e)
    assert t[0] == 0.0
    assert math.isclose(t[1], 0.5 * e[1] ** 2 / o.sigma_m**2, rel_tol=1e-5)  # ρ ≈ e² near 0
    assert math.isclose(t[2], 0.5 * o.robust_scale_m**2 * math.log(2.0) / o.sigma_m**2)
    assert t[3] < 0.5 * e[3] ** 2 / o.sigma_m**2 / 10  # far dots lose their pull
