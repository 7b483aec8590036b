"""The pose-free reach test before a cold fit (fitting.reach): sound, and it skips junk."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fitting import HandFitter
from fitting.kinematics import points_world
from fitting.reach import consistent_core, reach_bounds


@pytest.fixture(scope="module")
def fitter(hand, glove):
    return HandFitter(hand, glove)


@pytest.fixture(scope="module")
def reach(hand, glove):
    return reach_bounds(hand, glove.link, glove.p_link_m)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_no_pose_puts_two_dots_farther_apart_than_their_reach(hand, glove, fitter, reach, seed):
    rng = np.random.default_rng(seed)
    # joints anywhere, even beyond their limits: the bound is geometry, not range of motion
    angles = rng.uniform(hand.lower - 0.5, hand.upper + 0.5)
    q = hand.configuration(angles, R_world_wrist=pin.exp3(rng.normal(size=3)))
    xyz = points_world(fitter.kin.poses(q), glove.link, glove.p_link_m)
    r, b = reach
    idx = rng.choice(len(glove), 300, replace=False)
    d = np.linalg.norm(xyz[idx, None] - xyz[None, idx], axis=2)
    bound = r[idx, None] + r[None, idx] + np.linalg.norm(b[idx, None] - b[None, idx], axis=2)
    assert np.all(d <= bound + 1e-9)


def test_the_bound_is_tight_for_a_straight_finger(hand, glove, fitter, reach):
    # flat hand: a fingertip dot is (almost) as far from its MCP as its reach says
    r, b = reach
    tips = np.flatnonzero(glove.link_names == "middle_distal")
    xyz = points_world(fitter.kin.poses(hand.rest_q()), glove.link, glove.p_link_m)
    far = tips[np.argmax(r[tips])]
    assert np.linalg.norm(xyz[far] - b[far]) > 0.9 * r[far]


def test_core_keeps_a_hand_and_drops_scattered_points(hand, glove, fitter, reach):
    rng = np.random.default_rng(4)
    r, b = reach
    q = hand.configuration(rng.uniform(hand.lower, hand.upper), p_world_wrist_m=[0, 0, 0.5])
    xyz = points_world(fitter.kin.poses(q), glove.link, glove.p_link_m)
    idx = rng.choice(len(glove), 40, replace=False)
    noisy = xyz[idx] + rng.normal(scale=0.004, size=(40, 3))
    assert consistent_core(noisy, r[idx], b[idx], 5, 0.024).all()
    # the same labels scattered over a room (a real scene's chance labels)
    room = rng.uniform([-1.0, -0.6, 0.8], [1.0, 0.6, 3.0], size=(40, 3))
    assert consistent_core(room, r[idx], b[idx], 5, 0.024).sum() < 6
    assert consistent_core(np.zeros((0, 3)), r[:0], b[:0], 5, 0.024).shape == (0,)


def test_cold_fit_of_scattered_labels_fails_without_solving(hand, glove, fitter):
    rng = np.random.default_rng(5)
    ids = glove.ids[rng.choice(len(glove), 12, replace=False)]
    room = rng.uniform([-1.0, -0.6, 0.8], [1.0, 0.6, 3.0], size=(12, 3))
    res = fitter.fit(ids, room)
    assert res.status == "failed" and "reach" in res.message and res.iterations == 0
    # with a start, the fit runs as before (the test applies to cold fits only)
    q0 = hand.configuration(p_world_wrist_m=[0.0, 0.0, 1.5])
    assert fitter.fit(ids, room, q_init=q0).iterations > 0


def test_a_minority_of_consistent_labels_is_implausible_without_solving(hand, glove, fitter):
    rng = np.random.default_rng(6)
    q = hand.configuration(p_world_wrist_m=[0.0, 0.0, 0.5])
    xyz = points_world(fitter.kin.poses(q), glove.link, glove.p_link_m)
    idx = rng.choice(len(glove), 40, replace=False)
    good = xyz[idx[:10]]  # 10 right labels, 30 scattered over the room
    room = rng.uniform([-1.0, -0.6, 0.8], [1.0, 0.6, 3.0], size=(30, 3))
    res = fitter.fit(glove.ids[idx], np.vstack([good, room]))
    assert res.status == "implausible" and "outliers" in res.message and res.iterations == 0
    # the same 10 with only 5 scattered: a majority, so the solver runs (and fits them)
    res = fitter.fit(glove.ids[idx[:15]], np.vstack([good, room[:5]]))
    assert res.iterations > 0 and res.ok
