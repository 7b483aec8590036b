"""Real scenes without the glove: the tracker must stay quiet; real frames behind a render."""

from __future__ import annotations

import numpy as np
import pytest

from capture import StereoRig, check_rig, read_take, write_take
from dotglove.calibration import _dots_of_image
from dotglove.imports import import_take
from dotglove.pipeline import Pipeline, PipelineOptions
from identify import (
    SCREEN_MIN_HUE_CLASSES,
    ExtractParams,
    extract_dots,
    hue_classes_in_view,
    white_balance_gains,
)
from synth import RenderError, RenderOptions, record

HAND_STATUSES = ("ok", "predicted")


@pytest.fixture(scope="module")
def stb_take(real_data, tmp_path_factory):
    folder = real_data / "stb_b1counting"
    return read_take(
        import_take(
            tmp_path_factory.mktemp("stb") / "take",
            folder / "camera_params.json",
            folder / "BB_left_0.png",
            folder / "BB_right_0.png",
        )
    )


@pytest.fixture(scope="module")
def room_take(real_data, tmp_path_factory):
    folder = real_data / "handpose3d_stereo"
    return read_take(
        import_take(
            tmp_path_factory.mktemp("room") / "take",
            folder / "camera_parameters",
            folder / "media" / "cam0_test.mp4",
            folder / "media" / "cam1_test.mp4",
            unit_m=0.040,
        )
    )


def _statuses(take, frames) -> tuple[dict[str, int], list[float]]:
    pipeline = Pipeline(take.rig, fps=take.fps)
    counts: dict[str, int] = {}
    dots = []
    for k, i in enumerate(frames):
        left, right = take.frame(i)
        res = pipeline.process(left, right, frame=k, time_s=k / take.fps)
        counts[res.status] = counts.get(res.status, 0) + 1
        dots.append(0.5 * (len(res.uv_left_px) + len(res.uv_right_px)))
    return counts, dots


def _unscreened_dots(take, frames) -> float:
    """Mean dot candidates per image of the detector alone (no presence screen)."""
    return float(np.mean([len(extract_dots(im)) for i in frames for im in take.frame(i)]))


def _most_hue_classes(take, frames) -> int:
    return max(
        hue_classes_in_view(im, white_balance_gains(im)) for i in frames for im in take.frame(i)
    )


@pytest.mark.slow
def test_no_hand_in_the_real_room(room_take):
    frames = range(0, room_take.n_frames, 6)
    counts, dots = _statuses(room_take, frames)
    assert not any(counts.get(s) for s in HAND_STATUSES), counts
    # the detector alone finds false dot candidates all the time (measured: 125 per
    # image over 20 frames); the presence screen stops before it (at most 7 hue classes)
    assert _unscreened_dots(room_take, frames[::8]) > 100
    assert _most_hue_classes(room_take, frames) < SCREEN_MIN_HUE_CLASSES
    assert max(dots) == 0


def test_no_hand_on_the_stb_fabric(stb_take):
    # the same still frame 5 times: a floral print with ~1500 candidates per image for
    # the detector alone, 7 hue classes together for the screen (the glove: 10-12)
    counts, dots = _statuses(stb_take, [0] * 5)
    assert not any(counts.get(s) for s in HAND_STATUSES), counts
    assert _unscreened_dots(stb_take, [0]) > 1000
    assert _most_hue_classes(stb_take, [0]) < SCREEN_MIN_HUE_CLASSES
    assert max(dots) == 0


@pytest.mark.slow
def test_a_glove_appearing_from_behind_a_real_scene_is_found_as_without_the_screen(room_take):
    """The hand entering the view: a rendered glove behind the real room, uncovered from
    its right edge to its left over 6 frames; the screened pipeline finds it on the
    same frame as the detector alone does, and finds nothing before the glove shows."""
    take = record("fist", 9, seed=0, options=RenderOptions(seed=0, background="clutter"))
    w, h = take.rig.image_size
    frames = []
    for i in range(take.n_frames):
        gl, gr = take.frame(i)
        xs = np.nonzero(gl.min(axis=2) > 120)[1]
        lo, hi = np.percentile(xs, 1), np.percentile(xs, 99)
        edge = w if i < 2 else max(int(hi - (hi - lo) * (i - 2) / 4), 0)
        pair = []
        for glove, scene in zip((gl, gr), room_take.frame(i), strict=True):
            img = glove.copy()
            img[:, :edge] = scene[:h, :edge]
            pair.append(img)
        frames.append(pair)
    first_ok = {}
    for name, opts in (
        ("screen", PipelineOptions()),
        ("detector alone", PipelineOptions(extract=ExtractParams())),
    ):
        pipeline = Pipeline(take.rig, options=opts, fps=take.fps)
        statuses, dots = [], []
        for i, (left, right) in enumerate(frames):
            res = pipeline.process(left, right, frame=i, time_s=i / take.fps)
            statuses.append(res.status)
            dots.append(len(res.uv_left_px))
        first_ok[name] = statuses.index("ok") if "ok" in statuses else None
        if name == "screen":
            assert dots[:2] == [0, 0]  # the room alone: screened out
    assert first_ok["screen"] is not None and first_ok["screen"] < take.n_frames - 1
    assert first_ok["screen"] == first_ok["detector alone"], first_ok


def test_rig_check_says_the_scene_cannot_tell(stb_take):
    check = check_rig(stb_take, _dots_of_image)
    # measured: 152 matches at 0.39 px, 130 at 0.48 px against decoys: chance
    assert check.verdict == "inconclusive" and check.n_matches > 100
    assert check.chance_matches > 0.5 * check.n_matches
    assert "no better than chance" in check.summary()


def test_real_frames_behind_the_glove(tmp_path):
    rig = StereoRig.default()
    rng = np.random.default_rng(0)
    w, h = rig.image_size
    frames = [tuple(rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in "lr") for _ in "ab"]
    back = write_take(tmp_path / "back", frames, rig, 30.0)
    opt = RenderOptions(
        background="real",
        background_take=str(back),
        noise_sigma_dn=0,
        shot_noise=0,
        defocus_sigma_px=0,
    )
    take = record("open_palm", 3, options=opt, rig=rig)
    for i in range(3):
        left, right = take.frame(i)
        for img, bg in ((left, frames[i % 2][0]), (right, frames[i % 2][1])):
            same = np.all(img == bg, axis=2)
            # the glove covers part of the image; everywhere else, the real frame, exactly
            assert 0.5 < same.mean() < 0.995
    with pytest.raises(RenderError, match="go together"):
        RenderOptions(background="real")
    small = StereoRig(
        rig.K_left, rig.dist_left, rig.K_right, rig.dist_right, rig.R, rig.T, (320, 240)
    )
    with pytest.raises(RenderError, match="px frames"):
        record(
            "open_palm",
            1,
            options=RenderOptions(background="real", background_take=str(back)),
            rig=small,
        )
