"""OpenSim exports: virtual markers at the joints (``hand.trc``) and joint angles (``hand.mot``).

``hand.trc`` (OpenSim's marker file, tab-separated)
    The documented header: ``PathFileType 4 (X/Y/Z) NAME``; ``DataRate CameraRate
    NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame OrigNumFrames`` and their
    values; ``Frame# Time`` and each marker name (its column spanning X, Y, Z); ``X1 Y1 Z1
    X2 …``; a blank line; then one row per frame (``Frame#`` from 1, time [s]). The
    markers are *virtual*: the joint centres and fingertips of the fitted hand, the 21
    keypoints of :mod:`dotglove.keypoints` (:data:`MARKERS`: ``wrist``, ``thumb_cmc`` …
    ``thumb_tip``, ``index_mcp`` … ``little_tip``) [mm]; a frame without a pose has
    ``NaN`` fields, which OpenSim reads as missing markers (empty fields it does not: a
    row must have every column).
``hand.mot`` (OpenSim's motion file, a ``Storage``)
    ``NAME``, ``version=1``, ``nRows=F``, ``nColumns=27``, ``inDegrees=yes``,
    ``endheader``, then a tab-separated table: ``time``, the wrist translation
    ``wrist_tx wrist_ty wrist_tz`` [m], its orientation as body-fixed X-Y-Z rotations
    ``wrist_rx wrist_ry wrist_rz`` [deg] (continuous over frames) and the 20 joint angles
    [deg] named as the hand model's joints. A frame without a pose holds the last pose (the
    rest pose before the first), like the BVH and glTF exports: OpenSim's ``Storage``
    stops reading at a ``NaN``.

Both use the world frame ``up`` (:data:`OPENSIM_UP`): ``"y"`` (default, OpenSim's y up:
the left camera frame turned 180° about its x axis) or ``"camera"``. Filled frames of a
smoothed result carry their interpolated pose here; ``poses.jsonl`` says which they are.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dotglove.formats import ResultFileError
from dotglove.keypoints import KEYPOINT21_FRAMES, keypoint_placements
from handmodel import HandModel

#: Rotation from the left-camera frame into the file's world frame, per ``up``.
OPENSIM_UP: dict[str, np.ndarray] = {"camera": np.eye(3), "y": np.diag([1.0, -1.0, -1.0])}
MOT_WRIST = ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")


def _check(q: np.ndarray, hand: HandModel, fps: float, up: str) -> np.ndarray:
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    if Q.ndim != 2 or Q.shape[1] != hand.nq:
        raise ResultFileError(f"q must have shape (F, {hand.nq}), got {Q.shape}")
    if not (isinstance(fps, int | float) and fps > 0):
        raise ResultFileError(f"fps must be a positive frame rate, got {fps!r}")
    if up not in OPENSIM_UP:
        raise ResultFileError(f"up must be one of {', '.join(OPENSIM_UP)}, got {up!r}")
    return Q


#: The TRC's virtual markers: the 21 keypoints of :mod:`dotglove.keypoints` (MediaPipe's
#: and OpenPose's order), named after their hand-model frames.
MARKERS: tuple[str, ...] = tuple(f.removesuffix("_flex") for f in KEYPOINT21_FRAMES)


def joint_markers(hand: HandModel, q: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """Virtual markers: the wrist, the joint centres and the fingertips of each frame.

    Parameters
    ----------
    hand : HandModel
    q : (F, 27) float
        Configurations (wrist in the left-camera frame); NaN rows give NaN markers.

    Returns
    -------
    names : tuple of str
        :data:`MARKERS`: ``wrist``, then per digit proximal to distal (``thumb_cmc``,
        ``thumb_mcp``, ``thumb_ip``, ``thumb_tip``; ``index_mcp``, ``index_pip``,
        ``index_dip``, ``index_tip`` …).
    xyz_cam_m : (F, 21, 3) float
        Their positions in the left-camera frame [m].
    """
    Q = np.atleast_2d(np.asarray(q, dtype=float))
    out = np.full((len(Q), len(MARKERS), 3), np.nan)
    for f, row in enumerate(Q):
        if np.all(np.isfinite(row)):
            out[f] = keypoint_placements(hand, row)[0]
    return MARKERS, out


def _write(path: Path, text_lines: Iterable[str]) -> Path:
    """Write the lines as they come (a long take's rows are never all held) under a
    temporary name, renamed when complete."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            for line in text_lines:
                fh.write(line + "\n")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ResultFileError(f"cannot write {str(path)!r}: {exc.strerror}") from exc
    return path


def export_trc(
    path: str | Path, hand: HandModel, q: np.ndarray, fps: float, *, up: str = "y"
) -> Path:
    """Write the virtual joint markers of ``q`` (F, 27) as an OpenSim ``.trc`` [mm]."""
    Q = _check(q, hand, fps, up)
    names, U = MARKERS, OPENSIM_UP[up]
    path = Path(path)
    n, m = len(Q), len(names)
    header = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"{fps:.6g}\t{fps:.6g}\t{n}\t{m}\tmm\t{fps:.6g}\t1\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{name}\t\t" for name in names).rstrip("\t"),
        "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, m + 1)),
        "",
    ]

    def rows() -> Iterator[str]:
        yield from header
        for f in range(n):  # a frame at a time: joint_markers' FK, in mm
            row = (joint_markers(hand, Q[f])[1][0] @ U.T * 1e3).reshape(-1)
            cells = ["NaN" if not np.isfinite(v) else f"{v:.5f}" for v in row]
            yield f"{f + 1}\t{f / fps:.6f}\t" + "\t".join(cells)

    return _write(path, rows())


def mot_table(hand: HandModel, q: np.ndarray, up: str = "y") -> tuple[tuple[str, ...], np.ndarray]:
    """The ``.mot`` columns (after ``time``) and values (F, 26): wrist [m, deg], joints [deg]
    (frames without a pose hold the last one)."""
    Q = np.array(np.atleast_2d(q), dtype=float)
    U = OPENSIM_UP[up]
    last = hand.rest_q()
    for f, row in enumerate(Q):  # hold the last pose through frames without one
        if np.all(np.isfinite(row)):
            last = row
        Q[f] = last
    R = U @ Rotation.from_quat(Q[:, 3:7]).as_matrix()
    out = np.empty((len(Q), 6 + hand.nq - 7))
    out[:, :3] = Q[:, :3] @ U.T
    out[:, 3:6] = np.degrees(np.unwrap(Rotation.from_matrix(R).as_euler("XYZ"), axis=0))
    out[:, 6:] = np.degrees(Q[:, 7:])
    return (*MOT_WRIST, *hand.joint_names), out


def export_mot(
    path: str | Path, hand: HandModel, q: np.ndarray, fps: float, *, up: str = "y"
) -> Path:
    """Write the wrist pose and joint angles of ``q`` (F, 27) as an OpenSim ``.mot``."""
    Q = _check(q, hand, fps, up)
    columns, values = mot_table(hand, Q, up)
    path = Path(path)
    header = [
        path.stem,
        "version=1",
        f"nRows={len(Q)}",
        f"nColumns={1 + len(columns)}",
        "inDegrees=yes",
        "endheader",
        "time\t" + "\t".join(columns),
    ]
    rows = (f"{f / fps:.6f}\t" + "\t".join(f"{v:.6f}" for v in row) for f, row in enumerate(values))
    return _write(path, itertools.chain(header, rows))


__all__ = [
    "MARKERS",
    "MOT_WRIST",
    "OPENSIM_UP",
    "export_mot",
    "export_trc",
    "joint_markers",
    "mot_table",
]
