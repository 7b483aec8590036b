"""The output folder of a run: one writer at a time, files that appear whole, run identity.

:class:`OutputLock`
    ``.dotglove.lock`` in the output folder, held (``flock``) while a run writes there. A
    second run refuses at start, naming the holder's pid; a lock file left by a run that
    died (its pid no longer holds the lock) is taken over with a warning.
:func:`atomic_path`
    Write a file under a temporary name in the same folder and rename it into place only
    when it is complete: an interrupted export leaves the old file or none, never half.
:func:`digest`
    A short stable hash of JSON-able values or bytes, for the run fingerprint that
    ``poses.jsonl`` carries and ``--resume`` checks.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from handmodel import DotGloveError

log = logging.getLogger(__name__)

LOCK_NAME = ".dotglove.lock"


class OutputBusyError(DotGloveError):
    """Another run holds the output folder's lock."""


class OutputLock:
    """Exclusive lock of an output folder, for as long as a run writes to it.

    The lock is an ``flock`` on ``FOLDER/.dotglove.lock`` (released by the kernel when the
    holder exits, however it exits); the file holds the holder's pid so that a refused
    run can name it. Use as a context manager.

    Parameters
    ----------
    folder : path
        The output folder (created if needed).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> OutputLock:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DotGloveError(
                f"cannot create output folder {str(self.folder)!r}: {exc.strerror}"
            ) from exc
        for _ in range(10):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise DotGloveError(
                    f"cannot write in output folder {str(self.folder)!r}: {exc.strerror}"
                ) from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_pid(fd)
                os.close(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise DotGloveError(
                        f"cannot lock output folder {str(self.folder)!r}: {exc.strerror}"
                    ) from exc
                who = f"pid {holder}" if holder else "another process"
                raise OutputBusyError(
                    f"output folder {str(self.folder)!r} is in use by another dotglove run "
                    f"({who}); wait for it to finish or choose another --out"
                ) from None
            # The holder before us may have removed the file after we opened it: then our
            # lock is on a deleted inode, and the next run would lock a new file. Retry.
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            stale = _read_pid(fd)
            if stale and stale != os.getpid():
                log.warning(
                    "output folder %s: taking over the lock of pid %d, which is no longer "
                    "running (it stopped without cleaning up)",
                    self.folder,
                    stale,
                )
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            self._fd = fd
            return self
        raise OutputBusyError(f"output folder {str(self.folder)!r}: the lock keeps changing hands")

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)  # closing drops the flock
        self._fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``; renamed to ``path`` when the block ends cleanly.

    On any exception (an interrupt included) the temporary file is removed and ``path``
    is left as it was.
    """
    path = Path(path)
    if path.is_dir():
        raise DotGloveError(f"{str(path)!r} is a folder; cannot write a file there")
    # Keep the suffix: some writers (OpenCV's FileStorage) choose the format by it.
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def digest(*values: Any) -> str:
    """A 16-hex-digit SHA-256 of bytes or JSON-able values (order matters)."""
    h = hashlib.sha256()
    for v in values:
        if isinstance(v, bytes | bytearray | memoryview):
            h.update(bytes(v))
        else:
            h.update(json.dumps(v, sort_keys=True, default=repr).encode())
        h.update(b"\x00")
    return h.hexdigest()[:16]


def check_output_file(path: str | Path, what: str) -> Path:
    """Refuse early an output file that is a folder or whose folder cannot be made."""
    path = Path(path)
    if path.is_dir():
        raise DotGloveError(f"{what} {str(path)!r} is a folder; give a file name")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise DotGloveError(f"{what} {str(path)!r}: {str(parent)!r} is not a folder")
    return path


__all__ = [
    "LOCK_NAME",
    "OutputBusyError",
    "OutputLock",
    "atomic_path",
    "check_output_file",
    "digest",
]
