"""``--hands left`` on ``synth``, ``track`` and ``demo``'s code path: a left-hand take
rendered, tracked end to end and scored; right-hand files stay as they were."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dotglove.cli import main
from dotglove.formats import read_poses
from handmodel import MIRROR, load_hand, mirror_configuration
from synth.motions import motion_q

FRAMES = 8


@pytest.fixture(scope="module")
def left_take(tmp_path_factory):
    path = tmp_path_factory.mktemp("left") / "take"
    args = ["synth", "--motion", "fist", "--frames", str(FRAMES), "--seed", "1"]
    assert main([*args, "--hands", "left", "--out", str(path), "-q"]) == 0
    return path


@pytest.fixture(scope="module")
def left_result(left_take, tmp_path_factory):
    out = tmp_path_factory.mktemp("left") / "out"
    assert main(["track", str(left_take), "--hands", "left", "--out", str(out), "-q"]) == 0
    return out


def test_left_motion_is_the_right_motion_mirrored_between_the_cameras():
    """Same seed: each left configuration is the right one's mirror image in the plane
    x = x_home midway between the cameras (same angles)."""
    right, left = load_hand(), load_hand(side="left")
    qr = motion_q("random", 5, seed=3, hand=right)
    ql = motion_q("random", 5, seed=3, hand=left)
    np.testing.assert_array_equal(ql[:, 7:], qr[:, 7:])
    for a, b in zip(qr, ql, strict=True):
        pr, pl = right.tip_positions(a), left.tip_positions(b)
        np.testing.assert_allclose(pl[:, 1:], pr[:, 1:], atol=1e-12)
        mid = 0.5 * (pl[:, 0] + pr[:, 0])  # one mirror plane for every tip and frame
        np.testing.assert_allclose(mid, mid[0], atol=1e-12)
        m = mirror_configuration(a, MIRROR)  # and that is a mirror_configuration shifted
        np.testing.assert_allclose(m[3:], b[3:], atol=1e-12)


def test_a_left_take_says_so(left_take):
    meta = json.loads((left_take / "take.json").read_text())
    assert meta["hand"]["side"] == "left"
    assert meta["glove"]["seed"] == 1  # the left glove's seed
    ids = np.load(left_take / "truth.npz")["dot_ids"]
    assert ids.min() == 1000 and ids.max() == 1999


def test_left_take_tracked_end_to_end(left_result):
    header, records = read_poses(left_result / "poses.jsonl")
    assert header["hand"]["side"] == "left"
    assert len(records) == FRAMES
    assert all(r.status == "ok" for r in records)
    labelled = [d[0] for r in records for d in r.dots if d[0] >= 0]
    assert labelled and min(labelled) >= 1000  # left glove ids only
    doc = json.loads((left_result / "summary.json").read_text())
    ident, pose = doc["identification"], doc["pose"]
    # Measured: precision 0.99+, fingertip median well under a millimetre (as the right).
    assert ident["precision"] > 0.97
    assert ident["recall_visible"] > 0.5
    assert pose["fingertip_mm"]["median"] < 2.0
    assert pose["joint_deg"]["median"] < 2.0


def test_eval_and_view_read_the_side_from_the_result(left_result, left_take, tmp_path, capsys):
    capsys.readouterr()
    assert main(["eval", str(left_result), str(left_take)]) == 0
    scores = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert scores["identification"]["precision"] > 0.97  # labels scored against left ids
    html = tmp_path / "v.html"
    assert main(["view", str(left_result), "--html", str(html)]) == 0
    assert html.stat().st_size > 1000


def test_the_wrong_hand_is_a_user_error(left_take, tmp_path, capsys):
    capsys.readouterr()
    assert main(["track", str(left_take), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dotglove: error: the take") and "--hands left" in err
    assert len(err.strip().splitlines()) == 1
    out = str(tmp_path / "o2")
    args = ["track", str(left_take), "--hands", "left", "--glove", "models/glove.json"]
    assert main([*args, "--out", out, "-q"]) == 2
    assert "is a right glove, not a left one" in capsys.readouterr().err


def test_right_hand_files_keep_their_form(tmp_path):
    """Without --hands a take and its result are what they were: no side anywhere."""
    take, out = tmp_path / "take", tmp_path / "out"
    assert main(["synth", "--motion", "open_palm", "--frames", "2", "--out", str(take), "-q"]) == 0
    assert "side" not in json.loads((take / "take.json").read_text())["hand"]
    assert main(["track", str(take), "--out", str(out), "-q"]) == 0
    header, records = read_poses(out / "poses.jsonl")
    assert set(header["hand"]) == {"length_m", "breadth_m"}
    labelled = [d[0] for r in records for d in r.dots if d[0] >= 0]
    assert labelled and max(labelled) < 1000


def test_left_demo_writes_everything_for_the_left_hand(tmp_path):
    import ezc3d

    from dotglove.demo import run_demo

    doc = run_demo(tmp_path / "demo", clips=(("pinch", 4),), progress=False, side="left")
    assert doc["frames"] == 4
    assert doc["identification"]["precision"] > 0.9
    header, _ = read_poses(tmp_path / "demo" / "poses.jsonl")
    assert header["hand"]["side"] == "left"
    c3d = ezc3d.c3d(str(tmp_path / "demo" / "dots.c3d"))  # a reader we did not write
    labels = c3d["parameters"]["POINT"]["LABELS"]["value"]  # the first 255 (then LABELS2 …)
    assert labels[:3] == ["D1000", "D1001", "D1002"]
    assert c3d["data"]["points"].shape[1] >= 1000  # the glove's dots, then the fitted tips
    for name in ("overlay.mp4", "viewer.html", "hand.bvh", "poses.npz"):
        assert (tmp_path / "demo" / name).stat().st_size > 0, name
