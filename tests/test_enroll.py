"""Enrollment of an unknown glove from two rendered stereo pairs of the flat hand."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from capture import StereoRig, save_rig, write_take
from dotglove.cli import main
from dotglove.enroll import EnrollError, glove_from_model_graph
from handmodel import load_glove, load_hand
from identify import ModelGraph
from synth import Renderer, RenderOptions, record

PALM = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])  # palm (+z wrist) toward the camera
BACK = np.array([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]])


@pytest.fixture(scope="module")
def flat_pairs(tmp_path_factory):
    hand, glove, rig = load_hand(), load_glove(), StereoRig.default()
    folder = tmp_path_factory.mktemp("enroll")
    frames = {}
    with Renderer(hand, glove, rig, RenderOptions()) as r:
        for name, R in (("palm", PALM), ("back", BACK)):
            q = hand.configuration(R_world_wrist=R, p_world_wrist_m=[0.03, 0.09, 0.40])
            f = r.render(q)
            frames[name] = f
            cv2.imwrite(str(folder / f"{name}_left.png"), f.left_bgr)
            cv2.imwrite(str(folder / f"{name}_right.png"), f.right_bgr)
    save_rig(rig, folder / "rig.yaml")
    return folder, frames, hand, glove


def enroll_argv(folder, out, rig=True):
    argv = [
        "enroll",
        "--palm",
        str(folder / "palm_left.png"),
        str(folder / "palm_right.png"),
        "--back",
        str(folder / "back_left.png"),
        str(folder / "back_right.png"),
        "--out",
        str(out),
    ]
    return [*argv, "--rig", str(folder / "rig.yaml")] if rig else argv


def test_enroll_recovers_the_glove(flat_pairs, tmp_path, capsys):
    folder, frames, _, truth_glove = flat_pairs
    out = tmp_path / "enrolled.json"
    assert main(enroll_argv(folder, out)) == 0
    assert "enrolled" in capsys.readouterr().out
    glove = load_glove(out)
    assert len(glove) > 500
    # The true identity of each enrolled dot: the rendered dot it was triangulated from.
    side_errors, link_ok = [], []
    for side, name in ((0, "palm"), (1, "back")):
        f = frames[name]
        vis = np.flatnonzero(f.visible_left & f.visible_right)
        sel = glove.side == side
        assert sel.sum() > 200
        # Camera-frame position of each enrolled dot = where it was seen.
        R, t = (PALM, BACK)[side], np.array([0.03, 0.09, 0.40])
        seen = glove.p_rest_m[sel] @ R.T + t
        _, k = cKDTree(f.xyz_cam_m[vis]).query(seen)
        true = vis[k]
        side_errors.append(
            np.median(np.linalg.norm(glove.p_rest_m[sel] - truth_glove.p_rest_m[true], axis=1))
        )
        link_ok.append(np.mean(glove.link[sel] == truth_glove.link[true]))
        assert np.mean(glove.hue_index[sel] == truth_glove.hue_index[true]) > 0.9
    assert max(side_errors) < 0.004
    assert min(link_ok) > 0.9


def test_a_take_tracks_with_the_enrolled_glove(flat_pairs, tmp_path):
    folder, *_ = flat_pairs
    out = tmp_path / "enrolled.json"
    assert main(enroll_argv(folder, out)) == 0
    take = record("open_palm", 6, seed=1)
    write_take(tmp_path / "take", take.iter_frames(), take.rig, take.fps, truth=take.truth)
    assert (
        main(
            [
                "track",
                str(tmp_path / "take"),
                "--out",
                str(tmp_path / "trk"),
                "--glove",
                str(out),
                "-q",
            ]
        )
        == 0
    )
    summary = json.loads((tmp_path / "trk" / "summary.json").read_text())
    assert "identification" not in summary  # enrolled ids cannot be scored against truth
    assert summary["statuses"].get("ok", 0) >= 5
    assert summary["pose"]["fingertip_mm"]["median"] < 10.0


def test_too_few_dots_on_a_side_is_refused():
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(40, 3)) * 0.01 + [0, 0, 0.4]
    model = ModelGraph.from_arrays(np.arange(40), xyz, np.zeros(40), np.zeros(40, int))
    with pytest.raises(EnrollError, match="the back side pair gave 0 triangulated dots"):
        glove_from_model_graph(model, load_hand())


def test_enroll_needs_a_rig_for_image_files(flat_pairs, tmp_path, capsys):
    folder, *_ = flat_pairs
    code = main(enroll_argv(folder, tmp_path / "g.json", rig=False))
    assert code == 2
    assert "needs --rig" in capsys.readouterr().err
    assert not (tmp_path / "g.json").exists()


def test_swapped_palm_and_back_are_refused(flat_pairs, tmp_path, capsys):
    """Each view must be the side it claims (a flat hand's back is its palm mirrored)."""
    folder, *_ = flat_pairs
    out = tmp_path / "g.json"
    argv = enroll_argv(folder, out)
    palm, back = argv.index("--palm"), argv.index("--back")
    argv[palm + 1 : palm + 3], argv[back + 1 : back + 3] = (
        argv[back + 1 : back + 3],
        argv[palm + 1 : palm + 3],
    )
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("dotglove: error: the --palm pair looks like the back")
    assert not out.exists()
