"""The study's vocabulary: error kinds, options, conditions and what each measured."""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field
from typing import Any

from fitting import FitOptions
from fitting.tracker import TrackerOptions
from handmodel import DIGITS, DotGloveError

log = logging.getLogger(__name__)

#: Injected error kinds: name -> what is done to ``rate`` of the seen dots.
KINDS: dict[str, str] = {
    "wrong_uniform": "label replaced by a uniformly random other glove id",
    "wrong_neighbour": "label replaced by a glove neighbour of the true dot (same side)",
    "wrong_hue": "label replaced by a dot of the same hue elsewhere on the hand",
    "wrong_fingertips": "random wrong labels, fingertip (distal phalanx) dots first",
    "drop_uniform": "dot dropped (unlabelled), uniformly",
    "drop_fingertips": "dot dropped, fingertip (distal phalanx) dots first",
    "drop_finger": "dot dropped, dots of one finger first",
    "drop_palm_side": "dot dropped, palm-side dots first",
}
WRONG_KINDS = tuple(k for k in KINDS if k.startswith("wrong_"))
DROP_KINDS = tuple(k for k in KINDS if k.startswith("drop_"))
#: End-to-end identification methods: name -> description.
METHODS: dict[str, str] = {
    "e2e_eq1": "eq. (1) (White et al.) from scratch every frame",
    "e2e_eq2": "eq. (2) with the tuned sigma_d, from scratch every frame",
    "e2e_tracking": "tracking-by-fitting merged with eq. (2) (the pipeline's labels)",
}
#: Names of the pose-error metrics, as in :func:`dotglove.evaluate.pose_errors`.
METRICS = ("joint_deg", "fingertip_mm", "wrist_mm", "wrist_deg")
FILES = {
    "csv": "study.csv",
    "json": "study.json",
    "summary": "summary.txt",
    "fingertip_plot": "study_fingertip_vs_error.png",
    "pose_plot": "study_pose_vs_error.png",
}


class StudyError(DotGloveError):
    """A study that cannot run as asked (no truth, bad rates, unknown kinds, ...)."""


@dataclass(frozen=True)
class StudyOptions:
    """What the study runs.

    Attributes
    ----------
    rates : tuple of float
        Shares of wrong labels for the ``wrong_*`` kinds, each in [0, 1].
    drop_rates : tuple of float
        Shares of dropped dots for the ``drop_*`` kinds, each in [0, 1].
    kinds : tuple of str
        Injected kinds to run (keys of :data:`KINDS`).
    end_to_end : bool
        Also identify from the take's images (:data:`METHODS`).
    n_frames : int or None
        Use the first ``n_frames`` frames (all when None or larger than the take).
    seed : int
        Seed of the noise and the injected errors.
    noise_lateral_m : float
        Isotropic triangulation noise, per axis [m].
    noise_depth_m : float
        Extra noise along the viewing ray of the left camera [m].
    neighbour_radius_m : float
        ``wrong_neighbour``: the wrong dot lies within this of the true dot at rest [m].
    same_hue_min_m : float
        ``wrong_hue``: the wrong dot lies at least this far from the true dot at rest [m].
    finger : str
        ``drop_finger``: the finger whose dots go first (one of ``DIGITS``).
    tip_threshold_mm : float
        Break-down criterion: fingertip median error below this [mm].
    fit : FitOptions
    tracker : TrackerOptions
    """

    rates: tuple[float, ...] = (0.0, 0.05, 0.10, 0.20, 0.30, 0.50)
    drop_rates: tuple[float, ...] = (0.0, 0.10, 0.20, 0.30, 0.50, 0.70)
    kinds: tuple[str, ...] = tuple(KINDS)
    end_to_end: bool = True
    n_frames: int | None = None
    seed: int = 0
    noise_lateral_m: float = 0.0002
    noise_depth_m: float = 0.0005
    neighbour_radius_m: float = 0.012
    same_hue_min_m: float = 0.020
    finger: str = "index"
    tip_threshold_mm: float = 5.0
    fit: FitOptions = field(default_factory=FitOptions)
    tracker: TrackerOptions = field(default_factory=TrackerOptions)

    def __post_init__(self) -> None:
        for name in ("rates", "drop_rates"):
            v = tuple(float(r) for r in getattr(self, name))
            if not v or not all(0.0 <= r <= 1.0 for r in v):
                raise StudyError(f"{name} must be shares in [0, 1], got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(sorted(set(v))))
        bad = [k for k in self.kinds if k not in KINDS]
        if bad or not self.kinds:
            raise StudyError(
                f"unknown error kinds {bad or list(self.kinds)}; allowed: {list(KINDS)}"
            )
        if self.n_frames is not None and self.n_frames < 1:
            raise StudyError(f"n_frames must be at least 1, got {self.n_frames}")
        for name in ("noise_lateral_m", "noise_depth_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise StudyError(f"{name} must be a non-negative number [m], got {v!r}")
        for name in ("neighbour_radius_m", "same_hue_min_m", "tip_threshold_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise StudyError(f"{name} must be a positive number, got {v!r}")
        if self.finger not in DIGITS:
            raise StudyError(f"finger must be one of {DIGITS}, got {self.finger!r}")


@dataclass(frozen=True)
class Condition:
    """One cell of the study.

    Attributes
    ----------
    kind : str
        A key of :data:`KINDS` or :data:`METHODS`.
    rate : float or None
        Nominal share of corrupted dots (None for the end-to-end methods).
    prior : bool
        Fitted with the Kalman prior (True) or frame by frame without one.
    """

    kind: str
    rate: float | None
    prior: bool

    @property
    def name(self) -> str:
        rate = "" if self.rate is None else f"@{self.rate:.0%}"
        return f"{self.kind}{rate}/{'kalman' if self.prior else 'no_prior'}"


@dataclass(frozen=True)
class ConditionResult:
    """Measured label errors and pose errors of one condition over the frames.

    Attributes
    ----------
    condition : Condition
    wrong_rate : float
        Share of the fitted labels that are wrong (1 − precision).
    missing_rate : float
        Share of the dots seen by both cameras that reached the fit without a label.
    error_rate : float
        The condition's identification error rate: ``missing_rate`` for the ``drop_*``
        kinds, ``wrong_rate`` otherwise.
    fingertip_error_rate : float
        Share of the fingertip (distal phalanx) dots seen by both cameras that did not
        reach the fit with their correct label (wrong or missing).
    labelled_per_frame : float
        Mean number of labelled dots given to the fit.
    pose : dict
        :func:`dotglove.evaluate.pose_errors`: ``joint_deg``, ``fingertip_mm``,
        ``wrist_mm``, ``wrist_deg`` (each ``median``/``p95``), ``frames_posed``.
    statuses : dict
        Fit statuses and their frame counts.
    fingertip_mm_median_all : float
        Median fingertip error over all frames and tips [mm], a frame without a pose
        counting as an infinite error (``inf`` when at least half the frames have none).
        The break-down criterion.
    """

    condition: Condition
    wrong_rate: float
    missing_rate: float
    error_rate: float
    fingertip_error_rate: float
    labelled_per_frame: float
    pose: dict[str, Any]
    statuses: dict[str, int]
    fingertip_mm_median_all: float = math.inf

    def row(self) -> dict[str, Any]:
        """The condition's CSV row (flat; errors in deg and mm)."""
        c = self.condition
        out: dict[str, Any] = {
            "kind": c.kind,
            "rate": "" if c.rate is None else round(c.rate, 4),
            "prior": "kalman" if c.prior else "none",
            "error_rate": round(self.error_rate, 4),
            "wrong_rate": round(self.wrong_rate, 4),
            "missing_rate": round(self.missing_rate, 4),
            "fingertip_error_rate": round(self.fingertip_error_rate, 4),
            "labelled_per_frame": round(self.labelled_per_frame, 1),
            "frames": self.pose["frames"],
            "frames_posed": self.pose["frames_posed"],
            "frames_ok": self.statuses.get("ok", 0),
            "fingertip_mm_median_all": (
                round(self.fingertip_mm_median_all, 3)
                if math.isfinite(self.fingertip_mm_median_all)
                else ""
            ),
        }
        for m in METRICS:
            for s in ("median", "p95"):
                v = self.pose[m][s]
                out[f"{m}_{s}"] = "" if v is None else v
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            **self.row(),
            **asdict(self.condition),  # rate as a number or null, prior as a bool
            "pose": self.pose,
            "statuses": self.statuses,
        }


@dataclass(frozen=True)
class StudyResult:
    """Every condition of a study, with what it ran on.

    Attributes
    ----------
    options : StudyOptions
    take : str
        Where the take came from.
    frames : int
        Frames used.
    results : tuple of ConditionResult
    triangulation_error_mm : dict or None
        End to end only: distance of the triangulated dots from their truth dots (median,
        p95) [mm], to compare with the injected noise.
    """

    options: StudyOptions
    take: str
    frames: int
    results: tuple[ConditionResult, ...]
    triangulation_error_mm: dict[str, float | None] | None = None

    def series(self, kind: str, prior: bool) -> list[ConditionResult]:
        """The results of one error kind, with or without the prior, by increasing rate."""
        rows = [r for r in self.results if r.condition.kind == kind and r.condition.prior == prior]
        return sorted(rows, key=lambda r: r.condition.rate or 0.0)

    def breakdown(self) -> dict[str, dict[str, Any]]:
        """Per kind and prior: the largest error rate with fingertip median under threshold.

        The rates are walked upward; the break-down point is the last measured error rate
        before the first rate whose fingertip median error reaches ``tip_threshold_mm``,
        frames without a pose counting as infinite errors
        (:attr:`ConditionResult.fingertip_mm_median_all`). ``None`` when even the smallest
        rate fails.
        """
        out: dict[str, dict[str, Any]] = {}
        th = self.options.tip_threshold_mm
        for kind in self.options.kinds:
            for prior in (True, False):
                rows = self.series(kind, prior)
                if not rows:
                    continue
                last, broke_at = None, None
                for r in rows:
                    tip = r.fingertip_mm_median_all
                    if not tip < th:  # NaN/inf: most frames had no pose
                        broke_at = r
                        break
                    last = r
                out[f"{kind}/{'kalman' if prior else 'no_prior'}"] = {
                    "kind": kind,
                    "prior": prior,
                    "max_ok_rate": None if last is None else last.condition.rate,
                    "max_ok_error_rate": None if last is None else round(last.error_rate, 4),
                    "max_ok_fingertip_error_rate": (
                        None if last is None else round(last.fingertip_error_rate, 4)
                    ),
                    "fails_at_rate": None if broke_at is None else broke_at.condition.rate,
                    "tested_up_to": rows[-1].condition.rate,
                }
        return out

    def summary(self) -> str:
        """A short text: break-down points per kind, and the end-to-end methods."""
        th = self.options.tip_threshold_mm
        lines = [
            f"dotglove study of {self.take} ({self.frames} frames, seed {self.options.seed})",
            f"largest identification error rate with fingertip median error < {th:g} mm "
            "(all frames; no pose = infinite error):",
        ]
        for b in self.breakdown().values():
            tag = f"  {b['kind']:<17} {'kalman' if b['prior'] else 'no prior':<9}"
            if b["max_ok_rate"] is None:
                lines.append(f"{tag} fails already at {b['fails_at_rate']:.0%}")
                continue
            txt = f"{tag} {b['max_ok_error_rate']:6.1%}"
            txt += f" (fingertip dots {b['max_ok_fingertip_error_rate']:6.1%})"
            if b["fails_at_rate"] is None:
                txt += f"  holds up to {b['tested_up_to']:.0%}, the largest rate tested"
            else:
                txt += f"  fails at {b['fails_at_rate']:.0%}"
            lines.append(txt)
        e2e = [r for r in self.results if r.condition.kind in METHODS]
        if e2e:
            lines.append("end to end (label error / unlabelled / fingertip median):")
            for r in e2e:
                tip = r.pose["fingertip_mm"]["median"]
                tip_s = "no pose" if tip is None else f"{tip:.2f} mm"
                lines.append(
                    f"  {r.condition.kind:<13} {'kalman' if r.condition.prior else 'no prior':<9}"
                    f" {r.wrong_rate:6.1%} / {r.missing_rate:6.1%} / {tip_s}"
                )
        if self.triangulation_error_mm is not None:
            t = self.triangulation_error_mm
            lines.append(
                f"triangulation error of the real pipeline: median {t['median']} mm, "
                f"p95 {t['p95']} mm"
            )
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        opts = asdict(self.options)
        return {
            "take": self.take,
            "frames": self.frames,
            "options": opts,
            "kinds": {k: KINDS[k] for k in self.options.kinds},
            "methods": METHODS if self.options.end_to_end else {},
            "triangulation_error_mm": self.triangulation_error_mm,
            "breakdown": self.breakdown(),
            "conditions": [r.to_json() for r in self.results],
        }
