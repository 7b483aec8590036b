"""Bad input on purpose: clear one-line errors or marked frames, nothing half-written,
faults that do not poison later frames, and the same bytes run after run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess

import cv2
import numpy as np
import pytest

from capture import read_take, write_take
from dotglove.cli import main
from dotglove.formats import read_poses
from dotglove.offline import track_take
from dotglove.pipeline import STATUSES, Pipeline
from synth import record


@pytest.fixture(scope="module")
def take_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("rel") / "take"
    take = record("open_palm", 5, seed=2)
    write_take(path, take.iter_frames(), take.rig, take.fps, truth=take.truth)
    return path


def copy_take(src, dst):
    shutil.copytree(src, dst)
    return dst


def run_cli(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code, err, *needles):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dotglove: error: "), err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_missing_take_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run_cli(["track", str(tmp_path / "nope"), "--out", str(out), "-q"], capsys)
    assert_one_line_error(code, err, "nope")
    assert not out.exists()


def test_take_without_frames(tmp_path, take_dir, capsys):
    empty = copy_take(take_dir, tmp_path / "empty")
    for side in ("left", "right"):
        for f in (empty / side).glob("*.png"):
            f.unlink()
    (empty / "truth.npz").unlink()
    out = tmp_path / "out"
    code, _, err = run_cli(["track", str(empty), "--out", str(out), "-q"], capsys)
    assert_one_line_error(code, err, "no frames")
    assert not out.exists()


def test_left_and_right_of_different_lengths(tmp_path, take_dir, capsys):
    bad = copy_take(take_dir, tmp_path / "bad")
    (bad / "right" / "000004.png").unlink()
    (bad / "truth.npz").unlink()
    code, _, err = run_cli(["track", str(bad), "--out", str(tmp_path / "o"), "-q"], capsys)
    assert_one_line_error(code, err, "5 left frames but 4 right frames")


def test_rig_with_a_missing_key(tmp_path, take_dir, capsys):
    bad = copy_take(take_dir, tmp_path / "bad")
    text = (bad / "rig.yaml").read_text()
    start = text.index("K2:")
    end = text.index("D2:")
    (bad / "rig.yaml").write_text(text[:start] + text[end:])
    code, _, err = run_cli(["track", str(bad), "--out", str(tmp_path / "o"), "-q"], capsys)
    assert_one_line_error(code, err, "K2")


def test_rig_with_a_non_positive_focal_length(tmp_path, take_dir, capsys):
    bad = copy_take(take_dir, tmp_path / "bad")
    fs = cv2.FileStorage(str(bad / "rig.yaml"), cv2.FILE_STORAGE_READ)
    K1 = fs.getNode("K1").mat()
    fs.release()
    text = (bad / "rig.yaml").read_text()
    (bad / "rig.yaml").write_text(text.replace(repr(float(K1[0, 0]))[:6], "-554.", 1))
    code, _, err = run_cli(["track", str(bad), "--out", str(tmp_path / "o"), "-q"], capsys)
    assert_one_line_error(code, err)
    assert "focal" in err or "K1" in err


def test_output_folder_that_cannot_be_written(tmp_path, take_dir, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, _, err = run_cli(["track", str(take_dir), "--out", str(blocker / "out"), "-q"], capsys)
    assert_one_line_error(code, err, "cannot create output folder")


def test_corrupt_video_take(tmp_path, take_dir, capsys):
    bad = tmp_path / "video"
    bad.mkdir()
    shutil.copy(take_dir / "rig.yaml", bad / "rig.yaml")
    (bad / "left.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 this is not a video")
    (bad / "right.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 this is not a video")
    code, _, err = run_cli(["track", str(bad), "--out", str(tmp_path / "o"), "-q"], capsys)
    assert_one_line_error(code, err)


def test_frames_of_the_wrong_size_are_marked_not_fatal(tmp_path, take_dir, hand, glove):
    bad = copy_take(take_dir, tmp_path / "bad")
    img = cv2.imread(str(bad / "left" / "000002.png"))
    cv2.imwrite(str(bad / "left" / "000002.png"), img[:240, :320])
    summary = track_take(read_take(bad), tmp_path / "o", hand=hand, glove=glove, progress=False)
    # Smoothed: the frame is filled from both sides; the causal record says what it was.
    assert summary.statuses == {"ok": 4, "filled": 1}
    _, causal = read_poses(tmp_path / "o" / "poses_causal.jsonl")
    assert [r.status for r in causal].count("unreadable") == 1


def test_every_status_is_documented():
    for status in ("ok", "predicted", "no_hand", "lost", "unreadable", "error", "filled"):
        assert status in STATUSES


def recolour(image_bgr, hue_deg):
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    dots = hsv[..., 1] > 60
    hsv[..., 0][dots] = int(hue_deg / 2)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def test_degenerate_frames_never_crash_and_never_poison_the_next(hand, glove):
    take = record("open_palm", 10, seed=6)
    rng = np.random.default_rng(0)
    pipeline = Pipeline(take.rig, hand=hand, glove=glove)
    left0, _ = take.frame(0)
    h, w = left0.shape[:2]
    noise = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    one_dot = np.zeros_like(left0)
    cv2.circle(one_dot, (320, 240), 4, (0, 0, 255), -1)
    statuses = []
    for i in range(10):
        left, right = take.frame(i)
        if i == 3:
            left, right = noise, noise.copy()  # sensor garbage
        elif i == 4:
            left, right = recolour(left, 120.0), recolour(right, 120.0)  # all one hue
        elif i == 5:
            left, right = one_dot, one_dot.copy()  # a single dot
        elif i == 6:
            # Two hands' worth of dots: the hand and a copy 200 px to the left.
            shift = np.float32([[1, 0, -200], [0, 1, 0]])
            left = np.maximum(left, cv2.warpAffine(left, shift, (w, h)))
            right = np.maximum(right, cv2.warpAffine(right, shift, (w, h)))
        res = pipeline.process(left, right, frame=i, time_s=i / 30)
        assert res.status in STATUSES
        statuses.append(res.status)
        if res.q is not None:
            assert np.all(np.isfinite(res.q))
    assert statuses[:3] == ["ok"] * 3
    assert statuses[5] in ("predicted", "no_hand")
    # After the bad frames the hand is tracked again, accurately.
    assert statuses[8:] == ["ok", "ok"]
    tips = hand.tip_positions(res.q) - hand.tip_positions(take.truth.q[9])
    assert np.median(np.linalg.norm(tips, axis=1)) < 0.005


def test_same_input_same_bytes(tmp_path, take_dir, hand, glove):
    take = read_take(take_dir)
    track_take(take, tmp_path / "a", hand=hand, glove=glove, progress=False)
    track_take(take, tmp_path / "b", hand=hand, glove=glove, progress=False)
    for name in ("poses.jsonl", "poses.npz", "hand.bvh", "dots.c3d"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


# ----------------------------------------------------------------- two gloves, exports


def _second_hand(a, b):
    """``b``'s glove pixels pasted over ``a``: a second hand in front of the first."""
    glove_b = cv2.cvtColor(b, cv2.COLOR_BGR2HSV)[..., 2] > 80
    glove_b = cv2.morphologyEx(glove_b.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((7, 7))) > 0
    out = a.copy()
    out[glove_b] = b[glove_b]
    return out


@pytest.mark.parametrize("shift_px", [40, 100, 200])
@pytest.mark.parametrize("motion", ["open_palm", "fist"])
def test_two_gloves_worth_of_dots_are_never_ok(hand, glove, motion, shift_px):
    take = record(motion, 8, seed=7)
    pipeline = Pipeline(take.rig, hand=hand, glove=glove)
    w, h = take.rig.image_size
    M = np.float32([[1, 0, -shift_px], [0, 1, 0]])
    statuses = []
    for i in range(8):
        left, right = take.frame(i)
        if 3 <= i < 6:
            left = _second_hand(left, cv2.warpAffine(left, M, (w, h)))
            right = _second_hand(right, cv2.warpAffine(right, M, (w, h)))
        res = pipeline.process(left, right, frame=i, time_s=i / 30)
        statuses.append(res.status)
    assert statuses[:3] == ["ok"] * 3
    assert all(s in ("lost", "predicted", "no_hand") for s in statuses[3:6]), statuses
    assert statuses[7] == "ok"  # and the hand is found again once alone


def test_c3d_missing_points_have_residual_minus_one(tmp_path, take_dir, hand, glove):
    import ezc3d

    track_take(read_take(take_dir), tmp_path, hand=hand, glove=glove, progress=False)
    c3d = ezc3d.c3d(str(tmp_path / "dots.c3d"))
    pts = c3d["data"]["points"]
    res = c3d["data"]["meta_points"]["residuals"][0]
    missing = np.isnan(pts[:3]).any(axis=0)
    assert missing.any() and (~missing).any()
    assert np.all(res[missing] == -1.0)
    assert np.all(res[~missing] > 0.0)
    rms = [r.rms_mm for r in read_poses(tmp_path / "poses.jsonl")[1]]
    np.testing.assert_allclose(res[~missing].max(), min(max(rms), 2.55), atol=0.006)
    assert c3d["parameters"]["POINT"]["FRAMES"]["value"][0] == 5


def test_bvh_frame_time_is_exact_and_up_y_turns_the_world(tmp_path, take_dir, hand, glove):
    from dotglove.exports import read_bvh

    take = read_take(take_dir)
    track_take(take, tmp_path / "cam", hand=hand, glove=glove, progress=False)
    track_take(take, tmp_path / "up", hand=hand, glove=glove, progress=False, up="y")
    cam, up = read_bvh(tmp_path / "cam" / "hand.bvh"), read_bvh(tmp_path / "up" / "hand.bvh")
    assert cam.frame_time_s == 1.0 / take.fps  # to the last bit, not 0.033333
    for f in range(cam.motion.shape[0]):
        p_cam, p_up = cam.world_positions(f), up.world_positions(f)
        np.testing.assert_allclose(p_up, p_cam * [1.0, -1.0, -1.0], atol=1e-3)
    assert (tmp_path / "cam" / "poses.jsonl").read_bytes() == (
        tmp_path / "up" / "poses.jsonl"
    ).read_bytes()


def _frames_in(path):
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def test_overlay_is_a_browser_codec_and_keeps_frames_before_a_resume(
    tmp_path, take_dir, monkeypatch, capsys
):
    from dotglove.cli import main as cli_main

    real = Pipeline.process_extracted  # offline tracking's stage 2 (dotglove.stages)

    def interrupt_after_frame_2(self, extracted, *, frame, time_s, **kw):
        out = real(self, extracted, frame=frame, time_s=time_s, **kw)
        if frame == 2:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C: stop after this frame
        return out

    out = tmp_path / "o"
    argv = ["track", str(take_dir), "--out", str(out), "--overlay", "video", "-q"]
    monkeypatch.setattr(Pipeline, "process_extracted", interrupt_after_frame_2)
    assert cli_main(argv) == 130
    first = (out / "poses.jsonl").read_bytes()
    assert _frames_in(out / "overlay.mp4") == 3
    monkeypatch.setattr(Pipeline, "process_extracted", real)
    assert cli_main([*argv, "--resume"]) == 0
    # The causal pass continued the interrupted file; the smoothed result took its place.
    assert (out / "poses_causal.jsonl").read_bytes().startswith(first)
    assert _frames_in(out / "overlay.mp4") == 5  # the 3 from before the resume kept
    capsys.readouterr()
    if shutil.which("ffprobe"):
        probe = subprocess.run(
            [
                *("ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries"),
                *("stream=codec_name,nb_frames", "-of", "json", str(out / "overlay.mp4")),
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        stream = json.loads(probe.stdout)["streams"][0]
        assert stream["codec_name"] in ("h264", "vp9"), stream
