"""Looking where the hand is: extraction inside a region, identification of a subset,
the predicted hand's boxes, the two-stage pipeline and the 720p rig (issue 19)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from capture import RigError, StereoRig
from dotglove.desync import DesyncOptions
from dotglove.focus import (
    FocusOptions,
    hand_boxes,
    identify_nodes,
    project,
    unexplained_dots,
    white_outside,
)
from dotglove.pipeline import Pipeline, PipelineOptions, model_graph_from_glove
from dotglove.stages import Prefetch
from fitting.tracking import predict_dots
from handmodel import DotGloveError
from identify import (
    SCREEN_MIN_HUE_CLASSES,
    ExtractParams,
    IdentifyError,
    IdentifyParams,
    build_data_graph,
    extract_dots,
    hue_classes_in_view,
    identify,
    match_stereo,
)
from synth import record


@pytest.fixture(scope="module")
def take():
    return record("random", 8, seed=7)


def _inside(uv: np.ndarray, roi) -> np.ndarray:
    x0, y0, x1, y1 = roi
    return (
        (uv[:, 0] >= x0 - 0.5)
        & (uv[:, 0] < x1 - 0.5)
        & (uv[:, 1] >= y0 - 0.5)
        & (uv[:, 1] < y1 - 0.5)
    )


def _same(full, part, roi) -> None:
    keep = _inside(full.uv_px, roi)
    assert len(part) == int(keep.sum())
    np.testing.assert_allclose(part.uv_px, full.uv_px[keep], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(part.hue_deg, full.hue_deg[keep])
    np.testing.assert_array_equal(part.area_px, full.area_px[keep])


@pytest.mark.parametrize("frame", [0, 5])
def test_region_around_the_glove_gives_the_whole_image_dots(take, frame):
    left, _ = take.frame(frame)
    full = extract_dots(left)
    assert len(full) > 100
    x, y, w, h = cv2.boundingRect(full.glove_mask.astype(np.uint8))
    roi = (x - 3, y - 3, x + w + 3, y + h + 3)
    part = extract_dots(left, roi=roi)
    assert len(part) == len(full)
    _same(full, part, roi)
    np.testing.assert_array_equal(part.wb_gains_bgr, full.wb_gains_bgr)
    # the mask is the whole image's inside the region
    x0, y0, x1, y1 = roi
    np.testing.assert_array_equal(part.glove_mask[y0:y1, x0:x1], full.glove_mask[y0:y1, x0:x1])


@pytest.mark.parametrize("detector", ["luma", "edges"])
def test_region_cutting_the_glove_gives_the_same_dots_inside(take, detector):
    """A box through the hand: the same dots inside it (white balance fixed, and no
    silhouette rule, whose median dot area is the region's)."""
    left, _ = take.frame(3)
    p = ExtractParams(detector=detector, white_balance=False, cut_area_frac=0.0)
    full = extract_dots(left, p)
    x, y, w, h = cv2.boundingRect(full.glove_mask.astype(np.uint8))
    for roi in ((x + w // 3, y + h // 4, x + w, y + 3 * h // 4), (0, 0, x + w // 2, y + h // 2)):
        part = extract_dots(left, p, roi=roi)
        assert 20 < len(part) < len(full)
        _same(full, part, roi)


def test_region_is_checked(take):
    left, _ = take.frame(0)
    with pytest.raises(IdentifyError, match="does not overlap"):
        extract_dots(left, roi=(700, 0, 800, 10))
    with pytest.raises(IdentifyError, match="roi must be"):
        extract_dots(left, roi=(1, 2, 3))
    # a region off the glove: nothing, and an all-zero mask of the image's size
    empty = extract_dots(left, roi=(0, 0, 8, 8))
    assert len(empty) == 0 and empty.uv_px.shape == (0, 2)
    assert empty.glove_mask.shape == left.shape[:2]


def test_identifying_a_subset(take, glove):
    model = model_graph_from_glove(glove)
    params = IdentifyParams.recommended()
    left, right = take.frame(0)
    dots = match_stereo(extract_dots(left), extract_dots(right), take.rig)
    graph = build_data_graph(dots, params.d_th_m)
    every = identify(graph, model, params)
    all_nodes = identify(graph, model, params, nodes=np.ones(len(dots), dtype=bool))
    np.testing.assert_array_equal(all_nodes.model_id, every.model_id)
    none = identify(graph, model, params, nodes=np.zeros(len(dots), dtype=bool))
    assert np.all(none.model_id == -1) and np.all(none.confidence == 0)
    half = np.arange(len(dots)) % 2 == 0
    some = identify(graph, model, params, nodes=half)
    assert np.all(some.model_id[~half] == -1)
    assert np.count_nonzero(some.model_id[half] >= 0) > 0.5 * half.sum()
    with pytest.raises(IdentifyError, match="nodes must be"):
        identify(graph, model, params, nodes=half[:-1])


def test_identify_nodes_samples_every_explained_dot_in_turn():
    explained = np.array([True, False, True, True, True, False, True, True, True])
    seen = np.zeros(explained.size, dtype=bool)
    for frame in range(10, 14):
        nodes = identify_nodes(explained, frame, 4)
        assert np.all(nodes[~explained])
        assert 1 <= np.count_nonzero(nodes & explained) <= 2
        seen |= nodes
    assert seen.all()
    assert identify_nodes(np.zeros(0, dtype=bool), 3, 4).shape == (0,)


def test_hand_boxes_hold_the_true_dots(take, hand, glove):
    rig = take.rig
    cams = (rig.camera("left"), rig.camera("right"))
    q = take.truth.q[2]
    boxes = hand_boxes(predict_dots(hand, glove, q), cams, rig.image_size, FocusOptions())
    for box, uv, vis in (
        (boxes[0], take.truth.uv_left_px[2], take.truth.visible_left[2]),
        (boxes[1], take.truth.uv_right_px[2], take.truth.visible_right[2]),
    ):
        assert box is not None
        assert np.all(_inside(uv[vis], box))
        w, h = rig.image_size
        assert (box[2] - box[0]) * (box[3] - box[1]) < 0.8 * w * h
    # behind the camera: search the whole image
    far = predict_dots(hand, glove, q)
    behind = type(far)(far.xyz_cam_m * np.array([1, 1, -1]), far.normal_cam, far.sigma_m)
    assert hand_boxes(behind, cams, rig.image_size, FocusOptions()) == (None, None)
    with pytest.raises(DotGloveError, match="full_every"):
        FocusOptions(full_every=0)


def test_tracked_frames_search_boxes_and_identify_fewer_dots(take, hand, glove):
    pipeline = Pipeline(take.rig, hand=hand, glove=glove)
    results = [pipeline.process(*take.frame(i), frame=i, time_s=i / take.fps) for i in range(8)]
    assert all(r.status == "ok" for r in results)
    assert results[0].rois == (None, None) and results[0].identified.all()
    assert all(r.rois[0] is not None and r.rois[1] is not None for r in results[2:])
    assert all(r.identified.mean() < 0.7 for r in results[2:])
    # the pipeline without focus: the same labels nearly, the same poses within 1 mm
    plain = Pipeline(
        take.rig,
        hand=hand,
        glove=glove,
        options=PipelineOptions(focus=FocusOptions(roi=False, identify_subset=False)),
    )
    for i, r in enumerate(results):
        p = plain.process(*take.frame(i), frame=i, time_s=i / take.fps)
        tips = np.linalg.norm(hand.tip_positions(p.q) - hand.tip_positions(r.q), axis=1)
        assert np.median(tips) < 1e-3
        assert np.count_nonzero(r.model_id >= 0) >= 0.97 * np.count_nonzero(p.model_id >= 0)


def test_two_stage_pipeline_matches_one_thread(take, hand, glove):
    def run(two_stage: bool, threads: int) -> list:
        options = PipelineOptions(extract_threads=threads)
        pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options)
        out = []
        with Prefetch(pipeline, take.frame, take.fps, take.n_frames, two_stage) as frames:
            for i in range(take.n_frames):
                _, _, extracted = frames.get(i)
                out.append(pipeline.process_extracted(extracted, frame=i, time_s=i / take.fps))
        pipeline.close()
        return out

    one = run(False, 1)
    for two in (run(True, 1), run(True, 2)):
        # the same dots; hues mapped by classes one frame older, boxes a frame further
        for a, b in zip(one, two, strict=True):
            assert a.status == b.status == "ok"
            assert abs(len(a.dots) - len(b.dots)) <= 0.02 * len(a.dots)
            tips = np.linalg.norm(hand.tip_positions(a.q) - hand.tip_positions(b.q), axis=1)
            assert tips.max() < 5e-4
            ids_a, ids_b = a.model_id[a.model_id >= 0], b.model_id[b.model_id >= 0]
            assert np.isin(ids_a, ids_b).mean() > 0.97


def test_prefetch_passes_read_errors_on(take, hand, glove):
    pipeline = Pipeline(take.rig, hand=hand, glove=glove)

    def read(i: int):
        if i == 1:
            raise DotGloveError("frame 1 is broken")
        return take.frame(i)

    with Prefetch(pipeline, read, take.fps, 3) as frames:
        frames.get(0)
        with pytest.raises(DotGloveError, match="frame 1"):
            frames.get(1)
        assert frames.get(2)[2].left.uv_px.shape[1] == 2


def test_projection_matches_opencv(take, hand, glove):
    rig = take.rig.with_distortion(
        np.array([-0.2, 0.05, 0.001, -0.001, 0.0]), np.array([0.1, -0.02, 0.0, 0.0, 0.0])
    )
    xyz = predict_dots(hand, glove, take.truth.q[0]).xyz_cam_m
    for r in (take.rig, rig):
        for K, dist, R, t in (r.camera("left"), r.camera("right")):
            uv, z = project(xyz, (K, dist, R, t))
            want = cv2.projectPoints(xyz, cv2.Rodrigues(np.asarray(R, float))[0], t, K, dist)[0]
            np.testing.assert_allclose(uv, want.reshape(-1, 2), atol=1e-9)
            np.testing.assert_allclose(z, (xyz @ np.asarray(R).T + np.ravel(t))[:, 2])
    uv, z = project(np.zeros((0, 3)), rig.camera("left"))
    assert uv.shape == (0, 2) and z.shape == (0,)


def test_unexplained_dots_count_detections_off_the_hand(take, hand, glove):
    rig = take.rig
    cams = (rig.camera("left"), rig.camera("right"))
    xyz = predict_dots(hand, glove, take.truth.q[3]).xyz_cam_m
    tr = take.truth
    left, right = tr.uv_left_px[3][tr.visible_left[3]], tr.uv_right_px[3][tr.visible_right[3]]
    assert unexplained_dots(xyz, (left, right), cams, 6.0) == (0, 0)
    # a second glove 200 px to the side of the first, in the right image only
    both = np.concatenate([right, right + np.array([200.0, 0.0])])
    far, n = unexplained_dots(xyz, (left, both), cams, 6.0)
    assert n == len(both) and len(right) * 0.9 <= far <= len(right)
    assert unexplained_dots(xyz, (np.zeros((0, 2)), np.zeros((0, 2))), cams, 6.0) == (0, 0)
    assert unexplained_dots(np.zeros((0, 3)), (left, right), cams, 6.0) == (0, 0)


def test_white_outside_the_box():
    img = np.zeros((120, 160, 3), np.uint8)
    assert white_outside(img, (0, 0, 160, 120), 160) == 0.0  # nothing white
    img[20:60, 20:60] = 250
    assert white_outside(img, (10, 10, 70, 70), 160) == 0.0
    assert white_outside(img, (100, 100, 160, 120), 160) == 1.0
    assert white_outside(img, (20, 20, 40, 60), 160) == pytest.approx(0.5)
    img[20:60, 20:60, 1] = 100  # not every channel is bright: not glove-white
    assert white_outside(img, (100, 100, 160, 120), 160) == 0.0


def test_a_second_glove_beside_the_box_makes_a_whole_search(take, hand, glove):
    pipeline = Pipeline(take.rig, hand=hand, glove=glove)
    for i in range(3):
        res = pipeline.process(*take.frame(i), frame=i, time_s=i / take.fps)
    assert res.rois[0] is not None
    boxes = pipeline.regions(3 / take.fps)
    left, right = take.frame(3)
    assert pipeline.extract(left, right, boxes).rois == boxes
    # the same glove 200 px to the left, pasted beside the first
    shifted = np.zeros_like(right)
    shifted[:, :-200] = right[:, 200:]
    right2 = np.maximum(right, shifted)
    assert pipeline.extract(left, right2, boxes).rois == (None, None)


def test_two_stage_pipeline_with_delay_compensation(take, hand, glove):
    # the right shift needs the track: stage 1 then only extracts, stage 2 matches
    options = PipelineOptions(desync=DesyncOptions(mode="fixed", right_delay_s=0.0))
    pipeline = Pipeline(take.rig, hand=hand, glove=glove, options=options)
    with Prefetch(pipeline, take.frame, take.fps, take.n_frames) as frames:
        for i in range(take.n_frames):
            _, _, extracted = frames.get(i)
            assert not extracted.located
            res = pipeline.process_extracted(extracted, frame=i, time_s=i / take.fps)
            assert res.status == "ok"


def test_720p_rig_keeps_the_vertical_field_of_view():
    vga, hd = StereoRig.default(), StereoRig.default((1280, 720))
    assert hd.image_size == (1280, 720)
    assert hd.K_left[1, 1] == pytest.approx(1.5 * vga.K_left[1, 1])
    vfov = [2 * np.arctan(0.5 * r.image_size[1] / r.K_left[1, 1]) for r in (vga, hd)]
    assert vfov[0] == pytest.approx(vfov[1])
    np.testing.assert_array_equal(StereoRig.default().K_left, vga.K_left)
    with pytest.raises(RigError, match="image_size"):
        StereoRig.default((0, 720))


def test_presence_screen_passes_the_glove_and_changes_none_of_its_dots(take):
    """A rendered glove passes the screen with room to spare, and a screened whole-image
    extraction gives the detector's dots bit for bit."""
    screened = ExtractParams(min_hue_classes=SCREEN_MIN_HUE_CLASSES)
    for frame in (0, 4, 7):
        for img in take.frame(frame):
            plain = extract_dots(img)
            gains = plain.wb_gains_bgr
            assert hue_classes_in_view(img, gains) >= SCREEN_MIN_HUE_CLASSES + 2
            _same(plain, extract_dots(img, screened), (0, 0, img.shape[1], img.shape[0]))
    # the glove alone on black passes; the glove's box shifted and cut to a strip of a
    # few dot rows still passes (a hand entering the view), grey-scale does not
    left, _ = take.frame(0)
    dots = extract_dots(left)
    x, y, w, h = cv2.boundingRect(dots.glove_mask.astype(np.uint8))
    blank = np.zeros_like(left)
    blank[y : y + h, x : x + w] = left[y : y + h, x : x + w]
    assert hue_classes_in_view(blank, dots.wb_gains_bgr) >= SCREEN_MIN_HUE_CLASSES
    grey = cv2.cvtColor(cv2.cvtColor(blank, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    assert hue_classes_in_view(grey, dots.wb_gains_bgr) == 0
    assert len(extract_dots(grey, screened)) == 0


def test_presence_screen_degenerate_images():
    black = np.zeros((480, 640, 3), np.uint8)
    white = np.full((480, 640, 3), 235, np.uint8)
    screened = ExtractParams(min_hue_classes=SCREEN_MIN_HUE_CLASSES)
    for img in (black, white):
        assert hue_classes_in_view(img, np.ones(3)) == 0
        dots = extract_dots(img, screened)
        assert len(dots) == 0 and dots.uv_px.shape == (0, 2)
        assert dots.glove_mask.shape == (480, 640) and not dots.glove_mask.any()
    # too small to screen: never skipped
    assert hue_classes_in_view(np.zeros((40, 60, 3), np.uint8), np.ones(3)) == 12
    with pytest.raises(IdentifyError, match="min_hue_classes"):
        ExtractParams(min_hue_classes=13)
    with pytest.raises(IdentifyError, match="uint8"):
        hue_classes_in_view(black.astype(np.float32), np.ones(3))
    with pytest.raises(IdentifyError, match="gains_bgr"):
        hue_classes_in_view(black, np.ones(2))
