"""Skinning of dots and mesh, and the motion library."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from capture import StereoRig, TakeError
from handmodel import HandSurface
from synth.motions import MOTIONS, POSES, motion_q
from synth.skin import skin_dots, skin_mesh_vertices


@pytest.fixture(scope="module")
def mesh(hand):
    return HandSurface(hand.dims).mesh()


def test_rest_pose_gives_rest_positions(hand, glove):
    xyz, n = skin_dots(hand, glove, hand.rest_q())
    np.testing.assert_allclose(xyz, glove.p_rest_m, atol=1e-9)
    np.testing.assert_allclose(n, glove.n_rest, atol=1e-6)


def test_wrist_motion_moves_dots_rigidly(hand, glove):
    R = Rotation.from_rotvec([0.3, -1.2, 0.5]).as_matrix()
    p = np.array([0.02, -0.03, 0.4])
    q0 = hand.neutral_q()
    q1 = q0.copy()
    q1[:7] = hand.configuration(R_world_wrist=R, p_world_wrist_m=p)[:7]
    a, na = skin_dots(hand, glove, q0)
    b, nb = skin_dots(hand, glove, q1)
    np.testing.assert_allclose(b, a @ R.T + p, atol=1e-9)
    np.testing.assert_allclose(nb, na @ R.T, atol=1e-9)


def test_fist_stretches_skin_across_joints_only(hand, glove):
    fist = hand.configuration({k: math.radians(v) for k, v in POSES["fist"].items()})
    a, _ = skin_dots(hand, glove, hand.rest_q())
    b, n = skin_dots(hand, glove, fist)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    pairs = cKDTree(a).query_pairs(0.020, output_type="ndarray")
    d0 = np.linalg.norm(a[pairs[:, 0]] - a[pairs[:, 1]], axis=1)
    d1 = np.linalg.norm(b[pairs[:, 0]] - b[pairs[:, 1]], axis=1)
    change = np.abs(d1 / d0 - 1.0)
    rigid = np.max(glove.weights, axis=1) > 1 - 1e-12
    same = (glove.link[pairs[:, 0]] == glove.link[pairs[:, 1]]) & rigid[pairs].all(axis=1)
    assert same.sum() > 100
    np.testing.assert_allclose(change[same], 0.0, atol=1e-9)  # one bone: rigid
    assert change.max() > 0.10  # across a joint the glove stretches or folds


def test_mesh_and_dots_skin_alike(hand, glove, mesh):
    q = motion_q("fist", 20, fps=30.0)[-8]  # mid-way through closing
    v, vn = skin_mesh_vertices(hand, mesh, q)
    d, _ = skin_dots(hand, glove, q)
    assert v.shape == mesh.vertices_m.shape and vn.shape == v.shape
    # Each dot keeps its offset from its nearest rest-pose vertex: both skin alike.
    _, j = cKDTree(mesh.vertices_m).query(glove.p_rest_m)
    off_rest = np.linalg.norm(glove.p_rest_m - mesh.vertices_m[j], axis=1)
    off_now = np.linalg.norm(d - v[j], axis=1)
    assert np.abs(off_now - off_rest).max() < 0.001


@pytest.mark.parametrize("name", MOTIONS)
def test_motion_within_limits_in_view_and_realistic(name, hand):
    fps = 30.0
    Q = motion_q(name, 120, fps=fps, seed=3, hand=hand)
    assert Q.shape == (120, hand.nq)
    for q in Q:
        hand.check_q(q)
    rig = StereoRig.default()
    w, h = rig.image_size
    pts = np.concatenate([np.vstack([hand.tip_positions(q), q[None, :3]]) for q in Q[::10]])
    assert np.all((pts[:, 2] > 0.25) & (pts[:, 2] < 0.55))
    for cam in ("left", "right"):
        uv = rig.project(pts, cam)
        assert np.all((uv >= 0) & (uv < [w, h]))
    speed_deg_s = np.degrees(np.abs(np.diff(Q[:, 7:], axis=0))).max() * fps
    assert speed_deg_s < 800.0
    assert np.linalg.norm(np.diff(Q[:, :3], axis=0), axis=1).max() * fps < 1.0  # < 1 m/s


def test_motion_seed_and_rate():
    np.testing.assert_array_equal(motion_q("random", 30, seed=4), motion_q("random", 30, seed=4))
    assert not np.allclose(motion_q("random", 30, seed=4), motion_q("random", 30, seed=5))
    # The same motion at 60 Hz passes through the 30 Hz samples.
    np.testing.assert_allclose(motion_q("fist", 60, fps=60.0)[::2], motion_q("fist", 30), atol=1e-9)


def test_fist_motion_closes(hand):
    Q = motion_q("fist", 30, fps=30.0, hand=hand)
    flex = Q[:, 7 + hand.joint_names.index("middle_pip")]
    assert flex.min() < 0.01 and flex.max() > math.radians(90)


@pytest.mark.parametrize(
    ("args", "match"),
    [(("juggle", 10), "unknown motion"), (("fist", 0), "n_frames"), (("fist", 2.5), "n_frames")],
)
def test_motion_errors(args, match):
    with pytest.raises(TakeError, match=match):
        motion_q(*args)
    with pytest.raises(TakeError, match="fps"):
        motion_q("fist", 3, fps=-1.0)
