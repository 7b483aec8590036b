"""The articulated hand fitted to real marker or keypoint recordings, with a baseline calibration.

A :class:`MarkerSet` says which link of the hand each marker (or keypoint) rides on and
where on it (``p_link_m``, the offset in the link frame); :meth:`MarkerSet.as_glove` turns
it into the point set :class:`fitting.HandFitter` fits, so the project's own fitter and
Kalman tracker (:class:`fitting.HandTracker`) run unchanged on mocap markers.

Calibration here is a **baseline**, not the subject calibration of issue 15 (segment
lengths, offsets and joint ranges by multi-frame bundle adjustment,
:func:`fitting.subject.calibrate_subject`, which reached main after this was measured and
is not used here yet; it wants 20 labelled markers a frame, the Qualisys glove has 13):

* one global hand size (:class:`handmodel.HandDimensions` length, breadth in proportion),
  chosen on a grid by the calibration frames' residual, and
* each marker's offset on its link, by alternation: track the calibration frames with
  the current offsets, then move each offset to the median of its observations expressed
  in its link's frame over the frames fitted ``ok`` (a few rounds).

The proportions stay the model's (Buchholz fractions of hand length), which a real hand's
do not follow; that is what the subject calibration is for. :func:`fit_recording` then
tracks any frames with the calibrated set and returns, per frame and marker, the residual,
the fitted marker position (also for markers not seen: how gaps are bridged) and whether
a joint sits at its limit.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from capture.markers import MarkerRecording
from fitting import FitOptions, HandTracker, TrackerOptions
from fitting.digits import DigitOptions
from fitting.kinematics import SymbolicKinematics, points_world
from handmodel import (
    DIGITS,
    FINGERS,
    SKIN_LINKS,
    DotGloveError,
    Glove,
    HandDimensions,
    HandModel,
    load_hand,
)
from handmodel.hand import DEFAULT_BREADTH_M, DEFAULT_LENGTH_M, digit_links

log = logging.getLogger(__name__)

#: A joint is "at its limit" within this angle of it [rad] (0.5°).
AT_LIMIT_RAD = math.radians(0.5)
#: Per-digit checks for marker sets: a digit with one of its few markers rejected is
#: re-fitted from alternative starts (the glove's defaults wait for three rejected dots).
MARKER_DIGIT_OPTIONS = DigitOptions(min_outliers=1, max_outlier_share=0.25)


class MarkerFitError(DotGloveError):
    """A marker set or recording that cannot be fitted (the message says why)."""


@dataclass(frozen=True, eq=False)
class MarkerSet:
    """Markers attached to the hand's links.

    Attributes
    ----------
    names : tuple of str
        Marker names, as in the recording.
    link : (M,) int64
        Index into :data:`~handmodel.hand.SKIN_LINKS` of each marker's link.
    p_link_m : (M, 3) float64
        Each marker's position in its link's frame [m] (the offset).
    """

    names: tuple[str, ...]
    link: np.ndarray
    p_link_m: np.ndarray

    def __post_init__(self) -> None:
        link = np.asarray(self.link, dtype=np.int64).reshape(-1)
        p = np.asarray(self.p_link_m, dtype=np.float64)
        if p.shape != (len(self.names), 3) or link.shape != (len(self.names),):
            raise MarkerFitError(
                f"a marker set of {len(self.names)} names needs link ({len(self.names)},) and "
                f"p_link_m ({len(self.names)}, 3), got {link.shape} and {p.shape}"
            )
        if link.size and (link.min() < 0 or link.max() >= len(SKIN_LINKS)):
            raise MarkerFitError(f"link indices must be in 0..{len(SKIN_LINKS) - 1}")
        for a in (link, p):
            a.setflags(write=False)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "link", link)
        object.__setattr__(self, "p_link_m", p)

    @classmethod
    def from_links(
        cls, hand: HandModel, spec: Sequence[tuple[str, str, Sequence[float]]]
    ) -> MarkerSet:
        """From ``(name, link name, p_link_m)`` triples."""
        for _, link, _ in spec:
            if link not in SKIN_LINKS:
                raise MarkerFitError(f"unknown link {link!r}; links: {', '.join(SKIN_LINKS)}")
        return cls(
            tuple(n for n, _, _ in spec),
            np.array([SKIN_LINKS.index(lk) for _, lk, _ in spec]),
            np.array([p for _, _, p in spec], dtype=float),
        )

    def with_offsets(self, p_link_m: np.ndarray) -> MarkerSet:
        """The same markers at other offsets."""
        return MarkerSet(self.names, self.link, p_link_m)

    @property
    def link_names(self) -> tuple[str, ...]:
        """The link name of each marker."""
        return tuple(SKIN_LINKS[i] for i in self.link)

    def as_glove(self, hand: HandModel) -> Glove:
        """The markers as the point set :class:`fitting.HandFitter` fits (ids 0..M-1).

        Normals, hues and sides mean nothing for markers; they are set to neutral values.
        ``p_rest_m`` is each marker on the flat hand, in the wrist frame (the fitter's
        rigid initialisation uses it).
        """
        M = len(self.names)
        kin = SymbolicKinematics(hand.model, SKIN_LINKS)
        p_rest = points_world(kin.poses(hand.rest_q()), self.link, self.p_link_m)
        weights = np.zeros((M, len(SKIN_LINKS)))
        weights[np.arange(M), self.link] = 1.0
        return Glove(
            dims=hand.dims,
            dot_radius_m=0.0,
            ids=np.arange(M, dtype=np.int64),
            hue_index=np.zeros(M, dtype=np.int64),
            link=self.link.copy(),
            side=np.zeros(M, dtype=np.int64),
            p_link_m=self.p_link_m.copy(),
            n_link=np.tile([0.0, 0.0, 1.0], (M, 1)),
            p_rest_m=p_rest,
            n_rest=np.tile([0.0, 0.0, 1.0], (M, 1)),
            weights=weights,
        )


def _lengths(hand: HandModel, digit: str) -> tuple[float, ...]:
    return hand.dims.phalanx_lengths(digit)


def stb_marker_set(hand: HandModel) -> MarkerSet:
    """STB's 21 keypoints (:data:`capture.STB_KEYPOINTS`) on the hand's links.

    Joint keypoints ride on the bone that ends at them (a PIP on the proximal phalanx, at
    its distal end), MCPs and the thumb's base on the palm at the model's joint centres,
    tips at the end of the distal phalanx, the palm centre halfway to the MCP row. These
    are starting offsets: :func:`calibrate` moves them.
    """
    dims = hand.dims
    spec: list[tuple[str, str, Sequence[float]]] = []
    mcp_row = np.mean([dims.base_position(f) for f in FINGERS], axis=0)
    spec.append(("palm", "palm", 0.5 * mcp_row))
    for f in ("little", "ring", "middle", "index"):
        prox, mid, dist = _lengths(hand, f)
        spec += [
            (f"{f}_mcp", "palm", dims.base_position(f)),
            (f"{f}_pip", f"{f}_proximal", (0.0, prox, 0.0)),
            (f"{f}_dip", f"{f}_middle", (0.0, mid, 0.0)),
            (f"{f}_tip", f"{f}_distal", (0.0, dist, 0.0)),
        ]
    meta, prox, dist = _lengths(hand, "thumb")
    spec += [
        ("thumb_cmc", "palm", dims.base_position("thumb")),
        ("thumb_mcp", "thumb_metacarpal", (0.0, meta, 0.0)),
        ("thumb_ip", "thumb_proximal", (0.0, prox, 0.0)),
        ("thumb_tip", "thumb_distal", (0.0, dist, 0.0)),
    ]
    return MarkerSet.from_links(hand, spec)


def glove_marker_set(hand: HandModel, middle_on: str = "proximal") -> MarkerSet:
    """The 13-marker glove of dfki-ric/hand_embodiment (three on the back of the hand, a
    ``<digit>_middle`` and a ``<digit>_tip`` on each digit).

    Starting offsets: the back-of-hand markers 12 mm dorsal of the palm (``hand_top``
    over the middle MCP, ``hand_left`` / ``hand_right`` near the wrist, radial / ulnar),
    each ``<digit>_tip`` on the nail side of the distal phalanx, each ``<digit>_middle``
    halfway along the ``middle_on`` phalanx of each finger ("proximal" or "middle"; the
    thumb's on its proximal phalanx either way), dorsally.
    """
    if middle_on not in ("proximal", "middle"):
        raise MarkerFitError(f"middle_on must be 'proximal' or 'middle', got {middle_on!r}")
    dims = hand.dims
    back = -0.012
    mcp = dims.base_position("middle")
    spec: list[tuple[str, str, Sequence[float]]] = [
        ("hand_top", "palm", (mcp[0], 0.8 * mcp[1], back)),
        ("hand_left", "palm", (0.02, 0.02, back)),
        ("hand_right", "palm", (-0.02, 0.02, back)),
    ]
    for d in DIGITS:
        links = digit_links(d)
        lengths = _lengths(hand, d)
        k = 1 if d == "thumb" else (0 if middle_on == "proximal" else 1)
        r = dims.radii(d)
        spec.append((f"{d}_middle", links[k], (0.0, 0.5 * lengths[k], -r[2])))
        spec.append((f"{d}_tip", links[-1], (0.0, 0.8 * lengths[-1], -r[0])))
    return MarkerSet.from_links(hand, spec)


@dataclass(frozen=True, eq=False)
class MarkerFit:
    """A recording tracked with a marker set.

    Attributes
    ----------
    names : tuple of str
        Marker names (the marker set's order).
    status : (F,) str
        The tracker's status per frame ("ok", "predicted", "failed", …).
    q : (F, 27) float64
        Configuration per frame (NaN rows without any estimate).
    model_m : (F, M, 3) float64
        Each marker's position on the fitted hand [m] (recording frame), also where the
        marker was not seen.
    residual_m : (F, M) float64
        Distance of each seen marker from its fitted position [m]; NaN where unseen or
        without a pose.
    at_limit : (F, 20) bool
        Joints within :data:`AT_LIMIT_RAD` of a limit.
    joint_names : tuple of str
    """

    names: tuple[str, ...]
    status: np.ndarray
    q: np.ndarray
    model_m: np.ndarray
    residual_m: np.ndarray
    at_limit: np.ndarray
    joint_names: tuple[str, ...]

    @property
    def ok(self) -> np.ndarray:
        """(F,) frames fitted "ok"."""
        return self.status == "ok"


def fit_recording(
    hand: HandModel,
    markers: MarkerSet,
    rec: MarkerRecording,
    *,
    fit_options: FitOptions | None = None,
    tracker_options: TrackerOptions | None = None,
    progress: Callable[[int], None] | None = None,
) -> MarkerFit:
    """Track every frame of ``rec`` with the Kalman tracker and the markers' offsets.

    Markers not seen in a frame are left out of its fit; the hand (and with it their
    fitted positions) comes from the others and the Kalman prior. A digit carries two to
    four markers, not the glove's dozens, so one rejected marker makes it suspect and
    re-fitted from alternative starts (:data:`MARKER_DIGIT_OPTIONS`).
    """
    cols = [rec.index(n) for n in markers.names]
    xyz = rec.xyz_m[:, cols]
    glove = markers.as_glove(hand)
    tracker = HandTracker(hand, glove, fit_options, tracker_options, MARKER_DIGIT_OPTIONS)
    kin = tracker.fitter.kin
    F, M = len(xyz), len(cols)
    status = np.empty(F, dtype=object)
    q = np.full((F, hand.nq), np.nan)
    model = np.full((F, M, 3), np.nan)
    dt = 1.0 / rec.fps
    for f in range(F):
        seen = ~np.isnan(xyz[f, :, 0])
        res = tracker.step(np.flatnonzero(seen), xyz[f, seen], dt)
        status[f] = res.status
        if np.all(np.isfinite(res.q)):
            q[f] = res.q
            model[f] = points_world(kin.poses(res.q), markers.link, markers.p_link_m)
        if progress is not None:
            progress(f)
    residual = np.linalg.norm(model - xyz, axis=2)
    lo, hi = hand.lower, hand.upper
    angles = q[:, 7:]
    with np.errstate(invalid="ignore"):
        at_limit = (angles <= lo + AT_LIMIT_RAD) | (angles >= hi - AT_LIMIT_RAD)
    return MarkerFit(
        markers.names, status.astype(str), q, model, residual, at_limit, hand.joint_names
    )


def update_offsets(
    hand: HandModel, markers: MarkerSet, rec: MarkerRecording, fit: MarkerFit
) -> MarkerSet:
    """Each marker's offset moved to the median of its observations in its link's frame.

    Only frames fitted "ok" where the marker was seen count; a marker without any keeps
    its offset.
    """
    kin = SymbolicKinematics(hand.model, SKIN_LINKS)
    cols = [rec.index(n) for n in markers.names]
    xyz = rec.xyz_m[:, cols]
    local: list[list[np.ndarray]] = [[] for _ in markers.names]
    for f in np.flatnonzero(fit.ok):
        T = kin.poses(fit.q[f])  # (K, 4, 3): origin, then the axes
        for m, lk in enumerate(markers.link):
            y = xyz[f, m]
            if np.isnan(y[0]):
                continue
            R = T[lk, 1:].T  # columns are the link's axes in the recording frame
            local[m].append(R.T @ (y - T[lk, 0]))
    p = markers.p_link_m.copy()
    for m, obs in enumerate(local):
        if obs:
            p[m] = np.median(np.asarray(obs), axis=0)
    return markers.with_offsets(p)


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` found.

    Attributes
    ----------
    dims : HandDimensions
        The hand size chosen.
    markers : MarkerSet
        The calibrated offsets.
    residual_mm : float
        Median marker residual over the calibration frames at the end [mm].
    marker_residual_mm : dict of str to float
        The same per marker [mm].
    grid : tuple of (float, float)
        ``(length_m, residual_mm)`` of every size tried.
    """

    dims: HandDimensions
    markers: MarkerSet
    residual_mm: float
    marker_residual_mm: dict[str, float]
    grid: tuple[tuple[float, float], ...]


def _calibrate_offsets(
    hand: HandModel,
    markers: MarkerSet,
    rec: MarkerRecording,
    rounds: int,
    fit_options: FitOptions | None,
) -> tuple[MarkerSet, float, dict[str, float]]:
    for _ in range(rounds):
        fit = fit_recording(hand, markers, rec, fit_options=fit_options)
        markers = update_offsets(hand, markers, rec, fit)
    fit = fit_recording(hand, markers, rec, fit_options=fit_options)
    r = fit.residual_m[fit.ok] * 1e3
    if not np.isfinite(r).any():
        return markers, math.inf, {n: math.inf for n in markers.names}
    per = {
        n: float(np.nanmedian(r[:, m])) if np.isfinite(r[:, m]).any() else math.inf
        for m, n in enumerate(markers.names)
    }
    return markers, float(np.nanmedian(r)), per


def calibrate(
    make_markers: Callable[[HandModel], MarkerSet],
    rec: MarkerRecording,
    *,
    lengths_m: Sequence[float],
    rounds: int = 4,
    fit_options: FitOptions | None = None,
) -> Calibration:
    """Baseline calibration: a global hand size on a grid, then each marker's offset.

    Parameters
    ----------
    make_markers : callable
        The starting marker set for a hand (e.g. :func:`stb_marker_set`).
    rec : MarkerRecording
        The calibration frames (subsample a long recording: every size costs
        ``rounds + 1`` tracked passes).
    lengths_m : sequence of float
        Hand lengths to try [m]; the breadth keeps the default hand's proportion.
    rounds : int
        Offset updates per size.
    """
    if not lengths_m:
        raise MarkerFitError("calibrate needs at least one hand length to try")
    best: Calibration | None = None
    grid = []
    for length in lengths_m:
        dims = HandDimensions(float(length), float(length) * DEFAULT_BREADTH_M / DEFAULT_LENGTH_M)
        hand = load_hand(dims=dims)
        markers, med, per = _calibrate_offsets(hand, make_markers(hand), rec, rounds, fit_options)
        grid.append((float(length), med))
        log.info("hand length %.1f mm: calibration residual %.2f mm", length * 1e3, med)
        if best is None or med < best.residual_mm:
            best = Calibration(dims, markers, med, per, ())
    return Calibration(
        best.dims, best.markers, best.residual_mm, best.marker_residual_mm, tuple(grid)
    )
