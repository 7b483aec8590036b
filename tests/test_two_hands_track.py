"""``--hands both`` on ``synth`` and ``track``: a two-hand take rendered, tracked into one
``poses.jsonl`` with both hands, read back by every reader and exported per hand."""

from __future__ import annotations

import base64
import json

import ezc3d
import numpy as np
import pygltflib
import pytest
import umsgpack

from dotglove.cli import main
from dotglove.exports import read_bvh
from dotglove.formats import (
    PoseRecord,
    PosesWriter,
    ResultFileError,
    TwoHandRecord,
    poses_hands,
    read_poses,
)

FRAMES = 4


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    path = tmp_path_factory.mktemp("both") / "take"
    args = ["synth", "--motion", "grasp_sequence", "--frames", str(FRAMES), "--seed", "1"]
    assert main([*args, "--hands", "both", "--out", str(path), "-q"]) == 0
    return path


@pytest.fixture(scope="module")
def result(take, tmp_path_factory):
    out = tmp_path_factory.mktemp("both") / "out"
    args = ["track", str(take), "--hands", "both", "--overlay", "video"]
    assert main([*args, "--out", str(out), "-q"]) == 0
    return out


def _record(frame: int, rng: np.random.Generator, ids: np.ndarray) -> PoseRecord:
    dots = np.column_stack([ids, rng.normal(size=(len(ids), 3))])
    return PoseRecord(frame, frame / 30, "ok", rng.normal(size=27), dots, ids[:1], 1.25, "")


@pytest.mark.parametrize("seed", [0, 1])
def test_two_hand_records_round_trip(tmp_path, seed):
    rng = np.random.default_rng(seed)
    header = {"joint_names": [f"j{k}" for k in range(20)], "fps": 30.0}
    header["hands"] = {s: {"hand": {"side": s}, "glove_dots": 1000} for s in ("right", "left")}
    ids = {"right": np.arange(5), "left": np.arange(1000, 1007)}
    written = [
        TwoHandRecord(f, f / 30, {s: _record(f, rng, ids[s]) for s in ids}) for f in range(3)
    ]
    path = tmp_path / "poses.jsonl"
    with PosesWriter(path, header) as w:
        for rec in written:
            w.write(rec)
    assert poses_hands(path) == ("right", "left")
    # every line parses as plain JSON (a reader we did not write) with both hands
    docs = [json.loads(line) for line in path.read_text().splitlines()[1:]]
    for s in ids:
        head, records = read_poses(path, s)
        assert head["hand"]["side"] == s and "hands" not in head
        # (the wrist is q's first 7 numbers rounded again: not re-derived bit for bit)
        drop = [{k: v for k, v in d["hands"][s].items() if k != "wrist"} for d in docs]
        assert [{k: v for k, v in r.to_json().items() if k != "wrist"} for r in records] == drop
        for r, w in zip(records, written, strict=True):
            np.testing.assert_allclose(r.q, w.hands[s].q, atol=1e-8)
            np.testing.assert_allclose(r.dots, w.hands[s].dots, atol=1e-7)
    with pytest.raises(ResultFileError, match="holds two hands"):
        read_poses(path)


def test_a_one_hand_file_is_read_as_that_hand_only(tmp_path):
    path = tmp_path / "poses.jsonl"
    with PosesWriter(path, {"joint_names": [], "hand": {"side": "left"}}):
        pass
    assert poses_hands(path) == ("left",)
    assert read_poses(path, "left")[0]["hand"]["side"] == "left"
    with pytest.raises(ResultFileError, match="holds the left hand only"):
        read_poses(path, "right")


def test_a_two_hand_take_has_a_truth_per_hand(take):
    meta = json.loads((take / "take.json").read_text())
    assert meta["hand"]["side"] == "both"
    right, left = np.load(take / "truth.npz"), np.load(take / "truth_left.npz")
    assert right["dot_ids"].max() < 1000 <= left["dot_ids"].min()
    assert right["q"].shape == left["q"].shape == (FRAMES, 27)
    # the hands apart: the left on the image's left of the right
    assert left["xyz_cam_m"][0, :, 0].mean() < right["xyz_cam_m"][0, :, 0].mean() - 0.1


def test_both_hands_tracked_end_to_end_and_exported_per_hand(result):
    summary = json.loads((result / "summary.json").read_text())
    for s, first, last in (("right", 0, 999), ("left", 1000, 1999)):
        header, records = read_poses(result / "poses.jsonl", s)
        assert header["hand"]["side"] == s and len(records) == FRAMES
        assert all(r.status == "ok" for r in records)
        labelled = np.concatenate([r.dots[r.dots[:, 0] >= 0, 0] for r in records])
        assert labelled.min() >= first and labelled.max() <= last  # its own glove's ids
        doc = summary["hands"][s]
        assert doc["identification"]["precision"] > 0.97
        assert doc["pose"]["fingertip_mm"]["median"] < 2.0
        c3d = ezc3d.c3d(str(result / s / "dots.c3d"))
        assert c3d["parameters"]["POINT"]["LABELS"]["value"][0] == f"D{first:04d}"
        assert c3d["data"]["points"].shape[2] == FRAMES
        bvh = read_bvh(result / s / "hand.bvh")
        assert len(bvh.motion) == FRAMES
        glb = pygltflib.GLTF2().load(str(result / s / "hand.glb"))
        assert glb.animations
        npz = np.load(result / s / "poses.npz")
        assert npz["q"].shape == (FRAMES, 27)


def test_view_shows_both_hands_of_the_result(result, take, tmp_path, capsys):
    """Without --hand, both, each against its own truth (tests/test_viewer_browser.py
    draws such a page in chromium)."""
    capsys.readouterr()
    one, both = tmp_path / "right.html", tmp_path / "both.html"
    args = ["view", str(result), "--take", str(take), "--color-mode", "correct"]
    assert main([*args, "--hand", "right", "--html", str(one)]) == 0
    assert "both hands" not in capsys.readouterr().out
    assert main([*args, "--html", str(both)]) == 0
    assert f"({FRAMES} frames, both hands)" in capsys.readouterr().out
    page = both.read_text()
    start = page.index("var commands = [") + len("var commands = [")
    blobs = page[start : page.index("];", start)].split(",")
    commands = [umsgpack.unpackb(base64.b64decode(b.strip().strip('"'))) for b in blobs]
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}
    for s in ("right", "left"):
        assert any(p.startswith(f"/meshcat/dotglove/{s}/hand/") for p in objects), s
        assert any(p.startswith(f"/meshcat/dotglove/{s}/ghost/") for p in objects), s
        rec = read_poses(result / "poses.jsonl", s)[1][0]
        attrs = objects[f"/meshcat/dotglove/frames/00000/{s}/dots"]["geometries"][0]["data"]
        colours = attrs["attributes"]["color"]
        rgb = np.frombuffer(colours["array"].data, dtype=np.float32).reshape(-1, 3)
        assert len(rgb) == int(np.sum(rec.dots[:, 0] >= 0))  # its labelled dots
        green = np.all(np.abs(rgb - [0.1, 0.75, 0.2]) < 1e-6, axis=1)
        assert green.mean() > 0.97, s  # labels right against its own truth


def test_the_overlay_video_draws_both_hands_skeletons(result, take):
    """Read back with OpenCV's decoder: each hand's projected joints carry its skeleton's
    colour (the right yellow, the left cyan), not the other's."""
    import cv2

    from capture import read_take
    from dotglove.present import SKELETON_BGR
    from handmodel import load_hand
    from viewer import CameraView, skeleton_points

    cap = cv2.VideoCapture(str(result / "overlay.mp4"))
    images = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        images.append(img)
    cap.release()
    assert len(images) == FRAMES
    t = read_take(take)
    assert np.abs(images[0].astype(int) - t.frame(0)[0]).max() > 100  # drawn over
    camera = CameraView(t.rig.K_left, t.rig.dist_left, np.zeros(3), np.zeros(3))

    def colour_share(img: np.ndarray, uv: np.ndarray, bgr: tuple[int, int, int]) -> float:
        """Share of the points with a pixel of colour ``bgr`` (±50) within 1 px."""
        near = [
            (np.abs(img[v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3).astype(int) - bgr) < 50)
            .all(axis=1)
            .any()
            for u, v in np.round(uv).astype(int)
        ]
        return float(np.mean(near))

    for s, other in (("right", "left"), ("left", "right")):
        _, records = read_poses(result / "poses.jsonl", s)
        hand = load_hand(side=s)
        for f in (0, FRAMES - 1):
            joints = skeleton_points(hand, records[f].q)
            uv = camera.project(np.array(list(joints.values())))
            # (the glove's printed dots give either colour near ~10 % of any points)
            assert colour_share(images[f], uv, SKELETON_BGR[s]) > 0.7, (s, f)
            assert colour_share(images[f], uv, SKELETON_BGR[other]) < 0.3, (s, f)
            assert colour_share(images[f], uv + 9, SKELETON_BGR[s]) < 0.3, (s, f)  # off them


def test_demo_of_both_hands_writes_everything_for_both(tmp_path, capsys):
    from dotglove.demo import format_summary, run_demo

    out = tmp_path / "demo"
    doc = run_demo(out, clips=(("clapping", 3),), progress=False, side="both")
    assert doc["frames"] == 3 and doc["clips"] == ["clapping (3 frames, both hands)"]
    for s in ("right", "left"):
        assert doc["hands"][s]["identification"]["precision"] > 0.97, s
        assert (out / s / "hand.bvh").stat().st_size > 0
        assert len(read_poses(out / "poses.jsonl", s)[1]) == 3
    for name in ("overlay.mp4", "overlay.png", "viewer.html", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "summary.json").read_text())["outputs"]["viewer"].endswith(".html")
    assert not [p for p in out.iterdir() if p.name.startswith(".demo-take-")]  # the take went
    assert "[left hand]" in format_summary(doc)
    assert main(["demo", "--hands", "both", "--live", "--out", str(out)]) == 2
    assert "--live shows one hand" in capsys.readouterr().err


def test_eval_and_view_read_one_hand(result, take, tmp_path, capsys):
    capsys.readouterr()
    assert main(["eval", str(result), str(take), "--hand", "left"]) == 0
    scores = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert scores["identification"]["precision"] > 0.97  # against the left's truth
    assert main(["eval", str(result), str(take)]) == 2
    assert "--hand right or left" in capsys.readouterr().err
    html = tmp_path / "v.html"
    assert main(["view", str(result), "--hand", "right", "--html", str(html)]) == 0
    assert html.stat().st_size > 1000
    # a two-hand take is tracked with --hands both
    assert main(["track", str(take), "--out", str(tmp_path / "o"), "-q"]) == 2
    assert "--hands both" in capsys.readouterr().err
    args = ["track", str(take), "--hands", "both", "--resume", "--out", str(tmp_path / "r")]
    assert main(args) == 2


def test_synth_renders_a_contact_motion_with_both_truths(tmp_path, capsys):
    from capture.take import LEFT_TRUTH_FILE, load_truth
    from synth import two_hands_q

    path = tmp_path / "clap"
    args = ["synth", "--motion", "clapping", "--frames", "3", "--seed", "2", "--hands", "both"]
    assert main([*args, "--out", str(path), "-q"]) == 0
    assert "both hands in contact" in capsys.readouterr().out
    meta = json.loads((path / "take.json").read_text())
    assert meta["hand"]["side"] == "both" and meta["contact"] is True and "apart_m" not in meta
    qr, ql = two_hands_q("clapping", 3, seed=2)
    right, left = load_truth(path / "truth.npz"), load_truth(path / LEFT_TRUTH_FILE)
    np.testing.assert_allclose(right.q, qr)
    np.testing.assert_allclose(left.q, ql)
    assert right.dot_ids.max() < 1000 <= left.dot_ids.min()
    # one hand cannot clap
    assert (
        main(["synth", "--motion", "clapping", "--frames", "2", "--out", str(tmp_path / "x")]) != 0
    )
    assert "--hands both" in capsys.readouterr().err
