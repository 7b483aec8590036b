"""A subject: one wearer's hand and the glove as worn by it, and the subject file.

A subject calibration (``dotglove subject``, :mod:`fitting.subject`) estimates the
wearer's hand — overall scale, every segment's length, the MCP row and the thumb CMC —
each dot's position on its link as the glove sits, and the wearer's joint ranges. The
result is a :class:`Subject`; tracking with it (``dotglove track --subject``) uses that
hand and that glove instead of the parametric ones.

Joint ranges
------------
The anatomical limits of :data:`~handmodel.hand.JOINT_LIMITS` are the prior. A
calibration take that shows a joint beyond them widens that joint's range to what it
shows, but never past :data:`WIDEST_LIMITS_DEG` (documented bounds: clinical extremes,
e.g. MCP hyperextension to −45°, thumb MCP hyperextension to −35°); ranges never narrow.

File format (JSON, ``subject.json``)::

    {"format": "dotglove-subject", "version": 1, "name": "…",
     "hand": {"length_m", "breadth_m", "segment_scale": [15], "base_offset_m": [15]},
     "segment_lengths_m": {link: m}, "joint_limits_rad": {joint: [lower, upper]},
     "calibration": {…what the calibration measured: uncertainties, residuals…},
     "glove": {…a glove file's document (format "dotglove-glove"), on this hand…}}

``segment_lengths_m`` is informative (the hand's own lengths, :data:`SEGMENTS` order);
the hand is rebuilt from ``hand``. ``calibration`` is kept as written.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from handmodel.errors import DotGloveError, GloveFileError
from handmodel.glove import (
    Glove,
    glove_document,
    glove_from_document,
    hand_document,
    hand_from_document,
    read_json,
)
from handmodel.hand import (
    JOINT_LIMITS,
    JOINT_NAMES,
    SEGMENTS,
    SKIN_LINKS,
    HandDimensions,
    check_limits,
)
from handmodel.model import HandModel, load_hand

SUBJECT_FORMAT = "dotglove-subject"
SUBJECT_VERSION = 1

_FINGER_WIDEST = {"mcp_abd": (-30.0, 30.0), "mcp_flex": (-45.0, 100.0)}
_FINGER_WIDEST |= {"pip": (-10.0, 120.0), "dip": (-25.0, 100.0)}
_THUMB_WIDEST = {"cmc_abd": (-10.0, 80.0), "cmc_flex": (-35.0, 60.0)}
_THUMB_WIDEST |= {"mcp": (-35.0, 70.0), "ip": (-30.0, 90.0)}
#: The widest joint ranges a calibration may give a subject [deg] (clinical extremes).
WIDEST_LIMITS_DEG: dict[str, tuple[float, float]] = {
    j: (_THUMB_WIDEST if j.startswith("thumb_") else _FINGER_WIDEST)[j.split("_", 1)[1]]
    for j in JOINT_NAMES
}


class SubjectFileError(GloveFileError):
    """A subject file that cannot be read or is not what it claims to be."""


def widest_limits() -> dict[str, tuple[float, float]]:
    """:data:`WIDEST_LIMITS_DEG` in radians."""
    return {j: (math.radians(lo), math.radians(hi)) for j, (lo, hi) in WIDEST_LIMITS_DEG.items()}


def widen_limits(
    observed: Mapping[str, tuple[float, float]], margin_rad: float = math.radians(2.0)
) -> dict[str, tuple[float, float]]:
    """Joint limits [rad]: the anatomical ones widened to ``observed`` ranges plus a margin.

    Parameters
    ----------
    observed : mapping of joint name to (lowest, highest) angle seen [rad]
    margin_rad : float
        Added beyond what was seen where a range is widened [rad].

    Returns
    -------
    dict
        Every joint's limits: never narrower than :data:`~handmodel.hand.JOINT_LIMITS`,
        never wider than :data:`WIDEST_LIMITS_DEG`.
    """
    wide = widest_limits()
    out = {}
    for joint, (lo, hi) in JOINT_LIMITS.items():
        seen = observed.get(joint)
        if seen is not None:
            if seen[0] < lo:
                lo = max(wide[joint][0], seen[0] - margin_rad)
            if seen[1] > hi:
                hi = min(wide[joint][1], seen[1] + margin_rad)
        out[joint] = (lo, hi)
    return out


@dataclass(frozen=True, eq=False)
class Subject:
    """One wearer's hand and glove.

    Attributes
    ----------
    name : str
        For a person (the calibration take's name by default).
    dims : HandDimensions
        The hand, with its shape (segment lengths, joint centres).
    limits : dict of joint name to (lower, upper) [rad]
        Joint ranges of all 20 joints.
    glove : Glove
        The glove as worn: ``p_link_m`` each dot's calibrated position on its link,
        ``p_rest_m`` the same on this hand's rest pose; ``glove.dims`` is ``dims``.
    calibration : dict
        What the calibration measured (JSON-ready; see ``dotglove subject``).
    """

    name: str
    dims: HandDimensions
    limits: dict[str, tuple[float, float]]
    glove: Glove
    calibration: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        limits = check_limits(self.limits)
        missing = [j for j in JOINT_NAMES if j not in limits]
        if missing:
            raise DotGloveError(f"a subject needs limits for every joint; missing {missing}")
        object.__setattr__(self, "limits", {j: limits[j] for j in JOINT_NAMES})
        if self.glove.dims != self.dims:
            raise DotGloveError("a subject's glove must be on the subject's hand (glove.dims)")

    def hand(self) -> HandModel:
        """The subject's hand model (generated: a fresh Pinocchio model each call)."""
        return load_hand(dims=self.dims, limits=self.limits)

    def segment_lengths(self) -> dict[str, float]:
        """Length of each link of :data:`~handmodel.hand.SEGMENTS` [m]."""
        return self.hand().segment_lengths()

    def document(self) -> dict[str, Any]:
        """The JSON document of the subject file."""
        return {
            "format": SUBJECT_FORMAT,
            "version": SUBJECT_VERSION,
            "name": self.name,
            "hand": hand_document(self.dims),
            "segment_lengths_m": {k: round(v, 9) for k, v in self.segment_lengths().items()},
            "joint_limits_rad": {j: [lo, hi] for j, (lo, hi) in self.limits.items()},
            "calibration": self.calibration,
            "glove": glove_document(self.glove),
        }

    @property
    def digest(self) -> str:
        """A short content hash: which subject a result was tracked with."""
        text = json.dumps(self.document(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

    def header(self, path: str | Path | None = None) -> dict[str, Any]:
        """What a result file records of the subject it was tracked with."""
        lengths = self.segment_lengths()
        return {
            "name": self.name,
            "digest": self.digest,
            "file": None if path is None else str(path),
            "hand": hand_document(self.dims),
            "segment_lengths_m": {k: round(v, 9) for k, v in lengths.items()},
        }


def save_subject(subject: Subject, path: str | Path) -> Path:
    """Write a subject file (see the module docstring). Returns the path."""
    path = Path(path)
    try:
        path.write_text(json.dumps(subject.document(), separators=(",", ":")) + "\n", "utf-8")
    except OSError as exc:
        raise SubjectFileError(f"cannot write subject file {str(path)!r}: {exc}") from exc
    return path


def load_subject(path: str | Path) -> Subject:
    """Read a subject file.

    Raises
    ------
    SubjectFileError
        If the file is missing, not JSON, of another format or version, or inconsistent
        (the field is named).
    """
    source = f"subject file {str(path)!r}"
    doc = read_json(path, source, SubjectFileError)
    if not isinstance(doc, dict) or doc.get("format") != SUBJECT_FORMAT:
        raise SubjectFileError(f"{source} is not a dotglove subject file ({SUBJECT_FORMAT!r})")
    if doc.get("version") != SUBJECT_VERSION:
        raise SubjectFileError(
            f"{source} has version {doc.get('version')!r}; this dotglove reads version "
            f"{SUBJECT_VERSION}"
        )
    try:
        dims = hand_from_document(doc.get("hand"), source)
    except GloveFileError as exc:
        raise SubjectFileError(str(exc)) from exc
    raw = doc.get("joint_limits_rad")
    if not isinstance(raw, dict):
        raise SubjectFileError(f"{source}: joint_limits_rad is missing")
    try:
        glove = glove_from_document(doc.get("glove"), f"{source}, its glove")
        limits = check_limits({j: tuple(v) for j, v in raw.items()})
        subject = Subject(
            name=str(doc.get("name", "")),
            dims=dims,
            limits=limits,
            glove=glove,
            calibration=dict(doc.get("calibration") or {}),
        )
    except (TypeError, ValueError, DotGloveError) as exc:
        raise SubjectFileError(f"{source}: {exc}") from exc
    lengths = doc.get("segment_lengths_m")
    if isinstance(lengths, dict) and set(lengths) == set(SEGMENTS):
        mine = subject.segment_lengths()
        worst = max(abs(float(lengths[k]) - mine[k]) for k in SEGMENTS)
        if worst > 1e-6:
            raise SubjectFileError(
                f"{source}: segment_lengths_m disagree with the hand by {worst * 1e3:.3f} mm"
            )
    return subject


def rest_positions(hand: HandModel, link: np.ndarray, p_link_m: np.ndarray) -> np.ndarray:
    """(M, 3) rest-pose positions [m] in the wrist frame of points fixed on links."""
    T = hand.placements(hand.rest_q(), SKIN_LINKS)
    R = np.stack([T[n].rotation for n in SKIN_LINKS])[link]
    t = np.stack([T[n].translation for n in SKIN_LINKS])[link]
    return t + np.einsum("nab,nb->na", R, p_link_m)
