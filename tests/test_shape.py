"""Other hands: HandShape, the glove stretched onto them and worn, subject files, limits."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from handmodel import (
    DIGITS,
    JOINT_LIMITS,
    SEGMENTS,
    WIDEST_LIMITS_DEG,
    HandDimensions,
    HandModelError,
    HandShape,
    HandSurface,
    Subject,
    SubjectFileError,
    Worn,
    WornShift,
    load_glove,
    load_hand,
    load_subject,
    save_glove,
    save_subject,
    stretch_glove,
    widen_limits,
)
from handmodel.worn import dot_parts

SHAPE = HandShape.from_digit_scale({"thumb": 1.06, "index": 0.93, "little": 1.08})
DIMS = HandDimensions(0.172, 0.079, SHAPE)


@pytest.fixture(scope="module")
def small():
    return load_hand(dims=DIMS)


def test_shape_scales_each_digit_and_moves_joint_centres(hand, small):
    base = HandDimensions(0.172, 0.079)
    plain = load_hand(dims=base).segment_lengths()
    got = small.segment_lengths()
    for link in SEGMENTS:
        factor = {"thumb": 1.06, "index": 0.93, "little": 1.08}.get(link.split("_")[0], 1.0)
        assert got[link] == pytest.approx(plain[link] * factor, rel=1e-9)
    offset = np.zeros(15)
    offset[3:6] = [0.002, -0.003, 0.001]  # index MCP
    moved = load_hand(dims=HandDimensions(0.172, 0.079, HandShape(base_offset_m=tuple(offset))))
    a = moved.placements(moved.rest_q(), ("index_proximal",))["index_proximal"].translation
    b = load_hand(dims=base).placements(moved.rest_q(), ("index_proximal",))
    np.testing.assert_allclose(a - b["index_proximal"].translation, offset[3:6], atol=1e-12)
    assert HandDimensions() == HandDimensions(shape=HandShape())  # the committed hand


@pytest.mark.parametrize(
    ("text", "match"),
    [("thumb", "DIGIT=FACTOR"), ("thumb=x", "DIGIT=FACTOR"), ("toe=1.0", "unknown digits")],
)
def test_digit_scale_errors(text, match):
    with pytest.raises(HandModelError, match=match):
        HandShape.from_digit_scale(HandShape.parse_digit_scale(text))
    with pytest.raises(HandModelError, match="segment_scale must be 15 numbers in"):
        HandShape(segment_scale=(2.0,) * 15)


def test_glove_file_keeps_the_shape(tmp_path, glove):
    worn = stretch_glove(glove, DIMS)
    back = load_glove(save_glove(worn, tmp_path / "g.json"))
    assert back.dims == DIMS
    np.testing.assert_array_equal(back.p_link_m, worn.p_link_m)
    plain = json.loads((tmp_path / "g.json").read_text())
    assert "segment_scale" in plain["hand"]
    default = json.loads(save_glove(glove, tmp_path / "d.json").read_text())
    assert "segment_scale" not in default["hand"]  # files of the parametric hand unchanged


def test_stretching_onto_the_same_hand_changes_nothing(glove):
    same = stretch_glove(glove, glove.dims)
    np.testing.assert_allclose(same.p_rest_m, glove.p_rest_m, atol=1e-8)
    np.testing.assert_allclose(same.p_link_m, glove.p_link_m, atol=1e-8)
    np.testing.assert_array_equal(same.link, glove.link)


def test_stretched_glove_sits_on_the_new_skin_and_scales_with_the_bones(glove, hand, small):
    worn = stretch_glove(glove, DIMS)
    err = HandSurface(DIMS).surface_error(worn.p_rest_m)
    assert np.max(err) < 1e-5
    np.testing.assert_allclose(worn.weights.sum(axis=1), 1.0, atol=1e-6)
    # A dot's place along its phalanx scales with the phalanx.
    L0, L1 = hand.segment_lengths(), small.segment_lengths()
    for link in ("index_middle", "little_proximal", "thumb_metacarpal"):
        sel = (glove.link_names == link) & (glove.p_link_m[:, 1] > 0.002)
        ratio = worn.p_link_m[sel, 1] / glove.p_link_m[sel, 1]
        np.testing.assert_allclose(ratio, L1[link] / L0[link], rtol=1e-6)


def test_worn_shift_keeps_dots_on_the_skin_and_the_fingertips_in_place(glove):
    w = Worn.random(WornShift(along_m=0.003, roll_deg=10.0, palm_m=0.002), np.random.default_rng(3))
    plain, worn = stretch_glove(glove, DIMS), stretch_glove(glove, DIMS, w)
    assert np.max(HandSurface(DIMS).surface_error(worn.p_rest_m)) < 1e-5
    moved = np.linalg.norm(worn.p_rest_m - plain.p_rest_m, axis=1)
    assert np.median(moved) > 0.0005
    parts = dot_parts(HandSurface(DIMS), plain.p_rest_m)
    tube = HandSurface(DIMS).tubes["index"]
    s = tube.local(plain.p_rest_m)[:, 1]
    near_tip = (parts == 1 + DIGITS.index("index")) & (s > tube.s_tip - 0.003)
    root = (parts == 1 + DIGITS.index("index")) & (s < 0.01)
    axial = np.abs(tube.local(worn.p_rest_m)[:, 1] - s)
    assert axial[near_tip].max() < 0.2 * axial[root].mean()  # the sleeve slides at the root
    np.testing.assert_allclose(Worn.from_vector(w.vector()).vector(), w.vector())
    with pytest.raises(HandModelError, match="12 numbers"):
        Worn.from_vector(np.zeros(3))


def test_limits_widen_within_the_documented_bounds_and_never_narrow():
    lo, hi = JOINT_LIMITS["thumb_mcp"]
    got = widen_limits(
        {"thumb_mcp": (lo - math.radians(20), hi), "index_pip": (0.3, 0.5)},
        margin_rad=math.radians(2),
    )
    assert got["thumb_mcp"][0] == pytest.approx(lo - math.radians(22))
    assert got["index_pip"] == JOINT_LIMITS["index_pip"]  # a small range does not narrow
    far = widen_limits({"index_mcp_flex": (-3.0, 3.0)})
    assert far["index_mcp_flex"] == pytest.approx(
        tuple(math.radians(v) for v in WIDEST_LIMITS_DEG["index_mcp_flex"])
    )


def _subject(glove) -> Subject:
    worn = stretch_glove(glove, DIMS)
    limits = dict(JOINT_LIMITS)
    limits["thumb_mcp"] = (-0.3, limits["thumb_mcp"][1])
    return Subject("someone", DIMS, limits, worn, {"report": {"rms_mm": 0.7}})


def test_subject_file_round_trips(tmp_path, glove):
    subject = _subject(glove)
    back = load_subject(save_subject(subject, tmp_path / "s.json"))
    assert back.dims == subject.dims and back.name == "someone"
    assert back.limits == subject.limits
    np.testing.assert_array_equal(back.glove.p_link_m, subject.glove.p_link_m)
    assert back.digest == subject.digest
    hand = back.hand()
    assert hand.lower[hand.joint_names.index("thumb_mcp")] == pytest.approx(-0.3)
    assert back.segment_lengths() == pytest.approx(load_hand(dims=DIMS).segment_lengths())


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.update(version=7), "version 7"),
        (lambda d: d.pop("joint_limits_rad"), "joint_limits_rad is missing"),
        (lambda d: d["joint_limits_rad"].pop("index_dip"), "missing \\['index_dip'\\]"),
        (lambda d: d["hand"].update(length_m="long"), "size or shape"),
        (lambda d: d["segment_lengths_m"].update(index_distal=0.5), "disagree"),
        (lambda d: d["glove"].update(version=0), "its glove"),
    ],
)
def test_broken_subject_files_are_refused(tmp_path, glove, edit, match):
    path = save_subject(_subject(glove), tmp_path / "s.json")
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(SubjectFileError, match=match):
        load_subject(path)
