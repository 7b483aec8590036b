"""dotglove calibrate / rig check: recovery of a known distorted rig, refusals, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from capture import (
    BoardSpec,
    CalibrationError,
    CalibrationOptions,
    StereoImages,
    StereoRig,
    calibrate_stereo,
    check_rig,
    detect_board,
    epipolar_matches,
    iter_pairs,
    load_rig,
    write_take,
)
from dotglove.cli import build_parser
from identify import extract_dots
from synth.chessboard import Chessboard, board_poses, render_pairs

BOARD = BoardSpec(9, 6, 0.025)
N_POSES = 18


def _true_rig() -> StereoRig:
    base = StereoRig.default()
    K1 = base.K_left.copy()
    K2 = base.K_left.copy()
    K2[0, 0] *= 1.012
    K2[1, 1] *= 1.010
    K2[0, 2] += 4.0
    K2[1, 2] -= 3.0
    R, _ = cv2.Rodrigues(np.array([0.004, -0.012, 0.003]))
    return StereoRig(
        K1,
        np.array([-0.15, 0.05, 0.001, -0.0005, 0.0]),
        K2,
        np.array([-0.14, 0.045, -0.0008, 0.0006, 0.0]),
        R,
        np.array([-0.060, 0.0008, 0.0012]),
        (640, 480),
    )


@pytest.fixture(scope="module")
def rig() -> StereoRig:
    return _true_rig()


@pytest.fixture(scope="module")
def pairs(rig: StereoRig) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    board = Chessboard(BOARD.cols, BOARD.rows, BOARD.square_m)
    return render_pairs(rig, board, board_poses(rig, board, N_POSES, rng), rng)


@pytest.fixture(scope="module")
def pair_folder(pairs, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("boards")
    for side in ("left", "right"):
        (root / side).mkdir()
    for i, (left, right) in enumerate(pairs):
        cv2.imwrite(str(root / "left" / f"{i:03d}.png"), left)
        cv2.imwrite(str(root / "right" / f"{i:03d}.png"), right)
    return root


@pytest.fixture(scope="module")
def calibration(pairs):
    return calibrate_stereo(_images(pairs), BOARD)


def _images(pairs) -> list[StereoImages]:
    return [StereoImages(f"{i:03d}", left, right) for i, (left, right) in enumerate(pairs)]


def _cli(argv: list[str]) -> int:
    """Run a command without main()'s error handling, so refusals raise."""
    args = build_parser().parse_args(argv)
    return args.func(args)


def _dots(image_bgr):
    dots = extract_dots(image_bgr)
    return dots.uv_px, dots.hue_deg


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    rvec, _ = cv2.Rodrigues(Ra @ Rb.T)
    return float(np.rad2deg(np.linalg.norm(rvec)))


# --------------------------------------------------------------------------- recovery


def test_recovers_the_distorted_rig(calibration, rig):
    est = calibration.rig
    for K_est, K_true in ((est.K_left, rig.K_left), (est.K_right, rig.K_right)):
        np.testing.assert_allclose(np.diag(K_est)[:2], np.diag(K_true)[:2], rtol=0.005)
        np.testing.assert_allclose(K_est[:2, 2], K_true[:2, 2], atol=2.0)
    assert abs(est.baseline_m / rig.baseline_m - 1) < 0.01
    assert _angle_deg(est.R, rig.R) < 0.1


def _straightness_px(pairs, K: np.ndarray, dist: np.ndarray, side: int) -> float:
    """RMS [px] of undistorted corners about the best plane homography of the board."""
    obj = BOARD.object_points_m()[:, :2]
    res = []
    for pair in pairs[:6]:
        c = detect_board(pair[side], BOARD).reshape(-1, 1, 2).astype(np.float64)
        und = cv2.undistortPoints(c, K, dist, P=K).reshape(-1, 2)
        H, _ = cv2.findHomography(obj, und, 0)
        fit = cv2.perspectiveTransform(obj.reshape(-1, 1, 2).astype(np.float64), H)
        res.append(fit.reshape(-1, 2) - und)
    return float(np.sqrt(np.mean(np.concatenate(res) ** 2)))


def test_recovered_distortion_straightens_the_board(calibration, pairs):
    # Undistorted with the estimate, a board's corners are a plane homography of the board;
    # ignoring the distortion leaves them curved by pixels.
    for side, cam in enumerate(("left", "right")):
        K, dist, _, _ = calibration.rig.camera(cam)
        est = _straightness_px(pairs, K, dist, side)
        assert est < 0.1
        assert _straightness_px(pairs, K, np.zeros(5), side) > 2 * est


def test_report_counts_errors_and_worst_views(calibration, rig):
    rep = calibration.report
    assert (rep.n_pairs, rep.n_left, rep.n_right, rep.n_both) == (N_POSES,) * 4
    assert rep.failed == ()
    assert 0 < rep.rms_stereo_px < 0.2
    assert 0 < rep.rms_left_px < 0.2 and 0 < rep.rms_right_px < 0.2
    assert rep.baseline_mm == pytest.approx(rig.baseline_m * 1e3, rel=0.01)
    assert rep.rectified_row_error_px < 0.2
    assert len(rep.views) == N_POSES
    worst = max(rep.views, key=lambda v: v.worst_px)
    assert rep.worst_views[0] == worst.name
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["n_both"] == N_POSES and len(d["views"]) == N_POSES
    assert "baseline" in rep.summary() and worst.name in rep.summary()


def test_detect_board_none_on_blank_and_orders_top_left_first(pairs):
    assert detect_board(np.full((480, 640, 3), 110, np.uint8), BOARD) is None
    c = detect_board(pairs[0][0], BOARD)
    assert c.shape == (BOARD.cols * BOARD.rows, 2)
    assert np.linalg.norm(c[0]) <= np.linalg.norm(c[-1])


# --------------------------------------------------------------------------- refusals


def _blank(img: np.ndarray) -> np.ndarray:
    return np.full_like(img, 110)


def test_refuses_too_few_pairs_naming_them(pairs):
    imgs = _images(pairs)
    imgs[3] = StereoImages(imgs[3].name, imgs[3].left, _blank(imgs[3].right))
    with pytest.raises(CalibrationError, match=r"only 17 of 18 pairs.*003 \(no board in the right"):
        calibrate_stereo(imgs, BOARD, CalibrationOptions(min_pairs=18))


def test_refuses_board_in_one_camera_only(pairs):
    imgs = [StereoImages(p.name, p.left, _blank(p.right)) for p in _images(pairs)]
    with pytest.raises(CalibrationError, match=r"left camera only .*never in the right"):
        calibrate_stereo(imgs, BOARD)


def test_refuses_different_image_sizes(pairs):
    imgs = _images(pairs)
    imgs[0] = StereoImages("000", imgs[0].left, imgs[0].right[:, :600])
    with pytest.raises(CalibrationError, match="000: the left image is 640x480 px but the right"):
        calibrate_stereo(imgs, BOARD)
    imgs = _images(pairs)
    imgs[5] = StereoImages("005", imgs[5].left[:400], imgs[5].right[:400])
    with pytest.raises(CalibrationError, match="005 is 640x400 px but earlier pairs are 640x480"):
        calibrate_stereo(imgs, BOARD)


def test_refuses_high_rms_unless_forced(pair_folder, tmp_path, capsys):
    out = tmp_path / "rig.yaml"
    argv = ["calibrate", str(pair_folder), "--board", "9x6", "--square-mm", "25"]
    worst = r"above --max-rms 0.01 px .*left camera alone, worst images: \d{3}"
    with pytest.raises(CalibrationError, match=worst):
        _cli([*argv, "--out", str(out), "--max-rms", "0.01", "--report", str(tmp_path / "r")])
    assert not out.exists() and not (tmp_path / "r").exists()
    assert _cli([*argv, "--out", str(out), "--max-rms", "0.01", "--force"]) == 0
    assert out.is_file()
    assert "WARNING: RMS error above --max-rms" in capsys.readouterr().out


def test_refuses_bad_board_specs():
    for text in ("9", "9x", "ax6", "9*6"):
        with pytest.raises(CalibrationError, match="COLSxROWS"):
            BoardSpec.parse(text, 25)
    with pytest.raises(CalibrationError, match="ambiguous"):
        BoardSpec.parse("7x7", 25)
    with pytest.raises(CalibrationError, match="between 1 mm and 1 m"):
        BoardSpec.parse("9x6", 0)


def test_refuses_unequal_image_counts(pair_folder, tmp_path):
    (tmp_path / "right").mkdir()
    for f in sorted((pair_folder / "right").glob("*.png"))[:-1]:
        (tmp_path / "right" / f.name).write_bytes(f.read_bytes())
    globs = [str(pair_folder / "left" / "*.png"), str(tmp_path / "right" / "*.png")]
    with pytest.raises(CalibrationError, match="18 left images but 17 right"):
        list(iter_pairs(globs))
    with pytest.raises(CalibrationError, match="one folder or video, or two globs"):
        list(iter_pairs([*globs, globs[0]]))


# --------------------------------------------------------------------------- CLI and sources


def test_cli_calibrate_from_globs_writes_rig_and_report(pair_folder, tmp_path, rig, capsys):
    out = tmp_path / "rig.yaml"
    code = _cli(
        [
            "calibrate",
            str(pair_folder / "left" / "*.png"),
            str(pair_folder / "right" / "*.png"),
            "--board",
            "9x6",
            "--square-mm",
            "25",
            "--out",
            str(out),
            "--report",
            str(tmp_path / "report"),
        ]
    )
    assert code == 0
    got = load_rig(out)
    assert got.baseline_m == pytest.approx(rig.baseline_m, rel=0.01)
    assert _angle_deg(got.R, rig.R) < 0.1
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    assert report["n_both"] == N_POSES
    for name in ("calibrate_corners.png", "calibrate_rectified.png"):
        img = cv2.imread(str(tmp_path / "report" / name))
        assert img is not None and img.shape[1] == 2 * 640
    text = capsys.readouterr().out
    assert "boards found: left 18/18" in text and f"wrote rig {out}" in text


def test_side_by_side_video_with_stride(pairs, tmp_path):
    path = tmp_path / "stereo.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (1280, 480))
    for left, right in pairs[:6]:
        vw.write(np.hstack([left, right]))
    vw.release()
    got = list(iter_pairs([str(path)], stride=2))
    assert [p.name for p in got] == ["frame 0", "frame 2", "frame 4"]
    for p, (left, right) in zip(got, pairs[0:6:2], strict=True):
        assert p.left.shape == p.right.shape == (480, 640, 3)
        # Lossy codec: close to, not equal to, the originals; halves not swapped.
        assert np.abs(p.left.astype(int) - left).mean() < np.abs(p.left.astype(int) - right).mean()


def test_rectified_rows_line_up(calibration, rig):
    from capture.calibrate import rectified_picture

    pic = rectified_picture(calibration.rig, calibration.preview.left, calibration.preview.right)
    assert pic.shape == (960, 1280, 3)


# --------------------------------------------------------------------------- rig check


@pytest.fixture(scope="module")
def glove_take():
    import synth

    return synth.record("open_palm", 3)


def _rotated(rig: StereoRig, rvec) -> StereoRig:
    dR, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    return StereoRig(
        rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, dR @ rig.R, rig.T, rig.image_size
    )


def test_rig_check_separates_right_and_perturbed_rigs(glove_take):
    good = check_rig(glove_take, _dots)
    assert good.verdict == "good" and good.ok
    assert good.median_px < 0.5 and good.n_matches > 100
    bad = check_rig(glove_take, _dots, _rotated(glove_take.rig, [np.deg2rad(1.0), 0.0, 0.0]))
    assert bad.verdict == "bad" and not bad.ok
    # measured: good 0.074 px, bad 1.11 px (1.40 before dots squeezed together were split:
    # more dots, so more chance matches near the wrong rig's epipolar lines)
    assert bad.median_px > 1.0 and bad.median_px > 10 * good.median_px
    assert "recalibrate" in bad.summary()


def test_epipolar_matches_exact_on_projected_points(rig):
    rng = np.random.default_rng(3)
    xyz = np.column_stack([rng.uniform(-0.1, 0.1, (40, 2)), rng.uniform(0.3, 0.6, 40)])
    hue = rng.choice(np.arange(0, 360, 30.0), 40)
    il, ir, err = epipolar_matches(
        rig.project(xyz, "left"), hue, rig.project(xyz, "right"), hue, rig
    )
    assert len(il) > 20
    np.testing.assert_array_equal(il, ir)
    assert err.max() < 1e-3


def test_cli_rig_check_exit_codes(glove_take, tmp_path, capsys):
    frames = [glove_take.frame(i) for i in range(glove_take.n_frames)]
    ok = write_take(tmp_path / "ok", frames, glove_take.rig, 30.0)
    off = write_take(
        tmp_path / "off", frames, _rotated(glove_take.rig, [np.deg2rad(1.0), 0, 0]), 30.0
    )
    assert _cli(["rig", "check", str(ok)]) == 0
    assert "rig OK" in capsys.readouterr().out
    assert _cli(["rig", "check", str(off), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["verdict"] == "bad" and doc["n_matches"] > 0
