"""Two hands in one view: the per-image work once, then each hand tracked and fitted.

Not in the paper (one glove, one hand). A :class:`TwoHandPipeline` owns one
:class:`dotglove.pipeline.Pipeline` per hand (its own tracker, fitter, focus schedule)
and does once per stereo pair what both would otherwise do twice:

1. **Extraction** in the union of both hands' predicted boxes (the whole images unless
   both hands are tracked: a hand nobody tracks has to be found), stereo matching,
   triangulation and the data graph (§2-§3), on one set of learned hue classes.
2. **Which hand a dot is.** Each hand's prediction labels the dots it explains
   (tracking-by-fitting, :func:`fitting.tracking.label_by_prediction`); a dot both
   predictions explain goes to the one whose predicted dot is nearer. Data-graph edges
   between dots of two different hands are cut, as the glove mask cuts the edges
   between two fingers (§3), so one glove's dots are never the other's neighbours.
3. **Identification against both gloves' model graphs at once**
   (:func:`identify.combine_model_graphs`, eq. (2)): every dot the predictions leave
   unexplained is scored against both gloves' dots, and the id range of its label says
   the hand (the left glove's ids are 1000–1999). A dot a prediction explained (the
   focus schedule's sample) keeps that hand and is scored against its glove only, as
   one hand alone scores it (a label of the other glove on it would be dropped).
4. Each hand's pipeline then merges, tracks and fits its own dots exactly as one hand
   does (:meth:`Pipeline.process_extracted`), given the shared steps above.

5. **Where the hands cannot be separated** (:class:`ContactOptions`): each hand's
   digits are checked against the other fitted hand (:class:`ContactEvidence`); a digit
   touching it whose dots' hand is ambiguous (edges to the other's dots cut, dots both
   predictions claimed, too few own dots) and that its fit pins down less than a free
   digit is reported ``uncertain`` rather than ``tracked``: the one-hand evidence
   (:mod:`dotglove.evidence`) cannot tell, since the other glove's dots and silhouette
   lie where a misplaced finger would be.
6. **A finger among the other hand's is held** (:class:`ContactOptions`,
   :func:`sparse_labels`): on a digit near the other hand, a link with only a label or
   two loses those lying off their predicted dots (the other glove's fingers cut such
   dots or sit beside them), so the link keeps the prediction, whose hidden joints'
   velocity decays (``TrackerOptions.hidden_velocity_tau_s``), and the digit is
   reported ``uncertain``.

Why one file: the composition (shared steps, the hand each dot goes to, the contact
checks on both fits) is one frame's two-hand logic, each part reading the others'
per-dot arrays; split, each module would pass the same half-dozen arrays back and forth.

The one-glove check that the fitted hand explains the images' dots
(``PipelineOptions.max_unexplained_share``) is off inside: two gloves' worth of dots is
what a two-hand view is.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from dotglove.focus import Box, Focus
from dotglove.pipeline import FrameResult, Pipeline, PipelineOptions
from fitting.digits import LINK_DIGIT, DigitReport
from fitting.tracking import (
    MergedLabels,
    PredictedDots,
    facing_cameras,
    label_by_prediction,
    predict_dots,
)
from handmodel import DIGITS, DotGloveError, Glove, HandModel, load_glove, load_hand
from identify import (
    Dots3D,
    ExtractedPair,
    IdentifyError,
    Labels,
    StereoCameras,
    StereoIdentification,
    combine_model_graphs,
    identify,
    locate_pair,
)

#: The hands of a two-hand pipeline, in the order of every per-hand mapping.
SIDES: tuple[str, str] = ("right", "left")
_FOREIGN_M = 0.004  # the other hand's dot this near a digit's fitted dot lies on it
# Hands whose labelled dots' boxes are this far apart touch nowhere: a fitted digit the
# cameras do not see reaches a few cm past its hand's seen dots, at most.
_NEAR_M = 0.05


def _in_sight_mm(
    mine: np.ndarray, digit: np.ndarray, theirs: np.ndarray, centres: np.ndarray
) -> np.ndarray:
    """(5,) per digit the least distance across either camera's line of sight, at the
    digit's depth, between its fitted dots ``mine`` (M, 3) and the other hand's dots
    ``theirs`` (K, 3) [mm]."""
    out = np.full(len(DIGITS), np.inf)
    on = digit >= 0
    for c in centres:
        a, b = mine[on] - c, theirs - c
        depth = np.linalg.norm(a, axis=1)
        chord, _ = cKDTree(b / np.linalg.norm(b, axis=1)[:, None]).query(a / depth[:, None])
        across = chord * depth * 1e3  # a chord is the angle, at these small angles
        np.minimum.at(out, digit[on], across)
    return out


def _boxes_gap_m(xyz: np.ndarray, hand_of: np.ndarray) -> float:
    """Distance between the boxes around the two hands' labelled dots [m] (inf: a hand
    has none)."""
    a, b = xyz[hand_of == 0], xyz[hand_of == 1]
    if not len(a) or not len(b):
        return np.inf
    gap = np.maximum(np.maximum(a.min(0) - b.max(0), b.min(0) - a.max(0)), 0.0)
    return float(np.linalg.norm(gap))


class _HandOfTwo(Pipeline):
    """One hand's pipeline inside a :class:`TwoHandPipeline`: the steps both hands share
    come from the composer (``shared``, set before each frame) instead of being redone.
    Its :class:`StereoIdentification` carries no data graph (``graph`` None): eq. (2) on
    the frame's graph is the composer's (``shared["all"]``)."""

    shared: dict | None = None

    def _track_index(self, dots, dots_pred) -> np.ndarray:
        return self.shared["index"]

    def _identify_pair(self, extracted, select, shift) -> StereoIdentification:
        found = self.shared["found"]
        select(found.dots)  # this hand's tracking labels (shared["index"]) and its timing
        return found

    def _identify_all(self, found) -> Labels:
        return self.shared["all"]()

    def _with_evidence(self, fit, at_fit, found, xyz_cam_m) -> dict:
        self.shared["at_fit"] = at_fit  # the contact checks need the fitted dots too
        return super()._with_evidence(fit, at_fit, found, xyz_cam_m)

    def _merge(self, dots, labels, prediction, index) -> MergedLabels:
        """The one-hand merge, then on the digits ``shared["near"]`` marks the sparse
        links' labels off their predicted dots dropped (:func:`sparse_labels`); the
        near digits with a link left with too few labels are ``shared["held"]``."""
        merged = super()._merge(dots, labels, prediction, index)
        near = self.shared.get("near")
        if near is None or prediction is None or merged.lost:
            return merged
        on = merged.model_id >= 0
        k = self._index_of_id[merged.model_id[on]]
        link = np.full(len(dots), -1, dtype=np.int64)
        link[on] = self.glove.link[k]
        gap = np.full(len(dots), np.inf)
        gap[on] = np.linalg.norm(prediction[2].xyz_cam_m[k] - dots.xyz_cam_m[on], axis=1)
        o = self.shared["contact"]
        drop = sparse_labels(link, gap, near, o.min_link_dots, o.hold_gate_mm * 1e-3)
        # a link left with too few labels to fit rests on the prediction: held
        held = sparse_links(np.where(drop, -1, link), near, o.min_link_dots)
        self.shared["held"] = (
            np.bincount(LINK_DIGIT[held], minlength=len(DIGITS))[: len(DIGITS)] > 0
        )
        if not drop.any():
            return merged
        return replace(merged, model_id=np.where(drop, -1, merged.model_id))


@dataclass(frozen=True)
class TwoHandResult:
    """What the two-hand pipeline made of one stereo pair.

    Attributes
    ----------
    frame : int
    time_s : float
        [s]
    hands : dict
        ``{"right": FrameResult, "left": FrameResult}``: each hand as a one-hand result,
        over all the frame's triangulated dots (left-camera frame, [m]), labelled only
        with that hand's glove ids.
    owner : (N,) int8
        Per triangulated dot the hand it went to: 0 right, 1 left, -1 neither.
    contested : (N,) bool
        Dots both hands' predictions explained (each went to the nearer prediction).
    ms : dict
        Time per stage [ms]: ``extract``, ``stereo``, ``graph``, ``identify`` (shared),
        ``hands`` (both hands' tracking and fits) and ``total``.
    rois : (box or None, box or None)
        The region ``(x0, y0, x1, y1)`` [px] each image was searched in (None: whole).
    contact : dict
        ``{side: ContactEvidence}`` for the hands with labelled dots or a pose.
    held : dict
        ``{side: (5,) bool}`` (DIGITS order): the digits with a link left to the
        prediction this frame (``ContactOptions``, held), for the hands near the other.
    """

    frame: int
    time_s: float
    hands: dict[str, FrameResult]
    owner: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))
    contested: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    ms: dict[str, float] = field(default_factory=dict)
    rois: tuple[Box | None, Box | None] = (None, None)
    contact: dict = field(default_factory=dict)
    held: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ContactEvidence:
    """What says a hand's digits could be the other hand's, one frame (DIGITS order).

    Attributes
    ----------
    reach_mm : (5,) float
        Nearest distance from the digit's fitted dots to the other hand's fitted dots
        [mm]; inf when either hand has no pose or the boxes around the two hands'
        labelled dots are 5 cm apart or more (then ``foreign`` is 0 too).
    own : (5,) int
        Dots labelled on the digit (by this hand, after the fit's outliers).
    contested : (5,) int
        Of those, dots both hands' predictions claimed.
    cut : (5,) int
        Data-graph edges cut between the digit's dots and the other hand's.
    foreign : (5,) int
        The other hand's labelled dots within 4 mm of the digit's fitted dots.
    sight_mm : (5,) float or None
        How near the other hand's labelled dots come to the digit's fitted dots in either
        camera's view, as a distance across the line of sight at the digit's depth [mm]
        (inf as ``reach_mm``): under a dot spacing, the images' evidence for the digit
        (dots found where expected, fingertip on a glove) may be the other glove's.
    """

    reach_mm: np.ndarray
    own: np.ndarray
    contested: np.ndarray
    cut: np.ndarray
    foreign: np.ndarray
    sight_mm: np.ndarray | None = None


@dataclass(frozen=True)
class ContactOptions:
    """When a digit the fit calls ``tracked`` is reported ``uncertain`` because of the
    other hand (:func:`inseparable`), and when a finger among the other hand's is left
    to the prediction (held) instead of fitted.

    - **Inseparable**: its fitted dots within ``reach_mm`` of the other hand's fitted
      dots, its fingertip σ over ``sigma_mm``, and which hand its dots belong to
      ambiguous: ``min_cut`` or more data-graph edges to the other hand's dots cut,
      ``min_contested`` or more of its dots claimed by both predictions, or fewer own
      dots than ``own_share`` of those the images should show (``DigitReport.expected``).
    - **Near the other hand** (the boxes around the two hands' labelled dots within 5 cm)
      a σ over ``near_sigma_mm``: a lone hand's σ up to 15 mm counts as ``tracked`` when
      the images confirm the pose or cannot see the digit
      (``DigitOptions.uncertain_sigma_mm``, ``trust_hidden``), but beside
      another glove its dots and silhouette confirm a misplaced finger as well.

    Chosen on the tuning seeds 0-2 (clapping and interlaced, and the one-hand motions
    with the hands 8 cm apart, 60 frames a take; the digit statuses of main on
    2026-12-22): the digit-frames more than 10 mm off yet ``tracked`` fall from 0.75 %
    to 0.09 % of all digit-frames (touching 0.89 % to 0.12 %, interlaced 0.89 % to 0;
    clapping keeps its one, a digit 10.0 mm off with the hands 11 cm apart), for 5.1 % of
    the touching digit-frames flagged though within 5 mm of the truth (clapping 1.7 %,
    interlaced 3.6 %).

    - **Held** (not in the paper): a digit whose predicted dots come within
      ``hold_reach_mm`` of the other hand's loses, on each of its links with fewer than
      ``min_link_dots`` labels, the labels more than ``hold_gate_mm`` off their predicted
      dots (:func:`sparse_labels`); a link left with fewer rests on the prediction and
      its digit is reported ``uncertain``. Only a digit measured before (``tracked`` or
      held in the hand's last frame) is held: one the track has lost takes what dots
      there are, or it could never come back. With two hands every joint no dot constrains keeps
      its velocity decaying with ``hidden_velocity_tau_s`` (the one-hand
      ``TrackerOptions.hidden_velocity_tau_s``, off alone; the caller's own value stays):
      a hidden finger holds its last measured angles instead of flexing on to its limit.
      Chosen on the tuning seeds 0-2 (``interlaced``, 60 frames, the frames in contact,
      2026-12-22): the fingertip median of the right / left hand 4.72 / 1.57 mm on
      main, 1.25 / 1.34 mm with the velocity decay alone (0.05 s; 0.1 s 1.43 / 1.45,
      0.2 s 1.77 / 1.56), 1.25 / 1.33 mm with the hold beside it, which cuts the
      right's digit-frames more than 10 mm off from 41 % to 30 % (swept holding lost
      digits too: gate 3 mm 2.90 / 1.84, 5 mm 1.25 / 1.30, 7 mm 1.65 / 1.27, every label
      of a sparse link dropped 5.48 / 2.63; but holding lost digits cost the hands 8 cm
      apart 1.7 points of left digit-frames more than 10 mm off, held only once
      measured none).

    Attributes
    ----------
    reach_mm : float
        [mm]
    sigma_mm : float
        [mm] (the one-hand threshold, ``DigitOptions.tracked_sigma_mm``, is 6 mm)
    min_cut, min_contested : int
    own_share : float
        In [0, 1].
    near_sigma_mm : float
        [mm]
    hold_reach_mm, hold_gate_mm : float
        [mm]
    min_link_dots : int
        1 holds nothing.
    hidden_velocity_tau_s : float or None
        [s]; None: the tracker's own setting.
    """

    reach_mm: float = 5.0
    sigma_mm: float = 4.0
    min_cut: int = 20
    min_contested: int = 2
    own_share: float = 0.25
    near_sigma_mm: float = 4.5
    hold_reach_mm: float = 20.0
    min_link_dots: int = 3
    hold_gate_mm: float = 5.0
    hidden_velocity_tau_s: float | None = 0.05

    def __post_init__(self) -> None:
        for name in ("reach_mm", "sigma_mm", "near_sigma_mm", "hold_gate_mm", "hold_reach_mm"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v >= 0 and np.isfinite(v)):
                raise DotGloveError(f"ContactOptions.{name} must be a distance >= 0, got {v!r}")
        tau = self.hidden_velocity_tau_s
        if tau is not None and not (isinstance(tau, int | float) and tau > 0):
            raise DotGloveError(
                f"ContactOptions.hidden_velocity_tau_s must be > 0 or None, got {tau!r}"
            )
        for name in ("min_cut", "min_contested", "min_link_dots"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise DotGloveError(f"ContactOptions.{name} must be an integer >= 1, got {v!r}")
        if not (isinstance(self.own_share, int | float) and 0 <= self.own_share <= 1):
            raise DotGloveError(
                f"ContactOptions.own_share must be in [0, 1], got {self.own_share!r}"
            )


_DEFAULT_CONTACT = ContactOptions()


def inseparable(
    contact: ContactEvidence,
    digits: dict[str, DigitReport],
    options: ContactOptions,
    held: np.ndarray | None = None,
) -> np.ndarray:
    """(5,) bool: the digits (DIGITS order) reported ``tracked`` that the other hand makes
    ambiguous (:class:`ContactOptions`); ``contact.reach_mm`` finite says the hands are
    near (both fitted, their dots' boxes within 5 cm).

    ``held`` (5,) bool: the digits not reported ``tracked`` in the hand's previous frame. A
    held digit still within reach and ambiguous stays uncertain whatever its σ: the σ of
    a digit among the other hand's dots wavers around ``sigma_mm`` from frame to frame
    while its fingertip stays where the other glove's dots pulled it.
    """
    tracked = np.array([digits[d].status == "tracked" for d in DIGITS])
    sigma = np.array([digits[d].tip_sigma_mm for d in DIGITS])
    expected = np.array([digits[d].expected for d in DIGITS])
    ambiguous = (
        (contact.cut >= options.min_cut)
        | (contact.contested >= options.min_contested)
        | (contact.own < options.own_share * expected)
    )
    unsure = sigma > options.sigma_mm
    if held is not None:
        held = np.asarray(held, dtype=bool)
        if held.shape != (len(DIGITS),):
            raise DotGloveError(f"held must be ({len(DIGITS)},) bool, got shape {held.shape}")
        unsure = unsure | held
    touching = (contact.reach_mm < options.reach_mm) & unsure & ambiguous
    near = np.isfinite(contact.reach_mm) & (sigma > options.near_sigma_mm)
    return tracked & (touching | near)


def sparse_links(link: np.ndarray, near: np.ndarray, min_dots: int) -> np.ndarray:
    """(L,) bool over ``LINK_DIGIT``: the links of the digits ``near`` (5,) bool that carry
    fewer than ``min_dots`` of the labels ``link`` (N,) int (each label's link, -1 none)."""
    link = np.asarray(link)
    counts = np.bincount(link[link >= 0], minlength=len(LINK_DIGIT))[: len(LINK_DIGIT)]
    sparse = (counts < min_dots) & (LINK_DIGIT >= 0)
    return sparse & np.asarray(near, dtype=bool)[np.maximum(LINK_DIGIT, 0)]


def sparse_labels(
    link: np.ndarray, gap_m: np.ndarray, near: np.ndarray, min_dots: int, gate_m: float
) -> np.ndarray:
    """(N,) bool: the labels to leave out of the fit. On a link of a digit ``near`` (5,)
    bool (beside the other hand) that carries fewer than ``min_dots`` of the frame's
    labels, those farther than ``gate_m`` [m] from their predicted dot (``gap_m`` (N,)).

    ``link`` (N,) int: each label's link (index into ``LINK_DIGIT``), -1 unlabelled. A
    finger hidden between the other hand's shows a dot or two, and there the other
    glove's fingers cut its dots or sit beside them: such a detection lies a few mm off
    the dot it is named for, and with nothing else on the link the fit bends the finger
    onto it (a DIP to its limit in a few frames). Left to the prediction, the link holds.
    """
    sparse = sparse_links(link, near, min_dots)
    on = link >= 0
    out = np.zeros(len(link), dtype=bool)
    out[on] = sparse[link[on]] & (gap_m[on] > gate_m)
    return out


def _union(boxes: list[tuple[Box | None, Box | None]]) -> tuple[Box | None, Box | None]:
    """Per image the box around every hand's box; (None, None) if any hand has none."""
    if any(b[0] is None or b[1] is None for b in boxes):
        return (None, None)
    out = []
    for k in range(2):
        bs = np.array([b[k] for b in boxes])
        out.append(
            (int(bs[:, 0].min()), int(bs[:, 1].min()), int(bs[:, 2].max()), int(bs[:, 3].max()))
        )
    return (out[0], out[1])


def resolve_contested(
    index: dict[str, np.ndarray], dist_m: dict[str, np.ndarray]
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Each dot to at most one hand's prediction: where two predictions label the same
    dot, the nearer predicted dot keeps it (ties: the first hand).

    Parameters
    ----------
    index : {side: (N,) int64}
        Glove index per dot by each hand's prediction, -1 none.
    dist_m : {side: (N,) float}
        Distance to that predicted dot [m] (inf where none).

    Returns
    -------
    index : {side: (N,) int64}
        The same with the losing claims set to -1.
    contested : (N,) bool
        The dots more than one prediction labelled.
    """
    sides = list(index)
    claims = np.array([index[s] >= 0 for s in sides]).reshape(len(sides), -1)
    contested = claims.sum(axis=0) > 1
    if not contested.any():
        return dict(index), contested
    d = np.array([np.where(index[s] >= 0, dist_m[s], np.inf) for s in sides])
    winner = np.argmin(d, axis=0)
    out = {}
    for k, s in enumerate(sides):
        out[s] = np.where(contested & (winner != k), -1, index[s])
    return out, contested


class TwoHandPipeline:
    """Stereo pair in, both hands' poses out (the right and the left glove).

    Parameters
    ----------
    rig : StereoCameras
    hands : {"right": (HandModel, Glove), "left": (HandModel, Glove)}, optional
        Default: the committed hands and gloves. The gloves' ids must be disjoint.
    options : PipelineOptions, optional
        Both hands' settings (``desync`` is not supported with two hands).
    fps : float
        Nominal frame rate [Hz].
    contact : ContactOptions or None
        Where the hands cannot be separated a ``tracked`` digit is reported
        ``uncertain`` (:func:`inseparable`); None: each hand's one-hand statuses as they are.

    The same two-stage interface as :class:`Pipeline` (:meth:`regions`, :meth:`extract`,
    :meth:`hue_snapshot`, :meth:`process_extracted`), so :class:`dotglove.stages.Prefetch`
    drives it unchanged.
    """

    def __init__(
        self,
        rig: StereoCameras,
        *,
        hands: dict[str, tuple[HandModel, Glove]] | None = None,
        options: PipelineOptions | None = None,
        fps: float = 30.0,
        contact: ContactOptions | None = _DEFAULT_CONTACT,
    ) -> None:
        if contact is not None and not isinstance(contact, ContactOptions):
            raise DotGloveError(f"contact must be ContactOptions or None, got {contact!r}")
        self.contact_options = contact
        if hands is None:
            gloves = {s: load_glove(side=s) for s in SIDES}
            hands = {s: (load_hand(dims=g.dims, side=s), g) for s, g in gloves.items()}
        if set(hands) != set(SIDES):
            raise DotGloveError(f"hands must map {SIDES} to (hand, glove), got {sorted(hands)}")
        options = options or PipelineOptions()
        if options.desync.active:
            raise DotGloveError("the right camera's delay compensation is for one hand only")
        self.options = options
        inner = replace(options, max_unexplained_share=1.0)
        if contact is not None and contact.hidden_velocity_tau_s is not None:
            if options.tracker.hidden_velocity_tau_s is None:  # the caller's own stays
                tracker = replace(
                    options.tracker, hidden_velocity_tau_s=contact.hidden_velocity_tau_s
                )
                inner = replace(inner, tracker=tracker)
        self.hands: dict[str, _HandOfTwo] = {
            s: _HandOfTwo(rig, hand=hands[s][0], glove=hands[s][1], options=inner, fps=fps)
            for s in SIDES
        }
        for s, p in self.hands.items():
            if p.hand.side != s:
                raise DotGloveError(f"hands[{s!r}] is a {p.hand.side} hand")
        right, left = self.hands["right"], self.hands["left"]
        left.hues = right.hues  # one set of learned hue classes: both gloves print the same
        self.rig = rig
        self._own_models = [p.model for p in self.hands.values()]
        self.model = combine_model_graphs(self._own_models)
        for p in self.hands.values():
            p.model = self.model  # a restart scores every dot against both gloves
        self._side_of_id = np.full(int(self.model.ids.max()) + 1, -1, dtype=np.int8)
        for k, p in enumerate(self.hands.values()):
            self._side_of_id[p.glove.ids] = k
        self.focus = Focus(options.focus, right.focus.cameras, right.focus.image_size)
        # per hand, the digits its last frame did not report tracked (inseparable's held)
        self._held = {s: np.zeros(len(DIGITS), dtype=bool) for s in SIDES}
        # per hand, the digits the hold may keep: tracked or held in the last frame
        self._holding = {s: np.zeros(len(DIGITS), dtype=bool) for s in SIDES}

    # -- the two-stage interface ---------------------------------------------------------
    def close(self) -> None:
        for p in self.hands.values():
            p.close()

    def reset(self) -> None:
        """Forget both tracks."""
        for p in self.hands.values():
            p.reset()
        self._held = {s: np.zeros(len(DIGITS), dtype=bool) for s in SIDES}
        self._holding = {s: np.zeros(len(DIGITS), dtype=bool) for s in SIDES}

    def _tracked(self) -> bool:
        o = self.options
        return (
            o.use_kalman and o.tracking is not None and all(p._last_ok for p in self.hands.values())
        )

    def regions(self, time_s: float, predictions: dict | None = None, ahead: bool = False):
        """The union of both hands' boxes for a frame at ``time_s`` [s] (see
        :meth:`Pipeline.regions`); the whole images unless both hands are tracked."""
        if not self.focus.wants_boxes(self._tracked()):
            return (lambda: (None, None)) if ahead else (None, None)
        if predictions is not None and not ahead:
            return _union(
                [
                    p.focus.boxes(None if predictions[s] is None else predictions[s][2])
                    for s, p in self.hands.items()
                ]
            )
        jobs = [
            p.focus.boxes_job(p.tracker.frozen_peek(), p._next_dt(time_s), p.hand, p.glove)
            for p in self.hands.values()
        ]

        def job() -> tuple[Box | None, Box | None]:
            return _union([j() for j in jobs])

        return job if ahead else job()

    def extract(self, left_bgr, right_bgr, rois=(None, None), hues=False):
        """Stage 1, once for both hands (:meth:`Pipeline.extract`)."""
        return self.hands["right"].extract(left_bgr, right_bgr, rois, hues)

    def hue_snapshot(self):
        """The shared learned hue classes (a copy)."""
        return self.hands["right"].hue_snapshot()

    def process(self, left_bgr, right_bgr, *, frame: int, time_s: float) -> TwoHandResult:
        """Track both hands in one stereo pair (bad images: both hands ``error``)."""
        t0 = time.perf_counter()
        preds = self._predictions(time_s)
        rois = self.regions(time_s, preds)
        lead_ms = (time.perf_counter() - t0) * 1e3
        extracted = self.extract(left_bgr, right_bgr, rois)
        return self.process_extracted(
            extracted, frame=frame, time_s=time_s, predictions=preds, lead_ms=lead_ms
        )

    def skip(self, *, frame: int, time_s: float, status: str = "unreadable", message: str = ""):
        """A frame with no usable images: each hand predicts through it."""
        hands = {
            s: p.skip(frame=frame, time_s=time_s, status=status, message=message)
            for s, p in self.hands.items()
        }
        return TwoHandResult(frame, time_s, hands)

    def _predictions(self, time_s: float) -> dict:
        return {s: p._prediction(p._next_dt(time_s)) for s, p in self.hands.items()}

    # -- stage 2 -------------------------------------------------------------------------
    def process_extracted(
        self,
        extracted: ExtractedPair | str,
        *,
        frame: int,
        time_s: float,
        predictions: dict | None = None,
        lead_ms: float = 0.0,
    ) -> TwoHandResult:
        """Stage 2 of both hands: the shared stereo, graph and identification, then each
        hand's tracking and fit (a message gives both hands status ``error``)."""
        if isinstance(extracted, str):
            return self.skip(frame=frame, time_s=time_s, status="error", message=extracted)
        t0 = time.perf_counter() - (extracted.ms + lead_ms) / 1e3
        preds = predictions if predictions is not None else self._predictions(time_s)
        right = self.hands["right"]
        o = self.options
        try:
            if not extracted.located:
                hues = right.hues if o.learn_hues else None
                extracted = locate_pair(extracted, self.rig, o.identify.d_th_m, right._stereo, hues)
        except IdentifyError as exc:
            return self.skip(frame=frame, time_s=time_s, status="error", message=str(exc))
        dots, graph = extracted.dots, extracted.graph
        t1 = time.perf_counter()
        index, contested = self._track_labels(dots, preds)
        owner = np.full(len(dots), -1, dtype=np.int8)
        for k, s in enumerate(SIDES):
            if s in index:
                owner[index[s] >= 0] = k
        edges = graph.edges
        cut_edges = self._between_hands(graph, owner)
        if cut_edges.any():
            graph = graph.with_edges(~cut_edges)
        nodes = self.focus.nodes(owner >= 0 if index else None)
        labels = self._identify(graph, owner, nodes)
        t2 = time.perf_counter()
        ms_shared = extracted.stage_ms((t2 - t1) * 1e3)
        identified = np.ones(len(dots), dtype=bool) if nodes is None else np.asarray(nodes, bool)
        every: dict[str, Labels] = {}

        def all_labels() -> Labels:  # a hand's restart: every dot scored, once a frame
            if "labels" not in every:
                every["labels"] = identify(graph, self.model, o.identify)
            return every["labels"]

        side = self._side(labels)
        claimed = np.where(owner >= 0, owner, side)  # the prediction's hand, else the label's
        results: dict[str, FrameResult] = {}
        final_owner = np.full(len(dots), -1, dtype=np.int8)
        subs: dict[str, np.ndarray] = {}
        at_fit: dict[str, PredictedDots | None] = {}
        held: dict[str, np.ndarray | None] = {}
        co = self.contact_options
        near = self._near_digits(preds) if co is not None else {}
        ms_found = {**ms_shared, "total": sum(ms_shared.values())}
        for k, (s, p) in enumerate(self.hands.items()):
            # This hand sees the dots no other hand took: its own and the unclaimed ones.
            sub = np.flatnonzero((claimed < 0) | (claimed == k))
            own = self._own_labels(labels, owner, k)
            found = StereoIdentification(
                extracted.left,
                extracted.right,
                dots.take(sub),
                None,  # no data graph: only _identify_all reads it, and that is ours
                Labels(own.model_id[sub], own.log_score[sub], own.confidence[sub]),
                ms_found,
                identified[sub],
                extracted.rois,
            )
            p.shared = {
                "index": index[s][sub] if s in index else None,
                "found": found,
                "all": lambda k=k, sub=sub: self._own_labels(all_labels(), owner, k, sub),
                "near": near[s] & self._holding[s] if s in near else None,
                "contact": co,
            }
            try:
                results[s] = p.process_extracted(
                    extracted, frame=frame, time_s=time_s, prediction=preds[s]
                )
                at_fit[s] = p.shared.get("at_fit")
                held[s] = p.shared.get("held")
            finally:
                p.shared = None
            final_owner[sub[results[s].fit_id >= 0]] = k
            subs[s] = sub
        contact = self._contact(dots, results, subs, contested, edges[cut_edges], at_fit)
        if co is not None:
            for s in results:
                flag = np.zeros(len(DIGITS), dtype=bool)
                if s in contact:
                    flag = inseparable(contact[s], results[s].digits, co, self._held[s])
                if held.get(s) is not None:  # left to the prediction: not measured
                    flag |= held[s] & np.array(
                        [results[s].digits[d].status == "tracked" for d in DIGITS]
                    )
                if flag.any():
                    digits = dict(results[s].digits)
                    for j in np.flatnonzero(flag):
                        digits[DIGITS[j]] = replace(digits[DIGITS[j]], status="uncertain")
                    results[s] = replace(results[s], digits=digits)
        for s, r in results.items():
            self._held[s] = np.array(
                [r.digits.get(d) is not None and r.digits[d].status != "tracked" for d in DIGITS]
            )
            # a digit may be held once it was measured: tracked, or held since
            self._holding[s] = ~self._held[s] | (held.get(s) is not None and held[s])
        t3 = time.perf_counter()
        ms = {**ms_shared, "hands": (t3 - t2) * 1e3, "total": (t3 - t0) * 1e3}
        held = {s: h for s, h in held.items() if h is not None}
        return TwoHandResult(
            frame, time_s, results, final_owner, contested, ms, extracted.rois, contact, held
        )

    def _contact(
        self,
        dots: Dots3D,
        results: dict[str, FrameResult],
        subs: dict[str, np.ndarray],
        contested: np.ndarray,
        cut: np.ndarray,
        at_fit: dict[str, PredictedDots | None],
    ) -> dict[str, ContactEvidence]:
        """Each hand's :class:`ContactEvidence`: how near each digit is to the other hand
        and how ambiguous its dots' hand was (``at_fit``: each hand's dots at its fit, if
        its pipeline placed them already)."""
        # Per dot of the frame: the hand and digit it was labelled with (-1 none).
        hand_of = np.full(len(dots), -1, dtype=np.int8)
        digit_of = np.full(len(dots), -1, dtype=np.int64)
        for k, (s, p) in enumerate(self.hands.items()):
            mid = results[s].model_id
            lab = mid >= 0
            idx = subs[s][lab]
            hand_of[idx] = k
            digit_of[idx] = p._digit_of_dot[p._index_of_id[mid[lab]]]
        fitted = {}
        if _boxes_gap_m(dots.xyz_cam_m, hand_of) < _NEAR_M:  # else nothing is within reach
            for s, p in self.hands.items():
                r = results[s]
                if r.fit is not None and np.all(np.isfinite(r.fit.q)):
                    placed = at_fit.get(s) or predict_dots(p.hand, p.glove, r.fit.q)
                    fitted[s] = placed.xyz_cam_m
        out = {}
        n = len(DIGITS)
        for k, (s, p) in enumerate(self.hands.items()):
            other = SIDES[1 - k]
            reach = np.full(n, np.inf)
            sight = np.full(n, np.inf)
            foreign = np.zeros(n, dtype=np.int64)
            if s in fitted:
                mine = fitted[s]
                digit = p._digit_of_dot
                theirs = hand_of == 1 - k
                if theirs.any():
                    sight = _in_sight_mm(mine, digit, dots.xyz_cam_m[theirs], p._camera_centres)
                if other in fitted:
                    d_other, _ = cKDTree(fitted[other]).query(mine)
                    for j in range(n):
                        if np.any(digit == j):
                            reach[j] = float(d_other[digit == j].min()) * 1e3
                if theirs.any():
                    d_obs, near = cKDTree(mine).query(dots.xyz_cam_m[theirs])
                    close = d_obs < _FOREIGN_M
                    foreign = np.bincount(digit[near[close]][digit[near[close]] >= 0], minlength=n)[
                        :n
                    ]
            here = (hand_of == k) & (digit_of >= 0)
            own = np.bincount(digit_of[here], minlength=n)[:n]
            disputed = np.bincount(digit_of[here & contested], minlength=n)[:n]
            ends = cut.reshape(-1)
            ends = ends[(hand_of[ends] == k) & (digit_of[ends] >= 0)]
            n_cut = np.bincount(digit_of[ends], minlength=n)[:n]
            out[s] = ContactEvidence(reach, own, disputed, n_cut, foreign, sight)
        return out

    def _near_digits(self, preds: dict) -> dict[str, np.ndarray]:
        """Per hand with a prediction, (5,) bool: the digits whose predicted dots come
        within ``ContactOptions.hold_reach_mm`` of the other hand's predicted dots (both
        hands predicted; else no entry)."""
        if any(preds[s] is None for s in SIDES):
            return {}
        xyz = {s: preds[s][2].xyz_cam_m for s in SIDES}
        reach_m = self.contact_options.hold_reach_mm * 1e-3
        owner = np.repeat(np.arange(2, dtype=np.int8), [len(xyz[s]) for s in SIDES])
        if _boxes_gap_m(np.concatenate([xyz[s] for s in SIDES]), owner) >= reach_m:
            return {}
        out = {}
        for k, (s, p) in enumerate(self.hands.items()):
            d, _ = cKDTree(xyz[SIDES[1 - k]]).query(xyz[s], distance_upper_bound=reach_m)
            digit = p._digit_of_dot
            close = (d < reach_m) & (digit >= 0)
            out[s] = np.bincount(digit[close], minlength=len(DIGITS))[: len(DIGITS)] > 0
        return out

    def _track_labels(self, dots: Dots3D, preds: dict) -> tuple[dict, np.ndarray]:
        """Each tracked hand's prediction labels, contested dots to the nearer one."""
        index, dist = {}, {}
        if self.options.tracking is None:
            return index, np.zeros(len(dots), dtype=bool)
        xyz = dots.xyz_cam_m
        for s, p in self.hands.items():
            if preds[s] is None:
                continue
            pred, params = preds[s][2], p.options.tracking
            # Only the dots in the predicted hand's box, grown by the widest gate, can be
            # within a predicted dot's gate: the same labels for half the queries.
            near = np.all(
                (xyz >= pred.xyz_cam_m.min(axis=0) - params.max_gate_m)
                & (xyz <= pred.xyz_cam_m.max(axis=0) + params.max_gate_m),
                axis=1,
            )
            seen = facing_cameras(pred, p._camera_centres)
            index[s] = np.full(len(dots), -1, dtype=np.int64)
            dist[s] = np.full(len(dots), np.inf)
            index[s][near], dist[s][near] = label_by_prediction(
                xyz[near], dots.hue_deg[near], pred, p.glove.hue_deg, seen, params
            )
        if not index:
            return index, np.zeros(len(dots), dtype=bool)
        return resolve_contested(index, dist)

    @staticmethod
    def _between_hands(graph, owner: np.ndarray) -> np.ndarray:
        """(E,) bool: the data-graph edges between dots that went to different hands."""
        e = graph.edges
        if not len(e):
            return np.zeros(0, dtype=bool)
        a, b = owner[e[:, 0]], owner[e[:, 1]]
        return (a >= 0) & (b >= 0) & (a != b)

    def _identify(self, graph, owner: np.ndarray, nodes: np.ndarray | None) -> Labels:
        """eq. (2) on the dots ``nodes`` (None: all): a dot a prediction explained against
        its hand's glove only, as one hand alone scores it (a label of the other glove on
        it would be dropped, :meth:`_own_labels`), the rest against both gloves at once.
        Half the pairs of scoring every dot against both."""
        n = len(owner)
        wanted = np.ones(n, dtype=bool) if nodes is None else np.asarray(nodes, dtype=bool)
        groups = [(self.model, wanted & (owner < 0))]
        groups += [(m, wanted & (owner == k)) for k, m in enumerate(self._own_models)]
        out = Labels.unlabelled(n)
        for model, which in groups:
            if not which.any():
                continue
            lab = identify(graph, model, self.options.identify, nodes=which)
            for mine, theirs in zip(
                (out.model_id, out.log_score, out.confidence),
                (lab.model_id, lab.log_score, lab.confidence),
                strict=True,
            ):
                mine[which] = theirs[which]
        return out

    def _side(self, labels: Labels) -> np.ndarray:
        """(N,) the hand each label's id names (0 right, 1 left), -1 unlabelled."""
        mid = labels.model_id
        return np.where(mid >= 0, self._side_of_id[np.maximum(mid, 0)], -1).astype(np.int8)

    def _own_labels(
        self, labels: Labels, owner: np.ndarray, k: int, sub: np.ndarray | None = None
    ) -> Labels:
        """Hand ``k``'s from-scratch labels: its glove's ids, on dots no other hand's
        prediction took (at ``sub`` only, when given)."""
        keep = (self._side(labels) == k) & ((owner < 0) | (owner == k))
        out = (
            np.where(keep, labels.model_id, -1),
            np.where(keep, labels.log_score, -np.inf),
            np.where(keep, labels.confidence, 0.0),
        )
        return Labels(*(a if sub is None else a[sub] for a in out))


__all__ = [
    "SIDES",
    "ContactEvidence",
    "ContactOptions",
    "TwoHandPipeline",
    "TwoHandResult",
    "inseparable",
    "resolve_contested",
    "sparse_labels",
]
