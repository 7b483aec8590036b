"""Tests of fitting/: symbolic kinematics, the per-frame fit and the Kalman tracker."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from fitting import FitError, FitOptions, HandFitter, KalmanPrior, NoSolutionFound
from fitting.kinematics import SymbolicKinematics, points_jacobian, points_world
from fitting.tracker import HandTracker, TrackerOptions
from handmodel import SKIN_LINKS, TIP_FRAMES


@pytest.fixture(scope="module")
def fitter(hand, glove):
    return HandFitter(hand, glove)


def _random_q(hand, rng, *, margin=0.0):
    span = hand.upper - hand.lower
    angles = rng.uniform(hand.lower + margin * span, hand.upper - margin * span)
    R = pin.exp3(rng.normal(size=3))
    p = np.array([0.0, 0.0, 0.4]) + rng.normal(scale=0.03, size=3)
    return hand.configuration(angles, R_world_wrist=R, p_world_wrist_m=p)


def _rigid_dots(fitter, glove, q, *, visible_only=True):
    """Exact dot positions of a rigid glove at ``q`` and the ids of those facing the camera."""
    T = fitter.kin.poses(q)
    xyz = points_world(T, glove.link, glove.p_link_m)
    normals = np.einsum("nba,nb->na", T[glove.link, 1:], glove.n_link)
    seen = np.einsum("na,na->n", normals, -xyz) > 0 if visible_only else np.ones(len(xyz), bool)
    return glove.ids[seen], xyz[seen]


def test_symbolic_fk_matches_pinocchio(hand):
    model = hand.model
    kin = SymbolicKinematics(model, (*SKIN_LINKS, *TIP_FRAMES))
    data = model.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q0 = _random_q(hand, rng)
        dq = rng.normal(scale=0.7, size=model.nv)
        T = kin.poses(q0, dq)
        pin.framesForwardKinematics(model, data, pin.integrate(model, q0, dq))
        for k, name in enumerate(kin.frames):
            oMf = data.oMf[model.getFrameId(name)]
            np.testing.assert_allclose(T[k, 0], oMf.translation, atol=1e-9)
            np.testing.assert_allclose(T[k, 1:].T, oMf.rotation, atol=1e-9)


def test_symbolic_fk_at_zero_increment_is_the_reference(hand):
    kin = SymbolicKinematics(hand.model, SKIN_LINKS)
    q0 = _random_q(hand, np.random.default_rng(4))
    lin = kin.linearise(q0)
    np.testing.assert_allclose(lin.T, kin.poses(q0), atol=1e-12)


def test_point_jacobian_matches_finite_differences(hand, glove):
    kin = SymbolicKinematics(hand.model, SKIN_LINKS)
    rng = np.random.default_rng(5)
    q0 = _random_q(hand, rng)
    rows = rng.choice(len(glove.ids), size=60, replace=False)
    link, P = glove.link[rows], glove.p_link_m[rows]
    J = points_jacobian(kin.linearise(q0).J, link, P)
    h = 1e-6
    for v in range(hand.model.nv):
        dq = np.zeros(hand.model.nv)
        dq[v] = h
        fd = (
            points_world(kin.poses(q0, dq), link, P) - points_world(kin.poses(q0, -dq), link, P)
        ) / (2 * h)
        np.testing.assert_allclose(J[:, :, v], fd, atol=1e-7)


def test_exact_dots_recover_the_pose_without_a_prior(hand, glove, fitter):
    rng = np.random.default_rng(6)
    for _ in range(3):
        q = _random_q(hand, rng, margin=0.05)
        ids, xyz = _rigid_dots(fitter, glove, q)
        res = fitter.fit(ids, xyz)
        assert res.status == "ok", res.message
        assert np.max(np.abs(np.degrees(res.q[7:] - q[7:]))) < 0.02
        np.testing.assert_allclose(res.q[:3], q[:3], atol=2e-5)
        np.testing.assert_allclose(
            res.T_cam_wrist[:3, :3], pin.Quaternion(q[3:7]).matrix(), atol=1e-4
        )
        assert np.max(res.residuals_m) < 1e-5
        assert not res.outlier.any()
        assert res.q.shape == (27,) and res.joint_names == hand.joint_names


def test_joint_limits_are_respected(hand, glove, fitter):
    angles = np.zeros(20)
    pip = hand.q_index("index_pip") - 7
    angles[pip] = hand.upper[pip] + math.radians(25.0)  # the dots ask for too much flexion
    q = hand.configuration(angles, p_world_wrist_m=np.array([0.0, 0.0, 0.4]))
    ids, xyz = _rigid_dots(fitter, glove, q, visible_only=False)
    res = fitter.fit(ids, xyz, q_init=hand.configuration(p_world_wrist_m=np.array([0, 0, 0.4])))
    assert np.all(res.q[7:] >= hand.lower) and np.all(res.q[7:] <= hand.upper)
    assert res.q[7 + pip] == pytest.approx(hand.upper[pip], abs=1e-9)


@pytest.mark.parametrize("n", [0, 1, 5])
def test_too_few_dots_give_a_status_not_an_exception(hand, glove, fitter, n):
    ids, xyz = _rigid_dots(fitter, glove, hand.neutral_q())
    res = fitter.fit(ids[:n], xyz[:n])
    assert res.status == "not_enough_dots"
    assert str(n) in res.message
    assert np.all(np.isnan(res.q))
    with pytest.raises(NoSolutionFound) as err:
        res.raise_for_status()
    assert err.value.result is res


def test_too_few_dots_with_a_start_return_the_start(hand, fitter):
    q0 = hand.neutral_q()
    res = fitter.fit(np.zeros(0, dtype=int), np.zeros((0, 3)), q_init=q0)
    assert res.status == "not_enough_dots"
    np.testing.assert_array_equal(res.q, q0)


def test_nan_input_is_rejected_clearly(hand, glove, fitter):
    ids, xyz = _rigid_dots(fitter, glove, hand.neutral_q())
    xyz = xyz.copy()
    xyz[3, 1] = np.nan
    with pytest.raises(FitError, match="NaN"):
        fitter.fit(ids, xyz)


def test_bad_shapes_and_unknown_ids_are_rejected(fitter):
    with pytest.raises(FitError, match=r"\(N, 3\)"):
        fitter.fit(np.arange(4), np.zeros((4, 2)))
    with pytest.raises(FitError, match="match"):
        fitter.fit(np.arange(3), np.zeros((4, 3)))
    with pytest.raises(FitError, match="start configuration"):
        fitter.fit(np.arange(7), np.zeros((7, 3)), q_init=np.zeros(27))  # zero quaternion
    with pytest.raises(FitError, match="not on the glove"):
        fitter.fit(np.array([0, 1, 2, 99999, 4, 5, 6]), np.zeros((7, 3)))


def test_options_are_validated():
    with pytest.raises(FitError, match="loss"):
        FitOptions(loss="tukey")
    with pytest.raises(FitError, match="sigma_m"):
        FitOptions(sigma_m=-1.0)
    with pytest.raises(FitError, match="information"):
        KalmanPrior(np.zeros(27), np.eye(3))


def test_robust_loss_rejects_gross_outliers(hand, glove):
    rng = np.random.default_rng(7)
    q = _random_q(hand, rng, margin=0.1)
    base = HandFitter(hand, glove)
    ids, xyz = _rigid_dots(base, glove, q)
    xyz = xyz.copy()
    # Ten fingertip dots mislabelled: their targets sit 4-8 cm away, all to one side.
    tips = np.flatnonzero(np.isin(glove.link[base.rows(ids)], [3, 6, 9, 12, 15]))[:10]
    xyz[tips] += np.array([0.05, 0.03, 0.0]) * rng.uniform(1.0, 1.6, size=(len(tips), 1))
    start = hand.clamp(pin.integrate(hand.model, q, rng.normal(scale=0.03, size=26)))
    robust = base.fit(ids, xyz, q_init=start)
    plain = HandFitter(hand, glove, FitOptions(loss="l2")).fit(ids, xyz, q_init=start)
    tip_err = np.linalg.norm(hand.tip_positions(robust.q) - hand.tip_positions(q), axis=1)
    plain_err = np.linalg.norm(hand.tip_positions(plain.q) - hand.tip_positions(q), axis=1)
    assert robust.ok
    assert set(np.flatnonzero(robust.outlier)) == set(tips)
    assert tip_err.max() < 1e-3
    assert plain_err.max() > 5 * tip_err.max() + 2e-3  # the test's outliers do matter


def test_implausible_fit_is_flagged(hand, glove, fitter):
    rng = np.random.default_rng(8)
    ids, xyz = _rigid_dots(fitter, glove, _random_q(hand, rng))
    res = fitter.fit(ids, rng.permutation(xyz))  # every label wrong
    assert res.status in ("implausible", "failed")
    assert res.message


def _moving_q(hand, t):
    """A hand translating at 0.2 m/s while the index flexes at 1 rad/s."""
    angles = np.full(20, 0.2)
    angles[hand.q_index("index_pip") - 7] = 0.2 + 1.0 * t
    p = np.array([0.2 * t - 0.05, 0.0, 0.4])
    return hand.configuration(
        angles, R_world_wrist=pin.exp3(np.array([0.3, 2.8, 0.2])), p_world_wrist_m=p
    )


def test_kalman_predicts_through_a_missing_frame(hand, glove):
    tracker = HandTracker(hand, glove, options=TrackerOptions())
    dt = 1 / 30
    statuses = []
    for i in range(8):
        q = _moving_q(hand, i * dt)
        ids, xyz = _rigid_dots(tracker.fitter, glove, q)
        if i == 6:
            ids, xyz = ids[:0], xyz[:0]
        res = tracker.step(ids, xyz, dt)
        statuses.append(res.status)
        if i == 6:
            # Constant-velocity extrapolation of a constant-velocity motion.
            np.testing.assert_allclose(res.q[:3], q[:3], atol=1e-3)
            pip = hand.q_index("index_pip")
            assert abs(res.q[pip] - q[pip]) < math.radians(1.0)
    assert statuses == ["ok"] * 6 + ["predicted", "ok"]
    assert tracker.tracking
    # peek() predicts without consuming: the same answer twice, a larger spread further out.
    q1, cov1 = tracker.peek(dt)
    q1b, _ = tracker.peek(dt)
    _, cov2 = tracker.peek(2 * dt)
    np.testing.assert_array_equal(q1, q1b)
    np.testing.assert_allclose(q1[:3], _moving_q(hand, 8 * dt)[:3], atol=1e-3)
    assert cov1.shape == (26, 26) and np.all(np.diag(cov2) > np.diag(cov1))


def test_tracker_drops_the_track_after_too_many_missing_frames(hand, glove):
    tracker = HandTracker(hand, glove, options=TrackerOptions(max_predicted_frames=2))
    ids, xyz = _rigid_dots(tracker.fitter, glove, _moving_q(hand, 0.0))
    assert tracker.step(ids, xyz, 1 / 30).ok
    empty = (ids[:0], xyz[:0])
    assert [tracker.step(*empty, 1 / 30).status for _ in range(3)] == [
        "predicted",
        "predicted",
        "not_enough_dots",
    ]
    assert not tracker.tracking
    assert tracker.peek(1 / 30) is None
    with pytest.raises(FitError, match="dt"):
        tracker.step(ids, xyz, 0.0)


def test_dip_pip_coupling_helps_only_where_the_distal_dots_are_missing(hand, glove, fitter):
    """The optional soft DIP ≈ 2/3 PIP prior (method.md §7) decides an unseen distal joint."""
    rng = np.random.default_rng(11)
    coupled = HandFitter(hand, glove, FitOptions(dip_pip_sigma_rad=math.radians(10.0)))
    angles = {
        f"{f}_{j}": math.radians(v)
        for f in ("index", "middle", "ring", "little")
        for j, v in (("mcp_flex", 30.0), ("pip", 75.0), ("dip", 50.0))
    }
    q = hand.configuration(
        angles,
        R_world_wrist=pin.exp3(rng.normal(scale=0.3, size=3)),
        p_world_wrist_m=[0.0, 0.0, 0.4],
    )
    ids, xyz = _rigid_dots(fitter, glove, q, visible_only=False)
    on_distal = np.isin(
        glove.link_names[ids], [f"{f}_distal" for f in ("index", "middle", "ring", "little")]
    )
    keep = ~on_distal  # the fingertips are hidden: DIP is not observed
    dip = [hand.q_index(f"{f}_dip") for f in ("index", "middle", "ring", "little")]
    free = fitter.fit(ids[keep], xyz[keep])
    prior = coupled.fit(ids[keep], xyz[keep])
    assert free.ok and prior.ok
    err_free = np.abs(free.q[dip] - q[dip]).mean()
    err_prior = np.abs(prior.q[dip] - q[dip]).mean()
    assert err_prior < 0.5 * err_free
    # It is soft, not a constraint: with every dot seen, a straight DIP under a 75° PIP (50°
    # off the coupling) comes back within 8°, a hard coupling would be 50° off; the bias
    # is why the coupling is off by default.
    q_straight = q.copy()
    q_straight[dip] = 0.0
    ids, xyz = _rigid_dots(fitter, glove, q_straight, visible_only=False)
    full = coupled.fit(ids, xyz)
    bias = np.degrees(np.abs(full.q[dip] - q_straight[dip]))
    assert 0.5 < bias.max() < 8.0
    assert np.degrees(np.abs(fitter.fit(ids, xyz).q[dip] - q_straight[dip])).max() < 0.5


def test_a_gated_dip_pip_coupling_bends_only_the_distal_joints_its_dots_leave_open(
    hand, glove, fitter
):
    """``dip_pip_max_distal_dots``: the coupling acts on a finger with few distal dots only,
    so a seen distal joint keeps its own angle, however far from the coupling."""
    gated = HandFitter(
        hand, glove, FitOptions(dip_pip_sigma_rad=math.radians(10.0), dip_pip_max_distal_dots=2)
    )
    fingers = ("index", "middle", "ring", "little")
    dip = [hand.q_index(f"{f}_dip") for f in fingers]
    # a curled hand whose DIPs are at ⅔ PIP, the distal phalanges hidden, the fit started
    # with the DIPs drifted open (as a track that lost them): the coupling brings them back
    angles = {
        f"{f}_{j}": math.radians(v)
        for f in fingers
        for j, v in (("mcp_flex", 40.0), ("pip", 90.0), ("dip", 60.0))
    }
    q = hand.configuration(angles, p_world_wrist_m=[0.0, 0.0, 0.4])
    ids, xyz = _rigid_dots(fitter, glove, q, visible_only=False)
    keep = ~np.isin(glove.link_names[ids], [f"{f}_distal" for f in fingers])
    q0 = q.copy()
    q0[dip] = math.radians(10.0)
    free = fitter.fit(ids[keep], xyz[keep], q_init=q0)
    got = gated.fit(ids[keep], xyz[keep], q_init=q0)
    assert free.ok and got.ok
    assert np.degrees(np.abs(free.q[dip] - q[dip])).min() > 30.0  # nothing moves them
    assert np.degrees(np.abs(got.q[dip] - q[dip])).max() < 2.0
    # an open hand, a DIP bent 40° under a straight PIP, every dot seen: not straightened
    q_bent = hand.configuration({"index_dip": math.radians(40.0)}, p_world_wrist_m=[0.0, 0.0, 0.4])
    ids, xyz = _rigid_dots(fitter, glove, q_bent, visible_only=False)
    assert np.degrees(abs(gated.fit(ids, xyz).q[dip[0]] - q_bent[dip[0]])) < 0.5
    # an open hand whose distal dots are hidden: the coupling holds its DIPs straight
    q_open = hand.configuration({}, p_world_wrist_m=[0.0, 0.0, 0.4])
    ids, xyz = _rigid_dots(fitter, glove, q_open, visible_only=False)
    keep = ~np.isin(glove.link_names[ids], [f"{f}_distal" for f in fingers])
    assert np.degrees(np.abs(gated.fit(ids[keep], xyz[keep]).q[dip])).max() < 2.0
    with pytest.raises(FitError, match="dip_pip_max_distal_dots"):
        FitOptions(dip_pip_sigma_rad=0.3, dip_pip_max_distal_dots=-1)
    with pytest.raises(FitError, match="dip_pip_sigma_rad"):
        FitOptions(dip_pip_sigma_rad=0.0)
