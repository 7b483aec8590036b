"""One object from stereo pair to hand pose: extraction → stereo → identification → fit.

The same :class:`Pipeline` serves live capture and offline takes: it keeps the temporal
state (the Kalman track) between calls to :meth:`Pipeline.process`, and a frame that could
not be read is passed to :meth:`Pipeline.skip`, which predicts through it. For speed it
is also two stages (:meth:`Pipeline.extract`, :meth:`Pipeline.process_extracted`) that a
second thread can overlap (:mod:`dotglove.stages`).

Why one file: the options, the per-frame result and the one stateful object that reads
the first and builds the second belong together; what each step does lives elsewhere
(where to look and what to identify: :mod:`dotglove.focus`; the late right camera:
:mod:`dotglove.desync`; the model graph: :mod:`dotglove.enroll`).
"""

from __future__ import annotations

import copy
import logging
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from dotglove.desync import DelayCompensation, DesyncOptions
from dotglove.enroll import MODEL_GROUPINGS, model_graph_from_glove
from dotglove.evidence import EvidenceParams, digit_image_evidence
from dotglove.focus import Box, Focus, FocusOptions, unexplained_dots
from dotglove.formats import PoseRecord
from fitting import FitOptions, FitResult
from fitting.digits import (
    LINK_DIGIT,
    DigitEvidence,
    DigitOptions,
    DigitReport,
    coupled_alternative,
    digit_data_costs,
    digit_reports,
    explained_alternative_mm,
)
from fitting.tracker import FilterStep, HandTracker, TrackerOptions
from fitting.tracking import (
    MergedLabels,
    PredictedDots,
    TrackingParams,
    facing_cameras,
    label_by_prediction,
    merge_labels,
    predict_dots,
)
from handmodel import (
    DotGloveError,
    Glove,
    HandModel,
    Subject,
    load_glove,
    load_hand,
)
from identify import (
    SCREEN_MIN_HUE_CLASSES,
    Dots3D,
    ExtractedPair,
    ExtractParams,
    HueClasses,
    IdentifyError,
    IdentifyParams,
    Labels,
    StereoCameras,
    StereoParams,
    extract_pair,
    identify,
    identify_stereo_pair,
    locate_pair,
)
from identify import STAGES as IDENTIFY_STAGES

log = logging.getLogger(__name__)

_MIN_UNEXPLAINED = 40  # fewer unexplained dots than this never make a frame lost
_FAR_PX = 6.0  # a dot farther than this from every projected glove dot is unexplained

#: Keys of ``FrameResult.ms``: time per stage [ms] — identify's stages, then the method's.
STAGES: tuple[str, ...] = (*IDENTIFY_STAGES[:-1], "tracking", "fit", "total")

#: Frame statuses of a result (and of ``poses.jsonl``).
STATUSES: dict[str, str] = {
    "ok": "the hand was fitted to this frame's labelled dots",
    "predicted": "no usable fit this frame; the pose is the tracker's prediction",
    "no_hand": "too few labelled dots to fit a hand (and no track to predict from)",
    "lost": "the fit failed or was implausible and there is no track to predict from",
    "unreadable": "the frame could not be read or decoded; predicted if a track exists",
    "error": "the frame was rejected (bad input); predicted if a track exists",
    "filled": "smoothed results only: no measurement this frame; the pose is the smoother's "
    "interpolation from the measured frames around it (dotglove.smoothing)",
}


@dataclass(frozen=True)
class PipelineOptions:
    """Settings of every stage.

    Attributes
    ----------
    identify : IdentifyParams
        eq. (2) with the σ_d chosen by the identification benchmark.
    extract : ExtractParams or None
        Extraction parameters; by default identify's with the glove-presence screen on
        (``min_hue_classes`` = :data:`identify.SCREEN_MIN_HUE_CLASSES`): a whole-image
        search of an image without the glove in it stops after the screen (about 1.5 ms
        at 720 × 720 instead of 11 ms on a real room, where the detector finds hundreds
        of dot-like spots and everything after it ran on them). None: identify's
        defaults (no screen).
    stereo : StereoParams or None
        Stereo parameters (identify's defaults when None).
    fit : FitOptions
        Stops on a step below 0.1 mm / 0.1 mrad (``step_tol`` 1e-4, FitOptions' 1e-5): on
        tuning seed 0 (fist, random, grasp), 7.2 → 5.9 iterations a frame, labels and
        fingertip errors the same (99.06 %, median 0.774 mm, p95 11.96 mm either way).
        And the DIP ≈ ⅔ PIP coupling (``dip_pip_sigma_rad`` 20°) on the fingers with at
        most 2 labelled distal dots (``dip_pip_max_distal_dots``): it stops the distal
        joint of a curled finger, hidden against the palm, drifting to a wrong angle.
        On the tuning seeds (0-2, 60 frames; fist, grasp_sequence, random) the fingertip
        p95 13.8 → 9.9 mm, digit-frames more than 10 mm off 185 → 135 (fist 24 → 1,
        grasp_sequence 27 → 1, random 134 → 133), every motion's median within 0.02 mm
        (the other four motions unchanged). Ungated, σ 20° raised ``random``'s median
        0.76 → 0.82 mm (its keyframes do not follow the coupling), σ 10°: 1.14 mm;
        gated 10°: 0.80 mm; ungated 40° / 29°: p95 12.0 / 10.5 mm.
    tracker : TrackerOptions
    use_kalman : bool
        Track with the Kalman prior; False fits every frame on its own (then ``tracking``
        must be None: tracking-by-fitting labels dots from the Kalman prediction).
    tracking : TrackingParams or None
        Label dots from the predicted hand (tracking-by-fitting, :mod:`fitting.tracking`)
        and merge with the from-scratch labels; None labels every frame from scratch.
    label_residual_max_m : float
        After an ``ok`` fit, labels whose dot lies farther than this from its fitted model
        point are withdrawn from the output [m]. Measured on a rendered fist (0.5 mm
        triangulation error, skin that stretches): 2 mm keeps 98.3 % of the right labels
        and withdraws 78 % of the wrong ones, most of them two merged dots detected as one
        (2.5 mm: 99.5 % and 69 %).
    model_grouping : {"whole", "side", "digit"}
        How the model graph is split into components without edges between them.
        ``"side"`` is the paper's (§4: palm side and back side, because its enrollment
        sees the two sides in two views it cannot register); ``"digit"`` also cuts edges
        between digits and the palm, whose distances change with pose; ``"whole"`` (the
        default, a deviation from §4) is one graph, since a glove file holds the whole
        rest pose in one frame: the dots along the rim of the hand keep their neighbours
        on the other side. Measured on the tuning seeds (5 motions × 2 seeds × 30 frames):
        from-scratch eq. (2) precision 86.4 % → 90.8 %, recall over visible dots 63.9 %
        → 67.2 %, fingertip p95 13.9 → 2.8 mm.
    digits : DigitOptions
        Thresholds of the per-digit statuses (``FrameResult.digits``).
    learn_hues : bool
        Learn the hue classes from the take (:class:`identify.HueClasses`): after every
        ``ok`` frame the measured hues of its kept labels update their printed hue's
        centre, and the next frames' hues are mapped back onto the printed scale. Not in
        the paper (its hues are the printed ones): a camera's colour matrix, white
        balance and the ink shift hues by up to a class spacing's third.
    max_unexplained_share : float
        An ``ok`` fit must account for the dots the images show: when more than this share
        of either image's dots (and over 40 of them) lie farther than 6 px from every glove
        dot of the fitted hand projected into that image, the frame is ``lost`` — two
        gloves' worth of dots (a second hand overlapping the first, a reflection) make
        fits that look fine on the dots they took. Measured on rendered takes (5 motions ×
        8 frames): one glove at most 0.05 (0.09 through mp4 video); a second hand 40 or
        100 px beside the first, at least 0.23.
    desync : DesyncOptions
        Unsynchronised cameras: compensate the right camera's delay, known or estimated
        from the data (:mod:`dotglove.desync`); off by default.
    focus : FocusOptions
        Once tracked, extract inside the predicted hand's boxes and identify only what
        the prediction does not explain, plus a sample (:mod:`dotglove.focus`).
    extract_threads : {1, 2}
        2: the right image is extracted in a second thread beside the left one.
    evidence : EvidenceParams or None
        Check every ``ok`` fit's digits against the images (dots expected but not found,
        fingertips off the glove: :mod:`dotglove.evidence`) for their statuses; None
        reads the statuses from the fit alone.
    """

    identify: IdentifyParams = field(default_factory=IdentifyParams.recommended)
    extract: ExtractParams | None = field(
        default_factory=lambda: ExtractParams(min_hue_classes=SCREEN_MIN_HUE_CLASSES)
    )
    stereo: StereoParams | None = None
    fit: FitOptions = field(
        default_factory=lambda: FitOptions(
            step_tol=1e-4, dip_pip_sigma_rad=math.radians(20.0), dip_pip_max_distal_dots=2
        )
    )
    tracker: TrackerOptions = field(default_factory=TrackerOptions)
    use_kalman: bool = True
    tracking: TrackingParams | None = field(default_factory=TrackingParams)
    label_residual_max_m: float = 0.0020
    model_grouping: str = "whole"
    digits: DigitOptions = field(default_factory=DigitOptions)
    learn_hues: bool = True
    max_unexplained_share: float = 0.15
    desync: DesyncOptions = field(default_factory=DesyncOptions)
    focus: FocusOptions = field(default_factory=FocusOptions)
    extract_threads: int = 1
    evidence: EvidenceParams | None = field(default_factory=EvidenceParams)

    def __post_init__(self) -> None:
        if self.extract_threads not in (1, 2):
            raise DotGloveError(f"extract_threads must be 1 or 2, got {self.extract_threads!r}")
        if not 0.0 < self.label_residual_max_m <= 0.05:
            raise DotGloveError(
                f"label_residual_max_m must be in (0, 0.05] m, got {self.label_residual_max_m!r}"
            )
        if not self.use_kalman and self.tracking is not None:
            raise DotGloveError(
                "use_kalman=False needs tracking=None: tracking-by-fitting labels the dots "
                "from the Kalman prediction"
            )
        if not 0.0 < self.max_unexplained_share <= 1.0:
            raise DotGloveError(
                f"max_unexplained_share must be in (0, 1], got {self.max_unexplained_share!r}"
            )
        if self.model_grouping not in MODEL_GROUPINGS:
            raise DotGloveError(
                f"model_grouping must be one of {MODEL_GROUPINGS}, got {self.model_grouping!r}"
            )


@dataclass(frozen=True)
class FrameResult:
    """What the pipeline made of one stereo pair.

    Attributes
    ----------
    frame : int
    time_s : float
        [s]
    status : str
        One of :data:`STATUSES`.
    dots : Dots3D
        Triangulated dots (left-camera frame, [m]).
    model_id : (N,) int64
        Glove dot id per triangulated dot, -1 unlabelled: the labels the fit used, less
        those withdrawn after it (``outlier``).
    fit_id : (N,) int64
        The labels the fit was given (tracking merged with from scratch).
    scratch_id : (N,) int64
        The from-scratch (eq. (2) + WTA) label of each dot, before merging with tracking.
    track_id : (N,) int64
        The tracking-by-fitting label alone (-1 where the prediction explains nothing).
    label_source : (N,) int8
        0 unlabelled, 1 tracking-by-fitting, 2 from scratch.
    outlier : (N,) bool
        Labels withdrawn after the fit: the dot lies more than
        ``PipelineOptions.label_residual_max_m`` from its fitted model point (the fit's own
        outliers among them).
    fit : FitResult or None
    ms : dict
        Time per stage [ms]: extract, stereo, graph, identify, fit, total.
    message : str
    digits : dict
        ``{digit name: DigitReport}`` (:mod:`fitting.digits`): per digit a status
        (``tracked``, ``uncertain``, ``lost``), the fingertip's posterior σ [mm] and the
        digit's dots kept and rejected. An ``ok`` frame can have uncertain digits.
    uv_left_px, uv_right_px : (N_l, 2), (N_r, 2) float
        Every dot extracted in each image [px] (before stereo matching), for scoring the
        detection stage.
    tips_m : (5, 3) float or None
        Fingertips of the fitted hand (thumb to little), left-camera frame [m]; None
        without a pose.
    rois : (box or None, box or None)
        The region ``(x0, y0, x1, y1)`` [px] each image was searched in (None: whole).
    identified : (N,) bool
        The dots eq. (2) scored (all, or a subset: :mod:`dotglove.focus`).
    filter : FilterStep or None
        The Kalman filter after this frame (None without a track), for :mod:`fitting.smooth`.
    """

    frame: int
    time_s: float
    status: str
    dots: Dots3D
    model_id: np.ndarray
    fit_id: np.ndarray
    scratch_id: np.ndarray
    track_id: np.ndarray
    label_source: np.ndarray
    outlier: np.ndarray
    fit: FitResult | None
    ms: dict[str, float]
    message: str = ""
    digits: dict[str, DigitReport] = field(default_factory=dict)
    uv_left_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    uv_right_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    tips_m: np.ndarray | None = None
    rois: tuple[Box | None, Box | None] = (None, None)
    identified: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    filter: FilterStep | None = None

    @property
    def q(self) -> np.ndarray | None:
        """(27,) configuration, or None when there is no pose."""
        if self.fit is None or not np.all(np.isfinite(self.fit.q)):
            return None
        return self.fit.q

    def record(self) -> PoseRecord:
        """The ``poses.jsonl`` line of this frame."""
        dots = (
            np.column_stack([self.model_id, self.dots.xyz_cam_m])
            if len(self.dots)
            else (np.zeros((0, 4)))
        )
        rms = None
        if self.fit is not None and self.fit.status == "ok":
            rms = self.fit.inlier_rms_m * 1e3
        return PoseRecord(
            frame=self.frame,
            time_s=self.time_s,
            status=self.status,
            q=self.q,
            dots=dots,
            outliers=self.fit_id[self.outlier],
            rms_mm=rms,
            message=self.message,
            digits={name: r.to_json() for name, r in self.digits.items()} or None,
            tips_m=self.tips_m,
        )


class Pipeline:
    """Stereo pair in, hand pose out; keeps the track between frames.

    Parameters
    ----------
    rig : StereoCameras
        Calibrated stereo pair (e.g. ``capture.StereoRig``).
    hand, glove : optional
        Default: the committed glove (of the hand's side when a hand is given, else the
        right), and the hand the glove was made for. Both must be for the same hand.
    subject : Subject, optional
        A wearer's calibrated hand and glove (``dotglove subject``), instead of ``hand``
        and ``glove``.
    options : PipelineOptions, optional
    fps : float
        Nominal frame rate [Hz] of the stream: the time step before two frames have been
        seen (later steps come from the frames' ``time_s``).
    """

    def __init__(
        self,
        rig: StereoCameras,
        *,
        hand: HandModel | None = None,
        glove: Glove | None = None,
        options: PipelineOptions | None = None,
        fps: float = 30.0,
        subject: Subject | None = None,
    ) -> None:
        if not (isinstance(fps, int | float) and 0.0 < fps <= 10_000.0):
            raise DotGloveError(f"fps must be a frame rate in (0, 10000] Hz, got {fps!r}")
        if subject is not None:
            if hand is not None or glove is not None:
                raise DotGloveError("give the Pipeline a subject or a hand and a glove, not both")
            hand, glove = subject.hand(), subject.glove
        self.subject = subject
        self.rig = rig
        self.frame_interval_s = 1.0 / float(fps)
        self.glove = glove or load_glove(side=hand.side if hand is not None else None)
        self.hand = hand or load_hand(dims=self.glove.dims, side=self.glove.hand_side)
        if self.glove.hand_side != self.hand.side:
            raise DotGloveError(
                f"the glove is for the {self.glove.hand_side} hand, the hand model is the "
                f"{self.hand.side} hand"
            )
        self.options = options or PipelineOptions()
        self.model = model_graph_from_glove(
            self.glove, self.options.model_grouping, self.options.identify.d_th_m
        )
        self.tracker = HandTracker(
            self.hand, self.glove, self.options.fit, self.options.tracker, self.options.digits
        )
        self.fitter = self.tracker.fitter
        self._last_time: float | None = None
        self._index_of_id = np.full(int(self.glove.ids.max()) + 1, -1, dtype=np.int64)
        self._index_of_id[self.glove.ids] = np.arange(len(self.glove))
        self._digit_of_dot = LINK_DIGIT[self.glove.link]
        # a digit's image evidence: the dots of its two distal links (a digit's links are
        # listed proximal to distal)
        distal = [
            k
            for k, d in enumerate(LINK_DIGIT)
            if d >= 0 and np.count_nonzero(LINK_DIGIT[k + 1 :] == d) < 2
        ]
        self._evidence_digit = np.where(np.isin(self.glove.link, distal), self._digit_of_dot, -1)
        tip_links = [
            k for k in distal if np.count_nonzero(LINK_DIGIT[k + 1 :] == LINK_DIGIT[k]) == 0
        ]
        self._tip_dot = np.isin(self.glove.link, tip_links)
        # Camera centres in the left-camera frame: the left origin and −Rᵀ T.
        R, T = np.asarray(rig.R, dtype=float), np.asarray(rig.T, dtype=float).reshape(3)
        self._camera_centres = np.stack([np.zeros(3), -R.T @ T])
        self.hues = HueClasses(tuple(np.unique(self.glove.hue_deg)))
        self.desync: DelayCompensation | None = None
        self._stereo = self.options.stereo
        if self.options.desync.active:
            self.desync = DelayCompensation(rig, self.hand, self.glove, self.options.desync)
            if self._stereo is None:
                self._stereo = StereoParams(epipolar_band_px=self.options.desync.epipolar_band_px)
        K_l, K_r = np.asarray(rig.K_left, float), np.asarray(rig.K_right, float)
        d_l, d_r = np.asarray(rig.dist_left, float), np.asarray(rig.dist_right, float)
        cameras = ((K_l, d_l, np.eye(3), np.zeros(3)), (K_r, d_r, R, T))
        self.focus = Focus(self.options.focus, cameras, tuple(rig.image_size))
        self._executor: ThreadPoolExecutor | None = None
        if self.options.extract_threads == 2:
            self._executor = ThreadPoolExecutor(1, thread_name_prefix="dotglove-extract")
        self._last_ok = False

    @property
    def right_delay_s(self) -> float:
        """The right camera's delay compensated now [s] (0 with ``desync`` off)."""
        return 0.0 if self.desync is None else self.desync.delay_s

    def close(self) -> None:
        """Stop the extraction thread (if any); the pipeline still works, in one thread."""
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None

    def reset(self) -> None:
        """Forget the track (the next frame is fitted from scratch)."""
        self.tracker.reset()
        self._last_time = None
        self.hues.reset()
        if self.desync is not None:
            self.desync.reset()
        self._last_ok = False

    def _dt(self, time_s: float) -> float:
        dt = self._next_dt(time_s)
        self._last_time = time_s
        return dt

    def _next_dt(self, time_s: float) -> float:
        last = self._last_time  # the step to a frame at time_s, the clock left alone
        return self.frame_interval_s if last is None else max(time_s - last, 1e-3)

    def _prediction(self, dt: float) -> tuple[np.ndarray, np.ndarray, PredictedDots] | None:
        """(q, tangent covariance, glove dots) predicted ``dt`` [s] ahead; None untracked."""
        tracked = self.options.tracking is not None and self.options.use_kalman
        pred = self.tracker.peek(dt) if tracked else None
        return None if pred is None else (*pred, predict_dots(self.hand, self.glove, *pred))

    def regions(self, time_s: float, prediction: tuple | None = None, ahead: bool = False):
        """Boxes to search in a frame at ``time_s`` [s] ((None, None): whole); once per
        frame, in order. ``ahead`` (a two-stage pipeline, two frames ahead) returns a job
        that computes them on a copy of the track, for stage 1's thread."""
        o = self.options
        if not self.focus.wants_boxes(self._last_ok and o.use_kalman and o.tracking is not None):
            return (lambda: (None, None)) if ahead else (None, None)
        if prediction is not None and not ahead:
            return self.focus.boxes(prediction[2])
        peek, dt = self.tracker.frozen_peek(), self._next_dt(time_s)
        job = self.focus.boxes_job(peek, dt, self.hand, self.glove)
        return job if ahead else job()

    def extract(
        self, left_bgr: np.ndarray, right_bgr: np.ndarray, rois=(None, None), hues=False
    ) -> ExtractedPair | str:
        """Stage 1: both images' dots (in ``rois``), or the error message; with ``hues``
        (:meth:`hue_snapshot`) also §3 (:func:`identify.locate_pair`), unless the delay
        compensation needs the track's right shift there. Touches no state, so it may
        run in another thread while the previous frame is processed."""
        o, ex = self.options, self._executor
        rois = self.focus.checked((left_bgr, right_bgr), rois)
        try:
            pair = extract_pair(left_bgr, right_bgr, self.rig, o.extract, rois=rois, executor=ex)
            if hues is False or self.desync is not None:
                return pair
            return locate_pair(pair, self.rig, o.identify.d_th_m, self._stereo, hues)
        except IdentifyError as exc:
            return str(exc)

    def hue_snapshot(self) -> HueClasses | None:
        """The learned hue classes as they stand (a copy), for :meth:`extract` ahead."""
        return copy.deepcopy(self.hues) if self.options.learn_hues else None

    def process(
        self, left_bgr: np.ndarray, right_bgr: np.ndarray, *, frame: int, time_s: float
    ) -> FrameResult:
        """Track one stereo pair.

        Bad images (wrong size, grey-scale, …) do not raise: the frame gets status
        ``error`` with the reason, and the track predicts through it.
        """
        t0 = time.perf_counter()
        prediction = self._prediction(self._next_dt(time_s))
        rois = self.regions(time_s, prediction)
        lead_ms = (time.perf_counter() - t0) * 1e3
        extracted = self.extract(left_bgr, right_bgr, rois)
        return self.process_extracted(
            extracted, frame=frame, time_s=time_s, prediction=prediction, lead_ms=lead_ms
        )

    def process_extracted(
        self,
        extracted: ExtractedPair | str,
        *,
        frame: int,
        time_s: float,
        prediction: tuple | None = None,
        lead_ms: float = 0.0,
    ) -> FrameResult:
        """Stage 2: stereo, identification, tracking and fit of what :meth:`extract` gave
        (a message gives status ``error``); ``prediction``: this frame's, if made already,
        in ``lead_ms`` [ms] (counted as tracking)."""
        if isinstance(extracted, str):
            return self.skip(frame=frame, time_s=time_s, status="error", message=extracted)
        t0 = time.perf_counter() - (extracted.ms + lead_ms) / 1e3
        dt = self._next_dt(time_s)
        if prediction is None:
            prediction = self._prediction(dt)
        params = self.options.tracking
        track: dict[str, object] = {"ms": 0.0}

        def select(dots: Dots3D) -> np.ndarray | None:
            # tracking-by-fitting's labels first: eq. (2) then runs where they are missing
            if prediction is None or params is None:
                return self.focus.nodes(None)
            ts = time.perf_counter()
            index = self._track_index(dots, prediction[2])
            track["index"] = index
            track["ms"] = (time.perf_counter() - ts) * 1e3
            return self.focus.nodes(index >= 0)

        shift = None
        if self.desync is not None and self.options.use_kalman:
            shift = self.desync.right_shift(self.tracker, dt)
        try:
            found = self._identify_pair(extracted, select, shift)
        except IdentifyError as exc:
            return self.skip(frame=frame, time_s=time_s, status="error", message=str(exc))
        dots, labels, ms = found.dots, found.labels, dict(found.ms)
        ms["identify"] -= track["ms"]
        identified = found.identified
        t1 = time.perf_counter()
        self._dt(time_s)
        merged = self._merge(dots, labels, prediction, track.get("index"))
        if merged.lost and not identified.all():
            # the track looks wrong: a restart needs every dot's from-scratch label
            labels = self._identify_all(found)
            identified = np.ones(len(dots), dtype=bool)
            merged = self._merge(dots, labels, prediction, track.get("index"))
        model_id = merged.model_id
        labelled = model_id >= 0
        t2 = time.perf_counter()
        if merged.lost:
            # The track looks wrong: restart from the from-scratch labels, but only if they
            # fit a hand; otherwise (an edge-on view, say) keep the track and its labels.
            fresh = self.fitter.fit(model_id[labelled], dots.xyz_cam_m[labelled])
            if fresh.ok:
                log.info("frame %d: the track disagrees with the dots; re-initialised", frame)
                self.tracker.reset()
            else:
                model_id = merged.track_id
                labelled = model_id >= 0
        if self.desync is not None:
            dots = self._compensate(dots, model_id, labelled, time_s)
        if self.options.use_kalman:
            fit = self.tracker.step(model_id[labelled], dots.xyz_cam_m[labelled], dt)
        else:
            fit = self.fitter.fit(model_id[labelled], dots.xyz_cam_m[labelled])
        digits = None  # the fit's alone unless the images' evidence joins (once: σ is costly)
        t3 = time.perf_counter()
        ms = {
            **ms,
            "tracking": (t2 - t1) * 1e3 + track["ms"] + lead_ms,
            "fit": (t3 - t2) * 1e3,
            "total": (t3 - t0) * 1e3,
        }
        status, message = self._status(fit)
        outlier = np.zeros(len(dots), dtype=bool)
        if status == "ok":
            # A label whose dot sits well off the fitted hand is more likely a merged or
            # displaced detection (or a wrong label) than a glove that stretched that much.
            far = fit.outlier | (fit.residuals_m > self.options.label_residual_max_m)
            outlier[np.flatnonzero(labelled)[far]] = True
            # A late right camera sees the hand elsewhere: then only the left image tells.
            right_uv = found.right.uv_px if self.desync is None else np.zeros((0, 2))
            unexplained, n_seen = 0, 0  # a share of 1 can never be exceeded: no check
            at_fit = None
            if self.options.max_unexplained_share < 1.0 or self.options.evidence is not None:
                at_fit = predict_dots(self.hand, self.glove, fit.q)
            if self.options.max_unexplained_share < 1.0:
                unexplained, n_seen = unexplained_dots(
                    at_fit.xyz_cam_m, (found.left.uv_px, right_uv), self.focus.cameras, _FAR_PX
                )
            if unexplained > _MIN_UNEXPLAINED and (
                unexplained > self.options.max_unexplained_share * n_seen
            ):
                # The fit took the dots it could: the rest say it is not the only glove.
                status = "lost"
                message = (
                    f"{unexplained} of the {n_seen} dots in an image lie off the fitted hand: "
                    "more than one glove (or a reflection) in view"
                )
                self.tracker.reset()
                fit = None
            elif self.options.evidence is not None:
                digits = self._with_evidence(fit, at_fit, found, dots.xyz_cam_m[labelled])
            if status == "ok" and self.options.learn_hues:
                kept = labelled & ~outlier
                glove_hue = self.glove.hue_deg[self._index_of_id[model_id[kept]]]
                self.hues.update(self.hues.to_measured(dots.hue_deg[kept]), glove_hue)
        if self.desync is not None:
            kept = labelled & ~outlier
            self.desync.observe(
                status == "ok",
                model_id[kept],
                dots.uv_left_px[kept],
                dots.uv_right_px[kept],
                time_s,
            )
        if digits is None:
            digits = digit_reports(self.hand, self.glove, fit, self.options.digits)
        self._last_ok = status == "ok"
        ms["total"] = (time.perf_counter() - t0) * 1e3  # the checks after the fit included
        return FrameResult(
            frame=frame,
            time_s=time_s,
            status=status,
            dots=dots,
            model_id=np.where(outlier, -1, model_id),
            fit_id=model_id,
            scratch_id=labels.model_id,
            track_id=merged.track_id,
            label_source=merged.source,
            outlier=outlier,
            fit=fit,
            ms=ms,
            message=message,
            digits=digits,
            uv_left_px=found.left.uv_px,
            uv_right_px=found.right.uv_px,
            tips_m=self._tips(fit),
            rois=found.rois,
            identified=identified,
            filter=self.tracker.pop_step(),
        )

    # The three steps a two-hand pipeline (dotglove.twohands) does once for both hands.
    def _track_index(self, dots: Dots3D, dots_pred: PredictedDots) -> np.ndarray:
        """(N,) glove index of each dot by the prediction (tracking-by-fitting), -1 none."""
        seen = facing_cameras(dots_pred, self._camera_centres)
        return label_by_prediction(
            dots.xyz_cam_m, dots.hue_deg, dots_pred, self.glove.hue_deg, seen, self.options.tracking
        )[0]

    def _identify_pair(self, extracted: ExtractedPair, select, shift):
        """§3-§5 of a frame (:func:`identify.identify_stereo_pair`)."""
        return identify_stereo_pair(
            None,
            None,
            self.rig,
            self.model,
            self.options.identify,
            stereo_params=self._stereo,
            hue_classes=self.hues if self.options.learn_hues else None,
            right_shift=shift,
            extracted=extracted,
            select=select,
        )

    def _identify_all(self, found) -> Labels:
        """eq. (2) on every dot of ``found`` (a restart)."""
        return identify(found.graph, self.model, self.options.identify)

    def _compensate(
        self, dots: Dots3D, model_id: np.ndarray, labelled: np.ndarray, time_s: float
    ) -> Dots3D:
        """The labelled dots re-triangulated from their right centroids at ``time_s``."""
        sel = np.flatnonzero(labelled)
        out = dots.xyz_cam_m.copy()
        out[sel] = self.desync.refine(
            model_id[sel], dots.uv_left_px[sel], dots.uv_right_px[sel], out[sel], time_s
        )
        return replace(dots, xyz_cam_m=out)

    def _with_evidence(
        self, fit: FitResult, at_fit: PredictedDots, found, xyz_cam_m: np.ndarray
    ) -> dict:
        """The digits' statuses with what the images say of the fitted pose (and of the
        alternative a digit's evidence may not rule out); ``xyz_cam_m`` (N, 3) [m]: the
        labelled dots the fit was given."""
        tips = self.hand.tip_positions(fit.q)
        evidence = self._image_evidence(at_fit, tips, found)
        opt = self.options.digits
        if opt.max_alternative_tip_mm is not None:
            evidence = self._alternative(fit, tips, evidence, found, xyz_cam_m)
        return digit_reports(self.hand, self.glove, fit, opt, evidence)

    def _image_evidence(self, at: PredictedDots, tips_m: np.ndarray, found) -> DigitEvidence:
        """:func:`digit_image_evidence` of a pose (its glove dots ``at``, fingertips
        ``tips_m`` (5, 3) [m]) in the images."""
        images = [(found.left, found.rois[0], self.focus.cameras[0])]
        if self.desync is None:  # a late right image shows the hand elsewhere
            images.append((found.right, found.rois[1], self.focus.cameras[1]))
        return digit_image_evidence(
            at.xyz_cam_m,
            at.normal_cam,
            self._evidence_digit,
            tips_m,
            [c for _, _, c in images],
            tuple(self.rig.image_size),
            [d.uv_px for d, _, _ in images],
            [d.glove_mask for d, _, _ in images],
            [b for _, b, _ in images],
            self.options.evidence,
            tip_dot=self._tip_dot,
        )

    def _alternative(
        self,
        fit: FitResult,
        tips: np.ndarray,
        evidence: DigitEvidence,
        found,
        xyz_cam_m: np.ndarray,
    ) -> DigitEvidence:
        """``evidence`` with :attr:`DigitEvidence.alternative_tip_mm`: the coupled distal
        joints (:func:`fitting.digits.coupled_alternative`) of the digits where they move
        the fingertip far enough to matter, tested against the dots and the images."""
        opt = self.options.digits
        ratio = self.options.fit.dip_pip_ratio
        q_alt, moved = coupled_alternative(self.hand, fit.q, ratio)
        tips_alt = self.hand.tip_positions(q_alt)
        far = moved & (np.linalg.norm(tips_alt - tips, axis=1) * 1e3 > opt.max_alternative_tip_mm)
        if not far.any():
            return evidence
        # Only the far digits move, so that each one's images are read beside the others
        # as fitted (the digits rarely hide one another's fingertip links); a digit's
        # fingertip depends on its own joints only, so tips_alt stays right for them.
        q_alt, moved = coupled_alternative(self.hand, fit.q, ratio, far)
        tips_alt = np.where(moved[:, None], tips_alt, tips)
        at_alt = predict_dots(self.hand, self.glove, q_alt)
        evidence_alt = self._image_evidence(at_alt, tips_alt, found)
        alt = self.fitter.evaluate(fit.model_ids, xyz_cam_m, q_alt, status="ok")
        cost = digit_data_costs(self.fitter, self.glove, fit.model_ids, fit.residuals_m)
        cost_alt = digit_data_costs(self.fitter, self.glove, fit.model_ids, alt.residuals_m)
        mm = explained_alternative_mm(
            tips,
            tips_alt,
            moved,
            cost,
            cost_alt,
            evidence,
            evidence_alt,
            opt,
        )
        return replace(evidence, alternative_tip_mm=mm)

    def _tips(self, fit: FitResult | None) -> np.ndarray | None:
        if fit is None or not np.all(np.isfinite(fit.q)):
            return None
        return self.hand.tip_positions(fit.q)

    def _merge(self, dots: Dots3D, labels: Labels, prediction, index) -> MergedLabels:
        """Tracking-by-fitting labels (``index`` into the glove) merged with from scratch."""
        params = self.options.tracking
        if prediction is None or params is None or index is None:
            source = np.where(labels.model_id >= 0, 2, 0).astype(np.int8)
            none = np.full(len(dots), -1, dtype=np.int64)
            return MergedLabels(labels.model_id, none, source, 0, 0, False)
        dots_pred = prediction[2]
        ok = labels.model_id >= 0
        named = np.where(ok, self._index_of_id[np.maximum(labels.model_id, 0)], -1)
        gap = np.full(len(dots), np.inf)
        gap[ok] = np.linalg.norm(dots_pred.xyz_cam_m[named[ok]] - dots.xyz_cam_m[ok], axis=1)
        return merge_labels(
            index,
            labels.model_id,
            labels.confidence,
            self.glove.ids,
            params,
            gap,
            groups=self._digit_of_dot,
        )

    def skip(
        self, *, frame: int, time_s: float, status: str = "unreadable", message: str = ""
    ) -> FrameResult:
        """A frame with no usable images: predict through it if a track exists."""
        self._last_ok = False
        fit = None
        if self.options.use_kalman and self.tracker.tracking:
            fit = self.tracker.step(np.zeros(0, dtype=np.int64), np.zeros((0, 3)), self._dt(time_s))
        none = np.zeros(0, dtype=np.int64)
        return FrameResult(
            frame=frame,
            time_s=time_s,
            status=status,
            dots=Dots3D.empty(),
            model_id=none,
            fit_id=none,
            scratch_id=none,
            track_id=none,
            label_source=none.astype(np.int8),
            outlier=none.astype(bool),
            fit=fit,
            ms={},
            message=message,
            digits=digit_reports(self.hand, self.glove, fit, self.options.digits),
            tips_m=self._tips(fit),
            filter=self.tracker.pop_step(),
        )

    @staticmethod
    def _status(fit: FitResult) -> tuple[str, str]:
        if fit.status == "ok":
            return "ok", ""
        if fit.status == "predicted":
            return "predicted", fit.message
        if fit.status == "not_enough_dots":
            return "no_hand", fit.message
        return "lost", fit.message
