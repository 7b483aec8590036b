"""Desynchronised cameras: rendered against the truth, estimated, and compensated.

``synth`` renders the right camera at ``t + d``; the pipeline's estimate and the
model-free ``rig check --delay`` must find ``d``; with the compensation the fingertips
must come out far closer to the truth than without.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from capture import StereoRig, TakeError, estimate_right_delay, read_take
from dotglove.calibration import _dots_of_image
from dotglove.cli import main
from dotglove.desync import DelayEstimator, DesyncOptions, _lagrange
from dotglove.pipeline import Pipeline, PipelineOptions
from handmodel import DotGloveError
from identify import identify_stereo_pair
from synth import Renderer, motion_q, record
from synth.motions import stereo_motion_q

DELAY_S = 1.0 / 60.0


def test_right_camera_sees_the_motion_later():
    left, right = stereo_motion_q("random", 12, fps=30.0, seed=3, right_delay_s=1.0 / 30.0)
    assert np.array_equal(left, motion_q("random", 12, fps=30.0, seed=3))
    assert np.allclose(right[:-1], left[1:])  # one frame late = the next frame's pose
    same, same_r = stereo_motion_q("fist", 5, right_delay_s=0.0)
    assert np.array_equal(same, same_r)
    with pytest.raises(TakeError):
        stereo_motion_q("fist", 5, right_delay_s=0.9)


def test_renderer_shows_the_right_camera_its_own_pose(hand, glove):
    Q = motion_q("wrist_rotation", 20)
    with Renderer(hand, glove, StereoRig.default()) as r:
        late = r.render(Q[10], q_right=Q[14])
        plain = r.render(Q[10])
        other = r.render(Q[14])
    assert np.array_equal(late.left_bgr, plain.left_bgr)
    assert np.array_equal(late.right_bgr, other.right_bgr)
    assert np.array_equal(late.xyz_cam_m, plain.xyz_cam_m)  # the truth is the left's
    assert np.array_equal(late.uv_right_px, other.uv_right_px)
    assert np.array_equal(late.visible_right, other.visible_right)
    assert not np.array_equal(late.right_bgr, plain.right_bgr)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3, unique=True),
    st.floats(-2.0, 2.0),
    st.lists(st.floats(-5, 5), min_size=3, max_size=3),
)
def test_lagrange_weights_reproduce_quadratics(times, at, coef):
    t = np.asarray(times)
    if np.min(np.abs(np.subtract.outer(t, t)) + np.eye(3)) < 1e-2:
        return
    f = lambda x: coef[0] + coef[1] * x + coef[2] * x * x  # noqa: E731
    assert np.isclose(_lagrange(t, at) @ f(t), f(at), atol=1e-6 * (1 + abs(f(at))) * 1e3)
    slope = coef[1] + 2 * coef[2] * at
    assert np.isclose(_lagrange(t, at, derivative=True) @ f(t), slope, atol=1e-5 * 1e3)


def test_delay_estimator_recovers_a_delay_and_ignores_outliers():
    rng = np.random.default_rng(0)
    est = DelayEstimator(0.0, DesyncOptions(mode="estimate"))
    assert est.delay_s == 0.0 and est.add(np.zeros(0), np.zeros(0)) == 0
    for _ in range(20):
        g = rng.uniform(-400, 400, 200)  # px/s across the epipolar lines
        e = 0.012 * g + rng.normal(0, 0.2, 200)
        e[:10] += 20.0  # wrong pairs
        est.add(e, g)
    assert abs(est.delay_s - 0.012) < 5e-4
    with pytest.raises(DotGloveError):
        DesyncOptions(mode="guess")
    with pytest.raises(DotGloveError):
        DesyncOptions(mode="fixed", right_delay_s=0.3)


def test_right_shift_moves_the_right_dots_before_matching(glove):
    take = record("pinch", 1)
    left, right = take.frame(0)
    from dotglove.pipeline import model_graph_from_glove

    model = model_graph_from_glove(glove)
    found = identify_stereo_pair(left, right, take.rig, model)
    plain = found.dots
    zero = identify_stereo_pair(
        left, right, take.rig, model, right_shift=lambda uv: np.zeros_like(uv)
    ).dots
    assert np.array_equal(plain.xyz_cam_m, zero.xyz_cam_m)
    shifted = identify_stereo_pair(
        left, right, take.rig, model, right_shift=lambda uv: np.tile([3.0, 0.0], (len(uv), 1))
    )
    assert np.array_equal(shifted.right.uv_px, found.right.uv_px)  # the detections, as seen
    moved = shifted.dots
    # Moved back 3 px along the (horizontal) epipolar lines: the same pairs, with more
    # disparity so nearer, and the detected centroids kept.
    assert len(moved) > 0.8 * len(plain)
    common = np.intersect1d(plain.index_left, moved.index_left)
    a = np.searchsorted(plain.index_left, common)
    b = np.searchsorted(moved.index_left, common)
    same = plain.index_right[a] == moved.index_right[b]
    assert same.mean() > 0.9
    assert np.array_equal(plain.uv_right_px[a][same], moved.uv_right_px[b][same])
    assert np.all(moved.xyz_cam_m[b][same, 2] < plain.xyz_cam_m[a][same, 2])


@pytest.fixture(scope="module")
def late_take(tmp_path_factory):
    path = tmp_path_factory.mktemp("desync") / "late"
    code = main(
        [
            "synth", "--motion", "wrist_rotation", "--frames", "24", "--seed", "1",
            "--out", str(path), "--right-delay-ms", str(DELAY_S * 1e3), "-q",
        ]
    )  # fmt: skip
    assert code == 0
    return path


def _tip_median(hand, take, options) -> tuple[float, Pipeline]:
    pipeline = Pipeline(take.rig, options=options, fps=take.fps)
    errs = []
    for i in range(take.n_frames):
        res = pipeline.process(*take.frame(i), frame=i, time_s=i / take.fps)
        if res.q is not None:
            tips = hand.tip_positions(res.q) - hand.tip_positions(take.truth.q[i])
            errs.append(np.linalg.norm(tips, axis=1))
    return float(np.median(errs)) * 1e3, pipeline


@pytest.mark.slow
def test_pipeline_estimates_and_compensates_the_delay(hand, late_take):
    take = read_take(late_take)
    assert math.isclose(take.meta["right_delay_ms"], DELAY_S * 1e3)
    plain, _ = _tip_median(hand, take, PipelineOptions())
    estimated, pipeline = _tip_median(
        hand, take, PipelineOptions(desync=DesyncOptions(mode="estimate"))
    )
    assert abs(pipeline.right_delay_s - DELAY_S) < 0.002
    assert pipeline.desync.estimator.n_pairs > 100
    assert estimated < 0.5 * plain, (estimated, plain)


@pytest.mark.slow
def test_rig_check_estimates_the_delay_from_the_images(late_take, tmp_path, capsys):
    est = estimate_right_delay(read_take(late_take), _dots_of_image, max_triples=10)
    assert abs(est.right_delay_ms - DELAY_S * 1e3) < 2.5 and est.n_pairs > 50
    assert main(["rig", "check", str(late_take), "--delay", "--frames", "6"]) == 0
    assert "right camera delay: +" in capsys.readouterr().out
    sync = tmp_path / "sync"
    assert (
        main(
            [
                "synth",
                "--motion",
                "random",
                "--frames",
                "8",
                "--seed",
                "1",
                "--out",
                str(sync),
                "-q",
            ]
        )
        == 0
    )
    est = estimate_right_delay(read_take(sync), _dots_of_image, max_triples=6)
    assert abs(est.right_delay_ms) < 1.5
