"""The camera model after rendering (synth.camera) and the colour that survives it
(identify.colour): determinism, identity when off, white balance from the glove, learned
hue classes, dots through 4:2:0 chroma."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from capture.rig import StereoRig
from identify import ExtractParams, HueClasses, extract_dots, hue_distance_deg, white_balance_gains
from synth import CAMERA_PRESETS, CameraModel, Renderer, RenderOptions, camera_preset, record_to
from synth.errors import RenderError
from synth.motions import motion_q


@pytest.fixture(scope="module")
def frame(hand, glove):
    """One rendered stereo frame of an open hand (module-scoped: rendering is slow)."""
    with Renderer(hand, glove, StereoRig.default(), RenderOptions()) as r:
        return r.render(motion_q("open_palm", 3, hand=hand)[1])


def _recall(dots, f, glove, tol_px=1.5):
    uv = f.uv_left_px[f.visible_left]
    d, k = cKDTree(dots.uv_px).query(uv)
    ok = d < tol_px
    hue_err = hue_distance_deg(dots.hue_deg[k[ok]], glove.hue_deg[f.visible_left][ok])
    return float(ok.mean()), hue_err


# ---------------------------------------------------------------- the camera model


@pytest.mark.parametrize("preset", sorted(CAMERA_PRESETS))
def test_camera_is_deterministic_for_a_seed(frame, preset):
    model = camera_preset(preset, seed=3)
    runs = []
    for _ in range(2):
        with model.stream(0) as s:
            runs.append([s.process(frame.left_bgr, i) for i in range(3)])
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)
    with camera_preset(preset, seed=4).stream(0) as s:
        other = s.process(frame.left_bgr, 0)
    assert not np.array_equal(other, runs[0][0])  # the seed drives the noise
    assert runs[0][0].shape == frame.left_bgr.shape and runs[0][0].dtype == np.uint8


def test_camera_off_leaves_the_image_and_the_take_unchanged(hand, glove, frame, tmp_path):
    off = CameraModel(seed=5, quality=40)
    assert off.is_identity and not CameraModel(exposure=1.1).is_identity
    assert off.stream(0).process(frame.left_bgr, 0) is frame.left_bgr
    q = motion_q("open_palm", 3, hand=hand)[1]
    rig = StereoRig.default()
    with Renderer(hand, glove, rig, RenderOptions(camera=off)) as r:
        again = r.render(q)
    np.testing.assert_array_equal(again.left_bgr, frame.left_bgr)
    path = record_to(tmp_path / "t", "open_palm", 2, progress=False)
    meta = json.loads((path / "take.json").read_text())
    assert "camera" not in meta and "camera" not in meta["options"]


def test_camera_in_render_options_equals_the_camera_after_rendering(hand, glove, frame, tmp_path):
    cam = camera_preset("webcam", seed=2)
    q = motion_q("open_palm", 3, hand=hand)[1]
    with Renderer(hand, glove, StereoRig.default(), RenderOptions(camera=cam)) as r:
        f = r.render(q, frame_index=0)
    np.testing.assert_array_equal(f.left_bgr, cam.stream(0).process(frame.left_bgr, 0))
    np.testing.assert_array_equal(f.right_bgr, cam.stream(1).process(frame.right_bgr, 0))
    path = record_to(
        tmp_path / "w", "open_palm", 2, options=RenderOptions(camera=cam), progress=False
    )
    meta = json.loads((path / "take.json").read_text())
    assert meta["camera"]["name"] == "webcam" and meta["camera"]["quality"] == 75


def test_camera_knobs_do_what_they_say():
    grey = np.full((64, 96, 3), 128, np.uint8)
    cast = CameraModel(wb_gains_rgb=(1.2, 1.0, 0.8)).stream(0).process(grey, 0)
    b, g, r = cast.reshape(-1, 3).mean(axis=0)
    assert r > g > b  # a warm cast
    lin = ((np.array([r, g, b]) / 255 + 0.055) / 1.055) ** 2.4  # back to linear light
    np.testing.assert_allclose(lin / lin[1], [1.2, 1.0, 0.8], rtol=0.02)
    dark = CameraModel(exposure=0.6).stream(0).process(grey, 0)
    assert dark.mean() < 110
    drift = CameraModel(exposure_drift=0.3).stream(0)
    gains = [drift.drift(i) for i in range(300)]
    assert 0.7 <= min(gains) < 0.95 and 1.05 < max(gains) <= 1.3
    # 4:2:0 keeps luma at full resolution and averages chroma over 2x2 pixels
    img = np.full((32, 32, 3), 230, np.uint8)
    img[::2, ::2] = (40, 40, 220)
    sub = CameraModel(chroma="420").stream(0).process(img, 0)
    y = (img @ [0.114, 0.587, 0.299]).round()
    np.testing.assert_allclose(sub @ [0.114, 0.587, 0.299], y, atol=8)
    assert np.ptp(sub[..., 2].astype(int) - sub[..., 0]) < np.ptp(
        img[..., 2].astype(int) - img[..., 0]
    )


def test_camera_validates_its_knobs():
    with pytest.raises(RenderError, match="quality"):
        CameraModel(quality=0)
    with pytest.raises(RenderError, match="codec"):
        CameraModel(codec="mpeg2")
    with pytest.raises(RenderError, match="wb_gains_rgb"):
        CameraModel(wb_gains_rgb=(1.0, 1.0))
    with pytest.raises(RenderError, match="unknown camera preset"):
        camera_preset("potato")
    with pytest.raises(RenderError, match="camera"):
        RenderOptions(camera="webcam")
    with pytest.raises(RenderError, match="uint8"):
        CameraModel(exposure=2.0).stream(0).process(np.zeros((4, 4, 3)), 0)


# ---------------------------------------------------------------- colour that survives


def test_white_balance_recovers_known_gains_from_a_rendered_glove(frame):
    cast = (1.15, 1.0, 0.85)  # linear R, G, B
    img = CameraModel(wb_gains_rgb=cast).stream(0).process(frame.left_bgr, 0)
    base = white_balance_gains(frame.left_bgr)
    np.testing.assert_allclose(base / base[1], 1.0, atol=0.02)  # the render is neutral
    g = white_balance_gains(img)  # B, G, R on 8-bit levels
    # on sRGB levels a linear gain c is about c ** (1 / 2.2)
    expected = (np.array(cast[::-1]) / cast[1]) ** (-1 / 2.2)
    np.testing.assert_allclose(g / g[1], expected, rtol=0.03)
    dots = extract_dots(img)
    np.testing.assert_allclose(dots.wb_gains_bgr, g)
    # no glove in view: no correction
    np.testing.assert_array_equal(white_balance_gains(np.zeros((48, 64, 3), np.uint8)), 1.0)


def test_learned_hue_centres_converge_to_a_shifted_ink_set():
    rng = np.random.default_rng(0)
    printed = np.array(HueClasses().printed_deg)
    shift = rng.uniform(-8.0, 8.0, printed.size)  # the real inks (or camera) differ
    hues = HueClasses()
    np.testing.assert_allclose(hues.to_printed(printed + shift), (printed + shift) % 360)
    for _ in range(60):  # frames of labelled dots
        k = rng.integers(0, printed.size, 300)
        measured = printed[k] + shift[k] + rng.normal(0.0, 3.0, k.size)
        hues.update(measured % 360.0, printed[k])
    err = (hues.centres_deg - (printed + shift) + 180.0) % 360.0 - 180.0
    assert np.abs(err).max() < 1.0
    np.testing.assert_allclose(hues.spreads_deg, 3.0, atol=0.5)
    back = hues.to_printed((printed + shift) % 360.0)
    assert hue_distance_deg(back, printed).max() < 1.0
    probe = rng.uniform(0, 360, 50)
    assert hue_distance_deg(hues.to_measured(hues.to_printed(probe)), probe).max() < 1e-6
    hues.update(np.zeros(0), np.zeros(0))  # an empty frame only decays the evidence
    hues.reset()
    np.testing.assert_allclose(hues.centres_deg, printed % 360)


def test_hue_classes_ignore_wrong_labels_and_stay_bounded():
    hues = HueClasses(max_shift_deg=5.0)
    printed = np.array(hues.printed_deg)
    for _ in range(50):
        hues.update((printed + 40.0) % 360.0, printed)  # far off: wrong labels
    np.testing.assert_allclose(hues.centres_deg, printed % 360)
    for _ in range(50):
        hues.update((printed + 12.0) % 360.0, printed)
    err = (hues.centres_deg - printed + 180.0) % 360.0 - 180.0
    np.testing.assert_allclose(err, 5.0, atol=1e-9)  # clipped at max_shift_deg
    with pytest.raises(ValueError, match="distinct"):
        HueClasses(printed_deg=(0.0, 0.0))


@pytest.mark.parametrize(
    "camera",
    [CameraModel(chroma="420"), CameraModel(codec="jpeg", quality=75, chroma="420")],
    ids=["yuv420", "mjpeg420_q75"],
)
def test_a_420_render_still_gives_dots(frame, glove, camera):
    clean, _ = _recall(extract_dots(frame.left_bgr), frame, glove)
    img = camera.stream(0).process(frame.left_bgr, 0)
    recall, hue_err = _recall(extract_dots(img), frame, glove)
    assert recall > 0.75 and recall > clean - 0.1  # measured: 0.80 and 0.85 at JPEG 75
    assert np.mean(hue_err < 15.0) > 0.9
    # the paper's edge detector loses most of them (what the luma detector is for)
    edges, _ = _recall(extract_dots(img, ExtractParams(detector="edges")), frame, glove)
    if camera.codec == "jpeg":
        assert edges < recall - 0.1


def test_synth_command_takes_a_camera_preset(tmp_path, capsys):
    from dotglove.cli import main

    out = tmp_path / "webcam"
    argv = ["synth", "--motion", "open_palm", "--frames", "2", "--out", str(out), "-q"]
    assert main([*argv, "--camera", "webcam", "--camera-quality", "85"]) == 0
    cam = json.loads((out / "take.json").read_text())["camera"]
    assert cam["name"] == "webcam" and cam["quality"] == 85 and cam["codec"] == "jpeg"
    capsys.readouterr()
    bad = [*argv[:5], "--out", str(tmp_path / "bad"), "--camera", "phone", "--camera-quality", "0"]
    assert main(bad) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dotglove: error:") and "quality" in err[0]


def test_a_coloured_scene_gives_no_dots_off_the_glove(hand, glove):
    """On a cluttered, saturated background the glove-white ring rejects the scene's
    edges (without it they outnumbered the glove's dots) and keeps the glove's dots.
    A false detection is more than 2 px from every dot of the glove: the dots whose
    centre is hidden (at the silhouette) are the glove's, not the scene's edges."""
    q = motion_q("grasp_sequence", 8, hand=hand)[4]
    with Renderer(hand, glove, StereoRig.default(), RenderOptions(background="clutter")) as r:
        f = r.render(q)
    truth = f.uv_left_px[f.visible_left]

    def false_and_found(params):
        dots = extract_dots(f.left_bgr, params)
        d, _ = cKDTree(truth).query(dots.uv_px)
        d_any, _ = cKDTree(f.uv_left_px).query(dots.uv_px)
        return int(np.sum(d_any > 2.0)), int(np.sum(d <= 2.0))

    false_off, found_off = false_and_found(ExtractParams(min_white_ring=0.0))
    false_on, found_on = false_and_found(ExtractParams())
    assert false_off > found_off / 2  # the scene's edges: what the test is about
    assert false_on < 0.15 * found_on and false_on < false_off / 5
    assert found_on >= 0.95 * found_off


def test_the_white_ring_keeps_the_dots_on_a_dark_background(frame, glove):
    off, _ = _recall(extract_dots(frame.left_bgr, ExtractParams(min_white_ring=0.0)), frame, glove)
    on, _ = _recall(extract_dots(frame.left_bgr), frame, glove)
    assert on >= off - 0.005


def test_the_white_ring_keeps_the_dots_of_a_webcam_image(hand, glove):
    """A webcam's chroma (bilinear Bayer, 4:2:0 JPEG) bleeds past a dot's rim: white up
    to s_ring = 45 keeps the dots that white up to s_th = 30 dropped (measured on this
    oblique frame of ``random``: 0.659 without the ring, 0.654 with it, 0.608 at 30)."""
    with Renderer(hand, glove, StereoRig.default(), RenderOptions()) as r:
        f = r.render(motion_q("random", 8, hand=hand)[5])
    img = CAMERA_PRESETS["webcam"].stream(0).process(f.left_bgr, 0)

    def found(params):
        d, _ = cKDTree(extract_dots(img, params).uv_px).query(f.uv_left_px[f.visible_left])
        return float(np.mean(d < 1.5))

    off = found(ExtractParams(min_white_ring=0.0))
    assert found(ExtractParams()) >= off - 0.01
    assert found(ExtractParams(s_ring=30)) < off - 0.03  # white as the glove's s_th


def test_dots_squeezed_together_on_a_webcam_image_are_split(hand, glove):
    """An oblique view squeezes neighbouring dots together and a webcam (bilinear Bayer,
    4:2:0 JPEG) blurs the gap between them: split at the luma saddle, more of the visible
    dots have a detection on their centre (measured on this frame of ``random``: 0.706
    without the split, 0.755 with it) and fewer detections cover two visible dots (27
    -> 23)."""
    with Renderer(hand, glove, StereoRig.default(), RenderOptions()) as r:
        f = r.render(motion_q("random", 8, hand=hand)[5])
    img = CAMERA_PRESETS["webcam"].stream(0).process(f.left_bgr, 0)
    truth = cKDTree(f.uv_left_px[f.visible_left])

    def found_and_merged(params):
        dots = extract_dots(img, params)
        d, _ = cKDTree(dots.uv_px).query(truth.data)
        # visible dot centres inside a detection's disc (of its area)
        inside = truth.query_ball_point(dots.uv_px, np.sqrt(dots.area_px / np.pi))
        return float(np.mean(d < 1.5)), sum(len(c) >= 2 for c in inside)

    found_off, merged_off = found_and_merged(ExtractParams(split_saddle=0.0))
    found_on, merged_on = found_and_merged(ExtractParams())
    assert found_on > found_off + 0.03
    assert merged_on < merged_off
