"""How well each digit is known: per-digit confidence of a fit.

A frame can be ``ok`` while one finger sits in the wrong place: its dots hidden (the pose
comes from the prior, which drifts), or fitted into a wrong local minimum. So every digit
of every fit gets a status a user can act on and a number they can threshold:

* ``tip_sigma_mm``: the posterior standard deviation of the fingertip position, from the
  fit's posterior covariance of the tangent error (data information plus the Kalman
  prior's) pushed through the fingertip Jacobian: σ = √trace(J Σ Jᵀ) [mm]. A digit seen
  well is known to a millimetre; one whose dots are hidden grows uncertain with every
  unobserved frame, as the Kalman filter's process noise accumulates. The data
  information enters divided by ``DigitOptions.model_sigma_factor``²: the fit treats
  each dot as independent 1.5 mm noise, but a glove's stretch and folds near a joint move
  neighbouring dots together, so the dots pin a digit down less than their count says.
* the digit's labelled dots: how many the fit kept (inliers) and how many it rejected
  (outliers), and the RMS distance of the kept ones. Most of a digit's dots rejected, or
  kept ones several millimetres off, means its pose disagrees with its own dots.

:func:`digit_reports` turns them into a :class:`DigitReport` per digit with a status of
:data:`DIGIT_STATUSES`.

Fewer wrong fingers: a digit whose dots the fit rejects is most often a digit in the wrong
local minimum (flexed where it is straight, abducted the wrong way), which a warm-started
solve never leaves. :func:`refit_suspect_digits` re-fits such a digit from a few
alternative starts (open, half flexed, curled, the mirrored abduction) with the prior
released on its joints, and keeps the best by the robust cost.

A pose the evidence does not determine: a curled finger whose fingertip link is hidden
against the palm is held by the track alone, and the track's distal joint drifts while
the few dots the images show (on the middle phalanx) still fit. Its σ stays small (the
prior is confident) and its residuals are fine. :func:`coupled_alternative` proposes the
pose anatomy prefers, the distal joint at ``FitOptions.dip_pip_ratio`` × PIP (method.md
§7); when that puts the fingertip more than ``DigitOptions.max_alternative_tip_mm`` away
and explains the digit's labelled dots and its images about as well as the fit
(:func:`explained_alternative_mm`), the pose is not determined by the evidence, and the
digit is ``uncertain``.

Why one file: the statuses, the numbers behind them and the two ways a digit is doubted
(its dots rejected → re-fit; its pose not determined → an alternative explains it as
well) read the same options and the same per-digit bookkeeping; the images' side lives
in :mod:`dotglove.evidence`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from fitting.errors import FitError
from fitting.result import FitResult
from fitting.solve import HandFitter, KalmanPrior
from handmodel import DIGITS, SKIN_LINKS, TIP_FRAMES, Glove, HandModel

#: Per-digit statuses.
DIGIT_STATUSES: dict[str, str] = {
    "tracked": "the digit is fitted to its own dots and its fingertip is known to within "
    "DigitOptions.tracked_sigma_mm",
    "uncertain": "the digit's pose is a guess (hidden dots, a prior that drifted, or dots "
    "that disagree with the fit): do not act on it",
    "lost": "no pose for this digit (no pose at all this frame, or its fingertip is "
    "unknown beyond DigitOptions.lost_sigma_mm)",
}

#: Reported σ is capped here [mm]: beyond it the number means "unknown".
SIGMA_CAP_MM = 999.0

#: Digit index (into DIGITS) of each skin link; -1 for the palm.
LINK_DIGIT: np.ndarray = np.array(
    [-1 if name == "palm" else DIGITS.index(name.split("_")[0]) for name in SKIN_LINKS]
)


@dataclass(frozen=True)
class DigitOptions:
    """Thresholds of the per-digit statuses.

    Attributes
    ----------
    tracked_sigma_mm : float
        A digit is ``tracked`` when its fingertip's posterior σ is at most this [mm]
        (and its dots agree with the fit).
    lost_sigma_mm : float
        ... and ``lost`` when σ exceeds this [mm].
    max_outlier_share : float
        A digit whose labelled dots are rejected by the fit in more than this share (with
        at least ``min_outliers`` of them) is ``uncertain`` whatever its σ; the same test
        makes :func:`refit_suspect_digits` try alternative starts.
    min_outliers : int
    max_rms_mm : float
        ... and ``uncertain`` when the RMS distance of its kept dots exceeds this [mm]
        (dots fitted by a finger in the wrong place sit several millimetres off; the
        right pose leaves about 1 mm).
    model_sigma_factor : float
        The data information's share of the confidence is divided by this squared (see
        the module notes); with ``tracked_sigma_mm`` and ``max_rms_mm`` chosen on the
        tuning seeds (``benchmarks/seeds.py``: 11 takes of fist, grasp_sequence, random,
        wrist_rotation and pinch; a digit-frame more than 10 mm off being a positive)
        for the best precision at a flag recall above 90 %: recall 0.91, precision 0.38
        there. Most of the false flags are digits 5–10 mm off: imprecise, if not wrong.
    refit : bool
        Re-fit suspect digits from alternative starts (:func:`refit_suspect_digits`).
    uncertain_sigma_mm : float
        With image evidence (:class:`DigitEvidence`), a σ between ``tracked_sigma_mm``
        and this [mm] makes a digit ``uncertain`` only when the images disagree with its
        pose (``max_missing_share``); above it, whatever they say.
    max_missing_share : float
        ... the images disagree when more than this share of the digit's expected dots
        were not detected;
    min_expected_dots : int
        ... and cannot confirm a pose at which fewer of its dots should be seen.
    max_off_glove_px : float
        A digit whose fingertip projects farther than this [px] from the glove's
        silhouette in an image is ``uncertain`` whatever its σ (the true pose's never
        was more than 3 px off on the tuning seeds). These four chosen on the tuning
        seeds (``benchmarks/seeds.py``, 7 motions × 3 seeds × 60 frames, a sweep over
        the statuses of one run) with the same criterion as ``tracked_sigma_mm``: flag
        recall 0.92 → 0.91, precision 0.40 → 0.53 there.
    min_tip_expected, min_tip_missing : int
        A digit at least ``min_tip_expected`` of whose fingertip-link dots the images
        should show (:attr:`DigitEvidence.tip_expected`) is ``uncertain`` whatever its σ
        when at least ``min_tip_missing`` and more than ``max_tip_missing_share`` of them
        were not detected, unless its σ is at most ``tip_min_sigma_mm``. The finger a
        track gets wrong is most often a curled one whose distal joint drifted while the
        fingertip link was hidden against the palm: its middle phalanx still matches the
        images, so the two distal links' share of missing dots stays near that of a right
        digit (0.2–0.4 against a 95th percentile of 0.27 on the tuning seeds), while the
        fingertip link's dots project where the images show none.
    max_tip_missing_share : float
    tip_min_sigma_mm : float
        [mm]; a digit its dots pin down this well is not overruled by a few missing
        fingertip dots (the wrong curled fingers of the tuning seeds had 4.1–5.9 mm).
    trust_hidden : bool
        A digit the images cannot see at its pose (fewer than ``min_expected_dots``
        expected) and without labelled dots of its own is ``tracked`` up to
        ``uncertain_sigma_mm`` too: nothing contradicts its prediction (on the tuning
        seeds most such digits with σ of 6–15 mm were within 10 mm: fingers hidden
        while the wrist turns).
        These six, ``max_missing_share`` and ``uncertain_sigma_mm`` chosen on the tuning
        seeds (7 motions × 3 seeds × 60 frames, a sweep over the statuses of one run) for
        the best precision at a flag recall above 93 % and above 80 % on ``fist`` and
        ``grasp_sequence`` each: recall 0.89 → 0.94 (fist 0.55 → 0.95, grasp_sequence
        0.59 → 0.82), precision 0.64 → 0.66 there.
    max_alternative_tip_mm : float or None
        A digit with an alternative pose (:func:`coupled_alternative`) whose fingertip
        lies farther than this [mm] from the fit's, and that explains the digit's dots
        and images about as well (:func:`explained_alternative_mm`), is ``uncertain``
        whatever its σ: the evidence does not tell the two apart (None: not tested).
        10 mm, a wrong finger's definition in the benchmarks.
    alternative_cost_margin : float
        ... "about as well": the alternative's robust data cost over the digit's labelled
        dots (the fit's units, ½ Σ ρ/σ², :meth:`fitting.solve.HandFitter.data_terms`)
        exceeds the fit's by at most this. 8 is one dot one effective σ off
        (½ · ``model_sigma_factor``²); chosen among 1, 2, 4, 8, 16 on the tuning seeds
        (``benchmarks/seeds.py``, 7 motions × 3 seeds × 60 frames, the statuses of one
        run): flag recall 0.88 → 0.96 (fist 0.75 → 0.83, grasp_sequence 0.52 → 0.93),
        precision 0.63 → 0.60 there (16: 0.97 / 0.60; 4: 0.92 / 0.62).
    """

    tracked_sigma_mm: float = 6.0
    lost_sigma_mm: float = 100.0
    max_outlier_share: float = 0.5
    min_outliers: int = 3
    max_rms_mm: float = 5.0
    model_sigma_factor: float = 4.0
    refit: bool = True
    uncertain_sigma_mm: float = 15.0
    max_missing_share: float = 0.3
    min_expected_dots: int = 5
    max_off_glove_px: float = 5.0
    max_alternative_tip_mm: float | None = 10.0
    alternative_cost_margin: float = 8.0
    min_tip_expected: int = 6
    min_tip_missing: int = 4
    max_tip_missing_share: float = 0.45
    tip_min_sigma_mm: float = 4.5
    trust_hidden: bool = True

    def __post_init__(self) -> None:
        if not (self.tracked_sigma_mm <= self.uncertain_sigma_mm <= self.lost_sigma_mm):
            raise FitError(
                "DigitOptions needs tracked_sigma_mm <= uncertain_sigma_mm <= lost_sigma_mm "
                f"[mm], got {self.uncertain_sigma_mm!r}"
            )
        if not 0.0 <= self.max_missing_share <= 1.0:
            raise FitError(
                f"DigitOptions.max_missing_share must be in [0, 1], got {self.max_missing_share!r}"
            )
        if not 0.0 <= self.max_tip_missing_share <= 1.0:
            raise FitError(
                "DigitOptions.max_tip_missing_share must be in [0, 1], got "
                f"{self.max_tip_missing_share!r}"
            )
        for name in ("min_tip_expected", "min_tip_missing"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise FitError(f"DigitOptions.{name} must be an int >= 1, got {v!r}")
        if not (isinstance(self.tip_min_sigma_mm, int | float) and self.tip_min_sigma_mm >= 0):
            raise FitError(
                f"DigitOptions.tip_min_sigma_mm must be >= 0 [mm], got {self.tip_min_sigma_mm!r}"
            )
        if not (isinstance(self.min_expected_dots, int) and self.min_expected_dots >= 0):
            raise FitError(
                f"DigitOptions.min_expected_dots must be >= 0, got {self.min_expected_dots!r}"
            )
        mx = self.max_alternative_tip_mm
        if mx is not None and not (isinstance(mx, int | float) and mx > 0):
            raise FitError(
                f"DigitOptions.max_alternative_tip_mm must be > 0 [mm] or None, got {mx!r}"
            )
        if not (
            isinstance(self.alternative_cost_margin, int | float)
            and self.alternative_cost_margin >= 0
        ):
            raise FitError(
                "DigitOptions.alternative_cost_margin must be >= 0, got "
                f"{self.alternative_cost_margin!r}"
            )
        if not self.max_off_glove_px > 0.0:
            raise FitError(
                f"DigitOptions.max_off_glove_px must be > 0 [px], got {self.max_off_glove_px!r}"
            )
        if not (0.0 < self.tracked_sigma_mm <= self.lost_sigma_mm):
            raise FitError(
                "DigitOptions needs 0 < tracked_sigma_mm <= lost_sigma_mm [mm], got "
                f"{self.tracked_sigma_mm!r} and {self.lost_sigma_mm!r}"
            )
        if not 0.0 < self.max_outlier_share <= 1.0:
            raise FitError(
                f"DigitOptions.max_outlier_share must be in (0, 1], got {self.max_outlier_share!r}"
            )
        if not (isinstance(self.model_sigma_factor, int | float) and self.model_sigma_factor >= 1):
            raise FitError(
                f"DigitOptions.model_sigma_factor must be >= 1, got {self.model_sigma_factor!r}"
            )
        if not (isinstance(self.min_outliers, int) and self.min_outliers >= 1):
            raise FitError(f"DigitOptions.min_outliers must be >= 1, got {self.min_outliers!r}")


@dataclass(frozen=True)
class DigitEvidence:
    """What the images say about each digit at a fitted pose (computed by the application,
    which owns the cameras: :func:`dotglove.evidence.digit_image_evidence`).

    Attributes
    ----------
    expected : (5,) int
        Dots of the digit's two distal links that should be seen at the pose, summed over
        the images (facing a camera, inside its image, not hidden by nearer glove).
    missing : (5,) int
        Of those, how many have no detection near their projection.
    off_glove_px : (5,) float
        The fingertip's largest distance from the glove silhouette over the images [px];
        NaN where no image could tell.
    tip_expected, tip_missing : (5,) int, optional
        The same counts as ``expected`` and ``missing`` for the dots of the fingertip's
        link alone (None: zeros, unknown).
    alternative_tip_mm : (5,) float, optional
        How far [mm] the fingertip of an alternative pose lies from the fit's, where that
        alternative explains the digit's dots and images about as well
        (:func:`explained_alternative_mm`); 0 where none does or none was tried (None:
        zeros).
    """

    expected: np.ndarray
    missing: np.ndarray
    off_glove_px: np.ndarray
    tip_expected: np.ndarray | None = None
    tip_missing: np.ndarray | None = None
    alternative_tip_mm: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(DIGITS)
        for name in ("tip_expected", "tip_missing"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.zeros(n, dtype=np.int64))
        if self.alternative_tip_mm is None:
            object.__setattr__(self, "alternative_tip_mm", np.zeros(n))
        names = ("expected", "missing", "off_glove_px", "tip_expected", "tip_missing")
        for name in (*names, "alternative_tip_mm"):
            shape = np.shape(getattr(self, name))
            if shape != (n,):
                raise FitError(f"DigitEvidence.{name} must have shape ({n},), got {shape}")

    def tip_disagrees(
        self, k: int, max_missing_share: float, min_expected: int, min_missing: int
    ) -> bool:
        """Whether the images contradict digit ``k``'s fingertip link: at least
        ``min_expected`` of its dots expected, at least ``min_missing`` and more than
        ``max_missing_share`` of them missing."""
        n, m = int(self.tip_expected[k]), int(self.tip_missing[k])
        return n >= min_expected and m >= min_missing and m > max_missing_share * n

    def confirms(self, k: int, max_missing_share: float, min_expected: int) -> bool:
        """Whether the images confirm digit ``k``'s pose: at least ``min_expected`` of its
        dots expected, at most ``max_missing_share`` of them missing."""
        n = int(self.expected[k])
        return n >= min_expected and int(self.missing[k]) <= max_missing_share * n


@dataclass(frozen=True)
class DigitReport:
    """One digit of one frame.

    Attributes
    ----------
    status : str
        One of :data:`DIGIT_STATUSES`.
    tip_sigma_mm : float
        Posterior standard deviation of the fingertip position [mm], capped at
        :data:`SIGMA_CAP_MM`; NaN without a pose.
    dots : int
        Labelled dots on the digit's links that the fit kept.
    outliers : int
        Labelled dots on the digit's links that the fit rejected.
    rms_mm : float
        RMS distance of the kept dots from their model points [mm]; NaN without any.
    expected, missing : int
        Image evidence (:class:`DigitEvidence`): dots of the digit the images should show
        at the pose, and how many of them were not detected (0 and 0 without evidence).
    off_glove_px : float
        The fingertip's distance from the glove silhouette [px]; NaN when unknown.
    tip_expected, tip_missing : int
        ``expected`` and ``missing`` for the fingertip's link alone.
    alternative_tip_mm : float
        :attr:`DigitEvidence.alternative_tip_mm` [mm]: how far an alternative pose that
        explains the evidence about as well puts the fingertip (0: none does).
    """

    status: str
    tip_sigma_mm: float
    dots: int
    outliers: int
    rms_mm: float = math.nan
    expected: int = 0
    missing: int = 0
    off_glove_px: float = math.nan
    tip_expected: int = 0
    tip_missing: int = 0
    alternative_tip_mm: float = 0.0

    def to_json(self) -> dict[str, object]:
        """The ``poses.jsonl`` form (σ rounded to 0.1 mm, null without a pose)."""

        def num(x: float, digits: int) -> float | None:
            return None if math.isnan(x) else round(x, digits)

        return {
            "status": self.status,
            "tip_sigma_mm": num(self.tip_sigma_mm, 1),
            "dots": self.dots,
            "outliers": self.outliers,
            "rms_mm": num(self.rms_mm, 2),
            "expected": self.expected,
            "missing": self.missing,
            "off_glove_px": num(self.off_glove_px, 1),
            "tip_expected": self.tip_expected,
            "tip_missing": self.tip_missing,
            "alternative_tip_mm": num(self.alternative_tip_mm, 1),
        }


def tip_sigmas_m(hand: HandModel, q: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """(5,) posterior σ of each fingertip position [m], DIGITS order.

    Parameters
    ----------
    hand : HandModel
    q : (27,) configuration.
    covariance : (26, 26) covariance of the tangent error at ``q`` [m², rad²].
    """
    cov = np.asarray(covariance, dtype=float)
    if cov.shape != (hand.nv, hand.nv) or not np.all(np.isfinite(cov)):
        raise FitError(f"covariance must be a finite ({hand.nv}, {hand.nv}) matrix")
    model = hand.model
    data = model.createData()
    pin.computeJointJacobians(model, data, np.asarray(q, dtype=float))
    pin.updateFramePlacements(model, data)
    out = np.empty(len(TIP_FRAMES))
    for k, frame in enumerate(TIP_FRAMES):
        # Tangent errors are in the joints' local frames: LOCAL_WORLD_ALIGNED maps them
        # to the tip's velocity in the camera frame.
        J = pin.getFrameJacobian(model, data, hand.frame_id(frame), pin.LOCAL_WORLD_ALIGNED)[:3]
        out[k] = math.sqrt(max(float(np.trace(J @ cov @ J.T)), 0.0))
    return out


def confidence_covariance(result: FitResult, model_sigma_factor: float) -> np.ndarray | None:
    """The tangent covariance confidences are read from [m², rad²]: the posterior with the
    data information divided by ``model_sigma_factor``² (the posterior itself at 1)."""
    if result.prior_information is None:
        return result.covariance
    info = result.information / model_sigma_factor**2 + result.prior_information
    return np.linalg.inv(0.5 * (info + info.T))


def digit_of_dots(glove: Glove, model_ids: np.ndarray) -> np.ndarray:
    """(N,) digit index (into DIGITS) of each labelled dot, -1 on the palm."""
    ids = np.asarray(model_ids, dtype=np.int64)
    order = np.argsort(glove.ids, kind="stable")
    pos = np.clip(np.searchsorted(glove.ids[order], ids), 0, len(order) - 1)
    if ids.size and np.any(glove.ids[order][pos] != ids):
        raise FitError("model_ids contains ids that are not on the glove")
    return LINK_DIGIT[glove.link[order[pos]]]


def digit_reports(
    hand: HandModel,
    glove: Glove,
    result: FitResult | None,
    options: DigitOptions | None = None,
    evidence: DigitEvidence | None = None,
) -> dict[str, DigitReport]:
    """The :class:`DigitReport` of every digit of a fit, DIGITS order.

    A digit is ``tracked`` when its fingertip σ is at most ``tracked_sigma_mm`` and its
    dots agree with the fit. With image ``evidence`` a σ up to ``uncertain_sigma_mm``
    still counts as ``tracked`` when the images confirm the pose (few of its expected dots
    missing), and a fingertip off the glove silhouette makes the digit ``uncertain``
    whatever its σ: the σ says how much the fit's dots pin a digit down, the images say
    whether it is where they show it. Most of the fingertip link's expected dots missing
    makes a digit ``uncertain`` whatever its σ, too (``DigitOptions.min_tip_expected``);
    a digit the images cannot see and no dot of its own was labelled on keeps ``tracked``
    up to ``uncertain_sigma_mm`` (``DigitOptions.trust_hidden``). An alternative pose
    that explains the evidence about as well with the fingertip more than
    ``DigitOptions.max_alternative_tip_mm`` away makes it ``uncertain`` whatever its σ.

    Parameters
    ----------
    hand, glove : the fitted hand and its glove.
    result : FitResult or None
        The frame's fit (or prediction); None or a result without a finite pose gives
        every digit ``lost``.
    options : DigitOptions, optional
    evidence : DigitEvidence, optional
        What the images say about each digit at ``result``'s pose.

    Returns
    -------
    dict
        ``{digit name: DigitReport}``.
    """
    opt = options or DigitOptions()
    posed = result is not None and bool(np.all(np.isfinite(result.q)))
    if not posed:
        return {d: DigitReport("lost", math.nan, 0, 0) for d in DIGITS}
    digit = digit_of_dots(glove, result.model_ids)
    inlier = ~result.outlier
    cov = confidence_covariance(result, opt.model_sigma_factor)
    sigma_mm = (
        np.minimum(tip_sigmas_m(hand, result.q, cov) * 1e3, SIGMA_CAP_MM)
        if cov is not None
        else np.full(len(DIGITS), SIGMA_CAP_MM)
    )
    out: dict[str, DigitReport] = {}
    for k, name in enumerate(DIGITS):
        mine = digit == k
        n_in = int(np.count_nonzero(mine & inlier))
        n_out = int(np.count_nonzero(mine & ~inlier))
        rms = (
            float(np.sqrt(np.mean(result.residuals_m[mine & inlier] ** 2))) * 1e3
            if n_in
            else math.nan
        )
        off = _disagrees(n_in, n_out, opt) or (n_in > 0 and rms > opt.max_rms_mm)
        s = float(sigma_mm[k])
        vague = s > opt.tracked_sigma_mm
        extra: dict[str, float] = {}
        if evidence is not None:
            hidden = opt.trust_hidden and n_in == 0 and evidence.expected[k] < opt.min_expected_dots
            vague &= s > opt.uncertain_sigma_mm or not (
                hidden or evidence.confirms(k, opt.max_missing_share, opt.min_expected_dots)
            )
            off_glove = float(evidence.off_glove_px[k])
            off |= off_glove > opt.max_off_glove_px  # NaN: no image could tell
            off |= s > opt.tip_min_sigma_mm and evidence.tip_disagrees(
                k, opt.max_tip_missing_share, opt.min_tip_expected, opt.min_tip_missing
            )
            alt_mm = float(evidence.alternative_tip_mm[k])
            if opt.max_alternative_tip_mm is not None:
                off |= alt_mm > opt.max_alternative_tip_mm
            extra = {
                "alternative_tip_mm": alt_mm,
                "expected": int(evidence.expected[k]),
                "missing": int(evidence.missing[k]),
                "off_glove_px": off_glove,
                "tip_expected": int(evidence.tip_expected[k]),
                "tip_missing": int(evidence.tip_missing[k]),
            }
        if s > opt.lost_sigma_mm:
            status = "lost"
        elif vague or off or result.status != "ok":
            status = "uncertain"
        else:
            status = "tracked"
        out[name] = DigitReport(status, s, n_in, n_out, rms, **extra)
    return out


#: Joints of each digit, proximal to distal.
DIGIT_JOINTS: dict[str, tuple[str, ...]] = {
    "thumb": ("thumb_cmc_abd", "thumb_cmc_flex", "thumb_mcp", "thumb_ip"),
    **{f: (f"{f}_mcp_abd", f"{f}_mcp_flex", f"{f}_pip", f"{f}_dip") for f in DIGITS[1:]},
}
#: Flexion of each alternative start as a share of the joint's range above 0.
_FLEX_SHARES = {"open": 0.0, "half": 0.45, "curled": 0.85}


def coupled_alternative(
    hand: HandModel, q: np.ndarray, ratio: float, digits: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``q`` with each finger's distal joint at ``ratio`` × its PIP flexion (clamped to
    the limits): the pose anatomy prefers when the distal phalanx is not seen (method.md
    §7; ``FitOptions.dip_pip_ratio``).

    Parameters
    ----------
    hand : HandModel
    q : (27,) configuration.
    ratio : float
    digits : (5,) bool, optional
        The digits to move (default every finger); the thumb has no such coupling.

    Returns
    -------
    q_alt : (27,) the alternative configuration.
    moved : (5,) bool
        The digits whose distal joint it changed.
    """
    q_alt = np.array(q, dtype=float)
    want = np.ones(len(DIGITS), dtype=bool) if digits is None else np.asarray(digits, bool)
    if want.shape != (len(DIGITS),):
        raise FitError(f"digits must be a ({len(DIGITS)},) bool mask, got {want.shape}")
    moved = np.zeros(len(DIGITS), dtype=bool)
    for k, name in enumerate(DIGITS):
        if name == "thumb" or not want[k]:
            continue
        i, ip = hand.q_index(f"{name}_dip"), hand.q_index(f"{name}_pip")
        target = float(np.clip(ratio * q[ip], hand.lower[i - 7], hand.upper[i - 7]))
        moved[k] = target != q_alt[i]
        q_alt[i] = target
    return q_alt, moved


def digit_data_costs(
    fitter: HandFitter, glove: Glove, model_ids: np.ndarray, residuals_m: np.ndarray
) -> np.ndarray:
    """(5,) the robust data cost (:meth:`HandFitter.data_terms`) of each digit's labelled
    dots at their distances ``residuals_m`` (N,) [m]; ``model_ids`` (N,) their ids."""
    digit = digit_of_dots(glove, model_ids)
    terms = fitter.data_terms(residuals_m)
    mine = digit >= 0
    return np.bincount(digit[mine], weights=terms[mine], minlength=len(DIGITS))


def explained_alternative_mm(
    tips_m: np.ndarray,
    tips_alt_m: np.ndarray,
    moved: np.ndarray,
    cost: np.ndarray,
    cost_alt: np.ndarray,
    evidence: DigitEvidence,
    evidence_alt: DigitEvidence,
    options: DigitOptions | None = None,
) -> np.ndarray:
    """(5,) how far [mm] an alternative pose moves each fingertip, where the alternative
    explains the digit's evidence about as well as the fit; 0 elsewhere.

    About as well: its labelled dots' robust cost exceeds the fit's by at most
    ``DigitOptions.alternative_cost_margin``, the images show no more of its fingertip
    link's expected dots missing than at the fit, and its fingertip projects onto the
    glove's silhouette (within ``DigitOptions.max_off_glove_px``, or no image can tell).

    Parameters
    ----------
    tips_m, tips_alt_m : (5, 3)
        Fingertips at the fit and at the alternative [m].
    moved : (5,) bool
        The digits the alternative changes (the others get 0).
    cost, cost_alt : (5,)
        Each digit's data cost at the fit and at the alternative
        (:func:`digit_data_costs`).
    evidence, evidence_alt : DigitEvidence
        What the images say at the fit and at the alternative.
    options : DigitOptions, optional
    """
    opt = options or DigitOptions()
    d_mm = np.linalg.norm(np.asarray(tips_alt_m) - np.asarray(tips_m), axis=1) * 1e3
    explains = (
        np.asarray(moved, dtype=bool)
        & (np.asarray(cost_alt) - np.asarray(cost) <= opt.alternative_cost_margin)
        & (evidence_alt.tip_missing <= evidence.tip_missing)
        & ~(evidence_alt.off_glove_px > opt.max_off_glove_px)  # NaN: no image can tell
    )
    return np.where(explains, d_mm, 0.0)


def _disagrees(n_in: int, n_out: int, opt: DigitOptions) -> bool:
    return n_out >= opt.min_outliers and n_out > opt.max_outlier_share * (n_in + n_out)


def suspect_digits(
    glove: Glove, result: FitResult, options: DigitOptions | None = None
) -> list[int]:
    """Digits (indices into DIGITS) whose labelled dots the fit mostly rejects."""
    opt = options or DigitOptions()
    digit = digit_of_dots(glove, result.model_ids)
    out = []
    for k in range(len(DIGITS)):
        mine = digit == k
        n_out = int(np.count_nonzero(mine & result.outlier))
        if _disagrees(int(np.count_nonzero(mine)) - n_out, n_out, opt):
            out.append(k)
    return out


def digit_starts(hand: HandModel, q: np.ndarray, digit: int) -> list[np.ndarray]:
    """Alternative configurations of one digit, the rest of ``q`` unchanged.

    Open, half flexed and curled (flexion joints at a share of their range above zero,
    abduction as in ``q``), and ``q`` with the abduction mirrored about the middle of its
    range (the other solution a few dots on a finger's side often allow).
    """
    joints = DIGIT_JOINTS[DIGITS[digit]]
    lo, hi = hand.lower, hand.upper
    idx = [hand.q_index(j) for j in joints]
    starts = []
    for share in _FLEX_SHARES.values():
        s = np.array(q, dtype=float)
        for j, i in zip(joints, idx, strict=True):
            if j.endswith("_abd"):
                continue
            a, b = lo[i - 7], hi[i - 7]
            s[i] = np.clip(max(a, 0.0) + share * (b - max(a, 0.0)), a, b)
        starts.append(s)
    s = np.array(q, dtype=float)
    i = idx[0]
    a, b = lo[i - 7], hi[i - 7]
    s[i] = np.clip(a + b - q[i], a, b) if a >= 0.0 else np.clip(-q[i], a, b)
    starts.append(s)
    return starts


def release_prior(
    prior: KalmanPrior | None, hand: HandModel, digits: list[int]
) -> KalmanPrior | None:
    """``prior`` with no information on the joints of ``digits`` (they are free to move)."""
    if prior is None:
        return None
    v = [hand.q_index(j) - 1 for k in digits for j in DIGIT_JOINTS[DIGITS[k]]]
    L = prior.information.copy()
    L[v, :] = 0.0
    L[:, v] = 0.0
    return KalmanPrior(prior.q_mean, L)


def refit_suspect_digits(
    fitter: HandFitter,
    model_ids: np.ndarray,
    xyz_cam_m: np.ndarray,
    result: FitResult,
    prior: KalmanPrior | None,
    options: DigitOptions | None = None,
) -> tuple[FitResult, list[int]]:
    """Re-fit the digits whose dots the fit rejects from alternative starts.

    Every candidate (the fit itself among them) is solved again with the prior released
    on the suspect digits' joints, so that a wrong prediction cannot hold a finger in the
    wrong place, and the lowest robust cost wins.

    Returns
    -------
    result : FitResult
        The best fit (``result`` itself when nothing was suspect or nothing beat it).
    moved : list of int
        The digits whose pose the re-fit replaced (their filter state must be released).
    """
    opt = options or DigitOptions()
    if not (opt.refit and result.ok):
        return result, []
    suspects = suspect_digits(fitter.glove, result, opt)
    if not suspects:
        return result, []
    free = release_prior(prior, fitter.hand, suspects)
    best = fitter.fit(model_ids, xyz_cam_m, prior=free, q_init=result.q)
    moved = False
    for k in suspects:
        for start in digit_starts(fitter.hand, best.q, k):
            cand = fitter.fit(model_ids, xyz_cam_m, prior=free, q_init=start)
            if cand.ok and cand.cost < best.cost:
                best, moved = cand, True
    if not best.ok:
        return result, []
    return best, (suspects if moved else [])


__all__ = [
    "DIGIT_JOINTS",
    "DIGIT_STATUSES",
    "LINK_DIGIT",
    "SIGMA_CAP_MM",
    "DigitEvidence",
    "DigitOptions",
    "DigitReport",
    "confidence_covariance",
    "coupled_alternative",
    "digit_data_costs",
    "digit_of_dots",
    "digit_reports",
    "digit_starts",
    "explained_alternative_mm",
    "refit_suspect_digits",
    "release_prior",
    "suspect_digits",
    "tip_sigmas_m",
]
