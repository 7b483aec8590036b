"""Marker recordings: named 3D trajectories from optical motion capture or keypoint sets.

What a real mocap system (or an annotated data set) gives a user, read into one small
frozen value, :class:`MarkerRecording` (names, ``xyz_m`` (F, M, 3) [m] with NaN gaps, frame
rate). Readers and writers:

=========================  ==================================================================
format                     reader / writer
=========================  ==================================================================
Qualisys TSV export        :func:`read_qualisys_tsv` (header keys, ``MARKER_NAMES``, optional
                           ``Frame``/``Time`` columns; an empty cell is a gap)
C3D                        :func:`read_c3d` / :func:`write_c3d` (ezc3d; ``POINT:UNITS``
                           honoured, a negative residual or NaN is a gap)
TRC (OpenSim, Motive, …)   :func:`read_trc` / :func:`write_trc` (tab-separated, ``Units``
                           honoured, an empty or NaN cell is a gap)
STB keypoints (``.mat``)   :func:`read_stb_keypoints` (``handPara`` (3, 21, F) [mm], the
                           left-camera frame of the Stereo Hand Pose Tracking Benchmark)
=========================  ==================================================================

:func:`read_markers` and :func:`write_markers` pick the format by file extension. Errors are
:class:`MarkerFileError` (a :class:`~capture.errors.CaptureError`) naming the file and what
is wrong with it.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.errors import CaptureError

log = logging.getLogger(__name__)

#: Length units a marker file may declare, in metres.
UNITS_M: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "dm": 1e-1, "m": 1.0}

#: Keypoint order of STB's ``handPara``, checked by projecting frame 0 of ``B1Counting``
#: onto its stereo pair (README, "Real recordings"): the palm centre, then per finger from
#: the little finger to the index its MCP, PIP, DIP and tip, then the thumb from its base
#: to its tip. STB names the thumb's four points like a finger's; their spacing (30, 28,
#: 26 mm on frame 0) and the projection put the first near the base of the thumb
#: (CMC), so they are named by the joints of this project's hand.
STB_KEYPOINTS: tuple[str, ...] = (
    "palm",
    *(
        f"{f}_{j}"
        for f in ("little", "ring", "middle", "index")
        for j in ("mcp", "pip", "dip", "tip")
    ),
    "thumb_cmc",
    "thumb_mcp",
    "thumb_ip",
    "thumb_tip",
)


class MarkerFileError(CaptureError):
    """A marker file is missing, malformed or inconsistent (the message says how)."""


@dataclass(frozen=True, eq=False)
class MarkerRecording:
    """Named 3D marker trajectories of F frames.

    Attributes
    ----------
    names : tuple of str
        The M marker names, unique, in column order.
    xyz_m : (F, M, 3) float64
        Positions [m] in the recording's frame (``frame``); NaN where a marker was not seen
        (a gap). Read-only.
    fps : float
        Frame rate [Hz]; frame ``f`` is at ``f / fps`` seconds.
    frame : str
        The coordinate frame, for a person ("lab", "left camera").
    source : str
        Where it came from (a file name), for messages.
    """

    names: tuple[str, ...]
    xyz_m: np.ndarray
    fps: float
    frame: str = "lab"
    source: str = "memory"

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise MarkerFileError(f"{self.source}: marker names must be unique, repeated: {dup}")
        try:
            xyz = np.array(self.xyz_m, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise MarkerFileError(f"{self.source}: xyz_m must be numeric: {exc}") from exc
        if xyz.ndim != 3 or xyz.shape[1:] != (len(names), 3):
            raise MarkerFileError(
                f"{self.source}: xyz_m must have shape (F, {len(names)}, 3) for "
                f"{len(names)} markers, got {xyz.shape}"
            )
        if np.isinf(xyz).any():
            raise MarkerFileError(f"{self.source}: xyz_m contains infinite values")
        fps = self.fps
        if not (isinstance(fps, int | float | np.floating) and math.isfinite(fps) and fps > 0):
            raise MarkerFileError(f"{self.source}: fps must be a positive number, got {fps!r}")
        # a marker seen in only some coordinates is not seen
        xyz[np.isnan(xyz).any(axis=2)] = np.nan
        xyz.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "xyz_m", xyz)
        object.__setattr__(self, "fps", float(fps))

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.xyz_m.shape[0])

    @property
    def n_markers(self) -> int:
        """Number of markers M."""
        return len(self.names)

    @property
    def time_s(self) -> np.ndarray:
        """(F,) frame times [s] from the first frame."""
        return np.arange(self.n_frames) / self.fps

    @property
    def seen(self) -> np.ndarray:
        """(F, M) bool: the marker has a position in the frame."""
        return ~np.isnan(self.xyz_m[:, :, 0])

    def index(self, name: str) -> int:
        """Column of a marker (:class:`MarkerFileError` naming the known ones if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise MarkerFileError(
                f"{self.source} has no marker {name!r}; markers: {', '.join(self.names)}"
            ) from None

    def marker(self, name: str) -> np.ndarray:
        """(F, 3) trajectory of one marker [m] (NaN in its gaps)."""
        return self.xyz_m[:, self.index(name)]

    def select(self, names: Sequence[str]) -> MarkerRecording:
        """The recording of these markers only, in this order."""
        cols = [self.index(n) for n in names]
        return MarkerRecording(tuple(names), self.xyz_m[:, cols], self.fps, self.frame, self.source)

    def frames(self, start: int, stop: int | None = None, step: int = 1) -> MarkerRecording:
        """Frames ``start:stop:step`` (the frame rate divided by ``step``)."""
        if not (isinstance(step, int) and step >= 1):
            raise MarkerFileError(f"step must be a positive integer, got {step!r}")
        xyz = self.xyz_m[start:stop:step]
        if len(xyz) == 0:
            raise MarkerFileError(
                f"{self.source}: frames {start}:{stop}:{step} select nothing of "
                f"{self.n_frames} frames"
            )
        return MarkerRecording(self.names, xyz, self.fps / step, self.frame, self.source)

    def mirrored(self, axis: int = 0) -> MarkerRecording:
        """The recording reflected through the plane normal to ``axis`` (x by default).

        A reflected left hand is a right hand: fit a right-hand model to ``mirrored()``
        keypoints of a left hand, and reflect the fitted points back to show them.
        """
        if axis not in (0, 1, 2):
            raise MarkerFileError(f"axis must be 0, 1 or 2, got {axis!r}")
        xyz = np.array(self.xyz_m)
        xyz[..., axis] *= -1.0
        return MarkerRecording(self.names, xyz, self.fps, f"{self.frame} (mirrored)", self.source)

    def gaps(self, name: str) -> list[tuple[int, int]]:
        """Gaps of one marker as ``(first_frame, n_frames)`` runs, in order."""
        missing = ~self.seen[:, self.index(name)]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], missing.astype(np.int8), [0]])))
        return [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2], strict=True)]

    def summary(self) -> str:
        """One line per marker: share of frames seen and the gaps."""
        lines = [
            f"{self.n_markers} markers, {self.n_frames} frames at {self.fps:g} Hz "
            f"({self.n_frames / self.fps:.1f} s), frame: {self.frame}"
        ]
        seen = self.seen
        for j, name in enumerate(self.names):
            gaps = self.gaps(name)
            longest = max((n for _, n in gaps), default=0)
            lines.append(
                f"  {name}: seen in {seen[:, j].mean():.1%} of frames, {len(gaps)} gaps"
                + (f" (longest {longest} frames)" if gaps else "")
            )
        return "\n".join(lines)


def _units_m(unit: str, source: str) -> float:
    key = unit.strip().lower().replace("millimeters", "mm").replace("meters", "m")
    if key not in UNITS_M:
        raise MarkerFileError(
            f"{source}: unknown length unit {unit!r} (known: {', '.join(UNITS_M)})"
        )
    return UNITS_M[key]


def _float_cell(cell: str) -> float:
    cell = cell.strip()
    if not cell:
        return math.nan
    return float(cell)  # "NaN"/"nan" parse; anything else raises ValueError


def _parse_rows(lines: Sequence[str], n_cols: int, first_line: int, source: str) -> np.ndarray:
    """Tab-separated numeric rows (empty cells NaN) into (len(lines), n_cols)."""
    out = np.full((len(lines), n_cols), np.nan)
    for i, line in enumerate(lines):
        cells = line.rstrip("\r\n").split("\t")
        while len(cells) > n_cols and not cells[-1].strip():
            cells.pop()  # a trailing tab
        if len(cells) > n_cols:
            raise MarkerFileError(
                f"{source}, line {first_line + i}: {len(cells)} columns, expected {n_cols}"
            )
        try:
            out[i, : len(cells)] = [_float_cell(c) for c in cells]
        except ValueError as exc:
            raise MarkerFileError(
                f"{source}, line {first_line + i}: not a number ({exc})"
            ) from None
    return out


def read_qualisys_tsv(path: str | Path, *, zero_is_gap: bool = False) -> MarkerRecording:
    """Read a Qualisys Track Manager 3D TSV export.

    The header is ``KEY<TAB>value`` lines (``NO_OF_FRAMES``, ``NO_OF_MARKERS``,
    ``FREQUENCY``, ``MARKER_NAMES`` …); an optional column header line starts with
    ``Frame``; data rows hold ``X Y Z`` per marker in millimetres, optionally preceded by
    the ``Frame`` and ``Time`` columns. An empty cell is a gap.

    Parameters
    ----------
    path : path
    zero_is_gap : bool
        Older exports write an unseen marker as ``0 0 0``; treat exact zeros as gaps.

    Returns
    -------
    MarkerRecording
        In the lab frame of the export [m].
    """
    path = Path(path)
    source = f"Qualisys TSV {str(path)!r}"
    text = _read_text(path, source)
    lines = text.splitlines()
    header: dict[str, list[str]] = {}
    i = 0  # the first line after the KEY<TAB>value header
    while i < len(lines):
        cells = lines[i].rstrip("\r\n").split("\t")
        key = cells[0].strip()
        if not key or not re.fullmatch(r"[A-Z][A-Z0-9_]*", key):
            break
        header[key] = [c.strip() for c in cells[1:]]
        i += 1
    for key in ("MARKER_NAMES", "FREQUENCY"):
        if key not in header:
            raise MarkerFileError(f"{source} lacks the header key {key} (is it a 3D export?)")
    names = [n for n in header["MARKER_NAMES"] if n]
    try:
        fps = float(header["FREQUENCY"][0])
    except (IndexError, ValueError):
        raise MarkerFileError(f"{source}: FREQUENCY is not a number") from None
    if "NO_OF_MARKERS" in header and header["NO_OF_MARKERS"][:1] != [str(len(names))]:
        raise MarkerFileError(
            f"{source}: NO_OF_MARKERS says {header['NO_OF_MARKERS'][:1]}, MARKER_NAMES has "
            f"{len(names)} names"
        )
    n = 3 * len(names)
    lead = None
    if i < len(lines) and lines[i].split("\t")[0].strip().lower() == "frame":
        # the column header of newer exports: Frame, Time, then "<name> X" …
        cols = [c.strip() for c in lines[i].split("\t")]
        lead = next((k for k, c in enumerate(cols) if c.endswith(" X")), len(cols))
        i += 1
    data_lines = [ln for ln in lines[i:] if ln.strip()]
    if not data_lines:
        raise MarkerFileError(f"{source} has no data rows")
    if lead is None:  # no column header: the widest row tells (trailing gaps are empty)
        widths = [len(ln.rstrip("\r\n").rstrip("\t").split("\t")) for ln in data_lines]
        lead = max(widths) - n
    if lead not in (0, 2):
        raise MarkerFileError(
            f"{source}: data rows have {n + lead} columns; {len(names)} markers need {n} "
            f"(or {n + 2} with Frame and Time)"
        )
    rows = _parse_rows(data_lines, n + lead, i + 1, source)[:, lead:]
    if "NO_OF_FRAMES" in header and header["NO_OF_FRAMES"][:1] != [str(len(rows))]:
        log.warning(
            "%s: NO_OF_FRAMES says %s, found %d rows", source, header["NO_OF_FRAMES"], len(rows)
        )
    xyz = rows.reshape(len(rows), len(names), 3)
    if zero_is_gap:
        xyz[np.all(xyz == 0.0, axis=2)] = np.nan
    return MarkerRecording(tuple(names), xyz * 1e-3, fps, "lab", str(path))


def read_trc(path: str | Path) -> MarkerRecording:
    """Read a TRC marker file (OpenSim's tab-separated format, also written by Motive).

    Line 1 ``PathFileType…``, line 2 the keys (``DataRate``, ``NumFrames``, ``NumMarkers``,
    ``Units``, …) and line 3 their values, line 4 ``Frame#``, ``Time`` and the marker names
    (each over three columns), line 5 the ``X1 Y1 Z1 …`` labels; then rows of frame number,
    time and coordinates. An empty or ``NaN`` cell is a gap.
    """
    path = Path(path)
    source = f"TRC file {str(path)!r}"
    lines = _read_text(path, source).splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise MarkerFileError(f"{source} does not start with a TRC header (PathFileType …)")
    keys = [k.strip() for k in lines[1].split("\t")]
    values = [v.strip() for v in lines[2].split("\t")]
    meta = dict(zip(keys, values, strict=False))
    for key in ("DataRate", "NumMarkers", "Units"):
        if key not in meta:
            raise MarkerFileError(f"{source}: header line 2 lacks {key}")
    try:
        fps = float(meta["DataRate"])
        n_markers = int(meta["NumMarkers"])
    except ValueError:
        raise MarkerFileError(f"{source}: DataRate/NumMarkers are not numbers") from None
    scale = _units_m(meta["Units"], source)
    head = lines[3].rstrip("\r\n").split("\t")
    if len(head) < 2 or not head[0].strip().lower().startswith("frame"):
        raise MarkerFileError(f"{source}: line 4 must start with Frame# and Time")
    names = [c.strip() for c in head[2:] if c.strip()]
    if len(names) != n_markers:
        raise MarkerFileError(
            f"{source}: NumMarkers is {n_markers} but line 4 names {len(names)} markers"
        )
    data_lines = [ln for ln in lines[5:] if ln.strip()]
    if not data_lines:
        raise MarkerFileError(f"{source} has no data rows")
    rows = _parse_rows(data_lines, 2 + 3 * n_markers, 6, source)
    xyz = rows[:, 2:].reshape(len(rows), n_markers, 3) * scale
    return MarkerRecording(tuple(names), xyz, fps, "lab", str(path))


def write_trc(rec: MarkerRecording, path: str | Path, units: str = "mm") -> Path:
    """Write ``rec`` as TRC (gaps as empty cells); read back by :func:`read_trc`."""
    path = Path(path)
    scale = 1.0 / _units_m(units, f"TRC file {str(path)!r}")
    F, M = rec.n_frames, rec.n_markers
    out = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"{rec.fps:g}\t{rec.fps:g}\t{F}\t{M}\t{units}\t{rec.fps:g}\t1\t{F}",
        "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in rec.names).rstrip("\t"),
        "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, M + 1)),
        "",
    ]
    xyz = rec.xyz_m * scale
    for f in range(F):
        cells = [str(f + 1), f"{f / rec.fps:.6f}"]
        for m in range(M):
            p = xyz[f, m]
            cells += ["", "", ""] if np.isnan(p[0]) else [f"{c:.6f}" for c in p]
        out.append("\t".join(cells))
    try:
        path.write_text("\n".join(out) + "\n", encoding="utf-8")
    except OSError as exc:
        raise MarkerFileError(f"cannot write TRC file {str(path)!r}: {exc}") from exc
    return path


def read_c3d(path: str | Path) -> MarkerRecording:
    """Read the 3D points of a C3D file (ezc3d).

    ``POINT:LABELS`` name the markers, ``POINT:RATE`` is the frame rate and
    ``POINT:UNITS`` the length unit (mm when absent). A point whose residual is negative
    (the C3D convention for "not seen") or whose coordinates are NaN is a gap.
    """
    import ezc3d

    path = Path(path)
    source = f"C3D file {str(path)!r}"
    if not path.is_file():
        raise MarkerFileError(f"{source} does not exist")
    try:
        c3d = ezc3d.c3d(str(path))
    except (RuntimeError, ValueError, OSError) as exc:
        raise MarkerFileError(f"{source} is not readable C3D: {exc}") from exc
    point = c3d["parameters"]["POINT"]
    labels = [str(s).strip() for s in point["LABELS"]["value"]]
    pts = np.asarray(c3d["data"]["points"], dtype=np.float64)  # (4, M, F)
    labels = labels[: pts.shape[1]]
    rate = float(np.ravel(point["RATE"]["value"])[0]) if "RATE" in point else math.nan
    unit = "mm"
    if "UNITS" in point and len(point["UNITS"]["value"]):
        unit = str(point["UNITS"]["value"][0]).strip() or "mm"
    xyz = np.transpose(pts[:3], (2, 1, 0)) * _units_m(unit, source)
    residual = c3d["data"]["meta_points"].get("residuals") if "meta_points" in c3d["data"] else None
    if residual is not None and np.size(residual):
        res = np.transpose(np.asarray(residual, dtype=np.float64)[0], (1, 0))  # (F, M)
        xyz[res < 0] = np.nan
    return MarkerRecording(tuple(labels), xyz, rate, "lab", str(path))


def write_c3d(rec: MarkerRecording, path: str | Path) -> Path:
    """Write ``rec`` as C3D (ezc3d; millimetres, gaps as invalid points)."""
    import ezc3d

    path = Path(path)
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rec.fps]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(rec.names)
    pts = np.ones((4, rec.n_markers, rec.n_frames))
    pts[:3] = np.transpose(rec.xyz_m * 1e3, (2, 1, 0))
    c3d["data"]["points"] = pts
    try:
        c3d.write(str(path))
    except (RuntimeError, OSError) as exc:
        raise MarkerFileError(f"cannot write C3D file {str(path)!r}: {exc}") from exc
    return path


def read_stb_keypoints(path: str | Path, *, fps: float = 30.0) -> MarkerRecording:
    """Read an STB ground-truth keypoint file (``*_BB.mat`` / ``*_SK.mat``).

    ``handPara`` is (3, 21, F) in millimetres in the left camera's frame (for ``_BB``
    files, the Bumblebee2's rectified left camera); the keypoint order is
    :data:`STB_KEYPOINTS`. The hands of STB's sequences are left hands (seen palm-on in
    ``B1Counting``, the thumb is on the image's left): see :meth:`MarkerRecording.mirrored`.

    Parameters
    ----------
    path : path
    fps : float
        The file does not record a frame rate; STB's sequences are given as 30 Hz video
        (an assumption the caller can override) [Hz].
    """
    from scipy.io import loadmat

    path = Path(path)
    source = f"STB keypoint file {str(path)!r}"
    if not path.is_file():
        raise MarkerFileError(f"{source} does not exist")
    try:
        mat = loadmat(str(path))
    except (ValueError, OSError, NotImplementedError) as exc:
        raise MarkerFileError(f"{source} is not a readable MATLAB file: {exc}") from exc
    if "handPara" not in mat:
        keys = sorted(k for k in mat if not k.startswith("__"))
        raise MarkerFileError(f"{source} has no handPara (it has {keys})")
    h = np.asarray(mat["handPara"], dtype=np.float64)
    if h.ndim == 2:
        h = h[:, :, None]
    if h.ndim != 3 or h.shape[:2] != (3, len(STB_KEYPOINTS)):
        raise MarkerFileError(f"{source}: handPara must be (3, 21, F), got {h.shape}")
    xyz = np.transpose(h, (2, 1, 0)) * 1e-3
    return MarkerRecording(STB_KEYPOINTS, xyz, fps, "left camera", str(path))


_READERS = {
    ".tsv": read_qualisys_tsv,
    ".c3d": read_c3d,
    ".trc": read_trc,
    ".mat": read_stb_keypoints,
}
_WRITERS = {".c3d": write_c3d, ".trc": write_trc}


def read_markers(path: str | Path) -> MarkerRecording:
    """Read a marker file by extension: ``.tsv`` (Qualisys), ``.c3d``, ``.trc``, ``.mat`` (STB)."""
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise MarkerFileError(
            f"cannot tell the format of {str(path)!r} from its extension; known: "
            f"{', '.join(_READERS)}"
        )
    return reader(path)


def write_markers(rec: MarkerRecording, path: str | Path) -> Path:
    """Write a marker file by its extension: ``.c3d`` or ``.trc``."""
    path = Path(path)
    writer = _WRITERS.get(path.suffix.lower())
    if writer is None:
        raise MarkerFileError(
            f"cannot write markers as {path.suffix or 'a file without extension'!r}; "
            f"known: {', '.join(_WRITERS)}"
        )
    return writer(rec, path)


def _read_text(path: Path, source: str) -> str:
    if not path.is_file():
        raise MarkerFileError(f"{source} does not exist")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        return path.read_text(encoding="latin-1")
    except OSError as exc:
        raise MarkerFileError(f"{source} is not readable: {exc}") from exc
