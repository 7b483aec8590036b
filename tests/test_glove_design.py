"""Designed dot colours (handmodel.design): deterministic, constrained, and better."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dotglove.cli import main
from handmodel import GLOVE_VERSION, HUES_DEG, DotGloveError, generate_glove, load_glove
from handmodel.design import (
    DesignOptions,
    _neighbourhoods,
    _State,
    adjacent_same_hue,
    design_hues,
    score_glove,
)
from handmodel.glove import DEFAULT_GLOVE

DESIGNED = DEFAULT_GLOVE.with_name("glove_designed.json")
OPT = DesignOptions(sweeps=2)


@pytest.fixture(scope="module")
def small():
    return generate_glove(n_dots=250, seed=3)


@pytest.fixture(scope="module")
def small_designed(small):
    return design_hues(small, OPT, seed=5)


def test_design_is_deterministic_for_a_seed(small, small_designed):
    hue, report = small_designed
    again, report2 = design_hues(small, OPT, seed=5)
    np.testing.assert_array_equal(hue, again)
    assert report == report2
    other, _ = design_hues(small, OPT, seed=6)
    assert np.any(other != hue)


def test_design_lowers_its_objective_and_keeps_the_constraints(small, small_designed):
    hue, report = small_designed
    assert report.objective_end < report.objective_start
    assert sum(report.moved) > 0
    designed = type(small)(**{**small.__dict__, "hue_index": hue})
    assert adjacent_same_hue(designed, OPT.adjacent_m) == 0
    counts = np.bincount(hue, minlength=len(HUES_DEG))
    assert counts.max() - counts.min() <= OPT.balance


def test_incremental_objective_matches_a_fresh_count(small, small_designed):
    # the sweeps update pair sums move by move; recounting every pair must agree
    hue, report = small_designed
    nbh = _neighbourhoods(small, OPT, np.random.default_rng(5))
    fresh = _State(hue, nbh, OPT).objective / (len(small) * OPT.views)
    assert fresh == pytest.approx(report.objective_end, rel=1e-4)


def test_linear_annealed_objective_also_matches_a_fresh_count(small):
    # the unsaturated loss (expected winning rivals) with annealing: same bookkeeping
    opt = DesignOptions(sweeps=2, views=4, saturate=0.0, anneal=50.0)
    hue, report = design_hues(small, opt, seed=2)
    # the first draws of the design's rng are its views
    nbh = _neighbourhoods(small, opt, np.random.default_rng(2))
    fresh = _State(hue, nbh, opt).objective / (len(small) * opt.views)
    assert fresh == pytest.approx(report.objective_end, rel=1e-4)
    assert report.objective_end < report.objective_start


def test_views_mark_moved_neighbours_among_seen_ones(small):
    nbh = _neighbourhoods(
        small, DesignOptions(lost_cross=0.5, lost_same=0.0), np.random.default_rng(0)
    )
    assert set(np.unique(nbh.view).tolist()) == {0, 1, 2}
    assert nbh.model.all()  # the pipeline's whole-glove model graph
    rows = np.repeat(np.arange(len(small)), np.diff(nbh.indptr))
    same_link = small.link[rows] == small.link[nbh.indices]
    assert not np.any(nbh.view[same_link] == 2)
    moved = np.mean(nbh.view[~same_link] == 2) / np.mean(nbh.view[~same_link] > 0)
    assert 0.4 < moved < 0.6
    by_side = _neighbourhoods(small, DesignOptions(whole=False), np.random.default_rng(0))
    assert not by_side.model.all()
    none = _neighbourhoods(
        small, DesignOptions(lost_cross=0.0, lost_same=0.0), np.random.default_rng(0)
    )
    assert none.view.max() == 1


def test_score_prefers_the_designed_hues(small, small_designed):
    designed = type(small)(**{**small.__dict__, "hue_index": small_designed[0]})
    before, after = score_glove(small, OPT, seed=1), score_glove(designed, OPT, seed=1)
    assert after["eq2"]["win_rate"] > before["eq2"]["win_rate"]
    assert after["eq1"]["win_rate"] > before["eq1"]["win_rate"]
    assert 0.0 <= after["eq1"]["win_rate"] <= 1.0


def test_committed_designed_glove_is_todays_dots_recoloured(glove):
    designed = load_glove(DESIGNED)
    assert json.loads(DESIGNED.read_text())["version"] == GLOVE_VERSION == 1
    np.testing.assert_array_equal(designed.p_rest_m, glove.p_rest_m)
    np.testing.assert_array_equal(designed.link, glove.link)
    assert adjacent_same_hue(designed) == 0
    counts = np.bincount(designed.hue_index, minlength=len(HUES_DEG))
    assert counts.max() - counts.min() <= DesignOptions().balance
    assert np.mean(designed.hue_index != glove.hue_index) > 0.3


def test_options_and_sizes_are_checked(small):
    with pytest.raises(DotGloveError, match="adjacent_m"):
        DesignOptions(adjacent_m=0.03)
    with pytest.raises(DotGloveError, match="keep"):
        DesignOptions(keep=0.0)
    with pytest.raises(DotGloveError, match="lost_cross"):
        DesignOptions(lost_cross=1.0)
    with pytest.raises(DotGloveError, match="saturate"):
        DesignOptions(saturate=-1.0)


def test_cli_design_writes_a_loadable_glove(tmp_path, capsys):
    out = tmp_path / "mine.json"
    assert main(["glove", "design", "--out", str(out), "--dots", "150", "--sweeps", "1"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["dots"] == 150 and doc["designed"]["adjacent_same_hue"] == 0
    assert doc["objective"]["designed"] <= doc["objective"]["greedy_hues"]
    assert len(load_glove(out)) == 150
    assert main(["glove", "design", "--out", str(tmp_path / "no" / "x.json")]) == 2
    assert capsys.readouterr().err.startswith("dotglove: error: ")
