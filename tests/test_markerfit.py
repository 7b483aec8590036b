"""The hand fitted to markers and keypoints (dotglove.markerfit): synthetic, then real data."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from capture import MarkerRecording, read_markers
from dotglove.markerfit import (
    MarkerFitError,
    MarkerSet,
    calibrate,
    fit_recording,
    glove_marker_set,
    stb_marker_set,
    update_offsets,
)
from fitting.kinematics import SymbolicKinematics, points_world
from handmodel import SKIN_LINKS, load_hand

QUALISYS_GLOVE = (
    "hand_top",
    "hand_left",
    "hand_right",
    *(
        f"{d}_{k}"
        for d in ("thumb", "index", "middle", "ring", "little")
        for k in ("middle", "tip")
    ),
)


def _motion(hand, n: int, seed: int) -> np.ndarray:
    """A smooth motion: wrist drifting, joints swinging within their limits."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    mid, span = 0.5 * (hand.lower + hand.upper), 0.3 * (hand.upper - hand.lower)
    phase = rng.uniform(0, 2 * np.pi, 20)
    Q = []
    for ti in t:
        angles = mid + span * np.sin(2.0 * ti + phase)
        R = pin.exp3(np.array([0.2 * np.sin(ti), 2.8, 0.1]))
        Q.append(hand.configuration(angles, R_world_wrist=R, p_world_wrist_m=[0.01 * ti, 0, 0.5]))
    return np.array(Q)


def _record(hand, markers: MarkerSet, Q: np.ndarray, noise_m: float, seed: int):
    kin = SymbolicKinematics(hand.model, SKIN_LINKS)
    rng = np.random.default_rng(seed)
    xyz = np.stack([points_world(kin.poses(q), markers.link, markers.p_link_m) for q in Q])
    return MarkerRecording(markers.names, xyz + rng.normal(scale=noise_m, size=xyz.shape), 30.0)


def test_marker_set_validates(hand):
    with pytest.raises(MarkerFitError, match="unknown link"):
        MarkerSet.from_links(hand, [("a", "pinky", (0, 0, 0))])
    with pytest.raises(MarkerFitError, match=r"p_link_m \(2, 3\)"):
        MarkerSet(("a", "b"), np.zeros(2, int), np.zeros((3, 3)))
    with pytest.raises(MarkerFitError, match="middle_on"):
        glove_marker_set(hand, "distal")
    m = stb_marker_set(hand)
    assert len(m.names) == 21 and m.link_names[m.names.index("index_tip")] == "index_distal"
    glove = m.as_glove(hand)
    # p_rest_m is the flat hand's marker positions in the wrist frame
    kin = SymbolicKinematics(hand.model, SKIN_LINKS)
    np.testing.assert_allclose(
        glove.p_rest_m, points_world(kin.poses(hand.rest_q()), m.link, m.p_link_m), atol=1e-12
    )


def test_exact_keypoints_are_tracked_exactly(hand):
    # every joint seen (STB's keypoints): the pose is determined and found; the glove's two
    # markers per finger leave PIP/DIP a one-parameter family (see the README)
    markers = stb_marker_set(hand)
    Q = _motion(hand, 40, 0)
    rec = _record(hand, markers, Q, 0.0, 0)
    fit = fit_recording(hand, markers, rec)
    assert fit.ok.all()
    assert np.nanmax(fit.residual_m) < 1e-4


def test_a_gap_is_bridged_by_the_other_markers(hand):
    markers = glove_marker_set(hand)
    Q = _motion(hand, 40, 1)
    rec = _record(hand, markers, Q, 0.0003, 1)
    xyz = np.array(rec.xyz_m)
    tip = rec.index("thumb_tip")
    xyz[15:30, tip] = np.nan
    fit = fit_recording(hand, markers, MarkerRecording(rec.names, xyz, rec.fps))
    assert fit.ok[15:30].all() and np.isnan(fit.residual_m[15:30, tip]).all()
    # where it was hidden, the fitted thumb tip stays near the truth
    err = np.linalg.norm(fit.model_m[15:30, tip] - rec.xyz_m[15:30, tip], axis=1)
    assert np.median(err) < 0.005


def test_offset_calibration_explains_the_data(hand):
    # Offsets and poses trade off (a keypoint's offset along its bone against the joint
    # angle), so the alternation is judged by what it is for: the residual it leaves.
    true = stb_marker_set(hand)
    rng = np.random.default_rng(2)
    start = true.with_offsets(true.p_link_m + rng.normal(scale=0.004, size=true.p_link_m.shape))
    rec = _record(hand, true, _motion(hand, 60, 2), 0.0005, 2)
    before = fit_recording(hand, start, rec)
    moved = start
    for _ in range(3):
        moved = update_offsets(hand, moved, rec, fit_recording(hand, moved, rec))
    after = fit_recording(hand, moved, rec)
    r0, r1 = np.nanmedian(before.residual_m), np.nanmedian(after.residual_m)
    assert r1 < 0.4 * r0 and r1 < 0.001


def test_calibrate_picks_the_size_on_the_grid(hand):
    small = load_hand(dims=type(hand.dims)(0.17, 0.17 * hand.dims.breadth_m / hand.dims.length_m))
    rec = _record(small, stb_marker_set(small), _motion(small, 40, 3), 0.0005, 3)
    c = calibrate(stb_marker_set, rec, lengths_m=[0.17, 0.2], rounds=1)
    assert c.dims.length_m == pytest.approx(0.17) and c.residual_mm < 1.0
    assert [L for L, _ in c.grid] == [0.17, 0.2]
    with pytest.raises(MarkerFitError, match="at least one"):
        calibrate(stb_marker_set, rec, lengths_m=[])


# --------------------------------------------------------------------------- real data
# Bounds measured 2026-12-15 on these exact configurations (small calibrations, so the
# test stays in seconds; benchmarks/real_bench.py has the full figures).


@pytest.mark.slow
def test_stb_keypoints_fitted_within_measured_bounds(real_data):
    rec = read_markers(real_data / "stb_b1counting" / "B1Counting_BB.mat").mirrored()
    c = calibrate(stb_marker_set, rec.frames(750, 1500, 25), lengths_m=[0.16], rounds=2)
    fit = fit_recording(load_hand(dims=c.dims), c.markers, rec.frames(0, 120))
    r = fit.residual_m[fit.ok] * 1e3
    # measured: every frame ok, median 1.74 mm, p95 7.1 mm
    assert fit.ok.all()
    assert np.nanmedian(r) < 2.5 and np.nanpercentile(r, 95) < 9.0


@pytest.mark.slow
def test_qualisys_markers_fitted_and_thumb_gap_bridged(real_data):
    rec = read_markers(real_data / "qualisys_glove" / "recording.tsv").select(QUALISYS_GLOVE)
    c = calibrate(glove_marker_set, rec.frames(0, 2000, 50), lengths_m=[0.19], rounds=2)
    held = rec.frames(2000, 2200)
    fit = fit_recording(load_hand(dims=c.dims), c.markers, held)
    r = fit.residual_m[fit.ok] * 1e3
    gap = ~held.seen[:, held.index("thumb_tip")]
    # measured on 2000-2400: every frame ok, median 0.73 mm, p95 4.7 mm, max 9.7 mm; the
    # thumb tip's 49-frame gap at 2056 is bridged (every gap frame ok)
    assert gap.sum() >= 40 and fit.ok[gap].all() and fit.ok.all()
    assert np.nanmedian(r) < 1.2 and np.nanpercentile(r, 95) < 6.0
