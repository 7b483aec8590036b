"""The reliability table: what a tired user does at 2 am, and what dotglove answers.

Each row is one mistake or fault. Every row asserts the exit status, the one line on
stderr (``dotglove: error: …`` naming the cause) and that no finished frame of an earlier
result is lost or changed (the bytes of its ``poses.jsonl``). Rows by bullet of issue 23:
one writer and resumes that cannot mix runs; the error policy (environment, bugs,
signals, exports); validation at every boundary; enrollment and two gloves; exports.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from capture import write_take
from dotglove.cli import main
from dotglove.formats import read_poses
from synth import record

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def take_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("table") / "take"
    take = record("open_palm", 4, seed=3)
    write_take(path, take.iter_frames(), take.rig, take.fps, truth=take.truth)
    return path


@pytest.fixture(scope="module")
def other_take(tmp_path_factory):
    path = tmp_path_factory.mktemp("table") / "other"
    take = record("fist", 4, seed=4)
    write_take(path, take.iter_frames(), take.rig, take.fps, truth=take.truth)
    return path


@pytest.fixture(scope="module")
def finished(take_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("table") / "finished"
    assert main(["track", str(take_dir), "--out", str(out), "-q"]) == 0
    return out


def run(argv, capsys):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def assert_one_line(code, err, expected_code, *needles):
    assert code == expected_code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("dotglove: error: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert "Traceback" not in err


def copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def poses_bytes(folder):
    return (Path(folder) / "poses.jsonl").read_bytes()


# ----------------------------------------------------------------- one writer, resumes


def _resume_other_take(t, take, other, done):
    return ["track", other, "--out", copy(done, t / "o"), "--resume", "-q"], "another take"


def _resume_other_options(t, take, other, done):
    out = copy(done, t / "o")
    return ["track", take, "--out", out, "--resume", "--no-tracking", "-q"], "another options"


def _resume_other_glove(t, take, other, done):
    from handmodel import generate_glove, save_glove

    glove = save_glove(generate_glove(n_dots=200, seed=5), t / "g.json")
    out = copy(done, t / "o")
    return ["track", take, "--out", out, "--resume", "--glove", glove, "-q"], "another glove"


def _resume_longer_file(t, take, other, done):
    out = copy(done, t / "o")
    lines = (out / "poses.jsonl").read_text().splitlines(keepends=True)
    for k in (4, 5):
        doc = json.loads(lines[-1])
        doc["frame"] = k
        lines.append(json.dumps(doc) + "\n")
    (out / "poses.jsonl").write_text("".join(lines))
    return ["track", take, "--out", out, "--resume", "-q"], "holds 6 frames but the take has 4"


def _resume_file_starting_at_5(t, take, other, done):
    out = copy(done, t / "o")
    lines = (out / "poses.jsonl").read_text().splitlines(keepends=True)
    doc = json.loads(lines[1])
    doc["frame"] = 5
    (out / "poses.jsonl").write_text(lines[0] + json.dumps(doc) + "\n")
    return ["track", take, "--out", out, "--resume", "-q"], "starts at frame 5"


def _resume_garbage(t, take, other, done):
    out = copy(done, t / "o")
    lines = (out / "poses.jsonl").read_text().splitlines(keepends=True)
    (out / "poses.jsonl").write_text(lines[0] + "garbage\n" + "".join(lines[1:]))
    return ["track", take, "--out", out, "--resume", "-q"], "line 2 is malformed"


def _resume_binary(t, take, other, done):
    out = copy(done, t / "o")
    (out / "poses.jsonl").write_bytes(b"\xff\xfe\x00garbage\n")
    return ["track", take, "--out", out, "--resume", "-q"], "is not a dotglove-poses file"


def _resume_without_fingerprint(t, take, other, done):
    out = copy(done, t / "o")
    lines = (out / "poses.jsonl").read_text().splitlines(keepends=True)
    head = json.loads(lines[0])
    del head["run"]
    (out / "poses.jsonl").write_text(json.dumps(head) + "\n" + "".join(lines[1:3]))
    return ["track", take, "--out", out, "--resume", "-q"], "no run fingerprint"


def _rerun_without_resume(t, take, other, done):
    return ["track", take, "--out", copy(done, t / "o"), "-q"], "already holds a poses.jsonl"


def _resume_and_overwrite(t, take, other, done):
    out = copy(done, t / "o")
    return ["track", take, "--out", out, "--resume", "--overwrite", "-q"], "contradict"


RESUME_ROWS = [
    _resume_other_take,
    _resume_other_options,
    _resume_other_glove,
    _resume_longer_file,
    _resume_file_starting_at_5,
    _resume_garbage,
    _resume_binary,
    _resume_without_fingerprint,
    _rerun_without_resume,
    _resume_and_overwrite,
]


@pytest.mark.parametrize("row", RESUME_ROWS, ids=[r.__name__[1:] for r in RESUME_ROWS])
def test_resume_refuses_another_run(row, tmp_path, take_dir, other_take, finished, capsys):
    argv, needle = row(tmp_path, take_dir, other_take, finished)
    out = Path(argv[argv.index("--out") + 1])
    before = poses_bytes(out)
    code, _, err = run(argv, capsys)
    assert_one_line(code, err, 2, needle)
    assert poses_bytes(out) == before  # nothing appended, nothing rewritten


def test_resume_of_a_complete_file_leaves_its_bytes(tmp_path, take_dir, finished, capsys):
    out = copy(finished, tmp_path / "o")
    before = poses_bytes(out)
    code, _, err = run(["track", take_dir, "--out", out, "--resume", "-q"], capsys)
    assert code == 0, err
    assert poses_bytes(out) == before
    for name in ("poses.npz", "dots.c3d", "hand.bvh"):
        assert (out / name).read_bytes() == (finished / name).read_bytes(), name


def test_resume_after_a_torn_line_keeps_the_finished_bytes(tmp_path, take_dir, finished, capsys):
    out = copy(finished, tmp_path / "o")
    # The causal pass killed inside frame 2 (without smoothing its file is the result).
    full = (out / "poses_causal.jsonl").read_bytes()
    (out / "poses_causal.jsonl").unlink()
    lines = full.splitlines(keepends=True)
    kept = b"".join(lines[:3])  # header and frames 0, 1
    (out / "poses.jsonl").write_bytes(kept + lines[3][:40])  # killed inside frame 2
    argv = ["track", take_dir, "--out", out, "--resume", "--no-smooth", "-q"]
    code, _, err = run(argv, capsys)
    assert code == 0, err
    after = poses_bytes(out)
    assert after.startswith(kept)  # finished lines untouched
    _, records = read_poses(out / "poses.jsonl")
    assert [r.frame for r in records] == [0, 1, 2, 3]


def test_a_second_writer_is_refused_naming_the_holder(tmp_path, take_dir, capsys):
    out = tmp_path / "busy"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from dotglove.outputs import OutputLock; "
            "l = OutputLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(60)",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        code, _, err = run(["track", take_dir, "--out", out, "-q"], capsys)
        assert_one_line(code, err, 2, "in use by another dotglove run", f"pid {holder.pid}")
        assert not (out / "poses.jsonl").exists()
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()


def test_a_stale_lock_is_taken_over_with_a_warning(tmp_path, take_dir, capsys, caplog):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "stale"
    out.mkdir()
    (out / ".dotglove.lock").write_text(f"{dead.pid}\n")
    code, _, err = run(["track", take_dir, "--out", out, "-q"], capsys)
    assert code == 0, err
    assert f"taking over the lock of pid {dead.pid}" in caplog.text
    assert not (out / ".dotglove.lock").exists()


# ----------------------------------------------------------------- the error policy


def test_disk_full_while_tracking_is_one_line(tmp_path, take_dir, capsys):
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full to simulate a full disk")
    out = tmp_path / "full"
    out.mkdir()
    (out / "poses.jsonl").symlink_to("/dev/full")
    code, _, err = run(["track", take_dir, "--out", out, "--overwrite", "-q"], capsys)
    assert_one_line(code, err, 2, "No space left on device")


def test_resume_of_a_smoothed_file_cut_short_continues_the_causal_one(
    tmp_path, take_dir, finished, capsys, caplog
):
    out = copy(finished, tmp_path / "o")
    causal = (out / "poses_causal.jsonl").read_bytes()
    lines = poses_bytes(out).splitlines(keepends=True)
    (out / "poses.jsonl").write_bytes(b"".join(lines[:3]))  # cut by hand: 2 of 4 frames
    code, _, err = run(["track", take_dir, "--out", out, "--resume", "-q"], capsys)
    assert code == 0, err
    assert "cut short: resuming from the causal result" in caplog.text
    assert (out / "poses_causal.jsonl").read_bytes() == causal
    header, records = read_poses(out / "poses.jsonl")
    assert "smoothing" in header and [r.frame for r in records] == [0, 1, 2, 3]


def test_disk_full_during_the_exports_keeps_poses_and_leaves_no_half_file(
    tmp_path, take_dir, finished, capsys, monkeypatch
):
    from dotglove import exports

    def full(self, rec):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "poses.npz")

    monkeypatch.setattr(exports.NpzStream, "add", full)
    out = tmp_path / "o"
    code, _, err = run(["track", take_dir, "--out", out, "-q"], capsys)
    assert_one_line(code, err, 2, "No space left on device")
    assert poses_bytes(out) == poses_bytes(finished)  # every frame is there
    # No npz, no .partial: the smoothed poses.jsonl and the causal one it was made from.
    assert sorted(p.name for p in out.iterdir()) == ["poses.jsonl", "poses_causal.jsonl"]


def test_permission_denied_is_one_line(tmp_path, take_dir, capsys, monkeypatch):
    import dotglove.formats as formats

    def denied(path, *a, **k):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))

    monkeypatch.setattr(formats, "open", denied, raising=False)
    code, _, err = run(["track", take_dir, "--out", tmp_path / "o", "-q"], capsys)
    assert_one_line(code, err, 2, "Permission denied")


def test_a_bug_says_please_report_with_the_traceback(tmp_path, take_dir, capsys, monkeypatch):
    from dotglove.pipeline import Pipeline

    def boom(self, *a, **k):
        return 1 / 0

    monkeypatch.setattr(Pipeline, "process_extracted", boom)  # offline tracking's stage 2
    code, _, err = run(["track", take_dir, "--out", tmp_path / "o", "-q"], capsys)
    assert code == 70
    assert err.startswith("dotglove: internal error: ZeroDivisionError")
    assert "please report" in err and "Traceback" in err


@pytest.mark.parametrize("how", ["-v", "DOTGLOVE_DEBUG"])
def test_debug_adds_the_traceback_to_a_user_error(how, tmp_path, capsys, monkeypatch):
    argv = ["track", tmp_path / "nope", "--out", tmp_path / "o", "-q"]
    if how == "-v":
        argv = ["-v", *argv]
    else:
        monkeypatch.setenv("DOTGLOVE_DEBUG", "1")
    code, _, err = run(argv, capsys)
    assert code == 2
    assert err.startswith("dotglove: error: take folder") and "Traceback" in err


def _wait_for_start(proc, seconds):
    """Until the command is importing its heavy libraries (start-up), at most ``seconds``."""
    maps = Path(f"/proc/{proc.pid}/maps")
    end = time.monotonic() + seconds
    while time.monotonic() < end and proc.poll() is None:
        try:
            if "casadi" in maps.read_text() or "pinocchio" in maps.read_text():
                break
        except OSError:
            pass
        time.sleep(0.05)
    assert proc.poll() is None, "the command ended before the signal"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_start_up_exits_130_in_one_line(sig, tmp_path, take_dir):
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dotglove.cli",
            "track",
            str(take_dir),
            "--out",
            f"{tmp_path}",
            "-q",
        ],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        # SIGINT as a terminal gives it: a shell's background job (CI run with `&`)
        # inherits it ignored, and Python then never raises KeyboardInterrupt.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    _wait_for_start(proc, 30.0)  # importing Pinocchio, CasADi, numba: seconds
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "dotglove: interrupted"
    assert "Traceback" not in err


def test_ctrl_c_during_the_last_frame_stops_before_smoothing_and_resume_finishes(
    tmp_path, take_dir, finished, capsys, monkeypatch
):
    from dotglove.pipeline import Pipeline

    real = Pipeline.process_extracted

    def last_frame_interrupted(self, extracted, **kwargs):
        if kwargs["frame"] == 3:  # the take's last frame
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, extracted, **kwargs)

    monkeypatch.setattr(Pipeline, "process_extracted", last_frame_interrupted)
    out = tmp_path / "o"
    code, _, err = run(["track", take_dir, "--out", out, "-q"], capsys)
    assert code == 130 and err.strip().splitlines()[-1] == "dotglove: interrupted"
    assert not (out / "poses_causal.jsonl").exists()  # not smoothed unasked
    monkeypatch.setattr(Pipeline, "process_extracted", real)
    assert run(["track", take_dir, "--out", out, "--resume", "-q"], capsys)[0] == 0
    assert poses_bytes(out) == poses_bytes(finished)


def test_sigterm_during_the_exports_exits_130_and_resume_finishes(
    tmp_path, take_dir, finished, capsys, monkeypatch
):
    from dotglove import exports

    real = exports.BvhStream.add

    def terminated(self, q):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.1)  # the handler raises here
        return real(self, q)

    monkeypatch.setattr(exports.BvhStream, "add", terminated)
    out = tmp_path / "o"
    code, _, err = run(["track", take_dir, "--out", out, "-q"], capsys)
    assert code == 130
    assert err.strip() == "dotglove: interrupted"
    assert poses_bytes(out) == poses_bytes(finished)
    # Nothing half-written: the smoothed poses.jsonl and the causal one it was made from.
    assert sorted(p.name for p in out.iterdir()) == ["poses.jsonl", "poses_causal.jsonl"]
    monkeypatch.setattr(exports.BvhStream, "add", real)
    code, _, err = run(["track", take_dir, "--out", out, "--resume", "-q"], capsys)
    assert code == 0, err
    for name in ("poses.jsonl", "poses.npz", "dots.c3d", "hand.bvh"):
        assert (out / name).read_bytes() == (finished / name).read_bytes(), name


# ----------------------------------------------------------------- validation


def _rig_text(take, pattern, value):
    text = (take / "rig.yaml").read_text()
    import re

    (take / "rig.yaml").write_text(re.sub(pattern, value, text, count=1))


def _rig_nan_width(t, take, other):
    bad = copy(take, t / "t")
    _rig_text(bad, r"image_width: \d+", "image_width: .nan")
    return ["track", bad, "--out", t / "o", "-q"], "image_width must be an integer"


def _rig_inf_height(t, take, other):
    bad = copy(take, t / "t")
    _rig_text(bad, r"image_height: \d+", "image_height: .inf")
    return ["track", bad, "--out", t / "o", "-q"], "image_height must be an integer"


def _rig_other_image_size(t, take, other):
    bad = copy(take, t / "t")
    _rig_text(bad, r"image_width: \d+", "image_width: 320")
    return ["track", bad, "--out", t / "o", "-q"], "the rig is for 320x480 px images"


def _rig_zero_baseline(t, take, other):
    from capture import load_rig, save_rig

    bad = copy(take, t / "t")
    rig = load_rig(bad / "rig.yaml")
    (bad / "rig.yaml").unlink()
    fs = cv2.FileStorage(str(bad / "rig.yaml"), cv2.FILE_STORAGE_WRITE)
    for key, v in (("K1", rig.K_left), ("D1", rig.dist_left.reshape(1, 5))):
        fs.write(key, v)
    for key, v in (("K2", rig.K_right), ("D2", rig.dist_right.reshape(1, 5)), ("R", rig.R)):
        fs.write(key, v)
    fs.write("T", np.zeros((3, 1)))
    fs.write("image_width", rig.image_size[0])
    fs.write("image_height", rig.image_size[1])
    fs.release()
    assert save_rig  # the writer of good rigs refuses this one; write it by hand
    return ["track", bad, "--out", t / "o", "-q"], "cannot triangulate"


def _take_json(field, value, needle):
    def row(t, take, other):
        bad = copy(take, t / "t")
        doc = json.loads((bad / "take.json").read_text())
        doc[field] = value
        (bad / "take.json").write_text(json.dumps(doc))
        return ["track", bad, "--out", t / "o", "-q"], needle

    row.__name__ = f"_take_json_{field}_{value}"
    return row


def _glove_field(edit, needle, name):
    def row(t, take, other):
        from handmodel.glove import DEFAULT_GLOVE

        doc = json.loads(DEFAULT_GLOVE.read_text())
        edit(doc)
        (t / "g.json").write_text(json.dumps(doc))
        return ["track", take, "--out", t / "o", "--glove", t / "g.json", "-q"], needle

    row.__name__ = f"_glove_{name}"
    return row


def _set_id(doc, v):
    doc["dots"]["id"][0] = v


def _set_p(doc):
    doc["dots"]["p_rest_m"][3][1] = float("nan")


def _flag(argv_tail, needle, name):
    def row(t, take, other):
        argv = [a if a != "TAKE" else take for a in argv_tail]
        return [*argv], needle

    row.__name__ = f"_flag_{name}"
    return row


def _out_is_a_folder(cmd):
    def row(t, take, other):
        (t / "dir").mkdir()
        argv = {
            "view": ["view", t / "nothing.jsonl", "--html", t / "dir"],
            "eval": ["eval", t / "nothing.jsonl", take, "--json", t / "dir"],
            "calibrate": [
                "calibrate",
                take,
                "--board",
                "9x6",
                "--square-mm",
                "25",
                "--out",
                t / "dir",
            ],
            "enroll": ["enroll", "--palm", take, "--back", take, "--out", t / "dir"],
        }[cmd]
        return argv, "is a folder"

    row.__name__ = f"_output_{cmd}_is_a_folder"
    return row


def _track_out_is_a_file(t, take, other):
    (t / "file").write_text("x")
    return ["track", take, "--out", t / "file", "-q"], "cannot create output folder"


def _eval_bad_truth(kind):
    def row(t, take, other):
        bad = copy(take, t / "t")
        data = (bad / "truth.npz").read_bytes()
        if kind == "truncated":
            data = data[: len(data) // 2]
        else:
            data = data[:200] + bytes(b ^ 0xFF for b in data[200:260]) + data[260:]
        (bad / "truth.npz").write_bytes(data)
        return ["eval", t / "res.jsonl", bad], "truth file"

    row.__name__ = f"_eval_{kind}_truth"
    return row


def _view_garbage_poses(t, take, other):
    (t / "p.jsonl").write_text('["not", "a", "header"]\n')
    return ["view", t / "p.jsonl", "--html", t / "v.html"], "is not a dotglove-poses file"


def _eval_poses_of_another_format(t, take, other):
    (t / "p.jsonl").write_bytes(b"\x89PNG\r\n\x1a\n")
    return ["eval", t / "p.jsonl", take], "is not a dotglove-poses file"


VALIDATION_ROWS = [
    _rig_nan_width,
    _rig_inf_height,
    _rig_other_image_size,
    _rig_zero_baseline,
    _take_json("fps", 0, "fps must be a frame rate"),
    _take_json("fps", -30, "fps must be a frame rate"),
    _take_json("fps", "fast", "fps must be a frame rate"),
    _take_json("fps", None, "fps must be a frame rate"),
    _take_json("n_frames", 9, "n_frames 9 but the take has 4"),
    _take_json("layout", "film", "layout must be one of"),
    _take_json("version", 7, "version 7"),
    _glove_field(lambda d: d.update(hues_deg="red"), "uses hues", "hues_not_a_list"),
    _glove_field(lambda d: d.update(hues_deg=[0, "30"]), "uses hues", "hue_a_string"),
    _glove_field(lambda d: d.update(seed="x"), "seed must be an integer", "seed_a_string"),
    _glove_field(lambda d: _set_id(d, 10**12), "dot ids must lie in", "absurd_id"),
    _glove_field(lambda d: _set_id(d, -4), "dot ids must lie in", "negative_id"),
    _glove_field(lambda d: _set_id(d, 1.5), "dots.id must be integers", "fractional_id"),
    _glove_field(_set_p, "NaN or infinite", "nan_position"),
    _glove_field(lambda d: d["dots"]["side"].__setitem__(0, 2), "dots.side", "side_2"),
    _glove_field(
        lambda d: d["dots"].update({k: v[:3] for k, v in d["dots"].items()}), "has 3 dots", "3_dots"
    ),
    _glove_field(lambda d: d.update(dot_radius_m=-1), "dot_radius_m", "negative_radius"),
    _flag(["synth", "--motion", "fist", "--frames", "0", "--out", "x"], "positive", "frames_0"),
    _flag(["synth", "--motion", "fist", "--fps", "-30", "--out", "x"], "positive", "fps_neg"),
    _flag(["synth", "--motion", "fist", "--fps", "nan", "--out", "x"], "positive", "fps_nan"),
    _flag(["synth", "--motion", "fist", "--seed", "-1", "--out", "x"], "seed", "seed_neg"),
    _flag(["view", "p.jsonl", "--html", "v.html", "--stride", "0"], "positive", "stride_0"),
    _flag(["rig", "check", "TAKE", "--frames", "-2"], "positive", "rig_frames_neg"),
    _flag(["track", "TAKE", "--dip-pip-prior", "0"], "positive", "dip_pip_0"),
    _flag(
        ["calibrate", "TAKE", "--board", "9x6", "--square-mm", "0", "--out", "r.yaml"],
        "positive",
        "square_0",
    ),
    _flag(
        [
            "calibrate",
            "TAKE",
            "--board",
            "9x6",
            "--square-mm",
            "25",
            "--out",
            "r",
            "--min-pairs",
            "0",
        ],
        "positive",
        "min_pairs_0",
    ),
    _flag(
        ["enroll", "--palm", "TAKE", "--back", "TAKE", "--out", "g", "--frame", "-1"],
        ">= 0",
        "frame_neg",
    ),
    _out_is_a_folder("view"),
    _out_is_a_folder("eval"),
    _out_is_a_folder("calibrate"),
    _out_is_a_folder("enroll"),
    _track_out_is_a_file,
    _eval_bad_truth("truncated"),
    _eval_bad_truth("bitflipped"),
    _view_garbage_poses,
    _eval_poses_of_another_format,
]


@pytest.mark.parametrize("row", VALIDATION_ROWS, ids=[r.__name__[1:] for r in VALIDATION_ROWS])
def test_bad_input_is_one_line_and_exit_2(row, tmp_path, take_dir, other_take, finished, capsys):
    shutil.copy(finished / "poses.jsonl", tmp_path / "res.jsonl")
    argv, needle = row(tmp_path, take_dir, other_take)
    code, _, err = run(argv, capsys)
    assert_one_line(code, err, 2, needle)
    assert not (tmp_path / "o" / "poses.jsonl").exists()  # refused before any frame


@pytest.mark.parametrize("kind", ["truncated", "bitflipped"])
def test_a_bad_truth_is_a_warning_for_track(kind, tmp_path, take_dir, finished, capsys, caplog):
    bad = copy(take_dir, tmp_path / "t")
    data = (bad / "truth.npz").read_bytes()
    (bad / "truth.npz").write_bytes(
        data[: len(data) // 2] if kind == "truncated" else data[:50] + b"\x00" * 500 + data[550:]
    )
    code, _, err = run(["track", bad, "--out", tmp_path / "o", "-q"], capsys)
    assert code == 0, err
    assert "not scoring" in caplog.text and "truth file" in caplog.text
    _, records = read_poses(tmp_path / "o" / "poses.jsonl")
    assert len(records) == 4  # tracking never needed the truth


def test_rig_check_json_never_writes_nan(tmp_path, take_dir, capsys):
    dark = copy(take_dir, tmp_path / "dark")
    for f in (*dark.glob("left/*.png"), *dark.glob("right/*.png")):
        cv2.imwrite(str(f), np.zeros((480, 640, 3), np.uint8))
    code, out, _ = run(["rig", "check", dark, "--json"], capsys)
    assert code == 1

    def no_nan(name):
        raise ValueError(f"{name} is not JSON")

    doc = json.loads(out, parse_constant=no_nan)
    assert doc["verdict"] == "inconclusive" and doc["median_px"] is None
