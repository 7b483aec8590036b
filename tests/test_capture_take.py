"""Takes: round trips through every layout, record(), and clear errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import synth
from capture import RigError, TakeError, read_take, save_rig, write_take


@pytest.fixture(scope="module")
def take():
    return synth.record("fist", 4, seed=1)


def test_record_holds_frames_and_truth(take):
    t = take.truth
    assert take.n_frames == 4 and take.fps == 30.0
    assert t.q.shape == (4, 27) and t.xyz_cam_m.shape == (4, 1000, 3)
    assert t.joint_names[:7] == ("x", "y", "z", "qx", "qy", "qz", "qw")
    np.testing.assert_array_equal(t.q, synth.motion_q("fist", 4, seed=1))
    left, _ = take.frame(2)
    assert left.shape == (480, 640, 3) and left.dtype == np.uint8
    assert t.visible_left[2].sum() > 100 and t.visible_right[2].sum() > 100


@pytest.mark.parametrize("layout", ["png", "video", "sbs"])
def test_round_trip(take, tmp_path, layout):
    path = write_take(
        tmp_path / "t", take.iter_frames(), take.rig, take.fps, take.truth, layout, {"x": 1}
    )
    back = read_take(path)
    assert back.n_frames == take.n_frames and back.fps == take.fps
    assert back.meta["layout"] == layout and back.meta["x"] == 1
    np.testing.assert_array_equal(back.truth.xyz_cam_m, take.truth.xyz_cam_m)
    np.testing.assert_array_equal(back.truth.visible_right, take.truth.visible_right)
    assert back.truth.joint_names == take.truth.joint_names
    np.testing.assert_array_equal(back.rig.K_left, take.rig.K_left)
    for i in (0, 3, 1):  # out of order: the video reader seeks
        a, b = take.frame(i), back.frame(i)
        for x, y in zip(a, b, strict=True):
            if layout == "png":
                np.testing.assert_array_equal(x, y)
            else:  # mp4v is lossy
                assert cv2.PSNR(x, y) > 28.0
    assert len(list(back.iter_frames())) == take.n_frames


def test_record_to_writes_a_readable_take(tmp_path):
    path = synth.record_to(tmp_path / "r", "open_palm", 2, progress=False)
    back = read_take(path)
    meta = json.loads((path / "take.json").read_text())
    assert meta["motion"] == "open_palm" and meta["n_frames"] == 2
    assert back.truth.n_frames == 2 and back.frame(1)[0].shape == (480, 640, 3)


def test_errors(take, tmp_path):
    with pytest.raises(TakeError, match="does not exist"):
        read_take(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(TakeError, match=r"rig\.yaml"):
        read_take(tmp_path / "empty")
    path = write_take(tmp_path / "t", take.iter_frames(), take.rig, take.fps)
    assert read_take(path).truth is None
    # An unreadable frame names its file; the rest of the take stays usable.
    (path / "left" / "000002.png").write_bytes(b"not a png")
    t = read_take(path)
    with pytest.raises(TakeError, match=r"000002\.png"):
        t.frame(2)
    assert t.frame(3)[0].shape == (480, 640, 3)
    (path / "right" / "000003.png").unlink()
    with pytest.raises(TakeError, match="4 left frames but 3 right"):
        read_take(path)
    with pytest.raises(TakeError, match="not empty"):
        write_take(path, take.iter_frames(), take.rig, take.fps)
    with pytest.raises(TakeError, match="layout"):
        write_take(tmp_path / "u", take.iter_frames(), take.rig, take.fps, layout="gif")
    (path / "rig.yaml").write_text("%YAML:1.0\n---\nK1: 3\n")
    with pytest.raises(RigError):
        read_take(path)
    with pytest.raises(TakeError, match="frame index"):
        take.frame(10)
    nothing = tmp_path / "nothing"
    nothing.mkdir()
    save_rig(take.rig, nothing / "rig.yaml")
    with pytest.raises(TakeError, match="no frames"):
        read_take(nothing)
