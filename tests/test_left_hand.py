"""The left hand: the right hand mirrored (kinematics, limits, skin, skinning), and its files."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handmodel import SKIN_LINKS, TIP_FRAMES, HandModelError, HandSurface, build_urdf, load_hand
from handmodel.hand import MIRROR, mirror_configuration
from handmodel.model import default_urdf

FRAMES = (*SKIN_LINKS, *TIP_FRAMES)


@pytest.fixture(scope="module")
def left():
    return load_hand(side="left")


def _random_q(hand, rng):
    angles = rng.uniform(hand.lower, hand.upper)
    R = pin.Quaternion(*rng.normal(size=4)).normalized().matrix()
    return hand.configuration(angles, R_world_wrist=R, p_world_wrist_m=rng.normal(size=3))


def _frames(hand, q):
    data = hand.model.createData()
    pin.framesForwardKinematics(hand.model, data, q)
    return [data.oMf[hand.model.getFrameId(f)] for f in FRAMES]


def test_committed_left_urdf_is_what_the_generator_writes(left):
    assert default_urdf("left").read_text(encoding="utf-8") == build_urdf(side="left")
    assert 'robot name="dotglove_left_hand"' in build_urdf(side="left")
    assert left.side == "left"
    assert load_hand().side == "right"


def test_the_file_decides_the_side():
    assert load_hand(default_urdf("left")).side == "left"
    with pytest.raises(HandModelError, match="is a left hand, not a right one"):
        load_hand(default_urdf("left"), side="right")
    with pytest.raises(HandModelError, match="hand side must be one of right, left"):
        load_hand(side="both")


def test_same_joints_and_limits(hand, left):
    assert left.joint_names == hand.joint_names
    np.testing.assert_array_equal(left.lower, hand.lower)
    np.testing.assert_array_equal(left.upper, hand.upper)
    # The thumb sits on the other side of the wrist frame's x.
    assert hand.tip_positions(hand.rest_q())[0, 0] > 0 > left.tip_positions(left.rest_q())[0, 0]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), plane=st.sampled_from(["x", "y", "oblique"]))
def test_a_mirrored_pose_gives_mirrored_points(hand, left, seed, plane):
    """Pinocchio's FK of both hands: every frame of the left lies at the mirror image."""
    rng = np.random.default_rng(seed)
    if plane == "x":
        Mw = MIRROR
    elif plane == "y":
        Mw = np.diag([1.0, -1.0, 1.0])
    else:  # a reflection in a random plane through the origin
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        Mw = np.eye(3) - 2.0 * np.outer(n, n)
    q = _random_q(hand, rng)
    q_left = mirror_configuration(q, Mw)
    left.check_q(q_left)  # same angles: within the same limits
    pairs = zip(FRAMES, _frames(hand, q), _frames(left, q_left), strict=True)
    for f, Tr, Tl in pairs:
        np.testing.assert_allclose(Tl.translation, Mw @ Tr.translation, atol=1e-12, err_msg=f)
        np.testing.assert_allclose(Tl.rotation, Mw @ Tr.rotation @ MIRROR, atol=1e-12, err_msg=f)
    # Its own inverse, and the other way round (left to right).
    np.testing.assert_allclose(mirror_configuration(q_left, Mw), q, atol=1e-12)


def test_mirror_configuration_refuses_a_rotation(hand):
    with pytest.raises(HandModelError, match="reflection"):
        mirror_configuration(hand.rest_q(), np.eye(3))


def test_flexion_still_curls_toward_the_palm(left):
    """Positive flexion moves the index tip toward +z (palmar), abduction toward the thumb."""
    rest = left.tip_positions(left.rest_q())[1]
    flexed = left.tip_positions(left.configuration({"index_mcp_flex": 0.5}))[1]
    abducted = left.tip_positions(left.configuration({"index_mcp_abd": 0.3}))[1]
    assert flexed[2] > rest[2] + 0.02
    thumb_x = left.tip_positions(left.rest_q())[0, 0]
    assert np.sign(abducted[0] - rest[0]) == np.sign(thumb_x)


def test_left_skin_is_the_mirrored_right_skin():
    right, left = HandSurface(), HandSurface(side="left")
    mr, ml = right.mesh(), left.mesh()
    np.testing.assert_array_equal(ml.vertices_m, mr.vertices_m * [-1.0, 1.0, 1.0])
    np.testing.assert_array_equal(ml.normals, mr.normals * [-1.0, 1.0, 1.0])
    np.testing.assert_array_equal(ml.weights, mr.weights)
    v, f = ml.vertices_m, ml.faces
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.mean(np.sum(face_n * ml.normals[f[:, 0]], axis=1) > 0) > 0.999  # outward
    sr = right.sample(2000, np.random.default_rng(4))
    sl = left.sample(2000, np.random.default_rng(4))
    np.testing.assert_array_equal(sl.p_wrist_m, sr.p_wrist_m * [-1.0, 1.0, 1.0])
    np.testing.assert_array_equal(sl.link, sr.link)
    np.testing.assert_array_equal(sl.weights, sr.weights)
    assert left.surface_error(sl.p_wrist_m).max() < 1e-6
    box = np.random.default_rng(7).uniform([-0.08, -0.02, -0.03], [0.08, 0.2, 0.03], (4000, 3))
    inside = left.contains(box)
    assert 0.05 < inside.mean() < 0.5
    np.testing.assert_array_equal(inside, right.contains(box * [-1.0, 1.0, 1.0]))
    inner = sl.p_wrist_m - 0.001 * sl.normal_wrist
    assert left.contains(inner).mean() > 0.95 > right.contains(inner).mean()


def test_left_skin_follows_the_left_links(left):
    """A skin point rides its link: at the mirrored pose it lies at the mirrored place."""
    hand = load_hand()
    s = HandSurface(side="left").sample(500, np.random.default_rng(5))
    rng = np.random.default_rng(6)
    q = _random_q(hand, rng)
    q_left = mirror_configuration(q, MIRROR)

    def posed(h, qq, p):
        T0 = h.placements(h.rest_q())
        T = h.placements(qq)
        out = np.empty_like(p)
        for k, name in enumerate(SKIN_LINKS):
            sel = s.link == k
            local = (p[sel] - T0[name].translation) @ T0[name].rotation
            out[sel] = local @ T[name].rotation.T + T[name].translation
        return out

    right_points = s.p_wrist_m * [-1.0, 1.0, 1.0]
    np.testing.assert_allclose(
        posed(left, q_left, s.p_wrist_m), posed(hand, q, right_points) @ MIRROR, atol=1e-12
    )


def test_left_panels_are_the_right_panels_mirrored():
    from handmodel.panels import PANELS, flatten, panel_outline, unflatten

    right, left = HandSurface(), HandSurface(side="left")
    p = right.sample(600, np.random.default_rng(8)).p_wrist_m
    fr, fl = flatten(right, p), flatten(left, p * [-1.0, 1.0, 1.0])
    np.testing.assert_array_equal(fl.panel, fr.panel)
    np.testing.assert_allclose(fl.xy_m, fr.xy_m * [-1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(unflatten(left, fl), p * [-1.0, 1.0, 1.0], atol=1e-9)

    def rows(a):  # an outline as a set of points (a mirror reverses its direction)
        return a[np.lexsort(np.round(a, 6).T[::-1])]

    for name in PANELS:
        np.testing.assert_allclose(
            rows(panel_outline(left, name)),
            rows(panel_outline(right, name) * [-1.0, 1.0]),
            atol=1e-8,
        )


def test_openxr_joints_of_the_left_hand_are_mirrored(hand, left):
    """Both hands' OpenXR joints: mirrored positions, right-handed frames (X = Y × Z)."""
    from dotglove.xrhand import XrHandMapper

    q = _random_q(hand, np.random.default_rng(9))
    jr = XrHandMapper(hand).joints(q)
    jl = XrHandMapper(left).joints(mirror_configuration(q, MIRROR))
    # R_XR_CV (diag(1, -1, -1)) commutes with the mirror in x.
    np.testing.assert_allclose(jl.position_m, jr.position_m * [-1.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(jl.radius_m, jr.radius_m)
    for a, b in zip(jl.orientation_xyzw, jr.orientation_xyzw, strict=True):
        Rl = pin.Quaternion(a[3], *a[:3]).toRotationMatrix()
        Rr = pin.Quaternion(b[3], *b[:3]).toRotationMatrix()
        np.testing.assert_allclose(Rl, MIRROR @ Rr @ MIRROR, atol=1e-9)
