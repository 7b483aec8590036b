"""Warm child processes: a long-lived process with the tracking code imported that forks a
fresh child for every job.

A tracking child started cold spends about 2 s of CPU before its first frame (importing
SciPy, CasADi, Pinocchio, OpenCV, Numba and the project, and Numba's type registries on
the first kernel call), against ~5 s for tracking a 90-frame take: a batch of short takes
would spend a third of its cores on start-up. A *lane* pays it once: ``python -m
dotglove.lanes ENTRY`` imports ENTRY's module, runs an optional warm-up, then reads one job
(a JSON argument list) per line on stdin, forks, runs ``ENTRY(argv)`` in the child and
answers one JSON line ``{"returncode": …, "stderr": …}`` per job. Every job still has a
process of its own, so a job that crashes (or leaks, or leaves global state behind) costs
that job only; the lane, which runs no job code itself, goes on.

The lane ignores SIGINT so that after a Ctrl-C it can still report its child's exit status
(the child gets the default handler back); it stops when its stdin closes. Where there is
no ``fork`` (Windows) a :class:`Lane` starts each job cold, as ``subprocess.run`` would.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import IO, Any

log = logging.getLogger(__name__)

_STDERR_TAIL = 8192  # bytes of a child's stderr sent back with its exit status


@dataclass(frozen=True)
class Done:
    """How one job ended: its exit status (negative: the signal that killed it, as
    ``subprocess`` reports it) and the tail of what it wrote to stdout/stderr."""

    returncode: int
    stderr: str


def _resolve(spec: str) -> Callable[..., Any]:
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ValueError(f"expected 'module:function', got {spec!r}")
    return getattr(importlib.import_module(module), name)


def run_cold(entry: str, argv: Sequence[str], env: dict[str, str] | None = None) -> Done:
    """Run ``entry(argv)`` (``"module:function"``) in a fresh interpreter, as a lane's job
    but paying the start-up; never raises for the job's failure (its status says it)."""
    module, _, name = entry.partition(":")
    code = f"import sys; from {module} import {name} as f; sys.exit(f(sys.argv[1:]))"
    try:
        done = subprocess.run(
            [sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env
        )
    except OSError as exc:
        return Done(1, f"cannot start a child process: {exc}")
    return Done(done.returncode, (done.stdout + done.stderr)[-_STDERR_TAIL:])


class Lane:
    """A warm process running jobs ``entry(argv)`` one at a time, each in a forked child.

    Parameters
    ----------
    entry : str
        ``"module:function"``; the function takes the job's argument list and returns an
        exit status.
    warm : str, optional
        ``"module:function"`` called once (no arguments) in the lane before the first job.
    env : dict, optional
        The lane's environment (default: this process's); its children inherit it.

    Not thread-safe: one caller at a time (a pool keeps one lane per worker thread).
    """

    def __init__(
        self, entry: str, warm: str | None = None, env: dict[str, str] | None = None
    ) -> None:
        self.entry, self.warm, self.env = entry, warm, env
        self._proc: subprocess.Popen[str] | None = None
        self._log: IO[bytes] | None = None

    def _start(self) -> subprocess.Popen[str]:
        self._stop_log()
        self._log = tempfile.TemporaryFile()
        cmd = [sys.executable, "-m", "dotglove.lanes", self.entry]
        if self.warm:
            cmd += ["--warm", self.warm]
        self._proc = subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            env=self.env,
            text=True,
            bufsize=1,
        )
        return self._proc

    def run(self, argv: Sequence[str]) -> Done:
        """Run one job; never raises for the job's failure (its status says it)."""
        if not hasattr(os, "fork"):
            return run_cold(self.entry, argv, self.env)
        if self._proc is not None and self._proc.poll() is not None:  # died while idle
            self._close_pipes()
            self._proc = None
        reason = ""
        try:
            proc = self._proc or self._start()
            proc.stdin.write(json.dumps(list(argv)) + "\n")  # type: ignore[union-attr]
            proc.stdin.flush()  # type: ignore[union-attr]
            line = proc.stdout.readline()  # type: ignore[union-attr]
        except OSError as exc:  # the lane is gone (BrokenPipe) or cannot start
            line, reason = "", str(exc)
            log.warning("lane %s: %s", self.entry, exc)
        if line:
            doc = json.loads(line)
            return Done(int(doc["returncode"]), str(doc["stderr"]))
        # The lane itself died (killed, or its imports failed): report it, restart next time.
        code = self._proc.wait() if self._proc is not None else 1
        self._close_pipes()
        self._proc = None
        tail = self._log_tail()
        return Done(code or 1, "the job's lane stopped: " + (tail or reason or "no message"))

    def _log_tail(self) -> str:
        if self._log is None:
            return ""
        self._log.seek(0)
        lines = self._log.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else ""

    def _stop_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def _close_pipes(self) -> None:
        proc = self._proc
        for pipe in (proc.stdin, proc.stdout) if proc is not None else ():
            if pipe is not None:
                try:
                    pipe.close()
                except OSError:  # the lane is gone: nothing left to flush to
                    pass

    def close(self) -> None:
        """Stop the lane: its stdin closes, it finishes the job it runs and exits."""
        proc = self._proc
        if proc is not None:
            if proc.stdin is not None:
                try:
                    proc.stdin.close()
                except OSError:  # already gone
                    pass
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            self._close_pipes()
            self._proc = None
        self._stop_log()

    def __enter__(self) -> Lane:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _run_child(run: Callable[[list[str]], int], argv: list[str], out_fd: int) -> None:
    """In the forked child: run the job with stdout/stderr into ``out_fd``; never returns."""
    code = 1
    try:
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)  # the lane's job pipe is not the child's to read
        os.dup2(out_fd, 1)
        os.dup2(out_fd, 2)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        code = int(run(argv) or 0)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # the child must reach os._exit whatever the job did
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _serve(entry: str, warm: str | None) -> int:
    """The lane's loop (module notes)."""
    run = _resolve(entry)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # The protocol keeps the real stdout; anything else that prints goes to stderr.
    reply = os.fdopen(os.dup(1), "w", buffering=1, encoding="utf-8")
    os.dup2(2, 1)
    if warm:
        _resolve(warm)()
    for line in sys.stdin:
        argv = [str(a) for a in json.loads(line)]
        with tempfile.TemporaryFile() as out:
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                reply.close()
                _run_child(run, argv, out.fileno())
            _, status = os.waitpid(pid, 0)
            out.seek(0)
            text = out.read()[-_STDERR_TAIL:].decode(errors="replace")
        code = os.waitstatus_to_exitcode(status)
        reply.write(json.dumps({"returncode": code, "stderr": text}) + "\n")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dotglove.lanes MODULE:FUNCTION [--warm MODULE:FUNCTION]``: serve jobs."""
    p = argparse.ArgumentParser(prog="python -m dotglove.lanes", description=__doc__.split("\n")[0])
    p.add_argument("entry", metavar="MODULE:FUNCTION", help="what each job runs, on its argv")
    p.add_argument("--warm", metavar="MODULE:FUNCTION", help="called once before the jobs")
    args = p.parse_args(argv)
    return _serve(args.entry, args.warm)


if __name__ == "__main__":
    sys.exit(main())
