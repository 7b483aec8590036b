"""A streaming C3D writer: markers frame by frame, memory flat for any take length.

``ezc3d`` builds the whole file in memory before writing it (about 16 bytes per marker
per frame: 240 kB a frame for 1000 dots), so a long take would run out of memory at the
very end. This writer emits the header and parameter section first (the frame count is
known: it is the number of ``poses.jsonl`` lines) and then one frame at a time. The files
are read back with ``ezc3d`` in the tests.

Format (C3D, Intel byte order, floating-point data): a 512-byte header block, the
parameter section (groups ``POINT``, ``ANALOG``, ``TRIAL``), then per frame and marker
four float32 words ``x y z w``. A marker that was not seen has its coordinates 0 and
``w = −1`` (the format's "invalid point"; a residual of 0 would mean an interpolated,
modelled point). A seen one has ``w = 256·r + m``, the integer word of the format stored
as a float, as ezc3d reads it: ``r`` its residual in units of ``|POINT:SCALE|`` (0.01 mm
here: 1 … 255, i.e. 0.01 … 2.55 mm) and ``m`` the mask of the cameras that saw it
(both). Up to 65 535 frames the count is in the header; beyond it the header
says 65 535 and ``TRIAL:ACTUAL_END_FIELD`` (two 16-bit words, low first) holds it, as
the format describes. More than 255 labels are split over ``LABELS``, ``LABELS2``, …
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import BinaryIO

import numpy as np

from handmodel import DotGloveError

_BLOCK = 512
_INTEL = 84
_MAX_ARRAY = 255
#: ``POINT:SCALE``: negative for floating-point data; its size is the residuals' unit.
RESIDUAL_UNIT = 0.01
_BOTH_CAMERAS = 0b11


class C3dError(DotGloveError):
    """A C3D file cannot be written with these values."""


def _param(name: str, group: int, kind: int, dims: Sequence[int], data: bytes) -> bytes:
    body = struct.pack("<bB", kind, len(dims)) + bytes(dims) + data + b"\x00"  # no description
    name_b = name.upper().encode("ascii")
    return struct.pack("<bb", len(name_b), group) + name_b + struct.pack("<h", 2 + len(body)) + body


def _group(name: str, group: int) -> bytes:
    name_b = name.upper().encode("ascii")
    return struct.pack("<bb", len(name_b), -group) + name_b + struct.pack("<hB", 3, 0)


def _int16(name: str, group: int, values: Sequence[int]) -> bytes:
    dims = [] if len(values) == 1 else [len(values)]
    return _param(name, group, 2, dims, struct.pack(f"<{len(values)}H", *values))


def _float(name: str, group: int, value: float) -> bytes:
    return _param(name, group, 4, [], struct.pack("<f", value))


def _chars(name: str, group: int, text: str) -> bytes:
    data = text.encode("ascii")
    return _param(name, group, -1, [len(data)], data)


def _strings(name: str, group: int, strings: Sequence[str], width: int) -> list[bytes]:
    """A string array, split into NAME, NAME2, … of at most 255 entries each."""
    out = []
    for k in range(0, max(len(strings), 1), _MAX_ARRAY):
        chunk = strings[k : k + _MAX_ARRAY]
        data = b"".join(s.encode("ascii").ljust(width)[:width] for s in chunk)
        suffix = "" if k == 0 else str(k // _MAX_ARRAY + 1)
        out.append(_param(f"{name}{suffix}", group, -1, [width, len(chunk)], data))
    return out


class C3dWriter:
    """Write markers to an open binary file, one frame at a time.

    Parameters
    ----------
    fh : binary file
        Positioned at its start.
    labels : sequence of str
        Marker names (ASCII, at most 30 characters).
    rate_hz : float
        Frame rate [Hz].
    n_frames : int
        Number of frames that will be written (checked by :meth:`close`).
    units : str
        ``POINT:UNITS`` (the coordinates' unit).
    screen : (str, str)
        ``POINT:X_SCREEN`` and ``Y_SCREEN``: which axes point right and up on screen.
    """

    def __init__(
        self,
        fh: BinaryIO,
        labels: Sequence[str],
        rate_hz: float,
        n_frames: int,
        units: str = "mm",
        screen: tuple[str, str] = ("+X", "-Y"),
    ) -> None:
        labels = [str(s) for s in labels]
        if not labels or len(labels) > 32767:
            raise C3dError(f"a C3D file holds 1 to 32767 markers, got {len(labels)}")
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise C3dError(f"C3D frame rate must be positive, got {rate_hz!r}")
        if not (isinstance(n_frames, int) and 1 <= n_frames < 2**31):
            raise C3dError(f"a C3D file needs at least one frame, got {n_frames!r}")
        self.fh, self.n_points, self.n_frames = fh, len(labels), n_frames
        self.written = 0
        width = max(len(s) for s in labels)
        if width > 30 or not all(s.isascii() for s in labels):
            raise C3dError("C3D marker labels must be ASCII of at most 30 characters")
        # Readers take POINT:FRAMES as an unsigned 16-bit integer; 65535 means "see TRIAL".
        frames_param = _int16("FRAMES", 1, [min(n_frames, 0xFFFF)])
        records = [
            _group("POINT", 1),
            _int16("USED", 1, [self.n_points]),
            _float("SCALE", 1, -RESIDUAL_UNIT),  # negative: floating-point data
            _float("RATE", 1, float(rate_hz)),
            b"",  # DATA_START, filled in below once the section's size is known
            frames_param,
            *_strings("LABELS", 1, labels, width),
            *_strings("DESCRIPTIONS", 1, [""] * len(labels), 1),
            _chars("UNITS", 1, units),
            _chars("X_SCREEN", 1, screen[0]),
            _chars("Y_SCREEN", 1, screen[1]),
            _group("ANALOG", 2),
            _int16("USED", 2, [0]),
            _float("RATE", 2, 0.0),
            _float("GEN_SCALE", 2, 1.0),
            _group("TRIAL", 3),
            _int16("ACTUAL_START_FIELD", 3, [1, 0]),
            _int16("ACTUAL_END_FIELD", 3, [n_frames & 0xFFFF, n_frames >> 16]),
        ]
        size = 4 + sum(len(r) for r in records) + len(_int16("DATA_START", 1, [0])) + 2
        n_blocks = -(-size // _BLOCK)
        data_start = 2 + n_blocks
        records[4] = _int16("DATA_START", 1, [data_start])
        section = struct.pack("<BBBB", 1, 0x50, n_blocks, _INTEL) + b"".join(records)
        section += struct.pack("<bb", 0, 0)  # end of the parameters
        header = bytearray(_BLOCK)
        struct.pack_into(
            "<BBHHHHHfHHf",
            header,
            0,
            2,  # parameter section starts at block 2
            0x50,
            self.n_points,
            0,  # analog samples per frame
            1,  # first frame
            min(n_frames, 0xFFFF),
            0,  # maximum interpolation gap
            -RESIDUAL_UNIT,
            data_start,
            0,
            float(rate_hz),
        )
        fh.write(bytes(header))
        fh.write(section.ljust(n_blocks * _BLOCK, b"\x00"))

    def write(self, xyz: np.ndarray, residual: np.ndarray | float = RESIDUAL_UNIT) -> None:
        """One frame: ``(M, 3)`` coordinates (NaN where not seen), residuals [``units``].

        Residuals are clipped to the format's range (1 … 255 steps of ``RESIDUAL_UNIT``).
        """
        if self.written >= self.n_frames:
            raise C3dError(f"more than the announced {self.n_frames} C3D frames")
        p = np.asarray(xyz, dtype=np.float64).reshape(self.n_points, 3)
        out = np.empty((self.n_points, 4), dtype="<f4")
        seen = np.all(np.isfinite(p), axis=1)
        out[:, :3] = np.where(seen[:, None], p, 0.0)
        steps = np.clip(np.rint(np.asarray(residual, dtype=float) / RESIDUAL_UNIT), 1, 255)
        out[:, 3] = np.where(seen, steps * 256.0 + _BOTH_CAMERAS, -1.0)
        self.fh.write(out.tobytes())
        self.written += 1

    def close(self) -> None:
        """Check the frame count (the file object stays open: the caller owns it)."""
        if self.written != self.n_frames:
            raise C3dError(f"wrote {self.written} C3D frames, announced {self.n_frames}")


__all__ = ["C3dError", "C3dWriter"]
