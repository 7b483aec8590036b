"""Tests of dotglove.study: injected identification errors, fits, outputs, reproducibility."""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

import capture
import synth
from dotglove import study
from dotglove.study import (
    DROP_KINDS,
    KINDS,
    METHODS,
    WRONG_KINDS,
    StudyError,
    StudyOptions,
    parse_percentages,
    run_study,
)
from handmodel import SKIN_LINKS, load_glove


@pytest.fixture(scope="module")
def take_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("study") / "take"
    return synth.record_to(path, "open_palm", 5, progress=False)


@pytest.fixture(scope="module")
def take(take_dir: Path) -> capture.Take:
    return capture.read_take(take_dir)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dotglove")
    study.register(parser.add_subparsers(dest="command"))
    return parser


@pytest.fixture(scope="module")
def cli_run(take_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("study_out")
    args = _parser().parse_args(
        [
            "study",
            str(take_dir),
            "--out",
            str(out),
            "--rates",
            "0,50",
            "--drop-rates",
            "0,60",
            "--seed",
            "3",
            "--no-images",
            "-q",
        ]
    )
    assert args.func(args) == 0
    return out


def _conditions(out: Path) -> list[dict]:
    return json.loads((out / "study.json").read_text())["conditions"]


def _median(rows: list[dict], kind: str, rate: float, prior: bool, metric: str) -> float:
    """The condition's median error; infinite when no frame got a pose (fit rejected)."""
    (row,) = [r for r in rows if r["kind"] == kind and r["rate"] == rate and r["prior"] == prior]
    value = row["pose"][metric]["median"]
    return math.inf if value is None else value


def test_cli_writes_every_output(cli_run: Path) -> None:
    for name in ("study.csv", "study.json", "summary.txt", "study_fingertip_vs_error.png"):
        assert (cli_run / name).stat().st_size > 0, name
    assert (cli_run / "study_fingertip_vs_error.png").read_bytes()[:4] == b"\x89PNG"
    with (cli_run / "study.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    # 8 kinds x 2 rates x 2 fits, no end-to-end rows with --no-images.
    assert len(rows) == len(KINDS) * 2 * 2
    assert {r["kind"] for r in rows} == set(KINDS)
    for col in ("fingertip_mm_median", "joint_deg_p95", "wrist_mm_median", "wrist_deg_p95"):
        # Empty where no frame got a pose (the fit rejected every frame).
        assert all(r[col] == "" or float(r[col]) >= 0 for r in rows), col
        assert all((r[col] == "") == (r["frames_posed"] == "0") for r in rows), col
    doc = json.loads((cli_run / "study.json").read_text())
    assert doc["options"]["seed"] == 3
    assert set(doc["breakdown"]) == {f"{k}/{p}" for k in KINDS for p in ("kalman", "no_prior")}
    summary = (cli_run / "summary.txt").read_text()
    assert "fingertip median error < 5 mm" in summary
    assert "wrong_uniform" in summary


def test_measured_rates_match_the_injected_ones(cli_run: Path) -> None:
    for r in _conditions(cli_run):
        if r["kind"] in WRONG_KINDS:
            assert r["wrong_rate"] == pytest.approx(r["rate"], abs=0.01)
            assert r["missing_rate"] == 0.0
        else:
            assert r["missing_rate"] == pytest.approx(r["rate"], abs=0.01)
            assert r["wrong_rate"] == 0.0
        if r["kind"] in ("wrong_fingertips", "drop_fingertips") and r["rate"] > 0:
            # Concentrated on fingertips: every fingertip dot is hit before any other.
            assert r["fingertip_error_rate"] == 1.0


def test_error_free_labels_give_the_best_pose(cli_run: Path) -> None:
    rows = _conditions(cli_run)
    for kind in KINDS:
        for prior in (True, False):
            clean = _median(rows, kind, 0.0, prior, "fingertip_mm")
            worst_rate = 0.5 if kind in WRONG_KINDS else 0.6
            assert clean < 1.0  # true labels, sub-millimetre noise
            assert clean < _median(rows, kind, worst_rate, prior, "fingertip_mm"), kind


def test_pose_error_grows_with_the_wrong_label_rate(cli_run: Path) -> None:
    rows = _conditions(cli_run)
    for kind in WRONG_KINDS:
        for prior in (True, False):
            for metric in ("fingertip_mm", "joint_deg"):
                lo = _median(rows, kind, 0.0, prior, metric)
                hi = _median(rows, kind, 0.5, prior, metric)
                assert hi > lo, (kind, prior, metric)
    # Fingertip-concentrated errors hurt the fingertips far more than uniform ones.
    for prior in (True, False):
        uniform = _median(rows, "wrong_uniform", 0.5, prior, "fingertip_mm")
        tips = _median(rows, "wrong_fingertips", 0.5, prior, "fingertip_mm")
        assert tips > 2 * uniform


def test_same_seed_same_numbers_other_seed_other_numbers(take: capture.Take, cli_run: Path) -> None:
    opts = StudyOptions(rates=(0.0, 0.5), drop_rates=(0.0, 0.6), seed=3, end_to_end=False)
    again = run_study(take, opts).to_json()["conditions"]
    first = _conditions(cli_run)
    assert json.dumps(again) == json.dumps(first)
    other = StudyOptions(
        rates=(0.5,), drop_rates=(0.6,), kinds=("wrong_uniform",), seed=4, end_to_end=False
    )
    other_rows = run_study(take, other).to_json()
    same_rows = [r for r in first if r["kind"] == "wrong_uniform" and r["rate"] == 0.5]
    assert [r["pose"] for r in other_rows["conditions"]] != [r["pose"] for r in same_rows]


def test_end_to_end_methods_side_by_side(take: capture.Take, tmp_path: Path) -> None:
    opts = StudyOptions(rates=(0.0,), drop_rates=(0.0,), kinds=("wrong_uniform",), n_frames=3)
    result = run_study(take, opts)
    e2e = {
        (r.condition.kind, r.condition.prior): r for r in result.results if r.condition.rate is None
    }
    assert set(e2e) == {(m, p) for m in METHODS for p in (True, False)}
    for r in e2e.values():
        assert 0.0 <= r.wrong_rate <= 1.0 and 0.0 <= r.missing_rate <= 1.0
        assert r.pose["frames"] == 3
    # The paper's finding: eq. (2) labels better than eq. (1).
    assert e2e["e2e_eq2", True].wrong_rate < e2e["e2e_eq1", True].wrong_rate
    assert e2e["e2e_tracking", True].pose["frames_posed"] == 3
    assert 0.0 < result.triangulation_error_mm["median"] < 2.0
    paths = study.write_study(result, tmp_path / "out", plots=False)
    assert "fingertip_plot" not in paths
    text = paths["summary"].read_text()
    assert "e2e_eq1" in text and "triangulation error" in text


def test_plausible_errors_are_plausible(take: capture.Take) -> None:
    glove = load_glove()
    opts = StudyOptions()
    (frame,) = study.clean_frames(take.truth, 1, opts)
    injector = study.run._Injector(glove, opts)
    row = {int(i): k for k, i in enumerate(glove.ids)}
    rng = np.random.default_rng(0)
    nb = injector.apply(frame, "wrong_neighbour", 0.3, rng)
    hue = injector.apply(frame, "wrong_hue", 0.3, rng)
    assert nb.wrong == hue.wrong == round(0.3 * len(frame.ids))
    for obs, check in ((nb, "neighbour"), (hue, "hue")):
        changed = np.flatnonzero(obs.ids != frame.ids)
        a = np.array([row[int(i)] for i in frame.ids[changed]])
        b = np.array([row[int(i)] for i in obs.ids[changed]])
        d = np.linalg.norm(glove.p_rest_m[a] - glove.p_rest_m[b], axis=1)
        if check == "neighbour":
            assert np.all(d <= opts.neighbour_radius_m + 1e-9)
            assert np.all(glove.side[a] == glove.side[b])
        else:
            assert np.all(glove.hue_index[a] == glove.hue_index[b])
            assert np.all(d >= opts.same_hue_min_m)
    finger = injector.apply(frame, "drop_finger", 0.02, rng)
    dropped = np.setdiff1d(frame.ids, finger.ids)
    names = np.asarray(SKIN_LINKS)[glove.link[[row[int(i)] for i in dropped]]]
    assert dropped.size == round(0.02 * len(frame.ids))
    assert all(n.startswith("index_") for n in names)


def test_bad_input_is_a_clear_error(take: capture.Take) -> None:
    no_truth = capture.Take.from_arrays(take.rig, [take.frame(0)[0]], [take.frame(0)[1]], 30.0)
    with pytest.raises(StudyError, match="no truth"):
        run_study(no_truth, StudyOptions(end_to_end=False))
    with pytest.raises(StudyError, match="percentages"):
        parse_percentages("0,five")
    with pytest.raises(StudyError, match="between 0 and 100"):
        parse_percentages("0,150")
    assert parse_percentages("0, 5,50") == (0.0, 0.05, 0.5)
    with pytest.raises(StudyError, match="unknown error kinds"):
        StudyOptions(kinds=("wrong_everything",))
    with pytest.raises(StudyError, match="n_frames"):
        StudyOptions(n_frames=0)
    with pytest.raises(StudyError, match="finger"):
        StudyOptions(finger="sixth")
    assert set(WRONG_KINDS) | set(DROP_KINDS) == set(KINDS)


def test_breakdown_points(cli_run: Path) -> None:
    b = json.loads((cli_run / "study.json").read_text())["breakdown"]
    # All fingertip dots mislabelled: the fingertips are lost whatever the prior.
    assert b["wrong_fingertips/kalman"]["fails_at_rate"] == 0.5
    assert b["wrong_fingertips/kalman"]["max_ok_rate"] == 0.0
    # Uniformly dropped dots leave enough on every link.
    assert b["drop_uniform/kalman"]["max_ok_rate"] == 0.6
    assert b["drop_uniform/kalman"]["fails_at_rate"] is None


def test_frames_without_pose_count_as_infinite_error() -> None:
    from handmodel import load_hand

    hand = load_hand()
    q_true = np.stack([hand.neutral_q()] * 4)
    assert study.run._tip_median_all(hand, q_true, q_true) == 0.0
    q = q_true.copy()
    q[:1] = np.nan  # a third of the frames without a pose: the median is still finite
    assert study.run._tip_median_all(hand, q[:3], q_true[:3]) == 0.0
    q[:3] = np.nan
    assert study.run._tip_median_all(hand, q, q_true) == math.inf
