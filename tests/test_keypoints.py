"""The 21-keypoint convention (MediaPipe / OpenPose): order, positions from FK, stereo
triangulation of pixel pairs, and the ``track --keypoints21`` export."""

from __future__ import annotations

import json

import numpy as np
import pytest

from capture.rig import StereoRig
from dotglove.cli import main
from dotglove.formats import PoseRecord, PosesWriter, ResultFileError, read_poses
from dotglove.keypoints import (
    KEYPOINT21_FRAMES,
    KEYPOINT21_NAMES,
    TIP_KEYPOINTS,
    keypoint_placements,
    keypoints21,
    keypoints21_header,
    triangulate_pixels,
)
from handmodel import DIGITS, TIP_FRAMES, DotGloveError
from synth.motions import motion_q

# MediaPipe's HandLandmark enum, written out from its documentation (0 ... 20).
MEDIAPIPE_ORDER = """WRIST THUMB_CMC THUMB_MCP THUMB_IP THUMB_TIP INDEX_FINGER_MCP
INDEX_FINGER_PIP INDEX_FINGER_DIP INDEX_FINGER_TIP MIDDLE_FINGER_MCP MIDDLE_FINGER_PIP
MIDDLE_FINGER_DIP MIDDLE_FINGER_TIP RING_FINGER_MCP RING_FINGER_PIP RING_FINGER_DIP
RING_FINGER_TIP PINKY_MCP PINKY_PIP PINKY_DIP PINKY_TIP""".split()


def _random_q(hand, rng, n):
    qs = []
    for _ in range(n):
        q = hand.configuration(rng.uniform(hand.lower, hand.upper))
        axis = rng.normal(size=3)
        quat = np.r_[np.sin(0.7) * axis / np.linalg.norm(axis), np.cos(0.7)]
        q[:3], q[3:7] = rng.uniform(-0.1, 0.1, 3) + np.array([0, 0, 0.4]), quat
        qs.append(q)
    return qs


def test_order_is_mediapipes_and_frames_follow_it():
    assert list(KEYPOINT21_NAMES) == MEDIAPIPE_ORDER
    assert len(KEYPOINT21_FRAMES) == 21 and len(set(KEYPOINT21_FRAMES)) == 21
    assert tuple(KEYPOINT21_FRAMES[i] for i in TIP_KEYPOINTS) == TIP_FRAMES
    assert KEYPOINT21_FRAMES[0] == "wrist"
    mp_digit = {"THUMB": "thumb", "INDEX": "index", "MIDDLE": "middle", "RING": "ring"}
    mp_digit["PINKY"] = "little"
    for name, frame in zip(KEYPOINT21_NAMES[1:], KEYPOINT21_FRAMES[1:], strict=True):
        assert frame.startswith(mp_digit[name.split("_")[0]] + "_"), (name, frame)
        joint = name.rsplit("_", 1)[1].lower()
        assert frame.split("_")[1] == joint, (name, frame)


def test_positions_from_fk(hand):
    rng = np.random.default_rng(3)
    for q in _random_q(hand, rng, 8):
        kp = keypoints21(hand, q)
        assert kp.shape == (21, 3)
        np.testing.assert_allclose(kp[list(TIP_KEYPOINTS)], hand.tip_positions(q), atol=1e-12)
        np.testing.assert_allclose(kp[0], q[:3], atol=1e-12)  # the wrist joint centre
        # Consecutive keypoints of a digit are its bones: their lengths, in any pose.
        for d, digit in enumerate(DIGITS):
            chain = kp[[1 + 4 * d, 2 + 4 * d, 3 + 4 * d, 4 + 4 * d]]
            bones = np.linalg.norm(np.diff(chain, axis=0), axis=1)
            np.testing.assert_allclose(bones, hand.dims.phalanx_lengths(digit), atol=1e-9)
        # The MCP and CMC keypoints ride on the palm: fixed in the wrist frame.
        xyz, R = keypoint_placements(hand, q)
        wrist_R = R[0]
        for d, digit in enumerate(DIGITS):
            in_wrist = wrist_R.T @ (xyz[1 + 4 * d] - xyz[0])
            np.testing.assert_allclose(in_wrist, hand.dims.base_position(digit), atol=1e-9)
        np.testing.assert_allclose(
            np.einsum("kij,kil->kjl", R, R), np.tile(np.eye(3), (21, 1, 1)), atol=1e-9
        )
    assert keypoints21(hand, None) is None


def test_tip_frame_y_axis_runs_along_the_distal_bone(hand):
    q = motion_q("fist", 30, hand=hand)[20]
    xyz, R = keypoint_placements(hand, q)
    for tip in TIP_KEYPOINTS:
        bone = xyz[tip] - xyz[tip - 1]
        np.testing.assert_allclose(R[tip][:, 1], bone / np.linalg.norm(bone), atol=1e-9)


RIGS = {
    "default": StereoRig.default(),
    "distorted": StereoRig.default().with_distortion(
        [-0.25, 0.08, 0.001, -0.001, 0.0], [-0.2, 0.05, 0.0, 0.0, 0.0]
    ),
    "verged": StereoRig(
        K_left=StereoRig.default().K_left,
        dist_left=np.zeros(5),
        K_right=np.array([[600.0, 0.0, 330.0], [0.0, 605.0, 235.0], [0.0, 0.0, 1.0]]),
        dist_right=np.array([0.05, -0.01, 0.0, 0.0, 0.0]),
        R=np.array(
            [[np.cos(0.1), 0.0, -np.sin(0.1)], [0.0, 1.0, 0.0], [np.sin(0.1), 0.0, np.cos(0.1)]]
        ),
        T=np.array([-0.08, 0.002, 0.004]),
        image_size=(640, 480),
    ),
}


@pytest.mark.parametrize("name", sorted(RIGS))
def test_triangulation_recovers_known_points(name):
    rig = RIGS[name]
    rng = np.random.default_rng(11)
    xyz = rng.uniform([-0.08, -0.06, 0.3], [0.08, 0.06, 0.6], (50, 3))
    got = triangulate_pixels(rig, rig.project(xyz, "left"), rig.project(xyz, "right"))
    np.testing.assert_allclose(got, xyz, atol=1e-7)
    # Half a pixel of disagreement moves a point at 0.5 m by millimetres, not more.
    noisy = triangulate_pixels(
        rig, rig.project(xyz, "left") + np.array([0.5, 0.0]), rig.project(xyz, "right")
    )
    err = np.linalg.norm(noisy - xyz, axis=1)
    assert 0.0 < err.max() < 0.01


def test_triangulation_edge_cases():
    rig = RIGS["default"]
    assert triangulate_pixels(rig, np.zeros((0, 2)), np.zeros((0, 2))).shape == (0, 3)
    uv = rig.project(np.array([[0.0, 0.0, 0.4], [0.01, 0.0, 0.4]]), "left")
    uvr = rig.project(np.array([[0.0, 0.0, 0.4], [0.01, 0.0, 0.4]]), "right")
    uv[1] = np.nan
    got = triangulate_pixels(rig, uv, uvr)
    assert np.all(np.isnan(got[1])) and np.allclose(got[0], [0.0, 0.0, 0.4])
    with pytest.raises(DotGloveError, match="same shape"):
        triangulate_pixels(rig, np.zeros((3, 2)), np.zeros((2, 2)))


def test_poses_writer_keypoints_lines(tmp_path, hand):
    header = {"joint_names": list(hand.joint_names), "keypoints21": keypoints21_header()}
    q = motion_q("pinch", 2, hand=hand)[1]
    path = tmp_path / "poses.jsonl"
    with PosesWriter(path, header) as w:
        w.write(PoseRecord(0, 0.0, "no_hand"))
        w.write(PoseRecord(1, 0.1, "ok", q=q, keypoints21_m=keypoints21(hand, q)))
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert lines[0]["keypoints21"]["names"] == MEDIAPIPE_ORDER
    assert lines[1]["keypoints21_m"] is None
    np.testing.assert_allclose(lines[2]["keypoints21_m"], keypoints21(hand, q), atol=1e-6)
    _, records = read_poses(path)
    assert records[0].keypoints21_m is None and records[1].keypoints21_m.shape == (21, 3)
    with pytest.raises(ResultFileError, match="keypoints21"):
        PosesWriter(path, {"joint_names": list(hand.joint_names)}, resume=True)
    with PosesWriter(path, header, resume=True) as w:  # a resume rewrites what it keeps
        assert w.next_frame == 2
    assert [json.loads(line) for line in path.read_text().splitlines()] == lines


def test_track_keypoints21(tmp_path, hand):
    take = tmp_path / "take"
    assert main(["synth", "--motion", "pinch", "--frames", "4", "--out", str(take), "-q"]) == 0
    out = tmp_path / "out"
    assert main(["track", str(take), "--out", str(out), "--keypoints21", "-q"]) == 0
    lines = [json.loads(line) for line in (out / "poses.jsonl").read_text().splitlines()]
    assert lines[0]["keypoints21"]["frames"] == list(KEYPOINT21_FRAMES)
    npz = np.load(out / "poses.npz")
    assert npz["keypoints21_m"].shape == (4, 21, 3)
    for f, line in enumerate(lines[1:]):
        q = np.asarray(line["q"])
        kp = np.asarray(line["keypoints21_m"])
        np.testing.assert_allclose(kp, keypoints21(hand, q), atol=1e-6)
        np.testing.assert_allclose(kp[list(TIP_KEYPOINTS)], hand.tip_positions(q), atol=1e-6)
        np.testing.assert_allclose(npz["keypoints21_m"][f], kp, atol=1e-6)
    plain = tmp_path / "plain"
    assert main(["track", str(take), "--out", str(plain), "-q"]) == 0
    assert "keypoints21_m" not in (plain / "poses.jsonl").read_text()
    assert "keypoints21_m" not in np.load(plain / "poses.npz").files
