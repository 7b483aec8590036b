"""Real scenes without the glove: the tracker must stay quiet; real frames behind a render."""

from __future__ import annotations

import numpy as np
import pytest

from capture import StereoRig, check_rig, read_take, write_take
from dotglove.calibration import _dots_of_image
from dotglove.imports import import_take
from dotglove.pipeline import Pipeline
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


@pytest.mark.slow
def test_no_hand_in_the_real_room(room_take):
    counts, dots = _statuses(room_take, range(0, room_take.n_frames, 6))
    assert not any(counts.get(s) for s in HAND_STATUSES), counts
    # the room gives false dot candidates all the time (measured: 274 per image)
    assert np.mean(dots) > 100


def test_no_hand_on_the_stb_fabric(stb_take):
    # the same still frame 5 times: a floral print with ~1500 candidates per image
    counts, dots = _statuses(stb_take, [0] * 5)
    assert not any(counts.get(s) for s in HAND_STATUSES), counts
    assert np.mean(dots) > 1000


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
