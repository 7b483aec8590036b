"""Offline smoothing end to end: a rendered take with blank frames, filled and marked; an
interrupted run resumed and smoothed; the files each step leaves."""

from __future__ import annotations

import json
import os
import signal

import jsonschema
import numpy as np
import pytest

from capture import Take
from dotglove.cli import main
from dotglove.formats import read_poses
from dotglove.keypoints import keypoints21
from dotglove.offline import track_take
from dotglove.replay import replay_messages
from dotglove.smoothing import measurement_trust, trusted_dots
from dotglove.stream import SCHEMA_PATH
from dotglove.xrhand import XrHandMapper
from fitting.digits import DIGIT_JOINTS, digit_of_dots
from fitting.smooth import SmoothOptions
from handmodel import DIGITS
from synth import record

BLANK = range(8, 11)  # 0.1 s without the hand


@pytest.fixture(scope="module")
def occluded(tmp_path_factory):
    """A rendered take whose frames 8-10 are black (the hand out of view)."""
    take = record("grasp_sequence", 24, seed=7)
    frames = list(take.iter_frames())
    black = np.zeros_like(frames[0][0])
    left = [black if i in BLANK else f[0] for i, f in enumerate(frames)]
    right = [black if i in BLANK else f[1] for i, f in enumerate(frames)]
    return Take.from_arrays(take.rig, left, right, take.fps, take.truth, take.meta)


def _tip_mm(hand, q, q_true):
    return np.linalg.norm(hand.tip_positions(q) - hand.tip_positions(q_true), axis=1) * 1e3


def test_blank_frames_are_filled_and_marked(occluded, tmp_path, hand, glove):
    out = tmp_path / "out"
    summary = track_take(occluded, out, hand=hand, glove=glove, progress=False, keypoints21=True)
    header, records = read_poses(out / "poses.jsonl")
    c_header, causal = read_poses(out / "poses_causal.jsonl")
    assert header["smoothing"]["method"] == "rts" and "smoothing" not in c_header
    assert not (out / "filter_log.npy").exists()
    assert [r.status for r in causal[8:11]] == ["predicted"] * 3
    assert [r.status for r in records] == ["ok"] * 8 + ["filled"] * 3 + ["ok"] * 13
    assert summary.smoothing["filled"] == 3 and summary.statuses == {"ok": 21, "filled": 3}
    truth = occluded.truth.q
    for f in BLANK:
        rec = records[f]
        assert "predicted" in rec.message and rec.rms_mm is None
        # Fingers the frames around the gap saw are filled; any other is a guess.
        assert "filled" in {d["status"] for d in rec.digits.values()}
        assert {d["status"] for d in rec.digits.values()} <= {"filled", "uncertain", "lost"}
        assert np.median(_tip_mm(hand, rec.q, truth[f])) < 5.0
    # Filled is better than the causal prediction it replaces.
    assert sum(_tip_mm(hand, records[f].q, truth[f]).mean() for f in BLANK) < sum(
        _tip_mm(hand, causal[f].q, truth[f]).mean() for f in BLANK
    )
    # Measured frames keep their dots and labels; smoothing does not make them worse.
    assert all(np.array_equal(a.dots, b.dots) for a, b in zip(records, causal, strict=True))
    err = [np.median(_tip_mm(hand, r.q, truth[f])) for f, r in enumerate(records) if f not in BLANK]
    err_c = [
        np.median(_tip_mm(hand, r.q, truth[f])) for f, r in enumerate(causal) if f not in BLANK
    ]
    assert np.median(err) <= np.median(err_c) + 0.1
    assert all(set(r.digits) == set(DIGITS) for r in records)
    # Keypoints and fingertips follow the smoothed pose, the filled ones included.
    for f in (3, 9):
        np.testing.assert_allclose(
            records[f].keypoints21_m, keypoints21(hand, records[f].q), atol=1e-6
        )
        np.testing.assert_allclose(records[f].tips_m, hand.tip_positions(records[f].q), atol=1e-6)
    for name in ("hand.glb", "hand.trc", "hand.mot", "hand.bvh", "dots.c3d", "poses.npz"):
        assert (out / name).stat().st_size > 0, name
    npz = np.load(out / "poses.npz")
    assert list(npz["status"][8:11]) == ["filled"] * 3
    # dotglove replay streams the smoothed take, filled frames and digits within the schema.
    validator = jsonschema.Draft202012Validator(json.loads(SCHEMA_PATH.read_text()))
    for msg in replay_messages(records, XrHandMapper(hand)):
        validator.validate(json.loads(json.dumps(msg)))


def test_an_interrupted_run_resumes_and_is_smoothed_once(occluded, tmp_path, hand, glove):
    out = tmp_path / "out"

    def stop_at_12(result, _left, _right):
        if result.frame == 12:
            os.kill(os.getpid(), signal.SIGINT)

    first = track_take(occluded, out, hand=hand, glove=glove, progress=False, on_frame=stop_at_12)
    assert first.interrupted and first.smoothing is None
    header, records = read_poses(out / "poses.jsonl")
    assert "smoothing" not in header and len(records) == 13
    assert (out / "filter_log.npy").is_file() and not (out / "poses_causal.jsonl").exists()
    second = track_take(occluded, out, hand=hand, glove=glove, progress=False, resume=True)
    assert second.resumed_from == 13 and not second.interrupted
    header, records = read_poses(out / "poses.jsonl")
    assert "smoothing" in header and [r.frame for r in records] == list(range(24))
    assert [r.status for r in records[8:11]] == ["filled"] * 3
    third = track_take(occluded, out, hand=hand, glove=glove, progress=False, resume=True)
    assert third.resumed_from == 24 and third.smoothing is None  # nothing left to do
    _, again = read_poses(out / "poses.jsonl")
    assert [r.status for r in again] == [r.status for r in records]
    np.testing.assert_allclose([r.q for r in again], [r.q for r in records], atol=1e-6)
    # Without smoothing, the causal file is the result and nothing else is left behind.
    plain = tmp_path / "plain"
    track_take(occluded, plain, hand=hand, glove=glove, progress=False, smooth=False)
    header, records = read_poses(plain / "poses.jsonl")
    assert "smoothing" not in header and records[9].status == "predicted"
    assert not (plain / "poses_causal.jsonl").exists() and not (plain / "filter_log.npy").exists()


def test_live_tracking_cannot_smooth(tmp_path, capsys):
    code = main(["track", "--live", "--camera", "0", "--smooth", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == [err[0]] and err[0].startswith("dotglove: error:")
    assert "--live" in err[0]


def test_digits_reported_as_guesses_are_weighted_down_and_kept_out_of_the_refit(hand, glove):
    statuses = [["tracked"] * 5, ["uncertain", "tracked", "lost", "tracked", "tracked"]]
    w = measurement_trust(hand, statuses, SmoothOptions(uncertain_trust=0.25, lost_trust=0.0))
    assert w.shape == (2, hand.nv) and np.all(w[0] == 1.0)
    thumb = [hand.q_index(j) - 1 for j in DIGIT_JOINTS["thumb"]]
    middle = [hand.q_index(j) - 1 for j in DIGIT_JOINTS["middle"]]
    np.testing.assert_array_equal(w[1, thumb], 0.25)
    np.testing.assert_array_equal(w[1, middle], 0.0)
    assert np.all(np.delete(w[1], thumb + middle) == 1.0)  # the wrist and the tracked digits
    ids = glove.ids
    trusted = trusted_dots(glove, ids, statuses[1])
    part = digit_of_dots(glove, ids)
    np.testing.assert_array_equal(trusted, ~np.isin(part, [DIGITS.index("thumb"), 2]))
    assert trusted[part == -1].all()
