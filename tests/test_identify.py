"""Tests of the identify package (method.md §2-§5)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
import pytest
from identify_scenes import SimpleRig, dot_patch, project, render_pair, rigid_motion

import identify as idf
from identify.identification import candidate_pairs, log_scores

HUES = np.asarray(idf.PAPER_HUES_DEG)


@dataclass(frozen=True)
class TinyRig:
    """A rig defined in the test, satisfying identify.StereoCameras structurally."""

    K_left: np.ndarray = field(
        default_factory=lambda: np.array([[580.0, 0, 320.0], [0, 582.0, 241.0], [0, 0, 1]])
    )
    dist_left: np.ndarray = field(default_factory=lambda: np.array([-0.08, 0.02, 0, 0, 0]))
    K_right: np.ndarray = field(
        default_factory=lambda: np.array([[585.0, 0, 318.0], [0, 584.0, 238.0], [0, 0, 1]])
    )
    dist_right: np.ndarray = field(default_factory=lambda: np.array([-0.07, 0.015, 0, 0, 0]))
    R: np.ndarray = field(default_factory=lambda: cv2.Rodrigues(np.array([0.01, -0.05, 0.0]))[0])
    T: np.ndarray = field(default_factory=lambda: np.array([-0.06, 0.001, 0.002]))
    image_size: tuple[int, int] = (640, 480)


def _bgr(hue_deg: float) -> tuple[int, int, int]:
    c = cv2.cvtColor(np.uint8([[[round(hue_deg / 2) % 180, 255, 255]]]), cv2.COLOR_HSV2BGR)
    return tuple(int(v) for v in c[0, 0])


def _disc_image(rng: np.random.Generator, n: int = 40):
    img = np.zeros((480, 640, 3), np.uint8)
    cv2.ellipse(img, (320, 240), (260, 190), 0, 0, 360, (255, 255, 255), -1)
    pts = []
    while len(pts) < n:
        u, v = rng.uniform(120, 520), rng.uniform(100, 380)
        if ((u - 320) / 260) ** 2 + ((v - 240) / 190) ** 2 > 0.8:
            continue  # keep every disc well inside the glove
        if any(math.hypot(u - a, v - b) < 14 for a, b, _ in pts):
            continue
        pts.append((u, v, float(HUES[rng.integers(HUES.size)])))
    for u, v, h in pts:
        cv2.circle(
            img, (round(u * 16), round(v * 16)), round(3.5 * 16), _bgr(h), -1, cv2.LINE_AA, 4
        )
    return img, np.array(pts)


def _dots3d(xyz: np.ndarray, hue: np.ndarray, uv: np.ndarray | None = None) -> idf.Dots3D:
    n = len(xyz)
    uv = np.zeros((n, 2)) if uv is None else uv
    return idf.Dots3D(
        xyz_cam_m=xyz,
        hue_deg=hue,
        uv_left_px=uv,
        uv_right_px=uv,
        index_left=np.arange(n),
        index_right=np.arange(n),
    )


@pytest.fixture(scope="module")
def patch():
    """A model patch (11 hues) and a rigidly moved, noisy, partial data copy."""
    rng = np.random.default_rng(7)
    xyz, hue = dot_patch(rng, n=260, curvature_per_m=8.0)
    model = idf.ModelGraph.from_arrays(np.arange(len(xyz)) * 3 + 11, xyz, hue, np.zeros(len(xyz)))
    keep = np.sort(rng.permutation(len(xyz))[: int(0.85 * len(xyz))])
    moved = rigid_motion(xyz[keep], [0.3, -0.2, 1.0], [0.01, -0.02, 0.45])
    moved += rng.normal(scale=0.0003, size=moved.shape)
    hue_d = (hue[keep] + rng.normal(scale=3.0, size=keep.size)) % 360.0
    data = idf.build_data_graph(_dots3d(moved, hue_d))
    truth = model.ids[keep]
    return model, data, truth


# ---------------------------------------------------------------- extraction (§2)


def test_extract_finds_discs_subpixel_and_hue():
    img, pts = _disc_image(np.random.default_rng(0))
    dots = idf.extract_dots(img)
    assert len(dots) == len(pts)
    d = np.linalg.norm(dots.uv_px[:, None] - pts[None, :, :2], axis=2)
    nearest = d.argmin(1)
    assert np.unique(nearest).size == len(pts)
    assert d.min(1).max() < 0.15
    assert idf.hue_distance_deg(dots.hue_deg, pts[nearest, 2]).max() < 3.0
    assert dots.glove_mask.shape == (480, 640) and dots.glove_mask.dtype == bool
    assert dots.glove_mask[240, 320] and not dots.glove_mask[5, 5]
    assert np.all((dots.area_px > 20) & (dots.area_px < 80))


@pytest.mark.parametrize("value", [0, 255])
def test_extract_empty_image_gives_empty_shapes(value):
    dots = idf.extract_dots(np.full((48, 64, 3), value, np.uint8))
    assert dots.uv_px.shape == (0, 2)
    assert dots.hue_deg.shape == (0,) and dots.area_px.shape == (0,)
    assert dots.glove_mask.shape == (48, 64)
    assert dots.uv_px.dtype == np.float64


@pytest.mark.parametrize(
    "image",
    [
        np.zeros((48, 64), np.uint8),
        np.zeros((48, 64, 4), np.uint8),
        np.zeros((48, 64, 3), np.float32),
        np.zeros((0, 0, 3), np.uint8),
        [[1, 2, 3]],
    ],
    ids=["grey", "bgra", "float", "empty", "list"],
)
def test_extract_rejects_bad_images(image):
    with pytest.raises(idf.IdentifyError, match="received"):
        idf.extract_dots(image)


def test_extract_params_validated():
    with pytest.raises(idf.IdentifyError, match="s_th"):
        idf.ExtractParams(s_th=300)


def test_extract_recovers_small_dots_that_the_closing_fills():
    # discs 4 px across: the 3x3 closing of their Canny ring fills them (the paper's map)
    rng = np.random.default_rng(3)
    img = np.zeros((120, 160, 3), np.uint8)
    cv2.rectangle(img, (10, 10), (150, 110), (235, 235, 235), -1)
    pts = [
        (u, v, float(HUES[rng.integers(HUES.size)])) for u in (30, 60, 90, 120) for v in (35, 75)
    ]
    for u, v, h in pts:
        cv2.circle(img, (u * 16, v * 16), round(2.0 * 16), _bgr(h), -1, cv2.LINE_AA, 4)
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    edges = idf.ExtractParams(detector="edges")
    paper = idf.extract_dots(img, idf.ExtractParams(detector="edges", recover_small_dots=False))
    assert len(paper) == 0
    for dots in (idf.extract_dots(img, edges), idf.extract_dots(img)):  # and the luma detector
        assert len(dots) == len(pts)
        d = np.linalg.norm(dots.uv_px[:, None] - np.array(pts)[None, :, :2], axis=2)
        assert np.unique(d.argmin(1)).size == len(pts) and d.min(1).max() < 0.3
        hue_err = idf.hue_distance_deg(dots.hue_deg, np.array(pts)[d.argmin(1), 2])
        assert hue_err.max() < 5.0


def test_extract_glove_box_shortcut_equals_whole_image_closing():
    """The mask built inside the glove's box equals thresholding + closing everything."""
    img, _ = _disc_image(np.random.default_rng(4), n=10)
    img[400:, :40] = (0, 200, 200)  # a second, far-away saturated blob
    p = idf.ExtractParams()
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    _, s, v = cv2.split(hsv)
    full = ((s > p.s_th) & (v > p.v_min_dot)) | (v > p.v_th)
    kernel = np.ones((3, 3), np.uint8)
    full = cv2.morphologyEx(full.astype(np.uint8), cv2.MORPH_CLOSE, kernel, iterations=2)
    np.testing.assert_array_equal(idf.extract_dots(img, p).glove_mask, full.astype(bool))


# ---------------------------------------------------------------- stereo (§3)


def _projected_dots(xyz: np.ndarray, hue: np.ndarray, rig) -> tuple[idf.Dots2D, idf.Dots2D]:
    xyz_r = xyz @ rig.R.T + rig.T
    mask = np.ones((rig.image_size[1], rig.image_size[0]), bool)
    out = []
    for pts, K, dist in ((xyz, rig.K_left, rig.dist_left), (xyz_r, rig.K_right, rig.dist_right)):
        uv = project(pts, K, dist)
        out.append(idf.Dots2D(uv, hue.copy(), np.full(len(uv), 30.0), mask))
    return out[0], out[1]


def test_triangulation_recovers_projected_points():
    rng = np.random.default_rng(3)
    rig = TinyRig()
    xyz = rng.uniform([-0.08, -0.06, 0.3], [0.08, 0.06, 0.6], size=(60, 3))
    hue = HUES[rng.integers(HUES.size, size=60)]
    left, right = _projected_dots(xyz, hue, rig)
    perm = rng.permutation(60)
    right = idf.Dots2D(right.uv_px[perm], right.hue_deg[perm], right.area_px, right.glove_mask)
    dots = idf.match_stereo(left, right, rig)
    assert len(dots) >= 50  # a few may be dropped as ambiguous, never guessed
    np.testing.assert_array_equal(perm[dots.index_right], dots.index_left)
    err = np.linalg.norm(dots.xyz_cam_m - xyz[dots.index_left], axis=1)
    assert err.max() < 1e-4
    xl = idf.stereo.undistort_normalised(left.uv_px, rig.K_left, rig.dist_left)
    xr = idf.stereo.undistort_normalised(right.uv_px[np.argsort(perm)], rig.K_right, rig.dist_right)
    assert np.abs(idf.triangulate(xl, xr, rig.R, rig.T) - xyz).max() < 1e-4


def test_match_stereo_depth_range_and_empty():
    rig = TinyRig()
    xyz = np.array([[0.0, 0.0, 0.5], [0.02, 0.01, 3.0]])
    left, right = _projected_dots(xyz, np.array([0.0, 90.0]), rig)
    dots = idf.match_stereo(left, right, rig)
    assert dots.index_left.tolist() == [0]
    empty = idf.Dots2D(np.zeros((0, 2)), np.zeros(0), np.zeros(0), left.glove_mask)
    d0 = idf.match_stereo(empty, right, rig)
    assert d0.xyz_cam_m.shape == (0, 3) and d0.index_left.shape == (0,)


def test_match_stereo_rejects_size_mismatch():
    rig = TinyRig()
    xyz = np.array([[0.0, 0.0, 0.5]])
    left, right = _projected_dots(xyz, np.array([0.0]), rig)
    small = idf.Dots2D(right.uv_px, right.hue_deg, right.area_px, np.ones((240, 320), bool))
    with pytest.raises(idf.IdentifyError, match="differ in size"):
        idf.match_stereo(left, small, rig)
    with pytest.raises(idf.IdentifyError, match="image_size"):
        idf.match_stereo(left, right, replace(rig, image_size=(1280, 720)))
    with pytest.raises(idf.IdentifyError, match="StereoCameras"):
        idf.match_stereo(left, right, object())


# ---------------------------------------------------------------- graphs (§3, §4)


def test_data_graph_edges_within_dth_and_cut_by_mask():
    # two rows of dots 6 mm apart; the glove mask has a gap between image columns 300..310
    xyz = np.array([[x, 0.0, 0.4] for x in np.arange(-0.03, 0.031, 0.006)])
    uv = np.column_stack([320 + xyz[:, 0] / 0.4 * 600, np.full(len(xyz), 240.0)])
    mask = np.ones((480, 640), bool)
    mask[:, 300:310] = False
    g0 = idf.build_data_graph(_dots3d(xyz, np.zeros(len(xyz))))
    assert np.all(g0.d_m <= 0.020) and len(g0.edges) > 0
    d_all = np.linalg.norm(xyz[:, None] - xyz[None], axis=2)
    assert len(g0.edges) == ((d_all < 0.020).sum() - len(xyz)) // 2
    g = idf.build_data_graph(_dots3d(xyz, np.zeros(len(xyz)), uv), glove_masks=(mask, mask))
    crosses = (uv[g.edges[:, 0], 0] < 300) != (uv[g.edges[:, 1], 0] < 300)
    assert not crosses.any() and 0 < len(g.edges) < len(g0.edges)
    assert g.indptr.shape == (len(xyz) + 1,) and g.indices.size == 2 * len(g.edges)


def test_model_graph_components_have_no_edges_between():
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-0.02, 0.02, size=(80, 3))
    comp = (np.arange(80) % 2).astype(int)
    m = idf.ModelGraph.from_arrays(np.arange(80), xyz, np.zeros(80), comp)
    assert len(m.edges) > 0
    assert np.all(comp[m.edges[:, 0]] == comp[m.edges[:, 1]])
    with pytest.raises(idf.IdentifyError, match="received"):
        idf.ModelGraph.from_arrays(np.arange(3), np.zeros((4, 3)), np.zeros(3), np.zeros(3))
    with pytest.raises(idf.IdentifyError, match="unique"):
        idf.ModelGraph.from_arrays(np.zeros(3), np.zeros((3, 3)), np.zeros(3), np.zeros(3))


# ---------------------------------------------------------------- identification (§5)


def _precision_recall(labels: idf.Labels, truth: np.ndarray) -> tuple[float, float]:
    got = labels.model_id >= 0
    correct = (labels.model_id == truth) & got
    return correct.sum() / max(got.sum(), 1), correct.sum() / len(truth)


def test_known_answer_is_labelled_exactly(patch):
    model, data, truth = patch
    enough = data.degree() >= 3
    for assignment in ("wta", "optimal"):
        params = idf.IdentifyParams(sigma_d_m=0.002, assignment=assignment)
        labels = idf.identify(data, model, params)
        assert labels.model_id.shape == (len(data),)
        np.testing.assert_array_equal(labels.model_id[enough], truth[enough])
        assert np.all(labels.model_id[~enough] == -1)
        assert np.all((labels.confidence >= 0) & (labels.confidence <= 1))
        assert np.all(np.isfinite(labels.log_score[enough]))
        assert labels.confidence[enough].mean() > 0.9


def test_eq1_and_eq2_both_work_and_eq2_is_not_worse(patch):
    model, data, truth = patch
    p1, r1 = _precision_recall(idf.identify(data, model, idf.IdentifyParams(score="eq1")), truth)
    p2, r2 = _precision_recall(
        idf.identify(data, model, idf.IdentifyParams(score="eq2", sigma_d_m=0.002)), truth
    )
    chance = 1.0 / (len(model) / HUES.size)
    assert p1 > 5 * chance
    assert p2 >= p1 and r2 >= r1 and p2 > 0.99


def test_identification_invariant_to_order_of_detections(patch):
    model, data, _ = patch
    rng = np.random.default_rng(5)
    perm = rng.permutation(len(data))
    d = data.dots
    permuted = idf.build_data_graph(_dots3d(d.xyz_cam_m[perm], d.hue_deg[perm]))
    for params in (idf.IdentifyParams(), idf.IdentifyParams(score="eq1")):
        a = idf.identify(data, model, params)
        b = idf.identify(permuted, model, params)
        np.testing.assert_array_equal(b.model_id, a.model_id[perm])
        np.testing.assert_allclose(b.log_score, a.log_score[perm])


def test_log_domain_30_neighbours_do_not_underflow():
    # one data node with 30 neighbours, none of which the model can explain
    rng = np.random.default_rng(2)
    nb = rng.normal(size=(30, 3))
    nb = 0.015 * nb / np.linalg.norm(nb, axis=1, keepdims=True)
    centre = np.array([0.0, 0.0, 0.4])
    xyz = np.vstack([centre, nb + centre])
    hue = np.concatenate([[0.0], np.full(30, 90.0)])
    data = idf.build_data_graph(_dots3d(xyz, hue), d_th_m=0.031)
    assert data.degree()[0] == 30
    m_xyz = np.array([[0, 0, 0], [0.01, 0, 0], [0.5, 0, 0], [0.51, 0, 0]])
    model = idf.ModelGraph.from_arrays(
        np.arange(4), m_xyz, [0.0, 180.0, 0.0, 150.0], np.zeros(4), d_th_m=0.031
    )
    params = idf.IdentifyParams(log_floor=-50.0, d_th_m=0.031, min_neighbours=0)
    pi, pj = candidate_pairs(data, model, params)
    sel = pj == 0
    s = log_scores(data, model, pi[sel], pj[sel], params)
    assert np.all(np.isfinite(s)) and np.allclose(s, -1500.0)
    assert np.all(np.exp(s) == 0.0)  # the linear-domain product would be 0
    labels = idf.identify(data, model, params)
    assert labels.model_id[0] in (0, 2) and np.isfinite(labels.log_score[0])


def test_kernel_matches_naive_formula(patch):
    """The compiled scores equal a direct evaluation of eq. (1)/(2) (with the floor)."""
    model, data, _ = patch
    for score in ("eq1", "eq2"):
        params = idf.IdentifyParams(score=score, sigma_d_m=0.004)
        pi, pj = candidate_pairs(data, model, params)
        pick = np.random.default_rng(0).choice(pi.size, 200, replace=False)
        fast = log_scores(data, model, pi[pick], pj[pick], params)
        cls_m = idf._hue.hue_class(model.hue_deg, HUES)
        cls_d = idf._hue.hue_class(data.hue_deg, HUES)
        sc2 = 2 * params.sigma_c_deg**2
        sd2 = math.inf if score == "eq1" else 2 * params.sigma_d_m**2
        for f, i, j in zip(fast, pi[pick], pj[pick], strict=True):
            s = -(idf.hue_distance_deg(model.hue_deg[i], data.hue_deg[j]) ** 2) / sc2
            mi = model.indices[model.indptr[i] : model.indptr[i + 1]]
            md = model.nbr_d_m[model.indptr[i] : model.indptr[i + 1]]
            for jj, dj in zip(
                data.indices[data.indptr[j] : data.indptr[j + 1]],
                data.nbr_d_m[data.indptr[j] : data.indptr[j + 1]],
                strict=True,
            ):
                best = params.effective_log_floor
                for ii, di in zip(mi, md, strict=True):
                    if cls_m[ii] == cls_d[jj]:
                        c = idf.hue_distance_deg(model.hue_deg[ii], data.hue_deg[jj]) ** 2 / sc2
                        best = max(best, -c - (di - dj) ** 2 / sd2)
                s += best
            assert f == pytest.approx(s, abs=1e-9)


def test_pruned_scores_are_exact_or_provably_far_below_the_best(patch):
    model, data, _ = patch
    for score in ("eq1", "eq2"):
        params = idf.IdentifyParams(score=score, sigma_d_m=0.002, prune_log_margin=6.0)
        pi, pj = candidate_pairs(data, model, params)
        exact = log_scores(data, model, pi, pj, params)
        pruned = log_scores(data, model, pi, pj, params, prune=True)
        best = np.full(len(data), -np.inf)
        np.maximum.at(best, pj, exact)
        kept = np.isfinite(pruned)
        np.testing.assert_allclose(pruned[kept], exact[kept], atol=1e-9)
        np.testing.assert_array_equal(kept, exact >= best[pj] - 6.0)
        with pytest.raises(idf.IdentifyError, match="grouped"):
            log_scores(data, model, pi[::-1], pj[::-1], params, prune=True)


def test_identify_empty_inputs():
    model = idf.ModelGraph.from_arrays(np.arange(2), np.zeros((2, 3)), [0.0, 30.0], [0, 0])
    data = idf.build_data_graph(idf.Dots3D.empty())
    labels = idf.identify(data, model)
    assert labels.model_id.shape == (0,) and labels.confidence.shape == (0,)


def test_identify_params_validated():
    with pytest.raises(idf.IdentifyError, match="eq1"):
        idf.IdentifyParams(score="eq3")
    with pytest.raises(idf.IdentifyError, match="sigma_d_m"):
        idf.IdentifyParams(sigma_d_m=0.0)


# ---------------------------------------------------------------- whole stage


@pytest.fixture(scope="module")
def rendered():
    rng = np.random.default_rng(11)
    xyz, hue = dot_patch(rng, n=250)
    rig = SimpleRig()
    pose = rigid_motion(xyz, [0.15, -0.1, 0.3], [0.0, 0.0, 0.42])
    left, right, uv_l, _ = render_pair(pose, hue, rig)
    return rig, xyz, hue, pose, left, right, uv_l


def test_identify_stereo_pair_end_to_end(rendered):
    rig, xyz, hue, pose, left, right, uv_l = rendered
    model = idf.ModelGraph.from_arrays(np.arange(len(xyz)), xyz, hue, np.zeros(len(xyz)))
    found = idf.identify_stereo_pair(left, right, rig, model, idf.IdentifyParams.recommended())
    dots = found.dots
    labels = found.labels
    ms = found.ms
    assert set(ms) == set(idf.STAGES)
    assert len(dots) > 0.85 * len(xyz)
    truth = np.linalg.norm(dots.uv_left_px[:, None] - uv_l[None], axis=2).argmin(1)
    assert np.median(np.linalg.norm(dots.xyz_cam_m - pose[truth], axis=1)) < 0.0005
    prec, rec = _precision_recall(labels, truth)
    assert prec > 0.99 and rec > 0.9


def test_enrollment_then_identification(rendered):
    rig, _, hue, pose, left, right, _ = rendered
    model = idf.enroll_model_graph([(left, right), (left, right)], rig)
    assert set(np.unique(model.component)) == {0, 1}
    assert np.all(model.component[model.edges[:, 0]] == model.component[model.edges[:, 1]])
    moved = rigid_motion(pose - [0, 0, 0.42], [-0.2, 0.15, -0.5], [0.01, 0.0, 0.45])
    l2, r2, _, _ = render_pair(moved, hue, rig)
    found = idf.identify_stereo_pair(l2, r2, rig, model, idf.IdentifyParams.recommended())
    dots = found.dots
    labels = found.labels
    # both components hold the same dots: a label is right if its enrolled position
    # maps (rigidly) to the detection; check via the enrolled dots' 3-D distances
    got = labels.model_id >= 0
    assert got.mean() > 0.8
    enrolled = model.xyz_m[labels.model_id[got]]
    # distances between labelled dots are preserved when labels are right
    a, b = np.triu_indices(got.sum(), 1)
    d_data = np.linalg.norm(dots.xyz_cam_m[got][a] - dots.xyz_cam_m[got][b], axis=1)
    d_model = np.linalg.norm(enrolled[a] - enrolled[b], axis=1)
    assert np.median(np.abs(d_data - d_model)) < 0.001


def test_whole_stage_bad_inputs(rendered):
    rig, xyz, hue, _, left, right, _ = rendered
    model = idf.ModelGraph.from_arrays(np.arange(len(xyz)), xyz, hue, np.zeros(len(xyz)))
    with pytest.raises(idf.IdentifyError, match="differ in shape"):
        idf.identify_stereo_pair(left, right[:240], rig, model)
    with pytest.raises(idf.IdentifyError, match="grey-scale"):
        idf.identify_stereo_pair(left, cv2.cvtColor(right, cv2.COLOR_BGR2GRAY), rig, model)
    with pytest.raises(idf.IdentifyError, match="image_size"):
        idf.identify_stereo_pair(left, right, replace(rig, image_size=(320, 240)), model)
    black = np.zeros_like(left)
    found = idf.identify_stereo_pair(black, black, rig, model)
    dots = found.dots
    graph = found.graph
    labels = found.labels
    assert dots.xyz_cam_m.shape == (0, 3) and graph.edges.shape == (0, 2)
    assert labels.model_id.shape == (0,)


def test_identical_left_and_right_images_do_not_crash(rendered):
    # zero disparity: the rays are parallel, the triangulation is singular
    _, _, _, _, left, _, _ = rendered
    base = TinyRig()
    rig = replace(
        base, K_right=base.K_left, dist_left=np.zeros(5), dist_right=np.zeros(5), R=np.eye(3)
    )
    model = idf.ModelGraph.from_arrays(np.arange(3), np.eye(3) * 0.01, [0.0, 30.0, 90.0], [0, 0, 0])
    found = idf.identify_stereo_pair(left, left.copy(), rig, model)
    dots = found.dots
    labels = found.labels
    assert np.all(np.isfinite(dots.xyz_cam_m)) and len(labels) == len(dots)


def _brute_candidates(lines, xr, hue_l, hue_r, f_right, band_px, gate_deg):
    """Every (l, r) pair tested, in index order: what stereo_candidates must return."""
    e = np.abs(lines[:, :1] * xr[:, 0] + lines[:, 1:2] * xr[:, 1] + lines[:, 2:3])
    d = np.abs(hue_l[:, None] - hue_r[None]) % 360.0
    d = np.minimum(d, 360.0 - d)
    il, ir = np.nonzero((e <= band_px / f_right) & (d <= gate_deg))
    return il, ir, e[il, ir] * f_right, d[il, ir]


@pytest.mark.parametrize("seed", range(6))
def test_stereo_candidates_window_is_all_pairs(seed):
    """The bisection window finds exactly the pairs of testing every right dot: rectified
    (horizontal), tilted and steep lines, many and few dots, duplicates, no dots."""
    from identify._kernels import stereo_candidates

    rng = np.random.default_rng(seed)
    nl, nr = (2000, 1800) if seed % 2 else (int(rng.integers(0, 8)), int(rng.integers(0, 8)))
    xr = rng.uniform(-0.5, 0.5, (nr, 2))
    if nr > 3:
        xr[1] = xr[0]  # equal coordinates: ties in the sort
    angle = {0: 0.0, 1: 0.0, 2: 0.4, 3: 1.2, 4: math.pi / 2, 5: rng.uniform(0, math.pi)}[seed]
    theta = angle + rng.normal(0.0, 0.01, nl) * (seed not in (0, 1))
    lines = np.column_stack([-np.sin(theta), np.cos(theta), rng.uniform(-0.5, 0.5, nl)])
    hue_l, hue_r = rng.uniform(0, 360, nl), rng.uniform(0, 360, nr)
    args = (lines, xr, hue_l, hue_r, 800.0, 1.5, 30.0)
    got, want = stereo_candidates(*args), _brute_candidates(*args)
    assert len(got[0]) == len(want[0])
    if seed % 2:
        assert len(got[0]) > 100
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
