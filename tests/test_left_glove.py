"""The left glove: its ids, hues and file, and that eq. (2) tells it from the right glove."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from dotglove.pipeline import model_graph_from_glove
from handmodel import (
    HUES_DEG,
    SKIN_LINKS,
    GloveFileError,
    HandSurface,
    default_glove_path,
    generate_glove,
    glove_stats,
    load_glove,
    load_hand,
)
from handmodel.build import main as build_main
from handmodel.glove import LEFT_FIRST_ID, LEFT_GLOVE_SEED
from handmodel.model import default_urdf
from identify import Dots3D, IdentifyParams, build_data_graph, identify
from synth.motions import motion_q
from synth.skin import skin_dots


@pytest.fixture(scope="module")
def left_glove():
    return load_glove(side="left")


def test_committed_left_files_are_what_build_side_left_writes(tmp_path, left_glove):
    """``python -m handmodel.build --side left`` writes the committed files, byte for byte."""
    assert build_main(["--side", "left", "--out", str(tmp_path)]) == 0
    path = tmp_path / "glove_left.json"
    assert path.read_bytes() == default_glove_path("left").read_bytes()
    assert (tmp_path / "left_hand.urdf").read_bytes() == default_urdf("left").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["glove_left.json", "left_hand.urdf"]
    again = generate_glove(seed=LEFT_GLOVE_SEED, side="left", first_id=LEFT_FIRST_ID)
    np.testing.assert_array_equal(again.p_rest_m, left_glove.p_rest_m)
    np.testing.assert_array_equal(again.hue_index, left_glove.hue_index)
    assert left_glove.hand_side == "left" and left_glove.seed == LEFT_GLOVE_SEED
    assert json.loads(path.read_text())["hand"]["side"] == "left"
    # A right glove file has no side (absent means right): its bytes are as they were.
    assert "side" not in json.loads(default_glove_path("right").read_text())["hand"]


def test_the_file_names_its_hand(tmp_path, glove, left_glove):
    with pytest.raises(GloveFileError, match="is a left glove, not a right one"):
        load_glove(default_glove_path("left"), side="right")
    assert load_glove(default_glove_path("left")).hand_side == "left"
    doc = json.loads(default_glove_path("left").read_text())
    doc["hand"]["side"] = "middle"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(GloveFileError, match=r"hand\.side must be 'right' or 'left'"):
        load_glove(bad)


def test_left_ids_are_their_own_range(glove, left_glove):
    np.testing.assert_array_equal(left_glove.ids, np.arange(1000, 2000))
    assert not np.intersect1d(glove.ids, left_glove.ids).size


def test_left_hues_are_the_same_eleven_and_balanced(left_glove):
    s = glove_stats(left_glove)
    assert len(left_glove) == 1000
    assert sorted(set(left_glove.hue_deg.tolist())) == sorted(HUES_DEG)
    counts = list(s["hue_counts"].values())
    assert max(counts) - min(counts) <= 3
    assert s["nearest_neighbour_same_hue_share"] < 0.02
    assert 5.8 <= s["spacing_mm"]["median"] <= 7.5
    assert s["neighbours_within_20mm"]["min"] >= 8


def test_left_dots_sit_on_the_left_skin_and_links(left_glove):
    assert HandSurface(side="left").surface_error(left_glove.p_rest_m).max() < 0.5e-3
    left = load_hand(side="left")
    T = left.placements(left.rest_q())
    for k, name in enumerate(SKIN_LINKS):
        sel = left_glove.link == k
        world = left_glove.p_link_m[sel] @ T[name].rotation.T + T[name].translation
        np.testing.assert_allclose(world, left_glove.p_rest_m[sel], atol=1e-8)
    np.testing.assert_allclose(left_glove.weights.sum(axis=1), 1.0, atol=1e-8)


def test_left_glove_is_not_the_right_glove_mirrored(glove, left_glove):
    """A mirror image keeps every distance and hue, so eq. (2) could not tell them apart."""
    d, k = cKDTree(glove.p_rest_m).query(left_glove.p_rest_m * [-1.0, 1.0, 1.0])
    assert np.median(d) > 1.5e-3  # spacing is ~6 mm: the dots are elsewhere
    same_hue = np.mean(glove.hue_index[k] == left_glove.hue_index)
    assert same_hue < 0.2  # about 1/11 by chance


def _identify_posed(hand, glove, model, motion, seed, frame):
    rng = np.random.default_rng(seed)
    q = motion_q(motion, frame + 1, seed=seed, hand=hand)[frame]
    p, n = skin_dots(hand, glove, q)
    seen = np.sum(n * -p, axis=1) > 0.1 * np.linalg.norm(p, axis=1)  # faces the camera
    x = p[seen] + rng.normal(0.0, 0.0002, (int(seen.sum()), 3))  # triangulation-like noise
    hue = glove.hue_deg[seen] + rng.uniform(-5.0, 5.0, int(seen.sum()))
    uv = np.zeros((len(x), 2))
    graph = build_data_graph(Dots3D(x, hue, uv, uv, np.arange(len(x)), np.arange(len(x))))
    labels = identify(graph, model, IdentifyParams.recommended())
    per_neighbour = labels.log_score / np.maximum(graph.degree(), 1)
    # Confident and explained: a clear winner whose neighbours match on average (a fifth
    # of them at the floor of −8 would give −1.6).
    sure = (labels.confidence >= 0.9) & (per_neighbour > -1.5)
    return sure, labels.model_id == glove.ids[seen]


@pytest.mark.parametrize("motion", ["grasp_sequence", "random"])
def test_right_model_graph_on_left_glove_dots_gives_few_confident_labels(glove, left_glove, motion):
    """eq. (2) with the right glove's model graph, on posed dots of either glove (tuning
    seeds): the right glove's are mostly labelled surely, the left glove's seldom."""
    model = model_graph_from_glove(glove)
    right_hand, left_hand = load_hand(), load_hand(side="left")
    for seed, frame in ((0, 0), (1, 25)):
        sure_r, correct_r = _identify_posed(right_hand, glove, model, motion, seed, frame)
        sure_l, _ = _identify_posed(left_hand, left_glove, model, motion, seed, frame)
        assert sure_r.mean() > 0.5 and correct_r[sure_r].mean() > 0.97
        assert sure_l.mean() < 0.08, (motion, seed, sure_l.mean())
