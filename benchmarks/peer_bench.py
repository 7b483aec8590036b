"""dotglove against what users would pick instead: MediaPipe Hands on the same stereo rig.

For every motion and test seed (:mod:`benchmarks.seeds`) two takes are rendered with the
same motion seed, image seed and rig: the gloved hand (``synth`` default) and the *bare*
hand (``RenderOptions(bare_hand=True)``: skin, no dots; same pose, silhouette and truth).

* ``dotglove``: the full pipeline (:class:`dotglove.pipeline.Pipeline`, defaults) on the
  gloved take; its fitted ``q`` gives the 5 tips and the 21 keypoints by FK.
* ``mediapipe_stereo``: MediaPipe Hands (``mediapipe==0.10.14``, the palm and landmark
  models its wheel ships; its default settings: full landmark model, detection and
  tracking confidence 0.5, video mode with one tracker per camera) on the left and the
  right image of the bare take; its 21 image landmarks triangulated with the rig
  (:func:`dotglove.keypoints.triangulate_pixels`), as FreeMoCap and anipose lift a 2D
  tracker. A frame counts as having a hand when both cameras found one.
* ``mediapipe_world``: MediaPipe's own metric "world" landmarks from the left camera
  alone, in camera axes, translated so that its wrist lies on the *true* wrist (one
  camera has no depth; this alignment is an oracle and flatters the row). Beside it:
  the rotation about the wrist that would align them best (``rotation_deg_median``),
  their size against the truth's (``size_ratio_median``) and the tip error once so
  rotated (``tip_mm_median_rotation_aligned``, a second oracle).

Scores, the same for all rows: fingertip 3D error [mm] against the hand model's tip
frames at the true pose (median, p95 over frames with a hand × 5 tips); 2D tip error
[px] in the left image against the projected true tips; the error over all 21 keypoints;
the share of frames with a hand; median time per stereo frame [ms] on one core (the
pipeline's ``process``; MediaPipe's ``Hands.process`` on both images, in its worker).

``mediapipe_stereo.frames_with_hand_on_glove``: the share of frames in which MediaPipe
finds a hand in the left image of the *gloved* take (why it gets the bare hand).

A landmark is not our frame (:mod:`dotglove.keypoints`): ``mediapipe_stereo.tip_bias_mm``
is the median offset of MediaPipe's triangulated tip from our tip frame in that frame's
axes (``x`` flexion axis, ``y`` distal along the bone, ``z`` palmar) per digit, and
``keypoint_bias_mm`` the same for all 21 keypoints (by MediaPipe name), measured on the
test seeds. ``tip_mm_median_bias_removed`` subtracts the offset measured on the tuning
seeds (rotated into each frame with the *true* tip orientation: what a perfect
correction of the convention could gain at most).

MediaPipe needs NumPy < 2, so it never shares our interpreter: the benchmark makes a
virtual environment of its own (``--venv``, default ``~/.cache/dotglove/peer-venv``;
reused when it holds the pinned versions), installs the pins into it with pip and runs
``benchmarks/_mediapipe_worker.py`` there, over a pipe. Nothing of it is a dependency
of the package.

Usage: ``python3 benchmarks/peer_bench.py [--frames 60] [--motions a,b] [--seeds 101,...]``
(pins itself to one core). Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.seeds import TEST_MOTIONS, TEST_SEEDS, TUNING_SEEDS  # noqa: E402
from dotglove.keypoints import (  # noqa: E402
    KEYPOINT21_NAMES,
    TIP_KEYPOINTS,
    keypoint_placements,
    triangulate_pixels,
)
from dotglove.pipeline import Pipeline, PipelineOptions  # noqa: E402
from handmodel import DIGITS, load_glove, load_hand  # noqa: E402
from synth import RenderOptions, record  # noqa: E402

log = logging.getLogger("peer_bench")

MEDIAPIPE_PINS = ("mediapipe==0.10.14", "numpy==1.26.4")
MEDIAPIPE_VERSION = "0.10.14"
MEDIAPIPE_CONFIG = {
    "static_image_mode": False,
    "model_complexity": 1,
    "min_detection_confidence": 0.5,
    "min_tracking_confidence": 0.5,
}
WORKER = Path(__file__).resolve().parent / "_mediapipe_worker.py"
DEFAULT_VENV = Path.home() / ".cache" / "dotglove" / "peer-venv"


# -- MediaPipe in its own environment ----------------------------------------------------
def ensure_venv(path: Path) -> Path:
    """The Python of a venv at ``path`` holding :data:`MEDIAPIPE_PINS` (made if needed)."""
    python = path / "bin" / "python"
    probe = [str(python), "-c", "import mediapipe, numpy; print(mediapipe.__version__)"]
    if python.is_file():
        got = subprocess.run(probe, capture_output=True, text=True, check=False)
        if got.returncode == 0 and got.stdout.strip() == MEDIAPIPE_VERSION:
            return python
        log.warning("%s has no mediapipe %s: rebuilding it", path, MEDIAPIPE_VERSION)
    log.warning("creating the MediaPipe venv %s (%s)", path, ", ".join(MEDIAPIPE_PINS))
    path.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(path)], check=True)
    subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", *MEDIAPIPE_PINS],
        check=True,
        stdout=sys.stderr,
    )
    got = subprocess.run(probe, capture_output=True, text=True, check=True)
    if got.stdout.strip() != MEDIAPIPE_VERSION:
        raise SystemExit(f"peer_bench: {path} has mediapipe {got.stdout.strip()!r}")
    return python


class MediaPipeWorker:
    """MediaPipe Hands in a subprocess of the peer venv (protocol: the worker's docstring)."""

    def __init__(self, python: Path, config: dict) -> None:
        self._err = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [str(python), str(WORKER)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._err,
        )
        self.version = self._ask(config)["mediapipe"]

    def _ask(self, msg: dict, payload: bytes = b"") -> dict:
        try:
            self.proc.stdin.write((json.dumps(msg) + "\n").encode() + payload)
            self.proc.stdin.flush()
            line = self.proc.stdout.readline()
        except BrokenPipeError:
            line = b""
        if not line:
            self._err.seek(0)
            tail = self._err.read().decode(errors="replace")[-2000:]
            raise SystemExit(f"peer_bench: the MediaPipe worker died:\n{tail}")
        return json.loads(line)

    def process(self, stream: str, bgr: np.ndarray) -> dict:
        h, w = bgr.shape[:2]
        msg = {"cmd": "image", "stream": stream, "width": w, "height": h}
        return self._ask(msg, np.ascontiguousarray(bgr, dtype=np.uint8).tobytes())

    def reset(self) -> None:
        self._ask({"cmd": "reset"})

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.write(b'{"cmd": "quit"}\n')
            self.proc.stdin.close()
            self.proc.wait(timeout=30)
        self._err.close()


def landmarks_px(result: dict, size: tuple[int, int]) -> np.ndarray:
    """(21, 2) MediaPipe image landmarks in OpenCV pixels (centres at integers), or NaN.

    MediaPipe's ``x``, ``y`` are fractions of the width and height measured from the
    image's top-left corner, so a pixel centre ``u`` is at ``x * W - 0.5``.
    """
    if not result["hand"]:
        return np.full((21, 2), np.nan)
    xy = np.asarray(result["image"], dtype=float)[:, :2]
    return xy * np.asarray(size, dtype=float) - 0.5


def world_m(result: dict) -> np.ndarray:
    """(21, 3) MediaPipe world landmarks [m] (origin near the hand's centre), or NaN."""
    if not result["hand"]:
        return np.full((21, 3), np.nan)
    return np.asarray(result["world"], dtype=float)


# -- one take pair -------------------------------------------------------------------------
def truth_keypoints(hand, q_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, 21, 3) true keypoints [m] and (F, 21, 3, 3) orientations of their frames."""
    xyz, R = zip(*(keypoint_placements(hand, q) for q in q_true), strict=True)
    return np.array(xyz), np.array(R)


def run_dotglove(take, hand, glove) -> tuple[np.ndarray, list[float]]:
    """Fitted keypoints (F, 21, 3) (NaN without a pose) and ms per stereo frame."""
    pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=PipelineOptions())
    kp = np.full((take.n_frames, 21, 3), np.nan)
    ms = []
    for i in range(take.n_frames):
        left, right = take.frame(i)
        t0 = time.perf_counter()
        res = pipeline.process(left, right, frame=i, time_s=i / take.fps)
        ms.append((time.perf_counter() - t0) * 1e3)
        if res.q is not None:
            kp[i] = keypoint_placements(hand, res.q)[0]
    return kp, ms


def run_mediapipe(take, worker: MediaPipeWorker) -> dict[str, np.ndarray]:
    """MediaPipe on both cameras of a take: landmarks per frame and time per stereo frame."""
    worker.reset()
    n, size = take.n_frames, take.rig.image_size
    out = {
        "uv_left": np.full((n, 21, 2), np.nan),
        "uv_right": np.full((n, 21, 2), np.nan),
        "world_left": np.full((n, 21, 3), np.nan),
        "ms": np.zeros(n),
    }
    for i in range(n):
        left, right = take.frame(i)
        rl, rr = worker.process("left", left), worker.process("right", right)
        out["uv_left"][i], out["uv_right"][i] = landmarks_px(rl, size), landmarks_px(rr, size)
        out["world_left"][i] = world_m(rl)
        out["ms"][i] = rl["ms"] + rr["ms"]
    return out


def keypoint_offsets(est: np.ndarray, xyz: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(F, 21, 3) offsets ``est - truth`` [m] in each keypoint frame's own axes."""
    return np.einsum("fkji,fkj->fki", R, est - xyz)


# -- scores --------------------------------------------------------------------------------
def _stat(x: np.ndarray, q: float) -> float | None:
    x = np.asarray(x, dtype=float).ravel()
    x = x[np.isfinite(x)]
    return round(float(np.percentile(x, q)), 2) if x.size else None


def score(
    est: np.ndarray, truth: np.ndarray, uv_est: np.ndarray | None, uv_true: np.ndarray, ms
) -> dict:
    """One row: ``est``/``truth`` (F, 21, 3) [m], ``uv_*`` (F, 5, 2) left-image tips [px]."""
    has = np.all(np.isfinite(est), axis=(1, 2))
    err_mm = np.linalg.norm(est - truth, axis=2)[has] * 1e3
    tips = err_mm[:, list(TIP_KEYPOINTS)]
    row = {
        "tip_mm_median": _stat(tips, 50),
        "tip_mm_p95": _stat(tips, 95),
        "tip_px_median": None,
        "tip_px_p95": None,
        "keypoints_mm_median": _stat(err_mm, 50),
        "keypoints_mm_p95": _stat(err_mm, 95),
        "frames_with_hand": round(float(has.mean()), 4) if len(has) else None,
        "frames": len(has),
        "ms_per_stereo_frame": None if ms is None else _stat(ms, 50),
        "tip_mm_per_digit": {d: _stat(tips[:, i], 50) for i, d in enumerate(DIGITS)},
    }
    if uv_est is not None:
        px = np.linalg.norm(uv_est - uv_true, axis=2)[has]
        row["tip_px_median"], row["tip_px_p95"] = _stat(px, 50), _stat(px, 95)
    return row


def world_shape(world: np.ndarray, truth: np.ndarray) -> dict:
    """How MediaPipe's world landmarks differ from the truth beyond a wrist shift.

    Per frame, the rotation about the wrist that best aligns the 21 world landmarks
    with the true keypoints (least squares), its angle, the landmarks' size relative to
    the truth's, and the tip error once so rotated (an oracle alignment, like the shift).
    """
    from scipy.spatial.transform import Rotation

    angles, scales, tips = [], [], []
    for w, t in zip(world, truth, strict=True):
        if not np.all(np.isfinite(w)):
            continue
        a, b = w - w[0], t - t[0]
        rot, _ = Rotation.align_vectors(b, a)
        angles.append(np.degrees(rot.magnitude()))
        scales.append(np.linalg.norm(a, axis=1).sum() / np.linalg.norm(b, axis=1).sum())
        tips.append(np.linalg.norm(rot.apply(a) - b, axis=1)[list(TIP_KEYPOINTS)] * 1e3)
    return {
        "rotation_deg_median": _stat(angles, 50),
        "size_ratio_median": None if not scales else round(float(np.median(scales)), 3),
        "tip_mm_median_rotation_aligned": _stat(tips, 50) if tips else None,
    }


def bias_table(offsets: np.ndarray) -> np.ndarray:
    """(21, 3) median offset [m] per keypoint over frames with a hand."""
    has = np.all(np.isfinite(offsets), axis=(1, 2))
    if not has.any():
        return np.full((21, 3), np.nan)
    return np.median(offsets[has], axis=0)


def _mm(v: np.ndarray) -> list[float]:
    return [round(float(x) * 1e3, 1) for x in v]


class Acc:
    """Per-frame arrays of one group of takes (a motion, or all), concatenated on demand."""

    def __init__(self) -> None:
        self.parts: dict[str, list[np.ndarray]] = {}

    def add(self, **arrays: np.ndarray) -> None:
        for k, v in arrays.items():
            self.parts.setdefault(k, []).append(np.asarray(v))

    def __getitem__(self, k: str) -> np.ndarray:
        return np.concatenate(self.parts[k])


def rows(a: Acc, bias_tuning: np.ndarray | None) -> dict:
    """The rows of the JSON for one group of takes."""
    truth = a["truth"]
    dg = score(a["dotglove"], truth, a["dotglove_uv"], a["truth_uv"], a["dotglove_ms"])
    mp = score(a["mp_stereo"], truth, a["mp_uv"], a["truth_uv"], a["mp_ms"])
    world = score(a["mp_world"], truth, None, a["truth_uv"], None)
    world.update(world_shape(a["mp_world"], truth))
    bias = bias_table(a["mp_offsets"])
    mp["tip_bias_mm"] = {
        d: {"xyz": _mm(bias[k]), "norm": round(float(np.linalg.norm(bias[k])) * 1e3, 1)}
        for d, k in zip(DIGITS, TIP_KEYPOINTS, strict=True)
    }
    mp["keypoint_bias_mm"] = {n: _mm(b) for n, b in zip(KEYPOINT21_NAMES, bias, strict=True)}
    if bias_tuning is not None:
        # Remove the tuning seeds' offset, turned into each frame by the true orientation.
        shift = np.einsum("fkij,kj->fki", a["truth_R"], bias_tuning)
        mp["tip_mm_median_bias_removed"] = score(
            a["mp_stereo"] - shift, truth, None, a["truth_uv"], None
        )["tip_mm_median"]
    mp["frames_with_hand_on_glove"] = round(float(a["mp_on_glove_hand"].mean()), 4)
    ratio = None
    if mp["tip_mm_median"] is not None and dg["tip_mm_median"]:
        ratio = round(mp["tip_mm_median"] / dg["tip_mm_median"], 1)
    return {
        "dotglove": dg,
        "mediapipe_stereo": mp,
        "mediapipe_world": world,
        "ratio_tip_median": ratio,
    }


def run_pair(motion, seed, frames, hand, glove, worker, with_dotglove=True) -> dict:
    """Render both takes of (motion, seed), run both systems, return the per-frame arrays."""
    bare = record(motion, frames, seed=seed, options=RenderOptions(seed=seed, bare_hand=True))
    q_true = bare.truth.q
    xyz, R = truth_keypoints(hand, q_true)
    rig = bare.rig
    tips = xyz[:, list(TIP_KEYPOINTS)]
    truth_uv = rig.project(tips.reshape(-1, 3), "left").reshape(-1, 5, 2)
    mp = run_mediapipe(bare, worker)
    mp_xyz = triangulate_pixels(
        rig, mp["uv_left"].reshape(-1, 2), mp["uv_right"].reshape(-1, 2)
    ).reshape(-1, 21, 3)
    world = mp["world_left"] - mp["world_left"][:, :1] + xyz[:, :1]
    out = {
        "truth": xyz,
        "truth_R": R,
        "truth_uv": truth_uv,
        "mp_stereo": mp_xyz,
        "mp_uv": mp["uv_left"][:, list(TIP_KEYPOINTS)],
        "mp_world": world,
        "mp_ms": mp["ms"],
        "mp_offsets": keypoint_offsets(mp_xyz, xyz, R),
    }
    if with_dotglove:
        gloved = record(motion, frames, seed=seed, options=RenderOptions(seed=seed))
        if not np.array_equal(gloved.truth.q, q_true):
            raise SystemExit(f"peer_bench: {motion} seed {seed}: the two takes' poses differ")
        on_glove = run_mediapipe(gloved, worker)["uv_left"]
        out["mp_on_glove_hand"] = np.all(np.isfinite(on_glove), axis=(1, 2))
        kp, ms = run_dotglove(gloved, hand, glove)
        tips_est = kp[:, list(TIP_KEYPOINTS)].reshape(-1, 3)
        uv = np.full((len(tips_est), 2), np.nan)
        posed = np.all(np.isfinite(tips_est), axis=1)
        uv[posed] = rig.project(tips_est[posed], "left")
        out["dotglove"] = kp
        out["dotglove_uv"] = uv.reshape(-1, 5, 2)
        out["dotglove_ms"] = np.asarray(ms)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=90, help="frames per take (90)")
    ap.add_argument("--motions", default=",".join(TEST_MOTIONS))
    ap.add_argument("--seeds", default=",".join(map(str, TEST_SEEDS)))
    ap.add_argument(
        "--bias-seeds",
        default=",".join(map(str, TUNING_SEEDS)),
        help="tuning seeds on which the landmark offset is measured for the bias-removed row",
    )
    ap.add_argument(
        "--venv", type=Path, default=Path(os.environ.get("DOTGLOVE_PEER_VENV", DEFAULT_VENV))
    )
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > 1:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # the worker inherits it
    motions = args.motions.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    bias_seeds = [int(s) for s in args.bias_seeds.split(",") if s]
    if set(seeds) & set(TUNING_SEEDS):
        log.warning(
            "reporting on tuning seeds %s: not for the README", set(seeds) & set(TUNING_SEEDS)
        )
    hand, glove = load_hand(), load_glove()
    worker = MediaPipeWorker(ensure_venv(args.venv.expanduser()), MEDIAPIPE_CONFIG)
    try:
        # Warm-up outside the figures: JIT kernels, solver, MediaPipe's delegates.
        run_pair(motions[0], TUNING_SEEDS[-1], 3, hand, glove, worker)
        tuning = Acc()
        for motion in motions:
            for seed in bias_seeds:
                tuning.add(**run_pair(motion, seed, args.frames, hand, glove, worker, False))
        bias_tuning = bias_table(tuning["mp_offsets"]) if bias_seeds else None
        total, per_motion = Acc(), {}
        for motion in motions:
            acc = Acc()
            for seed in seeds:
                pair = run_pair(motion, seed, args.frames, hand, glove, worker)
                acc.add(**pair)
                total.add(**pair)
            per_motion[motion] = rows(acc, bias_tuning)
            print(motion, json.dumps(per_motion[motion]), file=sys.stderr)
    finally:
        worker.close()
    out = {
        "date": datetime.date.today().isoformat(),
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "frames_per_take": args.frames,
        "seeds": seeds,
        "bias_seeds": bias_seeds,
        "motions": motions,
        "mediapipe": {
            "version": worker.version,
            **MEDIAPIPE_CONFIG,
            "one_tracker_per_camera": True,
        },
        **rows(total, bias_tuning),
        "per_motion": per_motion,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
