"""The dot glove: placement on the skin, spacing, hues, and the file format."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from handmodel import (
    DIGITS,
    GLOVE_VERSION,
    HUES_DEG,
    SKIN_LINKS,
    GloveFileError,
    HandDimensions,
    HandSurface,
    generate_glove,
    glove_stats,
    load_glove,
    load_hand,
    save_glove,
)
from handmodel.glove import DEFAULT_GLOVE, MIN_GAP_M
from handmodel.hand import digit_links


def test_default_glove_is_the_paper_glove(glove):
    assert len(glove) == 1000
    assert glove.dot_radius_m == pytest.approx(0.0025)
    assert len(HUES_DEG) == 11
    assert 60.0 not in HUES_DEG  # yellow is left out (method.md §1)
    assert np.all(np.diff(HUES_DEG) >= 30.0)


def test_committed_glove_is_reproducible_from_its_seed(glove):
    again = generate_glove(seed=glove.seed)
    np.testing.assert_array_equal(again.p_rest_m, glove.p_rest_m)
    np.testing.assert_array_equal(again.hue_index, glove.hue_index)
    np.testing.assert_array_equal(again.link, glove.link)


def test_every_dot_lies_on_the_skin_of_its_link(glove):
    err = HandSurface(glove.dims).surface_error(glove.p_rest_m)
    assert err.max() < 0.5e-3
    # On a phalanx, a dot sits beside the link's bone: within the skin radius of its axis
    # and along it, no further than a joint's skinning band beyond either end.
    for digit in DIGITS:
        lengths = glove.dims.phalanx_lengths(digit)
        r_max = max(glove.dims.radii(digit))
        for name, length in zip(digit_links(digit), lengths, strict=True):
            p = glove.p_link_m[glove.link == SKIN_LINKS.index(name)]
            assert np.hypot(p[:, 0], p[:, 2]).max() <= r_max + 1e-4, name
            assert p[:, 1].min() > -0.6 * r_max and p[:, 1].max() < length + 1e-4, name


def test_link_frame_and_rest_positions_agree(glove):
    hand = load_hand()
    T = hand.placements(hand.rest_q())
    for k, name in enumerate(SKIN_LINKS):
        sel = glove.link == k
        world = glove.p_link_m[sel] @ T[name].rotation.T + T[name].translation
        np.testing.assert_allclose(world, glove.p_rest_m[sel], atol=1e-8)
        np.testing.assert_allclose(
            glove.n_link[sel] @ T[name].rotation.T, glove.n_rest[sel], atol=1e-8
        )


def test_spacing_and_neighbour_statistics(glove):
    s = glove_stats(glove)
    # Printed dots never touch, and are spread evenly (about 7 mm spacing, method.md §7).
    assert s["spacing_mm"]["min"] >= (2 * glove.dot_radius_m + MIN_GAP_M) * 1e3 - 1e-6
    assert 5.8 <= s["spacing_mm"]["median"] <= 7.5
    nb = s["neighbours_within_20mm"]
    assert 25 <= nb["mean"] <= 45  # method.md §7: about 28 on a flat patch
    assert nb["min"] >= 8  # eq. (2) needs a few neighbours even at fingertips
    assert min(nb["per_link"].values()) >= 15
    counts = list(s["hue_counts"].values())
    assert max(counts) - min(counts) <= 3
    assert s["nearest_neighbour_same_hue_share"] < 0.02
    palmar, dorsal = s["palmar_dorsal"]
    assert abs(palmar - dorsal) < 100
    assert min(s["dots_per_link"].values()) >= 10


def test_near_neighbours_rarely_share_a_hue(glove):
    tree = cKDTree(glove.p_rest_m)
    pairs = tree.query_pairs(0.009, output_type="ndarray")
    same = glove.hue_index[pairs[:, 0]] == glove.hue_index[pairs[:, 1]]
    assert same.mean() < 0.02


def test_skinning_weights_sum_to_one_and_include_the_owner(glove):
    np.testing.assert_allclose(glove.weights.sum(axis=1), 1.0, atol=1e-8)
    owner_w = glove.weights[np.arange(len(glove)), glove.link]
    assert np.all(owner_w >= 0.5 - 1e-9)
    assert np.any(owner_w < 0.99)  # some dots sit on a joint's band


def test_round_trip(tmp_path, glove):
    path = save_glove(glove, tmp_path / "g.json")
    back = load_glove(path)
    for name in ("ids", "hue_index", "link", "side", "p_link_m", "n_link", "p_rest_m", "n_rest"):
        np.testing.assert_array_equal(getattr(back, name), getattr(glove, name), err_msg=name)
    np.testing.assert_allclose(back.weights, glove.weights, atol=0)
    assert back.dims == glove.dims
    assert back.dot_radius_m == glove.dot_radius_m


def test_committed_file_is_the_default():
    assert DEFAULT_GLOVE.is_file()


def test_other_hand_sizes_get_their_own_glove():
    small = generate_glove(HandDimensions(0.17, 0.078), n_dots=600, seed=3)
    assert len(small) == 600
    assert HandSurface(small.dims).surface_error(small.p_rest_m).max() < 0.5e-3


def _rewrite(tmp_path, glove, edit):
    path = save_glove(glove, tmp_path / "g.json")
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    return path


def test_glove_of_another_version_is_refused(tmp_path, glove):
    path = _rewrite(tmp_path, glove, lambda d: d.update(version=GLOVE_VERSION + 1))
    with pytest.raises(GloveFileError, match=r"has version 2; this dotglove reads version 1"):
        load_glove(path)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(format="other"), "not a dotglove glove file"),
        (lambda d: d["dots"].pop("p_link_m"), "lack the field 'p_link_m'"),
        (lambda d: d["dots"]["p_rest_m"].pop(), r"has shape \(999, 3\), expected \(1000, 3\)"),
        (lambda d: d["dots"]["hue_index"].__setitem__(0, 11), r"hue_index must lie in \[0, 11\)"),
        (lambda d: d["dots"]["id"].__setitem__(1, 0), "not unique"),
        (lambda d: d["dots"]["n_link"][0].__setitem__(0, float("nan")), "NaN"),
        (lambda d: d["dots"]["weights"].__setitem__(0, [[0, 0.5]]), "sum to 1"),
        (lambda d: d.update(links=["palm"]), "names links"),
    ],
)
def test_malformed_glove_files_name_the_problem(tmp_path, glove, edit, message):
    path = _rewrite(tmp_path, glove, edit)
    with pytest.raises(GloveFileError, match=message):
        load_glove(path)


def test_missing_and_non_json_glove_files(tmp_path):
    with pytest.raises(GloveFileError, match="does not exist"):
        load_glove(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(GloveFileError, match="not readable JSON"):
        load_glove(bad)
