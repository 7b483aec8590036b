"""The application on small rendered takes: synth → track → eval, broken frames, resume,
and recovery of a deliberately broken track."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from capture import Take, read_take, write_take
from dotglove.cli import main
from dotglove.formats import read_poses
from dotglove.offline import track_take
from dotglove.pipeline import Pipeline
from handmodel import DIGITS
from synth import record


@pytest.fixture(scope="module")
def pinch_take(tmp_path_factory):
    path = tmp_path_factory.mktemp("takes") / "pinch"
    assert main(["synth", "--motion", "pinch", "--frames", "6", "--out", str(path), "-q"]) == 0
    return path


def test_synth_track_eval(pinch_take, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["track", str(pinch_take), "--out", str(out), "-q"]) == 0
    text = capsys.readouterr().out
    assert "frames      6 (ok 6)" in text
    header, records = read_poses(out / "poses.jsonl")
    assert len(records) == 6 and header["n_frames"] == 6
    assert all(r.status == "ok" and r.q is not None for r in records)
    for name in ("poses.npz", "dots.c3d", "hand.bvh", "summary.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["identification"]["precision"] > 0.9
    assert summary["pose"]["fingertip_mm"]["median"] < 5.0

    scores = tmp_path / "scores.json"
    assert main(["eval", str(out), str(pinch_take), "--json", str(scores)]) == 0
    doc = json.loads(scores.read_text())
    assert doc["identification"]["precision"] == summary["identification"]["precision"]
    assert doc["pose"]["frames"] == 6
    # Both denominators, and the funnel from what the cameras see to the right labels.
    ident = doc["identification"]
    assert ident["recall_visible"] < ident["recall_triangulated"]
    stages = [ident["funnel"][k] for k in ("visible", "detected", "matched", "labelled")]
    assert stages == sorted(stages, reverse=True) and stages[-1] >= ident["funnel"]["correct"]
    assert ident["recall_visible"] == pytest.approx(
        ident["funnel"]["correct"] / ident["funnel"]["visible"], abs=0.01
    )
    assert "funnel      visible" in capsys.readouterr().out
    # Every frame says how well each digit is known.
    assert all(set(r.digits) == set(DIGITS) for r in records)
    assert doc["digits"]["flagged"] is not None


def test_unreadable_frame_still_gets_its_line(pinch_take, tmp_path, hand, glove):
    broken = tmp_path / "broken"
    take = read_take(pinch_take)
    write_take(broken, take.iter_frames(), take.rig, take.fps, truth=take.truth)
    (broken / "left" / "000003.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    summary = track_take(
        read_take(broken), tmp_path / "out", hand=hand, glove=glove, progress=False
    )
    _, records = read_poses(tmp_path / "out" / "poses_causal.jsonl")
    assert [r.frame for r in records] == list(range(6))
    assert records[3].status == "unreadable"
    assert "000003.png" in records[3].message
    assert records[3].q is not None  # predicted through by the track
    assert records[4].status == "ok"
    # The smoothed result fills the frame from both sides, and says what it was.
    _, smoothed = read_poses(tmp_path / "out" / "poses.jsonl")
    assert smoothed[3].status == "filled" and "unreadable" in smoothed[3].message
    assert "000003.png" in smoothed[3].message
    assert summary.statuses == {"ok": 5, "filled": 1}


def test_resume_continues_without_duplicates(pinch_take, tmp_path, hand, glove):
    take = read_take(pinch_take)
    out = tmp_path / "out"
    track_take(take, out, hand=hand, glove=glove, progress=False, smooth=False)
    _, full = read_poses(out / "poses.jsonl")
    lines = (out / "poses.jsonl").read_text().splitlines()
    (out / "poses.jsonl").write_text("\n".join(lines[:4]) + "\n" + lines[4][:25])
    summary = track_take(
        take, out, hand=hand, glove=glove, resume=True, progress=False, smooth=False
    )
    assert summary.resumed_from == 3
    _, records = read_poses(out / "poses.jsonl")
    assert [r.frame for r in records] == list(range(6))
    np.testing.assert_allclose(records[1].q, full[1].q)


def test_sigterm_leaves_a_valid_file_and_resume_finishes(tmp_path):
    take_dir = tmp_path / "take"
    assert (
        main(["synth", "--motion", "open_palm", "--frames", "40", "--out", str(take_dir), "-q"])
        == 0
    )
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dotglove.cli", "track", str(take_dir), "--out", str(out), "-q"],
        env=env,
        stderr=subprocess.PIPE,
    )
    poses = out / "poses.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if poses.is_file() and len(poses.read_text().splitlines()) > 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    _, records = read_poses(poses)
    assert proc.returncode == 130, err.decode()
    assert 3 <= len(records) < 40
    assert [r.frame for r in records] == list(range(len(records)))
    assert main(["track", str(take_dir), "--out", str(out), "--resume", "-q"]) == 0
    _, records = read_poses(poses)
    assert [r.frame for r in records] == list(range(40))


def test_track_recovers_after_a_jump(hand, glove):
    """A jump of the hand between two frames: the track must recover within 5 frames."""
    take = record("open_palm", 16, seed=3)
    assert take.truth is not None
    q = take.truth.q.copy()
    pipeline = Pipeline(take.rig, hand=hand, glove=glove)
    frames = [take.frame(i) for i in range(16)]
    # Frames 8.. come from another time of the motion, 6 cm away: a jump.
    jumped = record("wrist_rotation", 16, seed=5)
    statuses, errors = [], []
    for i in range(16):
        left, right = frames[i] if i < 8 else jumped.frame(i)
        truth_q = q[i] if i < 8 else jumped.truth.q[i]
        res = pipeline.process(left, right, frame=i, time_s=i / 30)
        statuses.append(res.status)
        tips = hand.tip_positions(res.q) if res.q is not None else np.full((5, 3), np.inf)
        errors.append(float(np.median(np.linalg.norm(tips - hand.tip_positions(truth_q), axis=1))))
    assert all(e < 0.005 for e in errors[3:8])
    # Within 5 frames of the jump, the fingertips are back within 5 mm.
    assert min(errors[8:13]) < 0.005
    assert all(e < 0.005 for e in errors[13:])


def test_hand_out_of_view_then_back(hand, glove):
    """14 frames without the hand: predicted for a while, then dropped; back within 5."""
    take = record("open_palm", 30, seed=4)
    black = np.zeros_like(take.frame(0)[0])
    pipeline = Pipeline(take.rig, hand=hand, glove=glove)
    statuses, errors = [], []
    for i in range(30):
        left, right = take.frame(i) if not 6 <= i < 20 else (black, black)
        res = pipeline.process(left, right, frame=i, time_s=i / 30)
        statuses.append(res.status)
        tips = hand.tip_positions(res.q) if res.q is not None else np.full((5, 3), np.inf)
        errors.append(np.median(np.linalg.norm(tips - hand.tip_positions(take.truth.q[i]), axis=1)))
    assert statuses[:6] == ["ok"] * 6
    assert statuses[6] == "predicted"
    assert set(statuses[6:20]) == {"predicted", "no_hand"}
    assert statuses[19] == "no_hand"  # the track was dropped, not predicted forever
    first_ok = statuses.index("ok", 20)
    assert first_ok < 25
    assert max(errors[first_ok:]) < 0.005


def test_bad_images_give_an_error_status_not_a_crash(hand, glove):
    take = record("open_palm", 2)
    pipeline = Pipeline(take.rig, hand=hand, glove=glove)
    left, right = take.frame(0)
    res = pipeline.process(left[:, :, 0], right, frame=0, time_s=0.0)
    assert res.status == "error"
    assert "(480, 640)" in res.message
    res = pipeline.process(left[:100], right[:100], frame=1, time_s=0.03)
    assert res.status == "error"
    assert isinstance(take, Take)


def test_demo_writes_everything(tmp_path):
    from dotglove.demo import run_demo

    doc = run_demo(tmp_path / "demo", clips=(("pinch", 4), ("fist", 4)), progress=False)
    assert doc["frames"] == 8
    for name in (
        "poses.jsonl",
        "overlay.mp4",
        "overlay.png",
        "viewer.html",
        "summary.json",
        "dots.c3d",
        "hand.bvh",
        "poses.npz",
    ):
        assert (tmp_path / "demo" / name).stat().st_size > 0, name
    assert doc["identification"]["precision"] > 0.8
    html = (tmp_path / "demo" / "viewer.html").read_text()
    assert "<html" in html.lower() and "http://" not in html.split("<script", 1)[0]


def test_view_writes_a_replay(pinch_take, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["track", str(pinch_take), "--out", str(out), "-q"]) == 0
    html = tmp_path / "replay.html"
    assert (
        main(
            [
                "view",
                str(out),
                "--html",
                str(html),
                "--take",
                str(pinch_take),
                "--color-mode",
                "correct",
            ]
        )
        == 0
    )
    assert "6 frames" in capsys.readouterr().out
    assert html.stat().st_size > 100_000
    assert (
        main(["view", str(out), "--html", str(tmp_path / "x.html"), "--color-mode", "correct"]) == 2
    )


def test_live_tracking_from_video_devices(pinch_take, tmp_path, capsys):
    take = read_take(pinch_take)
    videos = tmp_path / "videos"
    write_take(videos, take.iter_frames(), take.rig, take.fps, layout="video")
    out = tmp_path / "live"
    code = main(
        [
            "track",
            "--live",
            "--camera",
            str(videos / "left.mp4"),
            str(videos / "right.mp4"),
            "--rig",
            str(videos / "rig.yaml"),
            "--out",
            str(out),
            "--camera-fps",
            "0",  # in step with the tracker: every frame (paced files drop stale pairs)
        ]
    )
    assert code == 0
    assert "tracked 6 frames" in capsys.readouterr().out
    _, records = read_poses(out / "poses.jsonl")
    assert len(records) == 6
    assert sum(r.status == "ok" for r in records) >= 5
    assert (
        main(
            [
                "track",
                "--live",
                "--camera",
                str(tmp_path / "nope.mp4"),
                "--rig",
                str(videos / "rig.yaml"),
                "--out",
                str(out),
            ]
        )
        == 2
    )


@pytest.mark.parametrize("kind", ["video", "png"])
def test_track_writes_overlays(pinch_take, tmp_path, kind):
    out = tmp_path / "out"
    assert main(["track", str(pinch_take), "--out", str(out), "--overlay", kind, "-q"]) == 0
    if kind == "video":
        cap = cv2.VideoCapture(str(out / "overlay.mp4"))
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.release()
        assert frames == 6
    else:
        pngs = sorted((out / "overlay").glob("*.png"))
        assert [p.name for p in pngs] == [f"{i:06d}.png" for i in range(6)]
        img = cv2.imread(str(pngs[0]))
        left = read_take(pinch_take).frame(0)[0]
        assert img.shape == left.shape and np.any(img != left)
