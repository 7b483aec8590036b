"""Benchmark of fitting/: accuracy and speed of the hand fit on synthetic labelled dots.

Run pinned to one core::

    taskset -c 0 python3 benchmarks/fit_bench.py [--frames 90] [--quick]

Data: motions from :func:`synth.motions.motion_q` (wrist in the left camera frame about
40 cm away), dots either RIGID (``placements @ p_link_m``, :func:`rigid_dots`) or SKINNED
like a real glove (:func:`synth.skin.skin_dots`: dots near joints stretch). A dot is seen
when its normal faces the camera (``n · (−xyz) > 0``). If ``synth`` is missing the
motions fall back to :func:`fallback_motion_q` (smooth random joint paths).

Scenarios (per-axis Gaussian noise σ [m], share of seen dots dropped, share of the kept
labels replaced by a random wrong id):

* ``exact_rigid``   rigid, no noise, no drops, no wrong labels (target ≤ 1°, ≤ 1 mm);
* ``noisy_skinned`` skinned, σ = 1 mm;
* ``mislabel_10/20/30`` skinned, σ = 1 mm, 30 % dropped, 10/20/30 % wrong ids
  (target fingertip median ≤ 5 mm at 20 %);
* ``sparse_20``     skinned, σ = 1 mm, 85 % dropped (about 70 dots left), 20 % wrong ids:
  where the temporal prior should matter most.

Variants per scenario: ``kalman`` (:class:`fitting.HandTracker`), ``no_prior``
(:class:`fitting.HandFitter` warm-started from its own previous estimate, re-initialised
from the dots when that was not "ok") and, on ``exact_rigid`` and ``mislabel_20``,
``scipy``: the same no-prior problems (same start, Cauchy loss of the same scale, same
joint bounds) solved by ``scipy.optimize.least_squares`` (trf) with Pinocchio's analytic
frame Jacobians (``LOCAL_WORLD_ALIGNED``) chained to point Jacobians and through
``pin.dIntegrate``.

Figures: joint-angle error over the 20 joints (median, p95) [deg], fingertip position
error over the 5 tips (median, p95) [mm], share of frames per status, outlier-flag
precision/recall against the wrong labels, and ``ms_per_fit`` (the fit's own wall time;
``ms_per_step`` adds the Kalman filter). The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

# One core, no hidden BLAS threads: the speed figures are per core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.seeds import TEST_SEEDS  # noqa: E402
from fitting import FitOptions, HandFitter, HandTracker  # noqa: E402
from handmodel import SKIN_LINKS, Glove, HandModel, load_glove, load_hand  # noqa: E402

try:
    from synth.motions import motion_q
    from synth.skin import skin_dots

    HAVE_SYNTH = True
except ImportError:  # synth not there yet: local stand-ins below
    HAVE_SYNTH = False

MOTIONS = ("random", "fist", "wrist_rotation", "grasp_sequence", "pinch", "open_back")
FPS = 30.0
SCENARIOS = {
    # name: (skinned, noise_std_m, drop_share, wrong_share)
    "exact_rigid": (False, 0.0, 0.0, 0.0),
    "noisy_skinned": (True, 0.001, 0.0, 0.0),
    "mislabel_10": (True, 0.001, 0.3, 0.1),
    "mislabel_20": (True, 0.001, 0.3, 0.2),
    "mislabel_30": (True, 0.001, 0.3, 0.3),
    "sparse_20": (True, 0.001, 0.85, 0.2),
}
SCIPY_SCENARIOS = ("exact_rigid", "mislabel_20")


def fallback_motion_q(hand: HandModel, n_frames: int, seed: int) -> np.ndarray:
    """Stand-in for ``synth.motions.motion_q``: smooth random joints, wrist 30-50 cm away."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / FPS
    mid, half = 0.5 * (hand.lower + hand.upper), 0.5 * (hand.upper - hand.lower)
    f, ph = rng.uniform(0.2, 0.8, 20), rng.uniform(0, 2 * np.pi, 20)
    angles = mid + 0.8 * half * np.sin(2 * np.pi * f * t[:, None] + ph)
    R0 = pin.rpy.rpyToMatrix(np.pi, 0.0, 0.0)  # palm toward the camera
    out = []
    for i, ti in enumerate(t):
        R = R0 @ pin.exp3(0.4 * np.sin(np.array([0.5, 0.7, 0.3]) * ti))
        p = np.array([0.03 * np.sin(ti), 0.02 * np.cos(0.7 * ti), 0.4 + 0.05 * np.sin(0.4 * ti)])
        out.append(hand.configuration(angles[i], R_world_wrist=R, p_world_wrist_m=p))
    return np.array(out)


def rigid_dots(hand: HandModel, glove: Glove, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dots rigidly attached to their links: positions [m] and normals, camera frame."""
    T = hand.placements(q)
    R = np.array([T[name].rotation for name in SKIN_LINKS])[glove.link]
    t = np.array([T[name].translation for name in SKIN_LINKS])[glove.link]
    return np.einsum("nab,nb->na", R, glove.p_link_m) + t, np.einsum("nab,nb->na", R, glove.n_link)


def make_frames(hand, glove, scenario, n_frames, seed):
    """Per motion, per frame: (q_true, ids, xyz, wrong (N,) bool)."""
    skinned, noise, drop, wrong = SCENARIOS[scenario]
    rng = np.random.default_rng(seed)
    takes = {}
    for m_i, motion in enumerate(MOTIONS):
        if HAVE_SYNTH:
            Q = motion_q(motion, n_frames, fps=FPS, seed=seed + m_i, hand=hand)
        else:
            Q = fallback_motion_q(hand, n_frames, seed + m_i)
        frames = []
        for q in Q:
            xyz, nrm = skin_dots(hand, glove, q) if skinned else rigid_dots(hand, glove, q)
            seen = np.einsum("na,na->n", nrm, -xyz) > 0
            rows = np.flatnonzero(seen & (rng.random(len(xyz)) >= drop))
            pts = xyz[rows] + rng.normal(scale=noise, size=(len(rows), 3))
            bad = rng.random(len(rows)) < wrong
            # A wrong label is any other dot of the glove.
            shift = rng.integers(1, len(glove.ids), int(bad.sum()))
            rows[bad] = (rows[bad] + shift) % len(glove.ids)
            frames.append((q, glove.ids[rows], pts, bad))
        takes[motion] = frames
    return takes


class ScipyFitter:
    """The no-prior problem solved by scipy least_squares with Pinocchio Jacobians."""

    def __init__(self, hand: HandModel, glove: Glove, options: FitOptions) -> None:
        self.hand, self.glove, self.options = hand, glove, options
        self.model = hand.model
        self.data = self.model.createData()
        self.fids = [self.model.getFrameId(n) for n in SKIN_LINKS]
        self.row_of = {int(i): r for r, i in enumerate(glove.ids)}

    def _points(self, q, link, P):
        pin.framesForwardKinematics(self.model, self.data, q)
        R = np.array([self.data.oMf[f].rotation for f in self.fids])
        t = np.array([self.data.oMf[f].translation for f in self.fids])
        return np.einsum("nab,nb->na", R[link], P) + t[link], t

    def fit(self, ids, xyz, q_start):
        t0 = time.perf_counter()
        rows = np.array([self.row_of[int(i)] for i in ids])
        link, P = self.glove.link[rows], self.glove.p_link_m[rows]
        model, data = self.model, self.data

        def fun(x):
            p, _ = self._points(pin.integrate(model, q_start, x), link, P)
            return (p - xyz).ravel()

        def jac(x):
            q = pin.integrate(model, q_start, x)
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            p, o = self._points(q, link, P)
            J6 = np.array(
                [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in self.fids]
            )
            Jl = J6[link]
            d = p - o[link]
            # v_point = v_origin + ω × d = v_origin − [d]× ω
            cross = np.stack(
                [
                    d[:, 1, None] * Jl[:, 5] - d[:, 2, None] * Jl[:, 4],
                    d[:, 2, None] * Jl[:, 3] - d[:, 0, None] * Jl[:, 5],
                    d[:, 0, None] * Jl[:, 4] - d[:, 1, None] * Jl[:, 3],
                ],
                axis=1,
            )
            Jp = (Jl[:, :3] - cross).reshape(-1, model.nv)
            return Jp @ pin.dIntegrate(model, q_start, x, pin.ArgumentPosition.ARG1)

        lo = np.r_[np.full(6, -np.inf), self.hand.lower - q_start[7:]]
        hi = np.r_[np.full(6, np.inf), self.hand.upper - q_start[7:]]
        x0 = np.clip(np.zeros(model.nv), lo, hi)
        sol = least_squares(
            fun,
            x0,
            jac=jac,
            bounds=(lo, hi),
            method="trf",
            loss="cauchy",
            f_scale=self.options.robust_scale_m,
            xtol=1e-10,
            ftol=1e-10,
        )
        q = self.hand.clamp(pin.integrate(model, q_start, sol.x))
        return q, time.perf_counter() - t0, sol.nfev


def errors(hand, q_est, q_true):
    """Joint-angle errors (20,) [deg] and fingertip errors (5,) [mm]."""
    d_deg = np.degrees(np.abs(q_est[7:] - q_true[7:]))
    tips = np.linalg.norm(hand.tip_positions(q_est) - hand.tip_positions(q_true), axis=1) * 1e3
    return d_deg, tips


def summarise(joint, tips, ms, statuses, flags=None, extra_ms=None):
    joint, tips = np.concatenate(joint), np.concatenate(tips)
    out = {
        "joint_deg": {"median": float(np.median(joint)), "p95": float(np.percentile(joint, 95))},
        "tip_mm": {"median": float(np.median(tips)), "p95": float(np.percentile(tips, 95))},
        "ms_per_fit": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95))},
        "status_share": {k: v / len(statuses) for k, v in sorted(Counter(statuses).items())},
    }
    if extra_ms is not None:
        out["ms_per_step"] = {
            "median": float(np.median(extra_ms)),
            "p95": float(np.percentile(extra_ms, 95)),
        }
    if flags is not None:
        tp, fp, fn = flags
        out["outlier_flags"] = {
            "precision": tp / max(tp + fp, 1),
            "recall": tp / max(tp + fn, 1),
        }
    return out


def run_ours(hand, glove, takes, variant, options):
    joint, tips, ms, step_ms, cpu_ms, statuses = [], [], [], [], [], []
    tp = fp = fn = 0
    for frames in takes.values():
        tracker = HandTracker(hand, glove, options) if variant == "kalman" else None
        fitter = tracker.fitter if tracker else HandFitter(hand, glove, options)
        prev = None
        for q_true, ids, xyz, wrong in frames:
            t0, c0 = time.perf_counter(), time.thread_time()
            if tracker is not None:
                res = tracker.step(ids, xyz, 1.0 / FPS)
            else:
                res = fitter.fit(ids, xyz, q_init=prev)
            step_ms.append((time.perf_counter() - t0) * 1e3)
            cpu_ms.append((time.thread_time() - c0) * 1e3)
            prev = res.q if res.ok else None
            statuses.append(res.status)
            if res.iterations > 0:  # a solve happened (not a bare prediction)
                ms.append(res.time_s * 1e3)
            if np.all(np.isfinite(res.q)):
                j, t = errors(hand, res.q, q_true)
                joint.append(j)
                tips.append(t)
                tp += int(np.sum(res.outlier & wrong))
                fp += int(np.sum(res.outlier & ~wrong))
                fn += int(np.sum(~res.outlier & wrong))
    summary = summarise(joint, tips, ms, statuses, (tp, fp, fn), step_ms if tracker else None)
    # CPU time of the call (fit, plus the filter for "kalman"): unlike wall time it does
    # not count the time other processes on the same core take.
    summary["cpu_ms_per_call"] = {
        "median": float(np.median(cpu_ms)),
        "p95": float(np.percentile(cpu_ms, 95)),
    }
    return summary


def run_scipy(hand, glove, takes, options, ours_first):
    sp = ScipyFitter(hand, glove, options)
    joint, tips, ms, cpu_ms, statuses = [], [], [], [], []
    for motion, frames in takes.items():
        prev = ours_first[motion]  # frame 0 starts where our initialisation ended
        for q_true, ids, xyz, _ in frames:
            c0 = time.thread_time()
            q, dt, _ = sp.fit(ids, xyz, prev)
            cpu_ms.append((time.thread_time() - c0) * 1e3)
            prev = q
            ms.append(dt * 1e3)
            statuses.append("ok")
            j, t = errors(hand, q, q_true)
            joint.append(j)
            tips.append(t)
    summary = summarise(joint, tips, ms, statuses)
    summary["cpu_ms_per_call"] = {
        "median": float(np.median(cpu_ms)),
        "p95": float(np.percentile(cpu_ms, 95)),
    }
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=90, help="frames per motion (30 fps)")
    ap.add_argument(
        "--seed",
        type=int,
        default=TEST_SEEDS[0],
        help="seed of the motions and noise (default: the first test seed; the noise levels "
        "were chosen on tuning seed 0, see benchmarks/seeds.py)",
    )
    ap.add_argument("--quick", action="store_true", help="20 frames per motion, no scipy")
    args = ap.parse_args(argv)
    n_frames = 20 if args.quick else args.frames
    hand, glove = load_hand(), load_glove()
    options = FitOptions()
    report: dict = {
        "data_source": "synth" if HAVE_SYNTH else "fallback (rigid, random joints)",
        "motions": list(MOTIONS),
        "frames_per_motion": n_frames,
        "fps": FPS,
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "scenarios": {},
    }
    for scenario in SCENARIOS:
        takes = make_frames(hand, glove, scenario, n_frames, args.seed)
        res: dict = {}
        for variant in ("kalman", "no_prior"):
            res[variant] = run_ours(hand, glove, takes, variant, options)
            print(scenario, variant, json.dumps(res[variant]), flush=True)
        if scenario in SCIPY_SCENARIOS and not args.quick:
            # Our frame-0 result (after initialisation) is scipy's first start.
            first = {}
            for motion, frames in takes.items():
                _, ids, xyz, _ = frames[0]
                first[motion] = HandFitter(hand, glove, options).fit(ids, xyz).q
            res["scipy"] = run_scipy(hand, glove, takes, options, first)
            res["scipy"]["speed_ratio_scipy_over_ours"] = (
                res["scipy"]["ms_per_fit"]["median"] / res["no_prior"]["ms_per_fit"]["median"]
            )
            print(scenario, "scipy", json.dumps(res["scipy"]), flush=True)
        k = res["kalman"]["tip_mm"]["median"]
        n = res["no_prior"]["tip_mm"]["median"]
        res["kalman_tip_median_gain_mm"] = n - k
        report["scenarios"][scenario] = res
    sc = report["scenarios"]
    # Headline figures: speed of the Kalman-tracked fit on the 20 %-mislabel problems.
    report["ms_per_fit"] = sc["mislabel_20"]["kalman"]["ms_per_fit"]
    report["cpu_ms_per_step"] = sc["mislabel_20"]["kalman"]["cpu_ms_per_call"]
    if "scipy" in sc.get("mislabel_20", {}):
        report["scipy"] = {
            "ms_per_fit": sc["mislabel_20"]["scipy"]["ms_per_fit"],
            "cpu_ms_per_fit": sc["mislabel_20"]["scipy"]["cpu_ms_per_call"],
            "mislabel_20": {
                k: sc["mislabel_20"]["scipy"][k] for k in ("joint_deg", "tip_mm", "ms_per_fit")
            },
            "exact_rigid": {
                k: sc["exact_rigid"]["scipy"][k] for k in ("joint_deg", "tip_mm", "ms_per_fit")
            },
            "speed_ratio_scipy_over_ours": sc["mislabel_20"]["scipy"][
                "speed_ratio_scipy_over_ours"
            ],
        }
    report["targets"] = {
        "exact_rigid_joint_median_le_1deg": sc["exact_rigid"]["kalman"]["joint_deg"]["median"]
        <= 1.0,
        "exact_rigid_tip_median_le_1mm": sc["exact_rigid"]["kalman"]["tip_mm"]["median"] <= 1.0,
        "mislabel_20_tip_median_le_5mm": sc["mislabel_20"]["kalman"]["tip_mm"]["median"] <= 5.0,
        "ms_per_fit_median_le_3": report["ms_per_fit"]["median"] <= 3.0,
    }
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
