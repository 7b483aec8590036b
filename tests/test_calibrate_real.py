"""Calibration on real photos: OpenCV's own stereo sample pairs (Debian's ``opencv-doc``).

13 real 640×480 pairs of a 9×6 board. Before the corner order was made consistent across
the two views by construction, ``calibrate`` refused them with a stereo RMS of 42.9 px
(one view's corner list reversed by an unstable sign test); plain OpenCV, given the same
corners, is the reference for baseline and rotation. ``scripts/test`` installs the
package; without it these tests are skipped, saying so.
"""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from capture import (
    BoardSpec,
    CalibrationError,
    calibrate_stereo,
    detect_pair,
    iter_pairs,
    orient_like,
)

DATA = Path("/usr/share/doc/opencv-doc/examples/data")
NUMBERS = ("01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14")
BOARD = BoardSpec(9, 6, 0.025)


def _sample(name: str, dst: Path) -> bool:
    for src in (DATA / name, DATA / f"{name}.gz"):
        if src.is_file():
            if src.suffix == ".gz":
                with gzip.open(src, "rb") as fi, open(dst, "wb") as fo:
                    shutil.copyfileobj(fi, fo)
            else:
                shutil.copy(src, dst)
            return True
    return False


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    root = tmp_path_factory.mktemp("opencv_samples")
    for side in ("left", "right"):
        (root / side).mkdir()
        for n in NUMBERS:
            if not _sample(f"{side}{n}.jpg", root / side / f"{n}.jpg"):
                pytest.skip(f"OpenCV's stereo samples are not installed ({DATA}: opencv-doc)")
    return root


@pytest.fixture(scope="module")
def calibration(samples):
    return calibrate_stereo(iter_pairs([str(samples)]), BOARD)


def test_real_pairs_calibrate_below_a_quarter_pixel(calibration):
    rep = calibration.report
    assert rep.n_both == 13
    assert rep.rms_stereo_px <= 0.25
    assert max(rep.rms_left_px, rep.rms_right_px) <= 0.25
    assert rep.rectified_row_error_px < 0.2


def test_baseline_and_rotation_agree_with_plain_opencv(samples, calibration):
    pairs = list(iter_pairs([str(samples)]))
    corners = [detect_pair(p.left, p.right, BOARD) for p in pairs]
    obj = [BOARD.object_points_m()] * len(corners)
    rms, *_, R, T, _, _ = cv2.stereoCalibrate(
        obj,
        [c[0] for c in corners],
        [c[1] for c in corners],
        None,
        None,
        None,
        None,
        (640, 480),
        flags=0,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-6),
    )
    rig = calibration.rig
    assert rig.baseline_m == pytest.approx(float(np.linalg.norm(T)), rel=0.005)
    d_rot, _ = cv2.Rodrigues(rig.R.T @ R)
    assert np.degrees(np.linalg.norm(d_rot)) < 0.05
    assert calibration.report.rms_stereo_px == pytest.approx(rms, abs=0.02)


def test_report_draws_the_best_and_the_worst_pair(calibration, tmp_path):
    from capture import write_report

    paths = write_report(calibration, BOARD, tmp_path)
    pic = cv2.imread(str(paths[1]))
    assert pic.shape == (960, 1280, 3)  # two rows: best, worst
    assert calibration.worst.name == calibration.report.worst_views[0]


def test_pairs_out_of_step_are_refused_naming_the_cause(samples, tmp_path):
    bad = tmp_path / "shifted"
    (bad / "left").mkdir(parents=True)
    (bad / "right").mkdir()
    for k, n in enumerate(NUMBERS):
        shutil.copy(samples / "left" / f"{n}.jpg", bad / "left" / f"{n}.jpg")
        m = NUMBERS[(k + 1) % len(NUMBERS)]
        shutil.copy(samples / "right" / f"{m}.jpg", bad / "right" / f"{n}.jpg")
    with pytest.raises(CalibrationError, match="each camera calibrates on its own") as exc:
        calibrate_stereo(iter_pairs([str(bad)]), BOARD)
    assert "not paired right" in str(exc.value)


def _board_view(angle: float, shift: np.ndarray, scale: float) -> np.ndarray:
    grid = BOARD.object_points_m()[:, :2] / BOARD.square_m
    c, s = np.cos(angle), np.sin(angle)
    return (grid - grid.mean(axis=0)) @ np.array([[c, -s], [s, c]]).T * scale + shift


@settings(max_examples=200, deadline=None)
@given(
    angle=st.floats(0.0, 2 * np.pi),
    roll=st.floats(-0.5, 0.5),
    disparity=st.floats(0.0, 120.0),
    flip=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_orient_like_agrees_for_any_board_turn(angle, roll, disparity, flip, seed):
    """Any turn of the board (the anti-diagonal included), cameras rolled up to ±29°."""
    rng = np.random.default_rng(seed)
    left = _board_view(angle, np.array([320.0, 240.0]), 30.0)
    right = _board_view(angle + roll, np.array([320.0 - disparity, 240.0]), 29.0)
    right = right + rng.normal(scale=0.5, size=right.shape)
    given_right = right[::-1] if flip else right
    np.testing.assert_allclose(orient_like(left, given_right), right.astype(np.float32))
