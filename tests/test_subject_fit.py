"""The subject calibration: shape kinematics, bundle adjustment, marker sets, refusals."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from fitting import HandFitter
from fitting.bundle import (
    BundleAdjuster,
    BundleState,
    MarkerData,
    NormalEquations,
    Observations,
    OffsetPrior,
    PoseAnchor,
    RangePrior,
    ThetaPrior,
)
from fitting.errors import FitError
from fitting.excitation import NotExcited
from fitting.kinematics import ShapeKinematics
from fitting.markers import MarkerSet
from fitting.shape import N_KIN, N_THETA, dims_of, shape_placements, shape_prior, theta_of
from fitting.subject import FrameObservation, SubjectOptions, calibrate_subject
from handmodel import (
    JOINT_LIMITS,
    SEGMENTS,
    SKIN_LINKS,
    TIP_FRAMES,
    HandDimensions,
    HandShape,
    Worn,
    WornShift,
    load_hand,
    stretch_glove,
)
from handmodel.subject import widest_limits
from synth.motions import motion_q
from synth.skin import skin_dots

SHAPE = HandShape.from_digit_scale({"thumb": 1.05, "index": 0.94, "ring": 1.06})
TRUE = HandDimensions(0.181, 0.0850, SHAPE)


@pytest.fixture(scope="module")
def kin(hand):
    return ShapeKinematics(hand.model, (*SKIN_LINKS, *TIP_FRAMES), shape_placements())


def random_q(hand, rng):
    R = pin.Quaternion(*rng.normal(size=4)).normalized().matrix()
    angles = rng.uniform(hand.lower, hand.upper)
    return hand.configuration(angles, R_world_wrist=R, p_world_wrist_m=rng.normal(0, 0.1, 3))


def test_shape_kinematics_are_pinocchio_of_any_hand(hand, kin):
    np.testing.assert_allclose(kin.theta_model, theta_of(hand.dims)[:N_KIN], atol=1e-12)
    other = load_hand(dims=TRUE)
    theta = theta_of(TRUE)[:N_KIN]
    rng = np.random.default_rng(0)
    Q = np.stack([random_q(other, rng) for _ in range(4)])
    T, _, _ = kin.linearise_shape(Q, theta)
    frames = (*SKIN_LINKS, *TIP_FRAMES)
    for f, q in enumerate(Q):
        placed = other.placements(q, frames)
        for k, name in enumerate(frames):
            np.testing.assert_allclose(T[f, k, 0], placed[name].translation, atol=1e-12)
            np.testing.assert_allclose(T[f, k, 1:].T, placed[name].rotation, atol=1e-12)


def test_shape_jacobians_match_finite_differences(hand, kin):
    rng = np.random.default_rng(1)
    q = random_q(hand, rng)
    theta = theta_of(TRUE)[:N_KIN]
    _, Jq, Jt = kin.linearise_shape(q[None], theta)
    eps = 1e-6
    for _ in range(3):
        d = rng.normal(size=kin.n_params)
        fd = (kin.shape_poses(q, theta + eps * d) - kin.shape_poses(q, theta - eps * d)) / (2 * eps)
        np.testing.assert_allclose(fd, np.einsum("kabp,p->kab", Jt[0], d), atol=1e-8)
        v = rng.normal(size=26)
        fd = (kin.shape_poses(q, theta, eps * v) - kin.shape_poses(q, theta, -eps * v)) / (2 * eps)
        np.testing.assert_allclose(fd, np.einsum("kabv,v->kab", Jq[0], v), atol=1e-8)


def test_theta_and_dims_round_trip():
    worn = Worn.random(WornShift(), np.random.default_rng(2))
    theta = theta_of(TRUE, worn)
    back = dims_of(theta)  # breadth in the default's proportion: the centres absorb the rest
    for digit in ("thumb", "index", "little"):
        np.testing.assert_allclose(back.base_position(digit), TRUE.base_position(digit), atol=1e-12)
    assert load_hand(dims=back).segment_lengths() == pytest.approx(
        load_hand(dims=TRUE).segment_lengths()
    )
    bad = theta.copy()
    bad[0] *= 2.0
    with pytest.raises(FitError, match="implausible"):
        dims_of(bad)


@pytest.fixture(scope="module")
def small_problem(hand, glove):
    """Three frames, 80 markers, every term of the bundle adjustment."""
    rng = np.random.default_rng(4)
    rows = np.sort(rng.choice(len(glove), 80, replace=False))
    markers = MarkerSet(glove.ids[rows], glove.link[rows], glove.p_link_m[rows], np.full(80, 0.002))
    kin = ShapeKinematics(hand.model, SKIN_LINKS, shape_placements())
    Q = np.stack([random_q(hand, rng) for _ in range(3)])
    Q[0, 7 + hand.joint_names.index("index_pip")] = hand.upper[5] + 0.1  # beyond anatomy
    frame = np.repeat(np.arange(3), 60)
    marker = np.concatenate([rng.choice(80, 60, replace=False) for _ in range(3)])
    obs = Observations(frame, marker, rng.normal(0, 0.1, (180, 3)) + np.array([0, 0, 0.4]))
    theta = theta_of(hand.dims) + rng.normal(0, 1e-3, N_THETA)
    residual, _ = shape_prior(1.0, 0.08, 0.005, 0.1, (0.003, 0.003, 0.1))
    wide = widest_limits()
    lo = np.array([wide[j][0] for j in hand.joint_names])
    hi = np.array([wide[j][1] for j in hand.joint_names])
    terms = [
        MarkerData(obs, markers.link, 0.001, 0.05),
        OffsetPrior(
            markers.offset_m, markers.prior_sigma_m, theta, rng.normal(size=(80, 3, N_THETA))
        ),
        ThetaPrior(residual),
        RangePrior(hand.lower, hand.upper, math.radians(2.0)),
        PoseAnchor(Q + 0.01, 1e-2),
    ]
    ba = BundleAdjuster(kin, hand.model, markers.link, N_THETA, lo, hi)
    state = BundleState(Q, theta, markers.offset_m + rng.normal(0, 0.002, (80, 3)))
    return ba, terms, state


def _flat(eq: NormalEquations) -> tuple[np.ndarray, np.ndarray]:
    """The full H and g of the blocks (dense; for the test only)."""
    F, P, M = eq.F, eq.P, eq.M
    n = 26 * F + P + 3 * M
    H = np.zeros((n, n))
    for f in range(F):
        s = slice(26 * f, 26 * f + 26)
        H[s, s] = eq.ff[f]
        H[s, 26 * F : 26 * F + P] = eq.ft[f]
        H[26 * F : 26 * F + P, s] = eq.ft[f].T
    H[26 * F : 26 * F + P, 26 * F : 26 * F + P] = eq.tt
    o = 26 * F + P
    for m in range(M):
        s = slice(o + 3 * m, o + 3 * m + 3)
        H[s, s] = eq.mm[m] * np.eye(3)
        H[26 * F : 26 * F + P, s] = eq.tm[m]
        H[s, 26 * F : 26 * F + P] = eq.tm[m].T
    for f, m, blk in zip(eq.pair_f, eq.pair_m, eq.fm, strict=True):
        H[26 * f : 26 * f + 26, o + 3 * m : o + 3 * m + 3] += blk
        H[o + 3 * m : o + 3 * m + 3, 26 * f : 26 * f + 26] += blk.T
    return H, np.concatenate([eq.gf.reshape(-1), eq.gt, eq.gm.reshape(-1)])


def test_bundle_gradient_matches_finite_differences(small_problem):
    ba, terms, state = small_problem
    lin = ba.linearise(state)
    _, g = _flat(ba.normal_equations(terms, state, lin))
    F, P = len(state.Q), len(state.theta)
    rng = np.random.default_rng(5)

    def cost(x: np.ndarray) -> float:
        s = ba._apply(state, x[: 26 * F + P], x[26 * F + P :].reshape(-1, 3))
        return ba.total_cost(terms, s, ba.linearise(s))

    eps = 1e-7
    for _ in range(4):
        d = rng.normal(size=g.size)
        fd = (cost(eps * d) - cost(-eps * d)) / (2 * eps)
        assert fd == pytest.approx(float(g @ d), rel=1e-5)


def test_offset_elimination_solves_the_full_system(small_problem):
    ba, terms, state = small_problem
    eq = ba.normal_equations(terms, state, ba.linearise(state))
    H, g = _flat(eq)
    S, r, h = ba._reduce(eq)
    z = -np.linalg.solve(S, r)
    dp = ba._back_substitute(eq, z, h)
    full = -np.linalg.solve(H, g)
    np.testing.assert_allclose(np.concatenate([z, dp.reshape(-1)]), full, rtol=1e-6, atol=1e-9)


def test_marker_offsets_update_without_rebuilding(hand, glove):
    markers = MarkerSet.from_glove(glove)
    fitter = HandFitter(hand, markers)
    kin = fitter.kin
    q = hand.neutral_q()
    q[2] = 0.4
    shifted = markers.offset_m + np.array([0.0, 0.003, 0.0])
    y = stretch_free_points(hand, markers.link, shifted, q)
    before = fitter.fit(markers.ids, y, q_init=q)
    fitter.set_offsets(shifted)
    after = fitter.fit(markers.ids, y, q_init=q)
    assert fitter.kin is kin
    assert np.median(after.residuals_m) < 1e-6 < np.median(before.residuals_m)
    with pytest.raises(FitError, match="offsets must be"):
        fitter.set_offsets(shifted[:5])


def stretch_free_points(hand, link, offsets, q):
    T = hand.placements(q, SKIN_LINKS)
    R = np.stack([T[n].rotation for n in SKIN_LINKS])[link]
    t = np.stack([T[n].translation for n in SKIN_LINKS])[link]
    return t + np.einsum("nab,nb->na", R, offsets)


def test_marker_set_from_a_mapping_and_its_errors():
    doc = {
        "markers": [
            {"id": 3, "name": "IDX", "link": "index_distal", "offset_m": [0, 0.01, 0]},
            {"id": 9, "link": "palm", "prior_sigma_m": 0.004},
        ]
    }
    m = MarkerSet.from_mapping(doc)
    assert m.names == ("IDX", "M0009") and list(m.link_names) == ["index_distal", "palm"]
    assert m.prior_sigma_m[0] == math.inf and m.prior_sigma_m[1] == 0.004
    np.testing.assert_array_equal(m.rows(np.array([9, 3])), [1, 0])
    with pytest.raises(FitError, match="link 'toe'"):
        MarkerSet.from_mapping({"markers": [{"link": "toe"}]})
    with pytest.raises(FitError, match="unique"):
        MarkerSet(np.array([1, 1]), np.array([0, 0]), np.zeros((2, 3)), np.ones(2))
    with pytest.raises(FitError, match="not markers"):
        m.rows(np.array([4]))


# -- calibration on the renderer's own dot positions (skinned, not rigid) ------------------
def skinned_take(hand, glove, Q, rng, noise_m=0.0004):
    """Each frame's dots facing the left camera, at their skinned positions plus noise."""
    frames = []
    for q in Q:
        xyz, n = skin_dots(hand, glove, q)
        seen = np.einsum("na,na->n", n, -xyz) > 0.25 * np.linalg.norm(xyz, axis=1)
        frames.append((glove.ids[seen], xyz[seen] + rng.normal(0, noise_m, (seen.sum(), 3))))
    return frames


def first_fits(frames, glove):
    """Observations with poses fitted by a hand of the default proportions at 0.94 scale."""
    start = load_hand(dims=HandDimensions(0.94 * 0.1933, 0.94 * 0.0883))
    fitter = HandFitter(start, stretch_glove(glove, start.dims))
    out = [FrameObservation(ids, xyz, fitter.fit(ids, xyz).q) for ids, xyz in frames]
    return start, out


@pytest.mark.slow
def test_a_rendered_hands_lengths_are_recovered(glove):
    rng = np.random.default_rng(6)
    hand = load_hand(dims=TRUE)
    worn = stretch_glove(glove, TRUE, Worn.random(WornShift(), rng))
    Q = motion_q("calibration", 378, hand=hand)[::12]
    Q[:8, hand.q_index("thumb_mcp")] = -0.35  # this wearer's thumb MCP hyperextends (-20°)
    start, frames = first_fits(skinned_take(hand, worn, Q, rng), glove)
    options = SubjectOptions(keyframes=24, rounds=1, max_iterations=12)
    est = calibrate_subject(start, glove, frames, options)
    lo, hi = est.limits["thumb_mcp"]
    assert -0.35 - 0.06 < lo < -0.35 + 0.04 and hi == JOINT_LIMITS["thumb_mcp"][1]
    widened = {j for j in est.limits if est.limits[j] != JOINT_LIMITS[j]}
    assert widened == {"thumb_mcp"}
    truth = hand.segment_lengths()
    err = np.array([est.segment_lengths()[k] - truth[k] for k in SEGMENTS])
    assert np.abs(err).max() < 0.0015
    assert est.dims.length_m == pytest.approx(TRUE.length_m, rel=0.03)
    rows = est.markers.rows(worn.ids)
    dot_err = np.linalg.norm(est.markers.offset_m[rows] - worn.p_link_m, axis=1)
    assert np.median(dot_err) < 0.0015
    assert est.rms_mm < 1.5
    assert max(est.segment_std().values()) < 0.002  # the information matrix pins them
    subject = est.subject(glove, "rendered")
    assert subject.segment_lengths() == pytest.approx(est.segment_lengths(), abs=1e-9)


def test_a_take_without_thumb_motion_is_refused_naming_the_thumb(hand, glove):
    rng = np.random.default_rng(7)
    Q = motion_q("calibration", 378, hand=hand)[::18]
    thumb = [hand.q_index(j) for j in hand.joint_names if j.startswith("thumb_")]
    Q[:, thumb] = Q[0, thumb]  # the thumb never moves
    frames = [
        FrameObservation(ids, xyz, q)
        for (ids, xyz), q in zip(skinned_take(hand, glove, Q, rng), Q, strict=True)
    ]
    with pytest.raises(NotExcited, match="the thumb") as err:
        calibrate_subject(hand, glove, frames)
    assert "index" not in str(err.value)


def test_a_digit_the_cameras_never_saw_is_refused(hand, glove):
    rng = np.random.default_rng(8)
    Q = motion_q("calibration", 378, hand=hand)[::24]
    little = np.char.startswith(glove.link_names.astype(str), "little")
    frames = []
    for (ids, xyz), q in zip(skinned_take(hand, glove, Q, rng), Q, strict=True):
        keep = ~np.isin(ids, glove.ids[little])
        frames.append(FrameObservation(ids[keep], xyz[keep], q))
    options = SubjectOptions(keyframes=12, rounds=1, max_iterations=4, min_range_scale=0.0)
    with pytest.raises(NotExcited, match="does not determine the little finger") as err:
        calibrate_subject(hand, glove, frames, options)
    assert "little_proximal length" in str(err.value) and "thumb" not in str(err.value)
