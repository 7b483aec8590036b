"""Two hands in one rendered view: both gloves drawn into one depth buffer, a truth each;
the contact motions (synth.pairs) really touch and interleave."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from capture.errors import TakeError
from capture.rig import StereoRig
from handmodel import HandSurface, load_glove, load_hand
from synth import (
    CONTACT_MOTIONS,
    Renderer,
    RenderError,
    RenderOptions,
    motion_q,
    skin_dots,
    skin_mesh_vertices,
    two_hands_q,
)


@pytest.fixture(scope="module")
def pair():
    return (load_hand(), load_glove()), (load_hand(side="left"), load_glove(side="left"))


@pytest.fixture(scope="module")
def renderer(pair):
    with Renderer(*pair[0], StereoRig.default(), RenderOptions(), second=pair[1]) as r:
        yield r


def test_both_apart_are_both_seen_each_with_its_truth(pair, renderer):
    glove_r, glove_l = pair[0][1], pair[1][1]
    qr, ql = two_hands_q("grasp_sequence", 3, seed=1)
    f = renderer.render(qr[2], q_second=ql[2], ids=True)
    assert f.second is not None
    n_r = len(glove_r)
    for ids_img, vis_r, vis_l in (
        (f.ids_left, f.visible_left, f.second.visible_left),
        (f.ids_right, f.visible_right, f.second.visible_right),
    ):
        seen = np.unique(ids_img[ids_img >= 0])
        seen_r, seen_l = seen[seen < n_r], seen[seen >= n_r] - n_r
        assert vis_r.sum() > 200 and vis_l.sum() > 200  # both hands in both views
        # Every dot the truth calls visible shows in the id image, for either glove.
        assert np.isin(np.flatnonzero(vis_r), seen_r).mean() > 0.97
        assert np.isin(np.flatnonzero(vis_l), seen_l).mean() > 0.97
    # The truth of each hand is its own skinned glove: the left's dots on the left of the
    # image, the right's on the right (camera x), hands apart.
    assert np.median(f.second.xyz_cam_m[:, 0]) < np.median(f.xyz_cam_m[:, 0]) - 0.1
    assert f.second.xyz_cam_m.shape == (len(glove_l), 3)


def test_a_second_hand_out_of_view_changes_no_pixel(pair, renderer):
    """Same images and truth as the one-hand renderer when the second hand is behind the
    camera: adding a hand does not change how the first is drawn."""
    right, glove_r = pair[0]
    q = motion_q("fist", 1, seed=2)[0]
    away = pair[1][0].configuration(p_world_wrist_m=np.array([0.0, 0.0, -1.0]))
    with Renderer(right, glove_r, StereoRig.default(), RenderOptions()) as one:
        a = one.render(q, ids=True)
    b = renderer.render(q, q_second=away, ids=True)
    np.testing.assert_array_equal(a.left_bgr, b.left_bgr)
    np.testing.assert_array_equal(a.right_bgr, b.right_bgr)
    np.testing.assert_array_equal(a.visible_left, b.visible_left)
    np.testing.assert_array_equal(a.ids_left, b.ids_left)
    assert not b.second.visible_left.any() and not b.second.visible_right.any()


def test_a_hand_in_front_hides_the_other(pair, renderer):
    """One depth buffer: the left hand 8 cm nearer the cameras, over the right, hides it."""
    left = pair[1][0]
    q = motion_q("open_palm", 1, seed=0)[0]
    front_left = q.copy()  # the same angles and orientation, 8 cm nearer, 6 cm across
    front_left[:3] += np.array([0.06, 0.0, -0.08])
    alone = renderer.render(q, q_second=left.configuration(p_world_wrist_m=[0, 0, -1.0]))
    hidden = renderer.render(q, q_second=front_left)
    assert hidden.second.visible_left.sum() > 100
    assert hidden.visible_left.sum() < 0.6 * alone.visible_left.sum()


def test_two_hand_inputs_are_checked(pair, renderer):
    right, glove_r = pair[0]
    q = motion_q("fist", 1, seed=2)[0]
    with pytest.raises(RenderError, match="q_second is needed exactly"):
        renderer.render(q)
    with pytest.raises(RenderError, match="share dot ids"):
        Renderer(right, glove_r, StereoRig.default(), second=(right, glove_r))
    with pytest.raises(RenderError, match="not supported"):
        renderer.render(q, q_second=q, q_right=q)


def test_two_hands_q_places_them_apart_and_moves_them_independently():
    qr, ql = two_hands_q("random", 20, seed=4)
    assert qr.shape == ql.shape == (20, 27)
    gap = qr[:, 0] - ql[:, 0]
    assert gap.min() > 0.05  # the right hand stays to the camera's right
    assert not np.allclose(qr[:, 7:], ql[:, 7:])  # not one motion mirrored


# -- contact motions (synth.pairs) ---------------------------------------------------------
def _gloves_gap_mm(pair, qr, ql) -> float:
    """Nearest distance between the two gloves' dots [mm] (dots lie on the skin, 5 mm
    apart: under 3 mm the surfaces touch)."""
    a, _ = skin_dots(*pair[0], qr)
    b, _ = skin_dots(*pair[1], ql)
    return float(cKDTree(b).query(a)[0].min() * 1e3)


def _palm_normal(hand, q) -> np.ndarray:
    return hand.placements(q)["palm"].rotation[:, 2]  # wrist +z is palmar


@pytest.mark.parametrize("motion", CONTACT_MOTIONS)
def test_contact_motions_render_both_hands_each_with_its_truth(pair, renderer, motion):
    (right, glove_r), (left, glove_l) = pair
    qr, ql = two_hands_q(motion, 45, seed=3)
    assert qr.shape == ql.shape == (45, 27)
    for hand, Q in ((right, qr), (left, ql)):
        assert np.all(Q[:, 7:] >= hand.lower - 1e-9) and np.all(Q[:, 7:] <= hand.upper + 1e-9)
    f = renderer.render(qr[-1], q_second=ql[-1], ids=True)
    # Each hand's truth is its own glove skinned at its own pose.
    np.testing.assert_allclose(f.xyz_cam_m, skin_dots(right, glove_r, qr[-1])[0], atol=1e-9)
    np.testing.assert_allclose(f.second.xyz_cam_m, skin_dots(left, glove_l, ql[-1])[0], atol=1e-9)
    n_r = len(glove_r)
    seen = np.unique(f.ids_left[f.ids_left >= 0])
    vis_r, vis_l = f.visible_left, f.second.visible_left
    assert vis_r.sum() > 100 and vis_l.sum() > 100  # both hands seen, in contact
    assert np.isin(np.flatnonzero(vis_r), seen[seen < n_r]).mean() > 0.97
    assert np.isin(np.flatnonzero(vis_l), seen[seen >= n_r] - n_r).mean() > 0.97
    # Same seed, same motion; another seed, another pair yaw or sway.
    again = two_hands_q(motion, 45, seed=3)
    np.testing.assert_array_equal(again[0], qr)
    assert not np.allclose(two_hands_q(motion, 45, seed=4)[0], qr)


def test_clapping_palms_face_each_other_meet_and_part(pair):
    (right, _), (left, _) = pair
    qr, ql = two_hands_q("clapping", 60, seed=0)  # claps touching at 1.05-1.2 s, 1.85-2.0 s
    gaps = np.array([_gloves_gap_mm(pair, qr[i], ql[i]) for i in range(60)])
    assert gaps[:9].min() > 80  # apart, facing the cameras
    assert gaps[33:36].max() < 3 and gaps[57:60].max() < 3  # palms touching
    assert gaps[44:48].min() > 50  # parted between the claps
    for i in (34, 46):  # palms face each other, touching or not
        assert _palm_normal(right, qr[i]) @ _palm_normal(left, ql[i]) < -0.99
    # The palms touch, not the fingertips: the nearest dots are palm dots.
    assert _palm_normal(right, qr[34]) @ (ql[34, :3] - qr[34, :3]) > 0  # the other is palmar


def test_interlaced_fingers_alternate_and_cross_between_the_others(pair):
    (right, _), (left, _) = pair
    qr, ql = two_hands_q("interlaced", 60, seed=1)
    held = range(40, 60)  # the grip is closed 1.3 s in
    assert max(_gloves_gap_mm(pair, qr[i], ql[i]) for i in held) < 3
    i = 50
    P_r, P_l = right.placements(qr[i]), left.placements(ql[i])
    row = P_r["palm"].rotation[:, 0]  # across the right's fingers (the fingers' row)
    across = _palm_normal(right, qr[i])  # from the right hand's palm to the left's
    mid = 0.5 * (P_r["palm"].translation + P_l["palm"].translation)

    def bases(P):  # middle of each proximal phalanx, along the row
        return {
            f: 0.5 * (P[f"{f}_proximal"].translation + P[f"{f}_middle"].translation) @ row
            for f in ("index", "middle", "ring", "little")
        }

    order = sorted(
        [(x, "R") for x in bases(P_r).values()] + [(x, "L") for x in bases(P_l).values()]
    )
    sides = [s for _, s in order]
    assert all(a != b for a, b in itertools.pairwise(sides))  # R, L, R, L, ...
    # The four fingers of each hand reach across the midplane, between the other's.
    assert np.all((right.tip_positions(qr[i])[1:] - mid) @ across > 0.02)
    assert np.all((left.tip_positions(ql[i])[1:] - mid) @ across < -0.02)
    assert _palm_normal(right, qr[i]) @ _palm_normal(left, ql[i]) < -0.99


def test_pass_hands_meet_and_part(pair):
    qr, ql = two_hands_q("pass", 75, seed=2)
    gaps = np.array([_gloves_gap_mm(pair, qr[i], ql[i]) for i in range(75)])
    assert gaps[:9].min() > 80 and gaps[-3:].min() > 30
    assert gaps[40:48].min() < 5  # the right's fingertips at the left's palm


def test_unknown_two_hand_motion_names_the_choices():
    with pytest.raises(TakeError, match="clapping, interlaced, pass"):
        two_hands_q("juggling", 3)
    with pytest.raises(TakeError, match="fps"):
        two_hands_q("clapping", 3, fps=0)


def _depth_inside_mm(pair, qr, ql) -> np.ndarray:
    """How deep each of the right glove's dots lies inside the left hand's skin [mm]
    (0 outside), by the nearest skin vertex's normal."""
    (right, glove_r), (left, _) = pair
    p, _ = skin_dots(right, glove_r, qr)
    v, n = skin_mesh_vertices(left, HandSurface(left.dims, left.side).mesh(), ql)
    d, k = cKDTree(v).query(p)
    depth = -np.einsum("ij,ij->i", p - v[k], n[k])
    return np.where((depth > 0) & (d < 0.03), depth * 1e3, 0.0)


@pytest.mark.parametrize(
    ("motion", "frame", "max_mm", "max_share"),
    [("clapping", 34, 1.0, 0.01), ("interlaced", 55, 10.0, 0.15), ("pass", 45, 8.0, 0.03)],
)
def test_contact_motions_overlap_the_skins_little(pair, motion, frame, max_mm, max_share):
    """Nothing keeps the skins apart; the overlap the module docstring states, bounded."""
    qr, ql = two_hands_q(motion, 60, seed=0)
    depth = _depth_inside_mm(pair, qr[frame], ql[frame])
    assert depth.max() < max_mm
    assert np.count_nonzero(depth) < max_share * len(depth)
