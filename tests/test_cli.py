"""The command line: help, model description, the model generator."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from dotglove.cli import build_parser, main
from handmodel import load_glove, load_hand
from handmodel.build import main as build_main


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in build_parser()._subparsers._group_actions[0].choices:
        assert command in out


def test_console_script_is_installed():
    done = subprocess.run(["dotglove", "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0
    assert "model" in done.stdout


def test_model_describes_hand_and_glove(capsys):
    assert main(["model"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["dof"] == 26
    assert doc["glove"]["dots"] == 1000


def test_user_errors_are_one_line_and_exit_2(capsys, tmp_path):
    assert main(["model", "--glove", str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dotglove: error: glove file")
    assert "does not exist" in err
    assert "Traceback" not in err


def test_generator_writes_a_hand_of_another_size(tmp_path, capsys):
    assert (
        build_main(
            ["--length-mm", "175", "--breadth-mm", "80", "--dots", "500", "--out", str(tmp_path)]
        )
        == 0
    )
    stats = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert stats["dots"] == 500
    glove = load_glove(tmp_path / "glove.json")
    hand = load_hand(tmp_path / "right_hand.urdf", dims=glove.dims)
    assert glove.dims.length_m == pytest.approx(0.175)
    assert hand.tip_positions(hand.rest_q())[2][1] < 0.175


def test_generator_refuses_bad_sizes(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "handmodel.build", "--length-mm", "5", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert "length_m must be a number" in done.stderr
