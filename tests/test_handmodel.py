"""The hand model: kinematics against the published figures, limits, sizes and errors."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from handmodel import (
    DIGITS,
    JOINT_LIMITS,
    HandDimensions,
    HandModelError,
    HandSurface,
    build_urdf,
    load_hand,
)
from handmodel.hand import BUCHHOLZ, digit_links, finger_joint_names, thumb_cmc_abd_axis
from handmodel.model import DEFAULT_URDF


def random_q(hand, rng):
    angles = rng.uniform(hand.lower, hand.upper)
    R = pin.Quaternion(*rng.normal(size=4)).normalized().matrix()
    return hand.configuration(angles, R_world_wrist=R, p_world_wrist_m=rng.normal(size=3))


def joint_centres(hand, q, digit):
    """World positions of a digit's joints, base to tip."""
    data = hand.model.createData()
    pin.framesForwardKinematics(hand.model, data, q)
    names = finger_joint_names(digit)[1:]  # the flexion joints sit at the joint centres
    pts = [data.oMi[hand.model.getJointId(j)].translation for j in names]
    pts.append(data.oMf[hand.frame_id(f"{digit}_tip")].translation)
    return np.array(pts)


def test_dof_and_names(hand):
    assert hand.nq == 27
    assert hand.nv == 26
    assert set(hand.joint_names) == set(JOINT_LIMITS)
    assert hand.model.names[1] == "wrist"


@pytest.mark.parametrize("digit", DIGITS)
def test_segment_lengths_match_buchholz(hand, digit):
    rng = np.random.default_rng(1)
    coeffs = BUCHHOLZ[digit] if digit == "thumb" else BUCHHOLZ[digit][1:]
    expected = np.array(coeffs) * hand.dims.length_m
    for q in (hand.rest_q(), random_q(hand, rng), random_q(hand, rng)):
        pts = joint_centres(hand, q, digit)
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        np.testing.assert_allclose(lengths, expected, atol=1e-9)


def test_other_hand_length_scales_the_model():
    small = load_hand(dims=HandDimensions(length_m=0.170, breadth_m=0.0883))
    big = load_hand()
    ratio = 0.170 / 0.1933
    for digit in DIGITS:
        a = joint_centres(small, small.rest_q(), digit)
        b = joint_centres(big, big.rest_q(), digit)
        la = np.linalg.norm(np.diff(a, axis=0), axis=1)
        lb = np.linalg.norm(np.diff(b, axis=0), axis=1)
        np.testing.assert_allclose(la, lb * ratio, rtol=1e-9)
    # Wrist to middle fingertip scales with length (breadth unchanged keeps x and z).
    tip_s = small.tip_positions(small.rest_q())[DIGITS.index("middle")]
    tip_b = big.tip_positions(big.rest_q())[DIGITS.index("middle")]
    assert tip_s[1] == pytest.approx(tip_b[1] * ratio, rel=1e-9)
    assert tip_s[0] == pytest.approx(tip_b[0], rel=1e-9)


def test_middle_finger_reaches_about_hand_length(hand):
    tip = hand.tip_positions(hand.rest_q())[DIGITS.index("middle")]
    # The wrist centre lies a little proximal of the wrist crease.
    assert 0.9 * hand.dims.length_m < tip[1] < 1.02 * hand.dims.length_m


def test_model_limits_are_the_documented_ones(hand):
    for name, (lo, hi) in JOINT_LIMITS.items():
        i = hand.q_index(name) - 7
        assert hand.lower[i] == pytest.approx(lo)
        assert hand.upper[i] == pytest.approx(hi)
    assert math.degrees(hand.upper[hand.q_index("index_pip") - 7]) == pytest.approx(110.0)


def test_limits_are_enforced(hand):
    q = hand.configuration({"index_pip": math.radians(130.0)})
    with pytest.raises(HandModelError, match=r"index_pip = 130\.00° is outside its range"):
        hand.check_q(q)
    clamped = hand.clamp(q)
    assert clamped[hand.q_index("index_pip")] == pytest.approx(math.radians(110.0))
    hand.check_q(clamped)


def test_reference_poses_are_within_limits(hand):
    hand.check_q(hand.rest_q())
    hand.check_q(hand.neutral_q())
    assert np.all(hand.neutral_q()[7:] >= hand.rest_q()[7:])


def test_flexion_curls_toward_the_palm_and_abduction_toward_the_thumb(hand):
    i = DIGITS.index("index")
    rest = hand.tip_positions(hand.rest_q())[i]
    flexed = hand.tip_positions(hand.configuration({"index_mcp_flex": 0.5}))[i]
    abducted = hand.tip_positions(hand.configuration({"index_mcp_abd": 0.2}))[i]
    assert flexed[2] > rest[2] + 0.03  # z is palmar
    assert abducted[0] > rest[0] + 0.01  # x points toward the thumb
    thumb = hand.tip_positions(hand.configuration({"thumb_mcp": 0.6, "thumb_ip": 0.6}))[0]
    assert thumb[0] < hand.tip_positions(hand.rest_q())[0][0]  # across the palm


def test_thumb_cmc_axes_are_81_degrees_apart():
    a = thumb_cmc_abd_axis()
    angle = math.degrees(math.acos(abs(a @ np.array([1.0, 0.0, 0.0]))))
    assert angle == pytest.approx(81.0)


def test_pose_inputs_are_validated(hand):
    with pytest.raises(HandModelError, match="unknown joint 'index_mcp'"):
        hand.configuration({"index_mcp": 0.1})
    with pytest.raises(HandModelError, match=r"shape \(27,\)"):
        hand.check_q(np.zeros(26))
    q = hand.rest_q()
    q[8] = np.nan
    with pytest.raises(HandModelError, match="NaN"):
        hand.check_q(q)
    q = hand.rest_q()
    q[6] = 2.0
    with pytest.raises(HandModelError, match="unit length"):
        hand.check_q(q)
    with pytest.raises(HandModelError, match="unknown frame"):
        hand.frame_id("index_nail")
    with pytest.raises(HandModelError, match="rotation"):
        hand.configuration(R_world_wrist=np.ones((3, 3)))


def test_bad_hand_sizes_are_refused():
    with pytest.raises(HandModelError, match=r"length_m must be a number in \[0.1, 0.3\]"):
        HandDimensions(length_m=1.9)
    with pytest.raises(HandModelError, match="breadth_m"):
        HandDimensions(breadth_m=float("nan"))


def test_bad_model_files_give_clear_errors(tmp_path):
    with pytest.raises(HandModelError, match="does not exist"):
        load_hand(tmp_path / "missing.urdf")
    junk = tmp_path / "junk.urdf"
    junk.write_text("<robot name='x'><link", encoding="utf-8")
    with pytest.raises(HandModelError, match="not a valid URDF"):
        load_hand(junk)
    other = tmp_path / "other.urdf"
    other.write_text(
        '<robot name="arm"><link name="a"/><link name="b"/><joint name="elbow" '
        'type="revolute"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>',
        encoding="utf-8",
    )
    with pytest.raises(HandModelError, match="not a dotglove hand: missing joints"):
        load_hand(other)


def test_committed_urdf_is_what_the_generator_writes():
    assert DEFAULT_URDF.read_text(encoding="utf-8") == build_urdf()


def test_geometry_is_loaded(hand):
    assert len(hand.visual.geometryObjects) == len(hand.collision.geometryObjects) > 40
    parents = {hand.model.frames[g.parentFrame].name for g in hand.visual.geometryObjects}
    assert "palm" in parents
    assert {lk for d in DIGITS for lk in digit_links(d)} <= parents


def test_skin_mesh_is_closed_outward_and_weighted():
    mesh = HandSurface().mesh()
    v, f = mesh.vertices_m, mesh.faces
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.mean(np.sum(face_n * mesh.normals[f[:, 0]], axis=1) > 0) > 0.999
    np.testing.assert_allclose(mesh.weights.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-9)
    # A joint's band blends two links; far from joints a vertex follows one link.
    assert np.any((mesh.weights > 0.3).sum(axis=1) == 2)
    assert np.mean(mesh.weights.max(axis=1) == 1.0) > 0.5
