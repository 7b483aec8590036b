"""``--hands both`` on ``synth`` and ``track``: a two-hand take rendered, tracked into one
``poses.jsonl`` with both hands (smoothed, with keypoints21, resumable), read back by every
reader and exported per hand and into one C3D with both gloves' markers."""

from __future__ import annotations

import base64
import json
import shutil
from pathlib import Path

import ezc3d
import numpy as np
import pandas as pd
import pygltflib
import pytest
import umsgpack

from dotglove.cli import main
from dotglove.exports import TIP_LABELS, read_bvh
from dotglove.formats import (
    PoseRecord,
    PosesWriter,
    ResultFileError,
    TwoHandRecord,
    poses_hands,
    read_poses,
)

FRAMES = 4
MODELS = Path(__file__).resolve().parents[1] / "models"
# The committed gloves given as files (the run is the default one's: same gloves).
GLOVES = ["--glove", str(MODELS / "glove.json"), "--glove-left", str(MODELS / "glove_left.json")]


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    path = tmp_path_factory.mktemp("both") / "take"
    args = ["synth", "--motion", "grasp_sequence", "--frames", str(FRAMES), "--seed", "1"]
    assert main([*args, "--hands", "both", "--out", str(path), "-q"]) == 0
    return path


@pytest.fixture(scope="module")
def result(take, tmp_path_factory):
    out = tmp_path_factory.mktemp("both") / "out"
    args = ["track", str(take), "--hands", "both", "--smooth", "--keypoints21"]
    args += ["--overlay", "video"]
    args += GLOVES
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
    args = ["track", str(take), "--hands", "both", "--out", str(tmp_path / "r")]
    assert main([*args, "--right-delay-ms", "3"]) == 2
    assert "not built for --hands both" in capsys.readouterr().err
    assert main([*args, "--glove-left", str(MODELS / "glove.json")]) == 2
    assert "is a right glove, not a left one" in capsys.readouterr().err
    one = ["track", str(take), "--out", str(tmp_path / "o"), "--glove-left", "x.json"]
    assert main(one) == 2 and "--glove-left" in capsys.readouterr().err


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


def _c3d_labels(c3d: ezc3d.c3d) -> list[str]:
    point = c3d["parameters"]["POINT"]
    extra = sorted((k for k in point if k.startswith("LABELS") and k != "LABELS"), key=len)
    return [x for k in ["LABELS", *sorted(extra)] for x in point[k]["value"]]


def test_both_hands_are_smoothed_with_keypoints21_and_every_export_round_trips(result):
    summary = json.loads((result / "summary.json").read_text())
    assert set(summary["smoothing"]) == {"right", "left"}
    assert summary["smoothing"]["right"]["frames"] == FRAMES
    causal = result / "poses_causal.jsonl"
    assert summary["outputs"]["poses_causal"] == str(causal)
    assert not list(result.glob("filter_log*")) and not list(result.glob("*.tmp"))
    head = json.loads((result / "poses.jsonl").read_text().splitlines()[0])
    assert head["smoothing"]["causal"] == "poses_causal.jsonl" and "keypoints21" in head
    assert "smoothing" not in json.loads(causal.read_text().splitlines()[0])
    labels = _c3d_labels(ezc3d.c3d(str(result / "dots.c3d")))
    both = ezc3d.c3d(str(result / "dots.c3d"))["data"]["points"]
    start = 0
    for s in ("right", "left"):
        header, records = read_poses(result / "poses.jsonl", s)
        assert header["smoothing"]["method"] == "rts"
        _, causal_records = read_poses(causal, s)
        assert [r.dots.tolist() for r in records] == [r.dots.tolist() for r in causal_records]
        q = np.array([r.q for r in records])
        # keypoints21 per hand, of the smoothed pose: its wrist and its fingertips
        for r in records:
            assert r.keypoints21_m.shape == (21, 3)
            np.testing.assert_allclose(r.keypoints21_m[[4, 8, 12, 16, 20]], r.tips_m, atol=1e-6)
        npz = np.load(result / s / "poses.npz")
        np.testing.assert_allclose(npz["q"], q, atol=1e-7)
        assert npz["keypoints21_m"].shape == (FRAMES, 21, 3)
        # the combined C3D: this hand's dots, then (after both hands' dots) its tips
        own = ezc3d.c3d(str(result / s / "dots.c3d"))
        own_labels = _c3d_labels(own)
        n = len(own_labels) - len(TIP_LABELS)
        assert labels[start : start + n] == own_labels[:n]
        k = 2 * n + (0 if s == "right" else len(TIP_LABELS))
        assert labels[k : k + len(TIP_LABELS)] == [f"{s}_{t}" for t in TIP_LABELS]
        pts = own["data"]["points"][:3]
        np.testing.assert_array_equal(both[:3, start : start + n], pts[:, :n])
        np.testing.assert_array_equal(both[:3, k : k + 5], pts[:, n:])
        tips_mm = np.array([r.tips_m for r in records]) * 1e3
        np.testing.assert_allclose(pts[:, n:].transpose(2, 1, 0), tips_mm, atol=1e-3)
        start += n
        # TRC (pandas): the virtual fingertip marker is the record's tip (camera frame, mm)
        trc = pd.read_csv(result / s / "hand.trc", sep="\t", skiprows=6, header=None)
        names = (result / s / "hand.trc").read_text().split("\n")[3].split("\t")[2::3]
        col = 2 + 3 * names.index("index_tip")
        np.testing.assert_allclose(trc.iloc[:, col : col + 3], tips_mm[:, 1], atol=1e-3)
        # MOT (pandas): the joint angles [deg]
        mot = pd.read_csv(result / s / "hand.mot", sep="\t", skiprows=6)
        names = list(header["joint_names"])
        np.testing.assert_allclose(mot[names].to_numpy(), np.degrees(q[:, 7:]), atol=1e-5)
        bvh = read_bvh(result / s / "hand.bvh")
        assert len(bvh.motion) == FRAMES
        glb = pygltflib.GLTF2().load(str(result / s / "hand.glb"))
        assert glb.animations
    assert len(labels) == both.shape[1] == start + 2 * len(TIP_LABELS)
    assert labels[0] == "D0000" and "D1000" in labels


def _cut(src: Path, dst: Path, frames: int) -> Path:
    """``dst`` holding the first ``frames`` frames of the poses file ``src`` (a run
    interrupted there)."""
    dst.mkdir(parents=True)
    lines = src.read_text().splitlines(keepends=True)
    (dst / "poses.jsonl").write_text("".join(lines[: 1 + frames]))
    return dst


def test_an_interrupted_two_hand_run_resumes_and_another_run_is_refused(
    take, result, tmp_path, capsys
):
    out = _cut(result / "poses_causal.jsonl", tmp_path / "cut", 2)
    kept = (out / "poses.jsonl").read_text()
    args = ["track", str(take), "--hands", "both", "--smooth", "--keypoints21", "--out", str(out)]
    args.append("-q")
    # another run: other options, or without keypoints21
    assert main([*args, "--resume", "--no-kalman"]) == 2
    assert "tracked with another options" in capsys.readouterr().err
    assert main([a for a in args if a != "--keypoints21"] + ["--resume"]) == 2
    assert "keypoints21" in capsys.readouterr().err
    assert main(args) == 2  # neither --resume nor --overwrite
    assert "--resume" in capsys.readouterr().err
    assert (out / "poses.jsonl").read_text() == kept  # refused untouched
    assert main([*args, "--resume", *GLOVES]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_from"] == 2 and summary["processed"] == FRAMES - 2
    causal = (out / "poses_causal.jsonl").read_text()
    assert causal.startswith(kept)  # the finished lines are never rewritten
    for s in ("right", "left"):
        _, records = read_poses(out / "poses.jsonl", s)
        assert [r.frame for r in records] == list(range(FRAMES))
        assert all(r.status == "ok" and r.keypoints21_m is not None for r in records)
        assert summary["hands"][s]["pose"]["fingertip_mm"]["median"] < 2.0
        assert ezc3d.c3d(str(out / s / "dots.c3d"))["data"]["points"].shape[2] == FRAMES
    assert ezc3d.c3d(str(out / "dots.c3d"))["data"]["points"].shape[2] == FRAMES
    # resuming a finished smoothed result leaves it as it is
    done = (out / "poses.jsonl").read_bytes()
    assert main([*args, "--resume"]) == 0
    assert (out / "poses.jsonl").read_bytes() == done
    assert json.loads((out / "summary.json").read_text())["processed"] == 0
    # a one-hand file is not continued as two hands
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(result / "poses.jsonl", one / "poses.jsonl")
    lines = (one / "poses.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    header = {**{k: v for k, v in header.items() if k != "hands"}, **header["hands"]["right"]}
    (one / "poses.jsonl").write_text(json.dumps(header) + "\n")
    assert main([*args, "--resume", "--out", str(one)]) == 2
    assert "holds one hand, not two" in capsys.readouterr().err


def test_the_right_hands_subject_and_each_hands_glove(tmp_path):
    from dotglove.track_both import two_hand_models
    from handmodel import DotGloveError, Subject, load_glove
    from handmodel.hand import JOINT_LIMITS

    glove = load_glove()
    subject = Subject("wearer", glove.dims, dict(JOINT_LIMITS), glove)
    hands = two_hand_models({"left": MODELS / "glove_left.json"}, subject)
    assert hands["right"][1] is subject.glove and hands["left"][0].side == "left"
    with pytest.raises(DotGloveError, match="--subject or --glove"):
        two_hand_models({"right": MODELS / "glove.json"}, subject)
    with pytest.raises(DotGloveError, match="per side"):
        two_hand_models({"both": None})


def test_the_right_hands_subject_is_in_its_header_and_run(take, tmp_path, capsys):
    from capture import read_take
    from dotglove.pipeline import PipelineOptions
    from dotglove.track_both import two_hand_models, two_hands_header
    from dotglove.twohands import TwoHandPipeline
    from handmodel import Subject, load_glove, save_subject
    from handmodel.hand import JOINT_LIMITS

    glove = load_glove()
    subject = Subject("wearer", glove.dims, dict(JOINT_LIMITS), glove)
    recording = read_take(take)
    pipeline = TwoHandPipeline(recording.rig, hands=two_hand_models(None, subject))
    header = two_hands_header(
        pipeline, recording, PipelineOptions(), subject=subject, subject_path="s.json"
    )
    right, left = header["hands"]["right"], header["hands"]["left"]
    assert right["subject"]["digest"] == subject.digest and right["subject"]["file"] == "s.json"
    assert right["run"]["subject"] == subject.digest
    assert left["subject"] is None and "subject" not in left["run"]
    pipeline.close()
    path = save_subject(subject, tmp_path / "s.json")
    args = ["track", str(take), "--hands", "both", "--subject", str(path), *GLOVES[:2]]
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    assert "--subject or --glove" in capsys.readouterr().err


def test_a_blank_frame_is_filled_in_each_hand_and_by_default_the_causal_is_kept(take, tmp_path):
    """``--smooth`` fills a black frame in each hand; without it (two hands: not smoothed
    by default, ``SMOOTH_BY_DEFAULT``) the result is the causal track."""
    import cv2

    blank = tmp_path / "take"
    shutil.copytree(take, blank)
    for cam in ("left", "right"):
        img = cv2.imread(str(blank / cam / "000001.png"))
        cv2.imwrite(str(blank / cam / "000001.png"), np.zeros_like(img))
    args = ["track", str(blank), "--hands", "both", "-q"]
    assert main([*args, "--smooth", "--out", str(tmp_path / "s")]) == 0
    assert main([*args, "--out", str(tmp_path / "c")]) == 0
    smoothed = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert not (tmp_path / "c" / "poses_causal.jsonl").exists()
    assert "smoothing" not in json.loads((tmp_path / "c" / "summary.json").read_text())
    for s in ("right", "left"):
        assert smoothed["smoothing"][s]["filled"] == 1
        _, causal = read_poses(tmp_path / "c" / "poses.jsonl", s)
        _, records = read_poses(tmp_path / "s" / "poses.jsonl", s)
        assert causal[1].status != "ok"  # the black frame, tracked causally
        assert [r.status for r in records] == ["ok", "filled", "ok", "ok"]
        assert records[1].q is not None and "filled by the smoother" in records[1].message
        # the causal run is the smoothed run's causal file, and the measured frames moved
        assert (tmp_path / "s" / "poses_causal.jsonl").read_text() == (
            tmp_path / "c" / "poses.jsonl"
        ).read_text()
        moved = [
            np.abs(r.q - c.q).max() for r, c in zip(records, causal, strict=True) if c.q is not None
        ]
        assert max(moved) > 0
        assert smoothed["hands"][s]["statuses"] == {"ok": 3, "filled": 1}


def test_ctrl_c_keeps_each_hands_filter_log_for_the_resume(take, tmp_path, monkeypatch):
    import os
    import signal

    from dotglove.twohands import TwoHandPipeline

    real = TwoHandPipeline.process_extracted

    def interrupt_after_frame_1(self, extracted, *, frame, **kw):
        if frame == 1:  # Ctrl-C while frame 1 is tracked: the run stops after it
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, extracted, frame=frame, **kw)

    out = tmp_path / "o"
    argv = ["track", str(take), "--hands", "both", "--smooth", "--out", str(out), "-q"]
    monkeypatch.setattr(TwoHandPipeline, "process_extracted", interrupt_after_frame_1)
    assert main(argv) == 130
    first = (out / "poses.jsonl").read_text()
    assert len(first.splitlines()) == 1 + 2
    logs = [out / f"filter_log_{s}.npy" for s in ("right", "left")]
    assert all(p.is_file() for p in logs)
    assert not (out / "dots.c3d").exists() and not (out / "right" / "poses.npz").exists()
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    monkeypatch.setattr(TwoHandPipeline, "process_extracted", real)
    assert main([*argv, "--resume"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed_from"] == 2 and summary["smoothing"]["left"]["frames"] == FRAMES
    assert (out / "poses_causal.jsonl").read_text().startswith(first)
    assert not any(p.exists() for p in logs)
    for s in ("right", "left"):
        assert summary["hands"][s]["statuses"] == {"ok": FRAMES}
        assert np.load(out / s / "poses.npz")["q"].shape == (FRAMES, 27)
    assert ezc3d.c3d(str(out / "dots.c3d"))["data"]["points"].shape[2] == FRAMES


def test_track_two_hands_makes_its_output_folder(take, tmp_path):
    """Called as a library (no CLI lock to create it), the folder is made, and the result
    is the causal track (two hands are not smoothed by default)."""
    from capture import read_take
    from dotglove.track_both import track_two_hands

    out = tmp_path / "new" / "deep"
    summary = track_two_hands(read_take(take), out, progress=False, exports=False)
    assert summary["processed"] == FRAMES and "smoothing" not in summary
    assert (out / "poses.jsonl").is_file() and not (out / "poses_causal.jsonl").exists()
