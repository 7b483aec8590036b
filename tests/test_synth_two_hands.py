"""Two hands in one rendered view: both gloves drawn into one depth buffer, a truth each."""

from __future__ import annotations

import numpy as np
import pytest

from capture.rig import StereoRig
from handmodel import load_glove, load_hand
from synth import Renderer, RenderError, RenderOptions, motion_q, two_hands_q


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
