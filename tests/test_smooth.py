"""The offline smoother: RTS on the manifold against filterpy's, gap filling across a track
break, the cavity re-fit, and the filter log on disk."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from filterpy.kalman import KalmanFilter, rts_smoother

from fitting import FitError, HandFitter
from fitting.digits import DIGIT_JOINTS, digit_of_dots
from fitting.kinematics import points_world
from fitting.refilter import refilter
from fitting.smooth import (
    FilterLog,
    SmoothedTrack,
    SmoothOptions,
    filled_result,
    refine_frame,
    smooth_track,
)
from fitting.tracker import FilterStep, HandTracker, TrackerOptions, constant_velocity
from handmodel import DIGITS

DT = 1 / 30


def _moving_q(hand, t):
    """The wrist translating at 0.2 m/s and turning at 1 rad/s, the index flexing at 1 rad/s."""
    angles = np.full(20, 0.3)
    angles[hand.q_index("index_pip") - 7] = 0.2 + 1.0 * t
    angles[hand.q_index("middle_mcp_flex") - 7] = 0.4 - 0.5 * t
    R = pin.exp3(np.array([0.3, 2.8, 0.2])) @ pin.exp3(np.array([0.0, 0.0, 1.0 * t]))
    return hand.configuration(angles, R_world_wrist=R, p_world_wrist_m=[0.2 * t - 0.05, 0, 0.4])


def _dots(fitter, glove, q, rng=None, noise_m=0.0):
    T = fitter.kin.poses(q)
    xyz = points_world(T, glove.link, glove.p_link_m)
    normals = np.einsum("nba,nb->na", T[glove.link, 1:], glove.n_link)
    seen = np.einsum("na,na->n", normals, -xyz) > 0
    xyz = xyz[seen]
    if rng is not None:
        xyz = xyz + rng.normal(0.0, noise_m, xyz.shape)
    return glove.ids[seen], xyz


def _track(hand, glove, qs, blank=(), rng=None, noise_m=0.0, options=None):
    """Run the tracker over ``qs`` (frames in ``blank`` without dots) into a FilterLog."""
    tracker = HandTracker(hand, glove, options=options)
    log = FilterLog(len(qs))
    causal = np.full((len(qs), hand.nq), np.nan)
    for i, q in enumerate(qs):
        ids, xyz = _dots(tracker.fitter, glove, q, rng, noise_m)
        if i in blank:
            ids, xyz = ids[:0], xyz[:0]
        res = tracker.step(ids, xyz, DT)
        if np.all(np.isfinite(res.q)):
            causal[i] = res.q
        log.write(i, i * DT, tracker.pop_step())
    return tracker, log, causal


def test_rts_on_the_manifold_is_filterpys_rts_where_the_charts_are_linear(hand):
    """Joints only (revolute charts are plain differences): the smoother's backward pass
    over re-centred states equals filterpy's RTS over the same filter in one chart."""
    rng = np.random.default_rng(3)
    opt = TrackerOptions()
    q0 = hand.neutral_q()
    q0[:3] = [0.0, 0.0, 0.4]
    n, nv = 25, hand.nv
    F, Q = constant_velocity(DT, opt.spectral_density())
    R = np.diag(np.r_[np.full(6, 1e-6), rng.uniform(1e-4, 3e-3, nv - 6)])
    truth = 0.2 * np.sin(np.linspace(0, 3, n))[:, None] * rng.uniform(0.5, 1, nv)
    truth[:, :6] = 0.0
    kf = KalmanFilter(dim_x=2 * nv, dim_z=nv)
    kf.H = np.hstack([np.eye(nv), np.zeros((nv, nv))])
    log = FilterLog(n)
    xs, ps = [], []
    for k in range(n):
        z = truth[k] + rng.normal(size=nv) * np.sqrt(np.diag(R))
        z[:6] = 0.0
        if k == 0:
            kf.x = np.r_[z, np.zeros(nv)].reshape(-1, 1)
            kf.P = np.diag(np.r_[np.diag(R), opt.velocity_variance()])
        else:
            kf.predict(F=F, Q=Q)
            kf.update(z.reshape(-1, 1), R=R)
        x, P = kf.x[:, 0].copy(), kf.P.copy()
        xs.append(x)
        ps.append(P)
        log.write(
            k,
            k * DT,
            FilterStep(
                kind="start" if k == 0 else "update",
                dt=0.0 if k == 0 else DT,
                q_ref=pin.integrate(hand.model, q0, x[:nv]),
                x=np.r_[np.zeros(nv), x[nv:]],
                P=P,
                released=np.zeros(nv, dtype=bool),
                measurement_information=np.linalg.inv(R),
                measurement_q=pin.integrate(hand.model, q0, z),
            ),
        )
    x_ref, P_ref, _, _ = rts_smoother(np.array(xs)[..., None], np.array(ps), [F] * n, [Q] * n)
    track = smooth_track(log, hand, opt)
    for k in range(n):
        f = track.read(k)
        assert f.kind == "measured"
        np.testing.assert_allclose(f.q[7:], q0[7:] + x_ref[k, 6:nv, 0], atol=1e-9)
        np.testing.assert_allclose(f.q[:7], q0[:7], atol=1e-12)
        np.testing.assert_allclose(f.covariance, P_ref[k][:nv, :nv], rtol=1e-6, atol=1e-14)
    # Smoothing never widens the filter's uncertainty.
    assert all(
        np.all(np.diag(track.read(k).covariance) <= np.diag(ps[k])[:nv] + 1e-15) for k in range(n)
    )


def test_a_gap_across_a_track_break_is_filled_from_both_sides(hand, glove):
    qs = [_moving_q(hand, i * DT) for i in range(40)]
    blank = set(range(15, 27))  # 12 frames: the tracker drops the track after 10
    tracker, log, _ = _track(hand, glove, qs, blank)
    assert log.kind(25) == "none" and log.kind(27) == "start"
    track = smooth_track(log, hand, tracker.options)
    kinds = [track.read(k).kind for k in range(40)]
    assert kinds == ["measured"] * 15 + ["filled"] * 12 + ["measured"] * 13
    pip = hand.q_index("index_pip")
    for k in blank:
        f = track.read(k)
        assert np.linalg.norm(f.q[:3] - qs[k][:3]) < 0.002
        assert abs(f.q[pip] - qs[k][pip]) < math.radians(2.0)
        assert np.all(np.linalg.eigvalsh(f.covariance) > 0)
    res = filled_result(tracker.fitter, track.read(20))
    assert res.status == "predicted" and res.covariance is not None
    # A gap longer than max_gap_s is left as the causal pass had it.
    short = smooth_track(log, hand, tracker.options, SmoothOptions(max_gap_s=0.3))
    assert {short.read(k).kind for k in blank} == {"kept"}
    with pytest.raises(FitError, match="filled"):
        filled_result(tracker.fitter, track.read(3))


def test_smoothing_lowers_the_error_of_a_noisy_track(hand, glove):
    rng = np.random.default_rng(0)
    qs = np.array([_moving_q(hand, i * DT) for i in range(30)])
    # Few, noisy dots: only every fourth one, 2 mm noise.
    tracker = HandTracker(hand, glove)
    log = FilterLog(len(qs))
    causal = np.empty_like(qs)
    for i, q in enumerate(qs):
        ids, xyz = _dots(tracker.fitter, glove, q, rng, 0.002)
        causal[i] = tracker.step(ids[::4], xyz[::4], DT).q
        log.write(i, i * DT, tracker.pop_step())
    track = smooth_track(log, hand, tracker.options)
    smoothed = np.array([track.read(k).q for k in range(len(qs))])

    def rms(q):
        return np.sqrt(np.mean((q[:, 7:] - qs[:, 7:]) ** 2)), np.sqrt(
            np.mean(np.sum((q[:, :3] - qs[:, :3]) ** 2, axis=1))
        )

    (j_c, w_c), (j_s, w_s) = rms(causal), rms(smoothed)
    assert j_s < 0.8 * j_c and w_s < w_c


def test_a_frame_whose_dots_disagree_is_refitted_with_its_cavity_prior(hand, glove):
    qs = [_moving_q(hand, i * DT) for i in range(12)]
    tracker, log, causal = _track(hand, glove, qs)
    fitter = HandFitter(hand, glove)
    track = smooth_track(log, hand, tracker.options)
    frame = track.read(6)
    ids, xyz = _dots(fitter, glove, qs[6])
    same, refitted = refine_frame(fitter, ids, xyz, frame, causal[6])
    assert not refitted and same.ok and same.prior_information is not None
    np.testing.assert_array_equal(same.q, frame.q)
    # The smoothed pose off by 25° in one finger: the dots disagree, the re-fit follows them.
    off = frame.q.copy()
    off[hand.q_index("ring_pip")] += math.radians(25.0)
    res, refitted = refine_frame(fitter, ids, xyz, replace(frame, q=off), causal[6])
    assert refitted and res.ok
    assert abs(res.q[hand.q_index("ring_pip")] - qs[6][hand.q_index("ring_pip")]) < 0.01
    _, again = refine_frame(
        fitter, ids, xyz, replace(frame, q=off), causal[6], SmoothOptions(refit=False)
    )
    assert not again
    with pytest.raises(FitError, match="measured"):
        refine_frame(fitter, ids, xyz, replace(frame, kind="filled"), causal[6])


def test_filter_log_on_disk_survives_a_resume(hand, glove, tmp_path):
    qs = [_moving_q(hand, i * DT) for i in range(4)]
    tracker = HandTracker(hand, glove)
    path = tmp_path / "filter_log.npy"
    log = FilterLog(6, path)
    steps = []
    for i, q in enumerate(qs):
        tracker.step(*_dots(tracker.fitter, glove, q), DT)
        steps.append(tracker.pop_step())
        log.write(i, i * DT, steps[-1])
    assert tracker.pop_step() is None  # handed out once
    log.flush()
    del log
    again = FilterLog(6, path, resume=True)
    assert [again.kind(i) for i in range(6)] == ["start", "update", "update", "update", None, None]
    back = again.read(2)
    np.testing.assert_allclose(back.P, steps[2].P, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(back.x, steps[2].x)
    np.testing.assert_array_equal(back.q_ref, steps[2].q_ref)
    assert again.time_s(3) == pytest.approx(3 * DT) and not again.written(4)
    again.write(4, 4 * DT, None)
    assert again.kind(4) == "none" and again.read(4) is None
    with pytest.raises(FitError, match="another take"):
        FilterLog(7, path, resume=True)
    again.close()
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size - 8)
    with pytest.raises(FitError, match="cut short"):
        FilterLog(6, path, resume=True)
    with pytest.raises(FitError, match="n_frames"):
        FilterLog(-1, tmp_path / "bad.npy")
    # Empty logs smooth to empty tracks.
    assert smooth_track(FilterLog(0), hand).n_frames == 0
    assert SmoothedTrack(3).read(1).kind == "kept"
    with pytest.raises(FitError, match="max_gap_s"):
        SmoothOptions(max_gap_s=-1.0)


def test_refilter_with_full_trust_is_the_causal_filter(hand, glove):
    qs = [_moving_q(hand, i * DT) for i in range(10)]
    _, log, _ = _track(hand, glove, qs, blank=(4, 5))
    again = refilter(log, hand, np.ones((len(qs), hand.nv)))
    for k in range(len(qs)):
        a, b = log.read(k), again.read(k)
        assert a.kind == b.kind
        np.testing.assert_allclose(b.q_ref, a.q_ref, atol=1e-9)
        np.testing.assert_allclose(b.x, a.x, atol=1e-9)
        np.testing.assert_allclose(b.P, a.P, rtol=1e-7, atol=1e-12)
    with pytest.raises(FitError, match=r"\[0, 1\]"):
        refilter(log, hand, np.full((len(qs), hand.nv), 2.0))
    with pytest.raises(FitError, match="shape"):
        refilter(log, hand, np.ones((3, hand.nv)))


def _wrong_ring(hand, glove, qs, stretch, bend_rad):
    """Track ``qs`` with the ring finger's dots of the frames in ``stretch`` put where a
    ring bent ``bend_rad`` more at the PIP would have them (a confidently wrong finger)."""
    tracker = HandTracker(hand, glove)
    log = FilterLog(len(qs))
    causal = np.empty((len(qs), hand.nq))
    ring = DIGITS.index("ring")
    for i, q in enumerate(qs):
        ids, xyz = _dots(tracker.fitter, glove, q)
        if i in stretch:
            wrong = q.copy()
            wrong[hand.q_index("ring_pip")] += bend_rad
            ids_w, xyz_w = _dots(tracker.fitter, glove, wrong)
            keep = digit_of_dots(glove, ids) != ring
            take = digit_of_dots(glove, ids_w) == ring
            ids, xyz = np.r_[ids[keep], ids_w[take]], np.r_[xyz[keep], xyz_w[take]]
        causal[i] = tracker.step(ids, xyz, DT).q
        log.write(i, i * DT, tracker.pop_step())
    return tracker, log, causal


def test_distrusted_digit_frames_are_carried_by_the_good_frames_around(hand, glove):
    """One finger wrong for five frames: smoothing the causal states spreads it over the
    frames around; with those frames' ring measurement distrusted (as an ``uncertain``
    status makes it, dotglove.smoothing) the backward pass carries the good frames into
    them, and the re-fit on the trusted dots keeps it there."""
    qs = [_moving_q(hand, i * DT) for i in range(24)]
    stretch = range(10, 15)
    tracker, log, causal = _wrong_ring(hand, glove, qs, stretch, 0.7)
    j = hand.q_index("ring_pip")
    truth = np.array([q[j] for q in qs])
    frames = list(range(7, 18))

    def err(track):
        return np.abs(np.array([track.read(k).q[j] for k in frames]) - truth[frames])

    assert np.abs(causal[list(stretch), j] - truth[list(stretch)]).min() > 0.3  # it followed
    plain = smooth_track(log, hand, tracker.options)
    w = np.ones((len(qs), hand.nv))
    w[np.ix_(list(stretch), [hand.q_index(n) - 1 for n in DIGIT_JOINTS["ring"]])] = 0.03
    robust = smooth_track(refilter(log, hand, w, tracker.options), hand, tracker.options)
    e_causal, e_plain, e_robust = np.abs(causal[frames, j] - truth[frames]), err(plain), err(robust)
    assert e_robust.mean() < 0.6 * min(e_plain.mean(), e_causal.mean())
    assert e_robust.max() < 0.7 * e_plain.max()
    around = [0, 1, 2, -3, -2, -1]  # the good frames either side: less of the wrong pose
    assert e_robust[around].sum() < 0.5 * e_plain[around].sum()
    # The re-fit of a stretch frame against all its dots would follow the wrong ring back;
    # on the trusted ones (palm and the other fingers) it stays with the smoothed pose.
    fitter = HandFitter(hand, glove)
    k = 12
    ids, xyz = _dots(fitter, glove, qs[k])
    wrong = qs[k].copy()
    wrong[j] += 0.7
    ids_w, xyz_w = _dots(fitter, glove, wrong)
    ring = DIGITS.index("ring")
    keep, take = digit_of_dots(glove, ids) != ring, digit_of_dots(glove, ids_w) == ring
    ids, xyz = np.r_[ids[keep], ids_w[take]], np.r_[xyz[keep], xyz_w[take]]
    trusted = digit_of_dots(glove, ids) != ring
    frame = robust.read(k)
    off = frame.q.copy()
    off[hand.q_index("index_pip")] += math.radians(25.0)  # a trusted finger off: re-fit
    res, refitted = refine_frame(fitter, ids, xyz, replace(frame, q=off), causal[k], None, trusted)
    assert refitted and len(res.model_ids) == len(ids)
    # the ring where the frames around put it (its cavity prior), not nearer the wrong dots
    assert abs(res.q[j] - truth[k]) <= abs(frame.q[j] - truth[k]) + 0.01
    assert abs(res.q[hand.q_index("index_pip")] - qs[k][hand.q_index("index_pip")]) < 0.02
    # Without the mask the wrong ring's dots (as many as a right one's) pull it back.
    res_all, _ = refine_frame(fitter, ids, xyz, replace(frame, q=off), causal[k])
    assert abs(res_all.q[j] - wrong[j]) < 0.05
