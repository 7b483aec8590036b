"""The bare-hand render (``RenderOptions(bare_hand=True)``): the gloved hand's pose and
silhouette in skin, without a dot."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from capture import read_take
from capture.rig import StereoRig
from dotglove.cli import main
from identify import extract_dots
from synth import record
from synth.errors import RenderError
from synth.motions import motion_q
from synth.render import SKIN_TONES, Renderer, RenderOptions

QUIET = dict(noise_sigma_dn=0.0, shot_noise=0.0, defocus_sigma_px=0.0)


@pytest.fixture(scope="module")
def pairs(hand, glove):
    """(gloved, bare) frames of a few poses of two motions, same options otherwise."""
    poses = [motion_q("grasp_sequence", 40, hand=hand, seed=5)[k] for k in (5, 20, 35)]
    poses.append(motion_q("random", 10, hand=hand, seed=5)[7])
    rig = StereoRig.default()
    frames = []
    for bare in (False, True):  # one GL context at a time
        with Renderer(hand, glove, rig, RenderOptions(bare_hand=bare, **QUIET)) as r:
            frames.append([r.render(q, ids=True) for q in poses])
    return list(zip(*frames, strict=True))


def _saturated_off_skin(bgr: np.ndarray) -> np.ndarray:
    """Pixels coloured like a printed dot: saturated, and not of the skin's hue."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV).astype(float)
    skin_hue = cv2.cvtColor(
        (np.array(SKIN_TONES["medium"])[::-1] * 255).astype(np.uint8)[None, None],
        cv2.COLOR_BGR2HSV,
    )[0, 0, 0]
    dh = np.abs((hsv[..., 0] - skin_hue + 90) % 180 - 90) * 2  # OpenCV hue is deg/2
    return (hsv[..., 1] > 100) & (hsv[..., 2] > 40) & (dh > 30)


def test_bare_hand_has_no_dot_pixels(pairs):
    for gloved, bare in pairs:
        for cam in ("left", "right"):
            g, b = getattr(gloved, f"{cam}_bgr"), getattr(bare, f"{cam}_bgr")
            assert _saturated_off_skin(g).sum() > 2000  # the glove's dots are there
            assert _saturated_off_skin(b).sum() == 0
            assert np.all(getattr(bare, f"ids_{cam}") == -1)
        # The dot detector's gates let a few orange skin blobs through; never a glove's worth.
        n_gloved = len(extract_dots(gloved.left_bgr))
        assert n_gloved > 150
        assert len(extract_dots(bare.left_bgr)) < 0.05 * n_gloved


def test_bare_hand_same_silhouette_and_truth(pairs):
    for gloved, bare in pairs:
        for cam in ("left", "right"):
            g, b = getattr(gloved, f"{cam}_bgr"), getattr(bare, f"{cam}_bgr")
            hand_g, hand_b = g.max(axis=2) > 20, b.max(axis=2) > 20
            assert hand_g.sum() > 3000
            np.testing.assert_array_equal(hand_g, hand_b)
            # Off the hand the images are the same bytes (background, same seed).
            np.testing.assert_array_equal(g[~hand_g], b[~hand_g])
            np.testing.assert_array_equal(
                getattr(gloved, f"visible_{cam}"), getattr(bare, f"visible_{cam}")
            )
            np.testing.assert_array_equal(
                getattr(gloved, f"uv_{cam}_px"), getattr(bare, f"uv_{cam}_px")
            )
        np.testing.assert_array_equal(gloved.xyz_cam_m, bare.xyz_cam_m)


def test_bare_hand_is_skin_coloured(pairs, hand, glove):
    _, bare = pairs[0]
    hand_px = bare.left_bgr[bare.left_bgr.max(axis=2) > 20].astype(float)
    b, g, r = hand_px.T
    assert np.mean((r > g) & (g > b)) > 0.99  # a skin tone, not the white glove
    dark = RenderOptions(bare_hand=True, skin_rgb=SKIN_TONES["dark"], **QUIET)
    with Renderer(hand, glove, StereoRig.default(), dark) as r:
        d = r.render(motion_q("grasp_sequence", 40, hand=hand, seed=5)[5]).left_bgr
    assert d[d.max(axis=2) > 20].mean() < 0.75 * hand_px.mean()


def test_bare_hand_options_are_checked():
    with pytest.raises(RenderError, match="bare_hand"):
        RenderOptions(bare_hand=1)
    with pytest.raises(RenderError, match="skin_rgb"):
        RenderOptions(bare_hand=True, skin_rgb=(1.2, 0.5, 0.4))
    with pytest.raises(RenderError, match="skin_rgb"):
        RenderOptions(skin_rgb=(0.5, 0.4))


def test_take_meta_lists_bare_hand_only_when_on():
    gloved = record("pinch", 1, options=RenderOptions(**QUIET))
    bare = record("pinch", 1, options=RenderOptions(bare_hand=True, **QUIET))
    assert "bare_hand" not in gloved.meta["options"]  # older takes keep their bytes
    assert bare.meta["options"]["bare_hand"] is True
    assert bare.meta["options"]["skin_rgb"] == list(SKIN_TONES["medium"])


def test_cli_synth_bare_hand(tmp_path, capsys):
    out = tmp_path / "bare"
    args = ["synth", "--motion", "pinch", "--frames", "2", "--out", str(out), "-q"]
    assert main([*args, "--bare-hand", "--skin-tone", "dark"]) == 0
    take = read_take(out)
    meta = json.loads((out / "take.json").read_text())
    assert meta["options"]["skin_rgb"] == list(SKIN_TONES["dark"])
    left, _ = take.frame(1)
    assert _saturated_off_skin(left).sum() == 0
    assert main([*args[:-2], str(tmp_path / "x"), "-q", "--skin-tone", "dark"]) == 2
    assert "--skin-tone needs --bare-hand" in capsys.readouterr().err
