"""Importers of real capture: marker files (Qualisys TSV, C3D, TRC, STB), calibrations, takes."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import ezc3d
import numpy as np
import pytest

from capture import (
    STB_KEYPOINTS,
    MarkerFileError,
    MarkerRecording,
    RigError,
    StereoRig,
    load_rig,
    read_calibration,
    read_dat_calibration,
    read_markers,
    read_stb_camera_params,
    read_take,
    write_markers,
)
from capture.markers import read_qualisys_tsv, read_trc, write_trc
from dotglove.cli import main as cli


def _recording(seed: int, frames: int = 30, markers: int = 4) -> MarkerRecording:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-1.0, 1.0, (frames, markers, 3))
    xyz[rng.random((frames, markers)) < 0.2] = np.nan
    return MarkerRecording(tuple(f"m{i}" for i in range(markers)), xyz, 120.0)


# ------------------------------------------------------------------------ the value


def test_recording_validates_and_is_frozen():
    rec = _recording(0)
    assert rec.n_frames == 30 and rec.n_markers == 4 and rec.time_s[3] == pytest.approx(3 / 120)
    with pytest.raises(ValueError):
        rec.xyz_m[0, 0, 0] = 1.0
    with pytest.raises(MarkerFileError, match="unique"):
        MarkerRecording(("a", "a"), np.zeros((2, 2, 3)), 30.0)
    with pytest.raises(MarkerFileError, match=r"\(F, 2, 3\)"):
        MarkerRecording(("a", "b"), np.zeros((2, 3, 3)), 30.0)
    with pytest.raises(MarkerFileError, match="fps"):
        MarkerRecording(("a",), np.zeros((2, 1, 3)), 0.0)
    with pytest.raises(MarkerFileError, match="has no marker 'z'; markers: m0"):
        rec.marker("z")


def test_partial_nan_is_a_gap_and_gaps_are_runs():
    xyz = np.zeros((6, 1, 3))
    xyz[1, 0, 2] = np.nan  # one coordinate missing: the marker is not seen
    xyz[3:5] = np.nan
    rec = MarkerRecording(("a",), xyz, 10.0)
    assert np.isnan(rec.xyz_m[1]).all()
    assert rec.gaps("a") == [(1, 1), (3, 2)]
    assert rec.frames(2, 6, 2).fps == 5.0 and rec.frames(2, 6, 2).n_frames == 2
    np.testing.assert_array_equal(rec.mirrored().xyz_m[0, 0], [-0.0, 0.0, 0.0])


# ------------------------------------------------------------------------ files


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("ext", [".c3d", ".trc"])
def test_marker_files_round_trip_with_gaps(tmp_path, seed, ext):
    rec = _recording(seed)
    back = read_markers(write_markers(rec, tmp_path / f"m{ext}"))
    assert back.names == rec.names and back.fps == rec.fps
    np.testing.assert_array_equal(np.isnan(back.xyz_m), np.isnan(rec.xyz_m))
    np.testing.assert_allclose(back.xyz_m, rec.xyz_m, atol=1e-6, equal_nan=True)


def test_c3d_is_read_by_ezc3d_and_units_are_honoured(tmp_path):
    rec = _recording(3)
    path = write_markers(rec, tmp_path / "m.c3d")
    c3d = ezc3d.c3d(str(path))  # a reader we did not write
    assert list(c3d["parameters"]["POINT"]["LABELS"]["value"]) == list(rec.names)
    assert c3d["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]
    # a file in metres, written directly with ezc3d
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [50.0]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ("a",)
    pts = np.ones((4, 1, 2))
    pts[:3, 0, 0] = [0.1, 0.2, 0.3]
    pts[:3, 0, 1] = np.nan
    c3d["data"]["points"] = pts
    c3d.write(str(tmp_path / "m_metres.c3d"))
    back = read_markers(tmp_path / "m_metres.c3d")
    np.testing.assert_allclose(back.xyz_m[0, 0], [0.1, 0.2, 0.3], atol=1e-7)
    assert np.isnan(back.xyz_m[1, 0]).all() and back.fps == 50.0


def test_trc_as_opensim_writes_it(tmp_path):
    text = (
        "PathFileType\t4\t(X/Y/Z)\tw.trc\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames\n"
        "60\t60\t2\t2\tm\t60\t1\t2\n"
        "Frame#\tTime\tR.Wrist\t\t\tR.Tip\t\t\n"
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
        "\n"
        "1\t0.000\t0.1\t0.2\t0.3\t\t\t\n"
        "2\t0.017\t0.4\t0.5\t0.6\tNaN\tNaN\tNaN\n"
    )
    (tmp_path / "w.trc").write_text(text)
    rec = read_trc(tmp_path / "w.trc")
    assert rec.names == ("R.Wrist", "R.Tip") and rec.fps == 60.0
    np.testing.assert_allclose(rec.xyz_m[1, 0], [0.4, 0.5, 0.6])
    assert not rec.seen[:, 1].any()
    write_trc(rec, tmp_path / "w2.trc", units="mm")
    assert "\tmm\t" in (tmp_path / "w2.trc").read_text()
    np.testing.assert_allclose(read_trc(tmp_path / "w2.trc").xyz_m, rec.xyz_m, equal_nan=True)


def _tsv(tmp_path: Path, rows: list[str], frame_cols: bool = True) -> Path:
    head = [
        "NO_OF_FRAMES\t2",
        "NO_OF_CAMERAS\t7",
        "NO_OF_MARKERS\t2",
        "FREQUENCY\t100",
        "MARKER_NAMES\ta\tb",
    ]
    if frame_cols:
        head.append("Frame\tTime\ta X\ta Y\ta Z\tb X\tb Y\tb Z\t")
    path = tmp_path / "r.tsv"
    path.write_text("\n".join(head + rows) + "\n")
    return path


def test_qualisys_tsv_variants_and_refusals(tmp_path):
    rec = read_qualisys_tsv(
        _tsv(tmp_path, ["1\t0.00\t1\t2\t3\t\t\t\t", "2\t0.01\t4\t5\t6\t7\t8\t9\t"])
    )
    assert rec.names == ("a", "b") and rec.fps == 100.0
    np.testing.assert_allclose(rec.xyz_m[1, 1], [0.007, 0.008, 0.009])
    assert rec.gaps("b") == [(0, 1)]
    rec = read_qualisys_tsv(
        _tsv(tmp_path, ["1\t2\t3\t0\t0\t0", "4\t5\t6\t7\t8\t9"], frame_cols=False),
        zero_is_gap=True,
    )
    assert rec.gaps("b") == [(0, 1)] and rec.seen[:, 0].all()
    with pytest.raises(MarkerFileError, match="data rows have 4 columns"):
        read_qualisys_tsv(_tsv(tmp_path, ["1\t2\t3\t4"], frame_cols=False))
    with pytest.raises(MarkerFileError, match="line 7: not a number"):
        read_qualisys_tsv(_tsv(tmp_path, ["1\t0\t1\t2\t3\t4\t5\tx"]))
    (tmp_path / "bad.tsv").write_text("NO_OF_FRAMES\t1\n1\t2\t3\n")
    with pytest.raises(MarkerFileError, match="MARKER_NAMES"):
        read_markers(tmp_path / "bad.tsv")
    with pytest.raises(MarkerFileError, match="extension"):
        read_markers(tmp_path / "r.xyz")
    with pytest.raises(MarkerFileError, match="does not exist"):
        read_markers(tmp_path / "missing.c3d")


# ------------------------------------------------------------------------ real files


def test_qualisys_recording(real_data):
    rec = read_markers(real_data / "qualisys_glove" / "recording.tsv")
    assert rec.n_frames == 6000 and rec.n_markers == 21 and rec.fps == 100.0
    np.testing.assert_allclose(rec.marker("hand_top")[0], [0.110406, 0.135075, 0.460584])
    gaps = rec.gaps("thumb_tip")
    assert len(gaps) == 17 and sum(n for _, n in gaps) == 493
    assert rec.seen[:, rec.index("index_tip")].all()
    # rigid markers on the back of the hand keep their distance (real mocap: ±0.3 mm)
    d = np.linalg.norm(rec.marker("hand_left") - rec.marker("hand_right"), axis=1)
    assert np.percentile(d, 99) - np.percentile(d, 1) < 0.001


def test_stb_keypoints_order(real_data):
    rec = read_markers(real_data / "stb_b1counting" / "B1Counting_BB.mat")
    assert rec.names == STB_KEYPOINTS and rec.n_frames == 1500 and rec.seen.all()
    p = {n: rec.xyz_m[:, i] for i, n in enumerate(rec.names)}

    def length(a, b):
        return float(np.median(np.linalg.norm(p[a] - p[b], axis=1))) * 1e3

    # frame 0 is an open hand: each chain runs from the palm outward
    f0 = {n: rec.xyz_m[0, i] for i, n in enumerate(rec.names)}
    for digit in ("little", "ring", "middle", "index"):
        d = [np.linalg.norm(f0[f"{digit}_{j}"] - f0["palm"]) for j in ("mcp", "pip", "dip", "tip")]
        assert np.all(np.diff(d) > 0.01), (digit, d)
    assert length("palm", "thumb_cmc") < length("palm", "thumb_tip")
    # the thumb sits beside the index, not the little finger
    assert length("thumb_ip", "index_mcp") < length("thumb_ip", "little_mcp") - 20
    # this hand's index phalanges (issue 24: 34 / 22 / 20 mm)
    lengths = [length("index_mcp", "index_pip"), length("index_pip", "index_dip")]
    np.testing.assert_allclose([*lengths, length("index_dip", "index_tip")], [34, 22, 20], atol=3)


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def test_stb_calibration_projects_keypoints_onto_the_pair(real_data):
    folder = real_data / "stb_b1counting"
    rig = read_stb_camera_params(folder / "camera_params.json")
    assert rig.image_size == (640, 480) and rig.baseline_m == pytest.approx(0.120054)
    xyz = read_markers(folder / "B1Counting_BB.mat").xyz_m[0]
    left = cv2.imread(str(folder / "BB_left_0.png"), cv2.IMREAD_GRAYSCALE).astype(float)
    right = cv2.imread(str(folder / "BB_right_0.png"), cv2.IMREAD_GRAYSCALE).astype(float)

    def agreement(r: StereoRig) -> float:
        scores = []
        for a, b in zip(r.project(xyz, "left"), r.project(xyz, "right"), strict=True):
            (ua, va), (ub, vb) = np.rint(a).astype(int), np.rint(b).astype(int)
            if not (7 <= ub < 633 and 7 <= vb < 473):
                scores.append(-1.0)
                continue
            pa, pb = left[va - 7 : va + 8, ua - 7 : ua + 8], right[vb - 7 : vb + 8, ub - 7 : ub + 8]
            scores.append(_ncc(pa, pb))
        return float(np.median(scores))

    flipped = StereoRig(
        rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, rig.R, -rig.T, rig.image_size
    )
    # the same skin patch in both images (measured median NCC 0.83; with T's sign
    # flipped 0.12)
    assert agreement(rig) > 0.7 and agreement(flipped) < 0.4


def test_dat_calibration(real_data, tmp_path):
    folder = real_data / "handpose3d_stereo" / "camera_parameters"
    rig = read_dat_calibration(folder, unit_m=0.04, image_size=(720, 720))
    # the files' own cam0 -> cam1 block, scaled: 12.52 units apart
    assert rig.baseline_m == pytest.approx(12.5195 * 0.04, rel=1e-4)
    assert rig.has_distortion and rig.image_size == (720, 720)
    with pytest.raises(RigError, match="unit-mm"):
        read_calibration(folder, image_size=(720, 720))
    with pytest.raises(RigError, match="image size"):
        read_calibration(folder, unit_m=0.04)
    # a stated cam0 -> cam1 block that disagrees is refused
    for name in ("c0.dat", "c1.dat", "rot_trans_c0.dat", "rot_trans_c1.dat"):
        (tmp_path / name).write_text((folder / name).read_text())
    text = (tmp_path / "rot_trans_c1.dat").read_text()
    (tmp_path / "rot_trans_c1.dat").write_text(text.replace("9.096032259574832", "9.5"))
    with pytest.raises(RigError, match="differs"):
        read_dat_calibration(tmp_path, unit_m=0.04, image_size=(720, 720))


def test_calibration_refusals(tmp_path):
    (tmp_path / "cam.json").write_text(json.dumps({"X": {"fx": 1.0}}))
    with pytest.raises(RigError, match="no entry 'BB2Stereo'"):
        read_calibration(tmp_path / "cam.json")
    with pytest.raises(RigError, match="not a stereo pair"):
        read_calibration(tmp_path / "cam.json", camera="X")
    with pytest.raises(RigError, match="cannot tell"):
        read_calibration(tmp_path)


# ------------------------------------------------------------------------ the CLI


def test_cli_import_markers_rig_and_take(real_data, tmp_path, capsys):
    stb = real_data / "stb_b1counting"
    out = tmp_path / "q.c3d"
    src = real_data / "qualisys_glove" / "recording.tsv"
    args = ["import", "markers", str(src), "--out", str(out), "--frames", "0:500"]
    assert cli([*args, "--markers", "hand_top,thumb_tip"]) == 0
    c3d = ezc3d.c3d(str(out))
    assert c3d["data"]["points"].shape == (4, 2, 500)
    assert "thumb_tip: seen in" in capsys.readouterr().out

    assert (
        cli(["import", "rig", str(stb / "camera_params.json"), "--out", str(tmp_path / "r.yaml")])
        == 0
    )
    assert load_rig(tmp_path / "r.yaml").baseline_m == pytest.approx(0.120054)

    take = tmp_path / "stb_take"
    args = ["import", "take", "--left", str(stb / "BB_left_0.png"), "--right"]
    args += [str(stb / "BB_right_0.png"), "--rig", str(stb / "camera_params.json")]
    assert cli([*args, "--out", str(take)]) == 0
    t = read_take(take)
    assert t.n_frames == 1 and t.rig.image_size == (640, 480)
    np.testing.assert_array_equal(t.frame(0)[0], cv2.imread(str(stb / "BB_left_0.png")))

    media = real_data / "handpose3d_stereo" / "media"
    room = tmp_path / "room"
    args = ["import", "take", "--left", str(media / "cam0_test.mp4"), "--right"]
    args += [str(media / "cam1_test.mp4"), "--rig", str(media.parent / "camera_parameters")]
    assert cli([*args, "--out", str(room)]) == 2
    assert "--unit-mm" in capsys.readouterr().err
    assert cli([*args, "--unit-mm", "40", "--out", str(room)]) == 0
    assert (room / "left.mp4").read_bytes() == (media / "cam0_test.mp4").read_bytes()
    t = read_take(room)
    assert t.n_frames == 378 and t.rig.image_size == (720, 720)
