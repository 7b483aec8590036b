"""Stereo rig: defaults, projection, YAML round trip and validation."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from capture import RigError, StereoRig, load_rig, save_rig


def test_default_rig_matches_the_paper_setup():
    rig = StereoRig.default()
    w, _ = rig.image_size
    assert rig.image_size == (640, 480)
    hfov = 2 * math.degrees(math.atan(0.5 * w / rig.K_left[0, 0]))
    assert abs(hfov - 60.0) < 0.5
    assert abs(rig.baseline_m - 0.060) < 1e-9
    np.testing.assert_allclose(rig.centre_m("right"), [0.06, 0.0, 0.0])


def test_projection_pinhole_and_right_camera():
    rig = StereoRig.default()
    p = np.array([[0.01, -0.02, 0.4], [-0.05, 0.03, 0.35]])
    K = rig.K_left
    uv = rig.project(p, "left")
    np.testing.assert_allclose(uv[:, 0], K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2])
    np.testing.assert_allclose(uv[:, 1], K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2])
    pr = p @ rig.R.T + rig.T
    np.testing.assert_allclose(rig.project(p, "right")[:, 0], K[0, 0] * pr[:, 0] / pr[:, 2] + 319.5)


def test_distortion_moves_off_axis_points_only():
    rig = StereoRig.default().with_distortion([-0.2, 0.05, 0, 0, 0], [-0.1, 0, 0, 0, 0])
    p = np.array([[0.0, 0.0, 0.4], [0.15, 0.1, 0.4]])
    a, b = StereoRig.default().project(p), rig.project(p)
    np.testing.assert_allclose(a[0], b[0])
    assert np.linalg.norm(a[1] - b[1]) > 5.0  # barrel distortion pulls it inward


def test_yaml_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    R, _ = cv2.Rodrigues(rng.normal(size=3) * 0.05)
    rig = StereoRig(
        K_left=np.array([[500.0, 0, 320.1], [0, 501.0, 240.2], [0, 0, 1]]),
        dist_left=rng.normal(size=5) * 0.01,
        K_right=np.array([[505.0, 0, 318.0], [0, 504.0, 241.0], [0, 0, 1]]),
        dist_right=rng.normal(size=5) * 0.01,
        R=R,
        T=np.array([-0.061, 0.001, 0.0005]),
        image_size=(640, 480),
    )
    back = load_rig(save_rig(rig, tmp_path / "rig.yaml"))
    for name in ("K_left", "dist_left", "K_right", "dist_right", "R", "T"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rig, name))
    assert back.image_size == rig.image_size


def _write_yaml(path, **overrides):
    rig = StereoRig.default()
    values = {
        "K1": rig.K_left,
        "D1": rig.dist_left.reshape(1, 5),
        "K2": rig.K_right,
        "D2": rig.dist_right.reshape(1, 5),
        "R": rig.R,
        "T": rig.T.reshape(3, 1),
        "image_width": 640,
        "image_height": 480,
    }
    values.update(overrides)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in values.items():
        if v is not None:
            fs.write(k, v)
    fs.release()
    return path


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"K2": None}, "K2"),
        ({"T": None}, "'T'"),
        ({"image_height": None}, "image_height"),
        ({"K1": np.diag([-500.0, 500.0, 1.0])}, "K1"),
        ({"D1": np.zeros((1, 4))}, "D1"),
        ({"R": np.eye(2)}, "R"),
        ({"R": 2 * np.eye(3)}, "R"),
        ({"image_width": -640}, "image_width"),
    ],
)
def test_bad_rig_files_name_the_key(tmp_path, overrides, key):
    path = _write_yaml(tmp_path / "rig.yaml", **overrides)
    with pytest.raises(RigError, match=key):
        load_rig(path)


def test_missing_and_garbage_files(tmp_path):
    with pytest.raises(RigError, match="does not exist"):
        load_rig(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("this: [is not: opencv\n")
    with pytest.raises(RigError):
        load_rig(bad)


def test_constructor_validation():
    rig = StereoRig.default()
    with pytest.raises(RigError, match="K_left"):
        StereoRig(np.eye(2), rig.dist_left, rig.K_right, rig.dist_right, rig.R, rig.T, (640, 480))
    with pytest.raises(RigError, match="image_size"):
        StereoRig(rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, rig.R, rig.T, (640,))
    with pytest.raises(RigError, match="camera"):
        rig.project(np.array([[0.0, 0.0, 1.0]]), "middle")
