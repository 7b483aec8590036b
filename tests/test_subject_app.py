"""``dotglove subject``, ``track --subject``, other hands in ``synth`` and in ``enroll``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from capture import StereoRig, read_take
from dotglove.cli import main
from dotglove.enroll import enroll
from dotglove.exports import read_bvh
from dotglove.formats import read_poses
from dotglove.pipeline import Pipeline
from handmodel import (
    JOINT_LIMITS,
    SEGMENTS,
    HandDimensions,
    HandShape,
    Subject,
    load_glove,
    load_hand,
    load_subject,
    save_subject,
    stretch_glove,
)
from handmodel.glove import hand_from_document
from synth import Renderer, RenderOptions, own_glove_dots, record, record_to, worn_hand

DIMS = HandDimensions(0.205, 0.0936, HandShape.from_digit_scale({"thumb": 1.05, "ring": 0.95}))


@pytest.fixture(scope="module")
def subject_and_take(tmp_path_factory):
    """A subject of the true hand and glove (a perfect calibration), and a short take."""
    folder = tmp_path_factory.mktemp("subject")
    hand, glove = worn_hand(DIMS, "stretched")
    subject = Subject("true", DIMS, dict(JOINT_LIMITS), glove)
    path = save_subject(subject, folder / "subject.json")
    take = record_to(folder / "take", "fist", 8, seed=2, hand=hand, glove=glove, progress=False)
    return path, take, hand


def test_track_with_a_subject_uses_its_hand(subject_and_take, tmp_path, capsys):
    path, take, hand = subject_and_take
    out = tmp_path / "trk"
    assert main(["track", str(take), "--subject", str(path), "--out", str(out), "-q"]) == 0
    header, records = read_poses(out / "poses.jsonl")
    subject = load_subject(path)
    assert header["subject"]["digest"] == subject.digest
    assert header["subject"]["file"] == str(path)
    assert header["segment_lengths_m"] == pytest.approx(subject.segment_lengths(), abs=1e-9)
    posed = [r for r in records if r.q is not None]
    assert len(posed) >= 6
    for r in posed:  # the fingertips are the subject's hand at the pose, not the default's
        np.testing.assert_allclose(r.tips_m, hand.tip_positions(r.q), atol=1e-6)
    truth = read_take(take).truth
    err = [
        np.linalg.norm(r.tips_m - hand.tip_positions(truth.q[r.frame]), axis=1).max() for r in posed
    ]
    assert np.median(err) < 0.003
    bvh = read_bvh(out / "hand.bvh")
    k = bvh.names.index("index_pip")
    assert bvh.offsets[k][1] == pytest.approx(subject.segment_lengths()["index_proximal"] * 1e3)
    with np.load(out / "poses.npz") as z:
        assert list(z["segment_names"]) == list(SEGMENTS)
        assert z["tips_m"].shape == (8, 5, 3)
    capsys.readouterr()
    assert main(["track", str(take), "--subject", str(path), "--glove", str(path), "-q"]) == 2
    assert "give --subject or --glove" in capsys.readouterr().err


def test_pipeline_subject_and_its_errors(subject_and_take):
    path, take, _ = subject_and_take
    subject = load_subject(path)
    rig = read_take(take).rig
    pipe = Pipeline(rig, subject=subject)
    assert pipe.hand.segment_lengths() == pytest.approx(subject.segment_lengths())
    assert pipe.glove is subject.glove and pipe.subject is subject
    with pytest.raises(Exception, match="not both"):
        Pipeline(rig, subject=subject, glove=subject.glove)


def test_resume_refuses_another_subject(subject_and_take, tmp_path, glove):
    path, take, _ = subject_and_take
    out = tmp_path / "trk"
    assert main(["track", str(take), "--subject", str(path), "--out", str(out), "-q"]) == 0
    other = Subject("other", glove.dims, dict(JOINT_LIMITS), glove)
    other_path = save_subject(other, tmp_path / "other.json")
    argv = ["track", str(take), "--subject", str(other_path), "--out", str(out), "--resume", "-q"]
    assert main(argv) == 2


@pytest.mark.slow
def test_subject_command_calibrates_a_rendered_take(tmp_path, capsys):
    """The whole command on the rendered calibration sequence at 10 Hz (the benchmark
    runs it at 30 Hz and holds the targets)."""
    take = tmp_path / "cal"
    argv = ["synth", "--motion", "calibration", "--fps", "10", "--out", str(take)]
    argv += ["--hand-length-mm", "200", "--digit-scale", "thumb=1.05,ring=0.95"]
    assert main([*argv, "--glove-fit", "stretched", "-q"]) == 0
    out = tmp_path / "subject.json"
    argv = ["subject", str(take), "--out", str(out), "--passes", "1", "--keyframes", "16"]
    assert main([*argv, "--report", str(tmp_path / "r.json"), "-q"]) == 0
    text = capsys.readouterr().out
    assert "hand        length" in text and f"wrote {out}" in text
    subject = load_subject(out)
    meta = json.loads((take / "take.json").read_text())
    truth = load_hand(dims=hand_from_document(meta["hand"], "take")).segment_lengths()
    got = subject.segment_lengths()
    assert max(abs(got[k] - truth[k]) for k in SEGMENTS) < 0.003
    report = json.loads((tmp_path / "r.json").read_text())["report"]
    assert report["residual_mm"]["median_per_marker"] < 1.0
    assert len(report["residual_mm"]["per_marker"]) == len(subject.glove)


def test_subject_command_refuses_a_take_that_does_not_move(tmp_path, capsys):
    take = tmp_path / "flat"
    record_to(take, "open_palm", 32, seed=3, progress=False)
    out = tmp_path / "subject.json"
    assert main(["subject", str(take), "--out", str(out), "--passes", "1", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dotglove: error: the take does not move the thumb")
    assert "little finger" in err
    assert not out.exists()
    record_to(tmp_path / "short", "open_palm", 5, progress=False)
    assert main(["subject", str(tmp_path / "short"), "--out", str(out), "-q"]) == 2
    assert "needs the whole sequence" in capsys.readouterr().err


def test_synth_renders_another_hand_wearing_the_default_glove(tmp_path):
    argv = ["synth", "--motion", "fist", "--frames", "2", "--out", str(tmp_path / "t")]
    argv += ["--hand-length-mm", "175", "--digit-scale", "index=0.95"]
    assert main([*argv, "--glove-fit", "stretched", "--worn-seed", "4", "-q"]) == 0
    meta = json.loads((tmp_path / "t" / "take.json").read_text())
    dims = hand_from_document(meta["hand"], "take")
    assert dims.length_m == pytest.approx(0.175)
    assert dims.shape.scale_of("index_middle") == pytest.approx(0.95)
    assert meta["glove"]["fit"] == "stretched" and len(meta["glove"]["worn"]) == 12
    assert own_glove_dots(HandDimensions(0.165, 0.0755)) < 750 < own_glove_dots(HandDimensions())


def test_enroll_estimates_the_size_of_a_larger_hand():
    dims = HandDimensions(0.210, 0.210 * 0.0883 / 0.1933)
    hand, glove = worn_hand(dims, "stretched")
    rig = StereoRig.default()
    palm = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
    back = np.array([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]])
    pairs = []
    with Renderer(hand, glove, rig, RenderOptions()) as r:
        for R in (palm, back):
            f = r.render(hand.configuration(R_world_wrist=R, p_world_wrist_m=[0.03, 0.09, 0.4]))
            pairs.append((f.left_bgr, f.right_bgr))
    enrolled, _ = enroll(pairs[0], pairs[1], rig, load_hand())
    assert enrolled.dims.length_m == pytest.approx(0.210, rel=0.02)
    plain, _ = enroll(pairs[0], pairs[1], rig, load_hand(), estimate_scale=False)
    assert plain.dims == load_hand().dims


def test_stretched_glove_renders(tmp_path):
    hand = load_hand(dims=DIMS)
    glove = stretch_glove(load_glove(), DIMS)
    take = record("open_palm", 1, hand=hand, glove=glove)
    vis = take.truth.visible_left[0] & take.truth.visible_right[0]
    assert vis.sum() > 250
