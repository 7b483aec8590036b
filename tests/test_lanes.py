"""Warm lanes (``dotglove.lanes``): every job in a forked child of its own, its exit status
and output reported, the lane serving on after a child crashed, raised or was killed."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

from dotglove.lanes import Done, Lane, main

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="lanes fork their children")

_STATE: list[str] = []  # a job's global state, which must not reach the next job


def job(argv: list[str]) -> int:
    """The lane's entry in these tests: ``argv[0]`` says what to do."""
    what = argv[0]
    _STATE.append(what)
    if what == "ok":
        sys.stdout.write(f"pid {os.getpid()} parent {os.getppid()} state {len(_STATE)}\n")
        return 0
    if what == "status":
        return int(argv[1])
    if what == "raise":
        raise RuntimeError("the job broke")
    if what == "exit":
        sys.exit(int(argv[1]))
    if what == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if what == "sigint":
        # The lane ignores SIGINT; its children get Python's handler back.
        return 0 if signal.getsignal(signal.SIGINT) is signal.default_int_handler else 1
    if what == "stdin":
        return 0 if sys.stdin.read() == "" else 1
    return 9


def warm() -> None:
    _STATE.append("warm")


@pytest.fixture()
def env():
    here = str(Path(__file__).resolve().parent)
    path = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path}


def test_each_job_runs_in_a_fresh_child_of_the_same_lane(env):
    with Lane("test_lanes:job", "test_lanes:warm", env) as lane:
        first, second = lane.run(["ok"]), lane.run(["ok"])
        pid = lane._proc.pid
    for done in (first, second):
        assert done.returncode == 0
        words = done.stderr.split()
        assert int(words[3]) == pid and int(words[1]) != pid
        assert words[5] == "2"  # the warm-up and this job: nothing of the first job
    assert first.stderr.split()[1] != second.stderr.split()[1]


def test_failures_are_reported_and_the_lane_goes_on(env):
    with Lane("test_lanes:job", env=env) as lane:
        assert lane.run(["status", "3"]) == Done(3, "")
        assert lane.run(["exit", "4"]).returncode == 4
        raised = lane.run(["raise"])
        assert raised.returncode == 1 and "RuntimeError: the job broke" in raised.stderr
        killed = lane.run(["kill"])
        assert killed.returncode == -signal.SIGKILL
        pid = lane._proc.pid
        assert lane.run(["sigint"]).returncode == 0
        assert lane.run(["stdin"]).returncode == 0
        assert lane._proc.pid == pid  # still the same lane


def test_the_lane_outlives_a_ctrl_c(env):
    with Lane("test_lanes:job", env=env) as lane:
        lane.run(["ok"])
        os.kill(lane._proc.pid, signal.SIGINT)
        assert lane.run(["ok"]).returncode == 0


def test_a_lane_that_cannot_start_fails_its_job_with_the_reason_and_starts_again(env):
    with Lane("no_such_module_here:job", env=env) as lane:
        done = lane.run(["ok"])
        assert done.returncode != 0 and "No module named 'no_such_module_here'" in done.stderr
        assert lane._proc is None
        assert "no_such_module_here" in lane.run(["ok"]).stderr  # tried again, same reason


def test_a_killed_lane_is_reported_and_replaced(env):
    with Lane("test_lanes:job", env=env) as lane:
        lane.run(["ok"])
        old = lane._proc
        old.kill()
        old.wait()
        assert lane.run(["ok"]).returncode == 0
        assert lane._proc.pid != old.pid


def test_the_lane_command_line_refuses_what_it_cannot_run(capsys):
    for argv in ([], ["a:b", "--warm"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2 and "usage" in capsys.readouterr().err
    with pytest.raises(ValueError, match="module:function"):
        main(["nocolon"])
