"""Two hands in one view: both gloves' model graphs at once, one extraction, a track each."""

from __future__ import annotations

import numpy as np
import pytest

from capture.rig import StereoRig
from dotglove.enroll import model_graph_from_glove
from dotglove.evaluate import FrameTruth, true_dot_of_detections
from dotglove.twohands import (
    SIDES,
    ContactEvidence,
    ContactOptions,
    TwoHandPipeline,
    inseparable,
    resolve_contested,
    sparse_labels,
)
from fitting.digits import DIGIT_JOINTS, LINK_DIGIT, DigitReport
from fitting.tracking import facing_cameras, label_by_prediction
from handmodel import DIGITS, DotGloveError, load_glove, load_hand
from identify import (
    Dots3D,
    IdentifyError,
    build_data_graph,
    combine_model_graphs,
    identify,
    locate_pair,
)
from synth import Renderer, RenderOptions, two_hands_q


@pytest.fixture(scope="module")
def hands():
    return {s: (load_hand(side=s), load_glove(side=s)) for s in SIDES}


def _dots(xyz: np.ndarray) -> Dots3D:
    n = len(xyz)
    return Dots3D(
        xyz,
        np.linspace(0.0, 330.0, n),
        xyz[:, :2] * 100,
        xyz[:, :2] * 100 + 1,
        np.arange(n),
        np.arange(n)[::-1].copy(),
    )


def test_combined_model_graph_keeps_each_graph_and_links_none_across(hands):
    g = {s: model_graph_from_glove(hands[s][1]) for s in SIDES}
    both = combine_model_graphs([g["right"], g["left"]])
    n = len(g["right"])
    assert len(both) == n + len(g["left"])
    np.testing.assert_array_equal(both.ids, np.r_[g["right"].ids, g["left"].ids])
    # the two gloves' rest poses overlap in space, yet no edge joins them
    assert not np.any((both.edges[:, 0] < n) & (both.edges[:, 1] >= n))
    np.testing.assert_array_equal(both.edges[: len(g["right"].edges)], g["right"].edges)
    np.testing.assert_array_equal(both.edges[len(g["right"].edges) :] - n, g["left"].edges)
    assert not set(both.component[:n]) & set(both.component[n:])
    with pytest.raises(IdentifyError, match="share dot ids"):
        combine_model_graphs([g["right"], g["right"]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_subgraph_is_the_graph_of_the_subset(seed):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(0.0, 0.08, (120, 3))
    full = build_data_graph(_dots(xyz), 0.02)
    keep = np.flatnonzero(rng.random(120) < 0.6)
    sub = full.subgraph(keep)
    direct = build_data_graph(full.dots.take(keep), 0.02)
    np.testing.assert_array_equal(sub.edges, direct.edges)
    np.testing.assert_allclose(sub.d_m, direct.d_m)
    np.testing.assert_array_equal(sub.indptr, direct.indptr)
    np.testing.assert_array_equal(sub.indices, direct.indices)
    # cutting edges: the same nodes, the kept edges only
    cut = full.with_edges(np.arange(len(full.edges)) % 2 == 0)
    assert len(cut) == len(full) and len(cut.edges) == (len(full.edges) + 1) // 2
    assert cut.degree().sum() == 2 * len(cut.edges)
    assert len(full.subgraph(np.zeros(0, dtype=np.int64))) == 0


def test_a_contested_dot_goes_to_the_nearer_prediction():
    index = {"right": np.array([3, -1, 5, 7]), "left": np.array([-1, 2, 4, 9])}
    dist = {
        "right": np.array([0.001, np.inf, 0.004, 0.002]),
        "left": np.array([np.inf, 0.001, 0.003, 0.002]),
    }
    out, contested = resolve_contested(index, dist)
    np.testing.assert_array_equal(contested, [False, False, True, True])
    np.testing.assert_array_equal(out["right"], [3, -1, -1, 7])  # a tie: the first hand
    np.testing.assert_array_equal(out["left"], [-1, 2, 4, -1])


@pytest.fixture(scope="module", params=[0.16, 0.08], ids=["apart", "touching"])
def tracked(hands, request):
    """Six frames of both hands apart (16 cm between the hand centres) or touching (8 cm)
    through the two-hand pipeline, with their truth."""
    qr, ql = two_hands_q("grasp_sequence", 6, seed=1, apart_m=request.param)
    ids = np.r_[hands["right"][1].ids, hands["left"][1].ids]
    out = []
    for i, (res, f) in enumerate(_track(hands, qr, ql)):
        truth = FrameTruth(
            ids,
            np.r_[f.xyz_cam_m, f.second.xyz_cam_m],
            np.r_[f.visible_left & f.visible_right, f.second.visible_left & f.second.visible_right],
        )
        out.append((res, truth, qr[i], ql[i]))
    return out


def _track(hands, qr: np.ndarray, ql: np.ndarray):
    """Each frame of both hands at ``qr``, ``ql`` rendered and through one two-hand
    pipeline: ``(TwoHandResult, RenderedFrame)`` per frame."""
    rig = StereoRig.default()
    pipe = TwoHandPipeline(rig, hands=hands)
    with Renderer(*hands["right"], rig, RenderOptions(), second=hands["left"]) as r:
        for i in range(len(qr)):
            f = r.render(qr[i], q_second=ql[i], frame_index=i)
            yield pipe.process(f.left_bgr, f.right_bgr, frame=i, time_s=i / 30), f


def test_no_dot_of_one_glove_gets_the_other_gloves_id(hands, tracked):
    """Measured by benchmarks/two_hands_bench.py on the test seeds: cross_hand_share 0
    apart, 0.024 % touching; here at most 0.1 % of the labels."""
    cross = labelled = 0
    for res, truth, _, _ in tracked:
        for s, (_, glove) in hands.items():
            r = res.hands[s]
            lab = r.model_id >= 0
            assert np.isin(r.model_id[lab], glove.ids).all()  # each hand its own ids
            true = true_dot_of_detections(r.dots.xyz_cam_m, truth)
            cross += int(np.count_nonzero(lab & (true >= 0) & ~np.isin(true, glove.ids)))
            labelled += int(lab.sum())
    assert labelled > 6 * 2 * 200
    assert cross <= 0.001 * labelled


def test_both_hands_are_fitted_each_to_its_own_pose(hands, tracked):
    for res, _, q_r, q_l in tracked[1:]:
        for s, q in (("right", q_r), ("left", q_l)):
            r = res.hands[s]
            assert r.status == "ok"
            err = np.linalg.norm(
                hands[s][0].tip_positions(r.q) - hands[s][0].tip_positions(q), axis=1
            )
            assert np.median(err) < 0.003
        # a dot goes to one hand at most: the two hands' labelled dots do not overlap
        own = [
            set(map(tuple, np.round(res.hands[s].dots.xyz_cam_m[res.hands[s].fit_id >= 0], 9)))
            for s in SIDES
        ]
        assert not own[0] & own[1]
        assert (res.owner >= 0).sum() == sum((res.hands[s].fit_id >= 0).sum() for s in SIDES)
    # once both are tracked, one box pair around both hands is searched
    assert tracked[-1][0].rois[0] is not None


# -- hands in contact: inseparable digits reported uncertain ---------------------------------
def _report(status="tracked", sigma=4.3, expected=20):
    return DigitReport(status, sigma, 10, 0, 1.0, expected, 2)


def _evidence(**over):
    n = len(DIGITS)
    base = {
        "reach_mm": np.full(n, 1.0),
        "own": np.full(n, 20),
        "contested": np.zeros(n, dtype=int),
        "cut": np.zeros(n, dtype=int),
        "foreign": np.zeros(n, dtype=int),
    }
    return ContactEvidence(**{**base, **{k: np.asarray(v) for k, v in over.items()}})


def test_a_digit_is_inseparable_only_touching_ambiguous_and_loosely_pinned():
    o = ContactOptions()
    digits = {d: _report() for d in DIGITS}
    # touching, sigma 4.3 mm > 4, but unambiguous: its own dots, none cut or contested
    assert not inseparable(_evidence(), digits, o).any()
    # each sign of ambiguity alone flags: cut edges, contested dots, too few own dots
    np.testing.assert_array_equal(
        inseparable(_evidence(cut=[20, 19, 0, 0, 0]), digits, o), [1, 0, 0, 0, 0]
    )
    np.testing.assert_array_equal(
        inseparable(_evidence(contested=[0, 2, 1, 0, 0]), digits, o), [0, 1, 0, 0, 0]
    )
    np.testing.assert_array_equal(
        inseparable(_evidence(own=[20, 20, 4, 5, 20]), digits, o), [0, 0, 1, 0, 0]
    )
    amb = _evidence(cut=np.full(5, 50), reach_mm=[1.0, 4.9, 5.0, np.inf, 1.0])
    np.testing.assert_array_equal(inseparable(amb, digits, o), [1, 1, 0, 0, 1])
    # a digit the fit pins down (sigma <= 4 mm), or already uncertain, is left as it is
    digits["thumb"] = _report(sigma=3.9)
    digits["little"] = _report(status="uncertain")
    np.testing.assert_array_equal(inseparable(amb, digits, o), [0, 1, 0, 0, 0])
    # near the other hand at all (reach finite) a sigma over 4.5 mm is enough; apart
    # (reach inf) the one-hand status stands
    loose = {d: _report(sigma=s) for d, s in zip(DIGITS, [4.6, 4.4, 9.0, 9.0, 4.6], strict=True)}
    far = _evidence(reach_mm=[30.0, 30.0, 80.0, np.inf, 1.0])
    np.testing.assert_array_equal(inseparable(far, loose, o), [1, 0, 1, 0, 1])


def test_a_digit_held_uncertain_stays_so_while_touching_and_ambiguous():
    o = ContactOptions()
    pinned = {d: _report(sigma=3.6) for d in DIGITS}  # below sigma_mm: alone, not flagged
    amb = _evidence(cut=np.full(5, 50), reach_mm=[1.0, 1.0, 1.0, 30.0, 1.0])
    held = np.array([1, 1, 0, 1, 0], dtype=bool)
    assert not inseparable(amb, pinned, o).any()
    # held and still touching and ambiguous: uncertain whatever the sigma; not touching
    # (ring, 30 mm away) or not held: the fit's status stands
    np.testing.assert_array_equal(inseparable(amb, pinned, o, held), [1, 1, 0, 0, 0])
    # the ambiguity gone (no cut edges), a held digit is tracked again
    assert not inseparable(_evidence(reach_mm=np.full(5, 1.0)), pinned, o, held).any()
    with pytest.raises(DotGloveError, match="held must be"):
        inseparable(amb, pinned, o, np.ones(4, dtype=bool))


@pytest.mark.parametrize(
    ("field", "value"),
    [("reach_mm", -1.0), ("sigma_mm", float("nan")), ("min_cut", 0), ("own_share", 1.5)],
)
def test_contact_options_are_checked(field, value):
    with pytest.raises(DotGloveError, match=f"ContactOptions.{field}"):
        ContactOptions(**{field: value})
    with pytest.raises(DotGloveError, match="contact must be"):
        TwoHandPipeline(StereoRig.default(), contact={"reach_mm": 5.0})


@pytest.fixture(scope="module")
def interlaced(hands):
    """Interlaced fingers through the two-hand pipeline: 0.8 s apart and turning, then
    closing into the grip (closed 1.3 s in), 45 frames."""
    qr, ql = two_hands_q("interlaced", 45, seed=2)
    return [(res, qr[i], ql[i]) for i, (res, _) in enumerate(_track(hands, qr, ql))]


def test_interlaced_hands_are_told_apart_and_inseparable_digits_are_uncertain(hands, interlaced):
    o = ContactOptions()
    flagged, errs = 0, []
    for i, (res, q_r, q_l) in enumerate(interlaced):
        for s, q in (("right", q_r), ("left", q_l)):
            r, c = res.hands[s], res.contact[s]
            assert r.status == "ok"
            if i < 9:  # apart, facing the cameras: no digit near the other hand
                assert np.all(c.reach_mm > 50)
            if i >= 40:  # the fingers interleaved: the other hand within a few mm
                assert c.reach_mm.min() < 3
            # the statuses the pipeline reports already carry the flags
            assert not inseparable(c, r.digits, o).any()
            hand = hands[s][0]
            err = np.linalg.norm(hand.tip_positions(r.q) - hand.tip_positions(q), axis=1)
            tracked = np.array([r.digits[d].status == "tracked" for d in DIGITS])
            # never confidently wrong: a fingertip 10 mm off is not reported tracked
            assert not np.any(tracked & (err > 0.010)), (i, s, err, tracked)
            flagged += int((~tracked).sum())
            errs.append(err)
    assert flagged > 0
    assert np.median(errs) < 0.003


# -- the shared steps done once, and no more than needed -------------------------------------
def test_tracking_labels_and_identification_match_the_unrestricted_ones(hands):
    """The prediction labels each dot as label_by_prediction on every dot does (only the
    dots near a prediction are queried), and eq. (2) names an explained dot with its own
    hand's glove only, an unexplained one as the two gloves' combined graph does."""
    rig = StereoRig.default()
    qr, ql = two_hands_q("grasp_sequence", 4, seed=2, apart_m=0.08)
    pipe = TwoHandPipeline(rig, hands=hands)
    with Renderer(*hands["right"], rig, RenderOptions(), second=hands["left"]) as r:
        frames = [r.render(qr[i], q_second=ql[i], frame_index=i) for i in range(len(qr))]
    for i, f in enumerate(frames[:-1]):
        pipe.process(f.left_bgr, f.right_bgr, frame=i, time_s=i / 30)
    t = (len(frames) - 1) / 30
    preds = pipe._predictions(t)
    right = pipe.hands["right"]
    ex = locate_pair(
        pipe.extract(frames[-1].left_bgr, frames[-1].right_bgr),
        rig,
        right.options.identify.d_th_m,
        None,
        right.hues,
    )
    dots = ex.dots
    index, contested = pipe._track_labels(dots, preds)
    for s, p in pipe.hands.items():
        pred = preds[s][2]
        seen = facing_cameras(pred, p._camera_centres)
        full, _ = label_by_prediction(
            dots.xyz_cam_m, dots.hue_deg, pred, p.glove.hue_deg, seen, p.options.tracking
        )
        mine = np.where(contested, -1, index[s])
        np.testing.assert_array_equal(mine, np.where(contested, -1, full))
        assert (full >= 0).sum() > 200
    owner = np.full(len(dots), -1, dtype=np.int8)
    for k, s in enumerate(SIDES):
        owner[index[s] >= 0] = k
    owner[::7] = -1  # some dots no prediction explains
    labels = pipe._identify(ex.graph, owner, None)
    for k, (_, glove) in enumerate(hands.values()):
        lab = (owner == k) & (labels.model_id >= 0)
        assert lab.sum() > 100 and np.isin(labels.model_id[lab], glove.ids).all()
    free = owner < 0
    both = identify(ex.graph, pipe.model, right.options.identify, nodes=free)
    assert (both.model_id[free] >= 0).sum() > 50
    np.testing.assert_array_equal(labels.model_id[free], both.model_id[free])
    np.testing.assert_array_equal(labels.confidence[free], both.confidence[free])


# -- a finger among the other hand's: held, not fitted to a stray dot ------------------------
def test_sparse_links_of_near_digits_lose_their_far_labels():
    index_distal = int(np.flatnonzero(LINK_DIGIT == 1)[-1])
    index_proximal = int(np.flatnonzero(LINK_DIGIT == 1)[0])
    ring_distal = int(np.flatnonzero(LINK_DIGIT == 3)[-1])
    palm = int(np.flatnonzero(LINK_DIGIT < 0)[0])
    # index: 2 labels on its distal link (one 8 mm off), 5 on its proximal (one 8 mm off);
    # ring: 1 label 8 mm off; the palm: 1 label 8 mm off; 2 dots unlabelled
    link = np.array([index_distal] * 2 + [index_proximal] * 5 + [ring_distal, palm, -1, -1])
    gap = np.array([0.001, 0.008] + [0.001] * 4 + [0.008] + [0.008, 0.008, np.inf, np.inf])
    near = np.ones(len(DIGITS), dtype=bool)
    drop = sparse_labels(link, gap, near, 3, 0.005)
    # only the sparse links' far labels go: the dense proximal link and the palm keep theirs
    np.testing.assert_array_equal(drop, [0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0])
    # a digit away from the other hand keeps every label
    near[3] = False
    np.testing.assert_array_equal(
        sparse_labels(link, gap, near, 3, 0.005), [0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    )
    # min_dots 1 holds nothing; none labelled, nothing to drop
    assert not sparse_labels(link, gap, np.ones(5, bool), 1, 0.005).any()
    assert not sparse_labels(np.full(3, -1), np.full(3, np.inf), near, 3, 0.005).any()


def test_two_hands_decay_the_velocity_of_hidden_joints():
    rig = StereoRig.default()
    tau = lambda pipe: {p.tracker.options.hidden_velocity_tau_s for p in pipe.hands.values()}  # noqa: E731
    assert tau(TwoHandPipeline(rig)) == {ContactOptions().hidden_velocity_tau_s}
    assert tau(TwoHandPipeline(rig, contact=None)) == {None}
    assert tau(TwoHandPipeline(rig, contact=ContactOptions(hidden_velocity_tau_s=None))) == {None}
    with pytest.raises(DotGloveError, match="hidden_velocity_tau_s"):
        ContactOptions(hidden_velocity_tau_s=0.0)
    with pytest.raises(DotGloveError, match="min_link_dots"):
        ContactOptions(min_link_dots=0)


def test_a_held_digit_keeps_its_angles_and_is_uncertain(hands, interlaced):
    """In the interlaced grip (closed 1.3 s in, frame 39) the digits with a link left to
    the prediction (too few labels to fit) are reported uncertain and their joints barely
    move from frame to frame once the grip is closed; before the hands meet nothing is
    held."""
    held_frames = 0
    last: dict = {}
    steps: list = []
    for i, (res, _, _) in enumerate(interlaced):
        if i < 9:
            assert not any(h.any() for h in res.held.values())
        for s, held in res.held.items():
            r = res.hands[s]
            hand = hands[s][0]
            for j in np.flatnonzero(held):
                assert r.digits[DIGITS[j]].status != "tracked"
                held_frames += 1
                qi = [hand.q_index(n) for n in DIGIT_JOINTS[DIGITS[j]]]
                if i > 40 and last.get((s, j)) is not None:
                    steps.append(np.abs(np.degrees(r.q[qi] - last[(s, j)])))
            for j in range(len(DIGITS)):
                qi = [hands[s][0].q_index(n) for n in DIGIT_JOINTS[DIGITS[j]]]
                last[(s, j)] = r.q[qi] if held[j] else None
    assert held_frames > 0
    # a held digit's joints change by a fraction of a degree a frame (its links with
    # enough dots are still fitted, and the grip sways)
    steps = np.concatenate(steps)
    assert steps.size > 20 and np.median(steps) < 0.5 and steps.max() < 10.0, steps.max()
