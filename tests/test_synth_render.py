"""Renderer: truth agrees with the pixels, visibility, determinism, options."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from capture import StereoRig
from handmodel import load_hand
from synth.errors import RenderError
from synth.motions import motion_q
from synth.render import Renderer, RenderOptions, dot_colours_bgr
from synth.skin import skin_dots

DISTORTED = StereoRig.default().with_distortion(
    [-0.25, 0.08, 0.001, -0.001, 0.0], [-0.2, 0.05, 0.0, 0.0, 0.0]
)


@pytest.fixture(scope="module", params=["pinhole", "distorted"])
def renderer(request, hand, glove):
    rig = StereoRig.default() if request.param == "pinhole" else DISTORTED
    with Renderer(hand, glove, rig, RenderOptions(noise_sigma_dn=0.0, shot_noise=0.0)) as r:
        yield r


def _frames(renderer, names=("open_palm", "fist", "wrist_rotation")):
    for name in names:
        q = motion_q(name, 40, hand=renderer.hand)[25]
        yield q, renderer.render(q, ids=True)


def _facing(hand, glove, q, rig, cam):
    p, n = skin_dots(hand, glove, q)
    c = rig.centre_m(cam)
    v = c - p
    return np.sum(n * v, axis=1) / np.linalg.norm(v, axis=1)


def test_truth_projects_onto_rendered_dot_centroids(renderer):
    errors = []
    for _, f in _frames(renderer):
        for cam in ("left", "right"):
            ids, uv = getattr(f, f"ids_{cam}"), getattr(f, f"uv_{cam}_px")
            vis = getattr(f, f"visible_{cam}")
            labels = ids + 1
            index = np.arange(1, len(uv) + 1)
            ones = np.ones_like(labels)
            count = ndimage.sum_labels(ones, labels, index)
            whole = vis & (count >= 20)  # seen whole, not clipped by an occluder
            with np.errstate(invalid="ignore", divide="ignore"):
                cy, cx = np.array(ndimage.center_of_mass(ones, labels, index[whole])).T
            errors.append(np.hypot(cx - uv[whole, 0], cy - uv[whole, 1]))
    e = np.concatenate(errors)
    assert len(e) > 1000
    assert e.mean() < 0.7  # sub-pixel on average
    assert np.median(e) < 0.5


def test_visibility_matches_the_id_buffer(renderer, hand, glove):
    agree_vis, agree_hidden = [], []
    for q, f in _frames(renderer):
        for cam in ("left", "right"):
            ids, uv = getattr(f, f"ids_{cam}"), getattr(f, f"uv_{cam}_px")
            vis = getattr(f, f"visible_{cam}")
            w, h = renderer.rig.image_size
            ui = np.rint(uv).astype(int)
            inside = (ui[:, 0] >= 0) & (ui[:, 0] < w) & (ui[:, 1] >= 0) & (ui[:, 1] < h)
            at = np.full(len(uv), -2)
            at[inside] = ids[ui[inside, 1], ui[inside, 0]]
            seen = at == np.arange(len(uv))
            clear = _facing(hand, glove, q, renderer.rig, cam) > 0.3  # not grazing
            agree_vis.append(seen[vis & clear])
            agree_hidden.append(~seen[~vis & clear & inside])
    v, hdn = np.concatenate(agree_vis), np.concatenate(agree_hidden)
    assert len(v) > 1000 and len(hdn) > 100  # the fist hides many dots that face the camera
    assert v.mean() > 0.97
    assert hdn.mean() > 0.97


def test_dots_have_their_hue(renderer, glove):
    import cv2

    _, f = next(_frames(renderer, ("open_palm",)))
    hsv = cv2.cvtColor(f.left_bgr, cv2.COLOR_BGR2HSV).astype(float)
    nominal = cv2.cvtColor(dot_colours_bgr(glove)[None], cv2.COLOR_BGR2HSV)[0].astype(float)
    ui = np.rint(f.uv_left_px).astype(int)
    sel = np.flatnonzero(f.visible_left)
    got = hsv[ui[sel, 1], ui[sel, 0]]
    dh = np.abs((got[:, 0] - nominal[sel, 0] + 90) % 180 - 90) * 2  # OpenCV hue is deg/2
    assert np.median(dh) < 10.0 and np.mean(dh < 20.0) > 0.9
    glove_px = hsv[(f.ids_left < 0) & (hsv[..., 2] > 150)]
    assert len(glove_px) > 5000 and np.median(glove_px[:, 1]) < 30  # a white glove


def test_same_seed_same_images(hand, glove):
    q = motion_q("random", 3, hand=hand)
    opt = RenderOptions(background="clutter", seed=7)
    with Renderer(hand, glove, StereoRig.default(), opt) as a:
        fa = [a.render(x, frame_index=i) for i, x in enumerate(q)]
    with Renderer(hand, glove, StereoRig.default(), opt) as b:
        fb = [b.render(x, frame_index=i) for i, x in enumerate(q)]
    for x, y in zip(fa, fb, strict=True):
        np.testing.assert_array_equal(x.left_bgr, y.left_bgr)
        np.testing.assert_array_equal(x.right_bgr, y.right_bgr)
    assert not np.array_equal(fa[0].left_bgr, fa[1].left_bgr)  # noise differs per frame
    with Renderer(hand, glove, StereoRig.default(), RenderOptions(seed=8)) as c:
        assert not np.array_equal(c.render(q[0]).left_bgr, fa[0].left_bgr)


def test_options_change_the_image(hand, glove):
    q = motion_q("open_palm", 1, hand=hand)[0]
    quiet = dict(noise_sigma_dn=0.0, shot_noise=0.0, defocus_sigma_px=0.0)
    rig = StereoRig.default()
    with Renderer(hand, glove, rig, RenderOptions(**quiet)) as r:
        base = r.render(q, ids=True)
    with Renderer(hand, glove, rig, RenderOptions(background="grey", **quiet)) as r:
        grey = r.render(q)
    bg = np.all(base.left_bgr < 15, axis=2)
    assert bg.mean() > 0.5 and np.all(grey.left_bgr[bg] == 110)
    np.testing.assert_array_equal(grey.left_bgr[~bg], base.left_bgr[~bg])
    with Renderer(hand, glove, rig, RenderOptions(exposure=0.5, **quiet)) as r:
        dark = r.render(q)
    assert dark.left_bgr[~bg].mean() < 0.85 * base.left_bgr[~bg].mean()
    with Renderer(hand, glove, rig, RenderOptions(dot_radius_m=0.0015, **quiet)) as r:
        small = r.render(q, ids=True)
    ratio = (small.ids_left >= 0).sum() / (base.ids_left >= 0).sum()
    assert 0.25 < ratio < 0.5  # area goes with radius squared: (1.5 / 2.5)^2 = 0.36


def test_motion_blur_smears_moving_dots(hand, glove):
    Q = motion_q("fist", 24, hand=hand)  # closing fast around frame 20
    quiet = dict(noise_sigma_dn=0.0, shot_noise=0.0, defocus_sigma_px=0.0)
    rig = StereoRig.default()
    with Renderer(hand, glove, rig, RenderOptions(**quiet)) as r:
        sharp = r.render(Q[20], q_prev=Q[19])
    opt = RenderOptions(motion_blur_samples=6, shutter_fraction=1.0, **quiet)
    with Renderer(hand, glove, rig, opt) as r:
        blurred = r.render(Q[20], q_prev=Q[19])
    np.testing.assert_array_equal(blurred.xyz_cam_m, sharp.xyz_cam_m)  # truth at q
    lap = [np.abs(np.diff(x.left_bgr.astype(float), axis=1)).mean() for x in (sharp, blurred)]
    assert lap[1] < 0.9 * lap[0]


def test_bad_options_and_inputs(hand, glove):
    with pytest.raises(RenderError, match="background"):
        RenderOptions(background="sky")
    with pytest.raises(RenderError, match="hue_jitter_deg"):
        RenderOptions(hue_jitter_deg=40.0)
    with pytest.raises(RenderError, match="motion_blur_samples"):
        RenderOptions(motion_blur_samples=0)
    other = load_hand(dims=type(hand.dims)(0.17, 0.08))
    with pytest.raises(RenderError, match="glove was made for"):
        Renderer(other, glove, StereoRig.default())
