"""Result files round-trip: poses.jsonl (with torn lines and resume), NPZ, C3D, BVH."""

from __future__ import annotations

import ezc3d
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from dotglove.exports import export_bvh, export_c3d, export_npz, read_bvh
from dotglove.formats import PoseRecord, PosesWriter, ResultFileError, read_poses


def random_q(hand, rng):
    R = pin.Quaternion(*rng.normal(size=4)).normalized().matrix()
    return hand.configuration(
        rng.uniform(hand.lower, hand.upper), R_world_wrist=R, p_world_wrist_m=[0.01, -0.02, 0.4]
    )


def records(hand, n, rng):
    out = []
    for f in range(n):
        dots = np.column_stack([rng.choice(1000, 6, replace=False), rng.normal(size=(6, 3))])
        dots[0, 0] = -1
        status = "no_hand" if f == 1 else "ok"
        q = None if status == "no_hand" else random_q(hand, rng)
        out.append(
            PoseRecord(
                frame=f,
                time_s=f / 30,
                status=status,
                q=q,
                dots=dots,
                outliers=np.array([int(dots[1, 0])]),
                rms_mm=1.5,
            )
        )
    return out


def header(hand):
    return {"joint_names": list(hand.joint_names), "fps": 30.0}


def test_poses_round_trip(tmp_path, hand):
    recs = records(hand, 4, np.random.default_rng(0))
    path = tmp_path / "poses.jsonl"
    with PosesWriter(path, header(hand)) as w:
        for r in recs:
            w.write(r)
    head, back = read_poses(path)
    assert head["joint_names"] == list(hand.joint_names)
    assert [r.frame for r in back] == [0, 1, 2, 3]
    assert back[1].q is None and back[1].status == "no_hand"
    np.testing.assert_allclose(back[2].q, recs[2].q, atol=1e-8)
    np.testing.assert_allclose(back[0].dots, recs[0].dots, atol=1e-7)
    assert back[0].dots[0, 0] == -1


def test_each_line_is_on_disk_as_soon_as_written(tmp_path, hand):
    recs = records(hand, 2, np.random.default_rng(1))
    path = tmp_path / "poses.jsonl"
    w = PosesWriter(path, header(hand))
    w.write(recs[0])
    _, back = read_poses(path)  # the writer is still open
    assert len(back) == 1
    w.close()


def test_torn_last_line_is_ignored_and_resume_continues(tmp_path, hand):
    recs = records(hand, 4, np.random.default_rng(2))
    path = tmp_path / "poses.jsonl"
    with PosesWriter(path, header(hand)) as w:
        for r in recs[:3]:
            w.write(r)
    with open(path, "a", encoding="utf-8") as fh:
        fh.write('{"frame": 3, "time_s": 0.1, "sta')  # killed mid-write
    _, back = read_poses(path)
    assert [r.frame for r in back] == [0, 1, 2]
    with PosesWriter(path, header(hand), resume=True) as w:
        assert w.next_frame == 3
        w.write(recs[3])
    _, back = read_poses(path)
    assert [r.frame for r in back] == [0, 1, 2, 3]


def test_frames_must_come_in_order(tmp_path, hand):
    recs = records(hand, 3, np.random.default_rng(3))
    with PosesWriter(tmp_path / "p.jsonl", header(hand)) as w:
        w.write(recs[0])
        with pytest.raises(ResultFileError, match="expected frame 1"):
            w.write(recs[2])


def test_unwritable_output_is_a_clear_error(tmp_path, hand):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ResultFileError, match="cannot write"):
        PosesWriter(blocker / "poses.jsonl", header(hand))


def test_not_a_poses_file(tmp_path):
    path = tmp_path / "x.jsonl"
    path.write_text('{"format": "other"}\n')
    with pytest.raises(ResultFileError, match="not a dotglove-poses file"):
        read_poses(path)


def test_c3d_reads_back_with_ezc3d(tmp_path, hand):
    recs = records(hand, 3, np.random.default_rng(4))
    ids = np.arange(1000)
    path = export_c3d(tmp_path / "dots.c3d", recs, ids, fps=30.0)
    c3d = ezc3d.c3d(str(path))
    pts = c3d["data"]["points"]
    assert pts.shape == (4, 1000, 3)
    assert c3d["parameters"]["POINT"]["LABELS"]["value"][7] == "D0007"
    assert c3d["parameters"]["POINT"]["RATE"]["value"][0] == pytest.approx(30.0)
    d = recs[2].dots[1]
    np.testing.assert_allclose(pts[:3, int(d[0]), 2], d[1:] * 1000.0, atol=1e-3)
    labelled = {int(i) for i in recs[2].dots[:, 0] if i >= 0}
    unseen = next(i for i in range(1000) if i not in labelled)
    assert np.all(np.isnan(pts[:3, unseen, 2]))


def test_bvh_parses_back_to_the_pinocchio_skeleton(tmp_path, hand):
    rng = np.random.default_rng(5)
    qs = np.array([random_q(hand, rng) for _ in range(3)])
    bvh = read_bvh(export_bvh(tmp_path / "hand.bvh", hand, qs, fps=30.0))
    assert bvh.motion.shape[0] == 3
    assert bvh.frame_time_s == pytest.approx(1 / 30, abs=1e-6)
    assert len(bvh.end_sites) == 5
    data = hand.model.createData()
    order = [hand.model.getJointId(n) for n in bvh.names]
    for k, q in enumerate(qs):
        pin.forwardKinematics(hand.model, data, q)
        expected = np.array([data.oMi[j].translation for j in order]) * 1000.0
        np.testing.assert_allclose(bvh.world_positions(k), expected, atol=1e-4)


def test_bvh_fills_frames_without_pose(tmp_path, hand):
    q = np.vstack([np.full(hand.nq, np.nan), hand.neutral_q()])
    bvh = read_bvh(export_bvh(tmp_path / "h.bvh", hand, q, fps=30.0))
    np.testing.assert_allclose(
        bvh.motion[0],
        read_bvh(export_bvh(tmp_path / "r.bvh", hand, hand.rest_q()[None], fps=30.0)).motion[0],
    )


def test_npz_export(tmp_path, hand):
    recs = records(hand, 3, np.random.default_rng(6))
    path = export_npz(tmp_path / "a.npz", header(hand), recs, np.arange(1000))
    with np.load(path) as z:
        assert z["q"].shape == (3, 27)
        assert np.all(np.isnan(z["q"][1]))
        assert z["dots_xyz_cam_m"].shape == (3, 1000, 3)
        assert list(z["status"]) == ["ok", "no_hand", "ok"]


@settings(max_examples=40, deadline=None)
@example(n_frames=2, cut=-1, seed=0)  # drops only the final newline
@given(
    n_frames=st.integers(min_value=1, max_value=5),
    cut=st.integers(min_value=-1, max_value=10_000),
    seed=st.integers(min_value=0, max_value=2**31 - 1),
)
def test_a_torn_file_at_any_byte_reads_back_its_complete_lines(
    tmp_path_factory, hand, n_frames, cut, seed
):
    """Killed at any byte of the last line, the file keeps every finished frame."""
    recs = records(hand, n_frames, np.random.default_rng(seed))
    path = tmp_path_factory.mktemp("torn") / "poses.jsonl"
    with PosesWriter(path, header(hand)) as w:
        for r in recs:
            w.write(r)
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    last = lines[-1]
    keep = cut % len(last)  # a cut inside the last line (0: the line is gone)
    path.write_text("".join(lines[:-1]) + last[:keep])
    _, back = read_poses(path)
    # Only the newline lost: the frame itself is complete and is kept.
    finished = n_frames if keep == len(last) - 1 else n_frames - 1
    assert [r.frame for r in back] == list(range(finished))
    for a, b in zip(back, recs, strict=False):
        assert a.status == b.status


@pytest.mark.parametrize(("n_markers", "n_frames"), [(300, 3), (1, 70_000)])
def test_streamed_c3d_reads_back_with_ezc3d(tmp_path, n_markers, n_frames):
    """Over 255 labels (LABELS2) and over 65535 frames (TRIAL:ACTUAL_END_FIELD)."""
    from dotglove.c3d import C3dWriter

    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(n_frames, n_markers, 3)) * 100.0
    xyz[rng.random((n_frames, n_markers)) < 0.3] = np.nan
    path = tmp_path / "m.c3d"
    with open(path, "wb") as fh:
        w = C3dWriter(fh, [f"D{i:04d}" for i in range(n_markers)], 120.0, n_frames)
        for f in range(n_frames):
            w.write(xyz[f], 0.7)
        w.close()
    c3d = ezc3d.c3d(str(path))
    back = np.transpose(c3d["data"]["points"][:3], (2, 1, 0))
    np.testing.assert_allclose(back, xyz.astype(np.float32), atol=1e-3)  # NaN where unseen
    res = c3d["data"]["meta_points"]["residuals"][0].T
    assert np.all(res[np.isnan(xyz[..., 0])] == -1.0)
    np.testing.assert_allclose(res[~np.isnan(xyz[..., 0])], 0.7, atol=1e-6)
    assert c3d["parameters"]["POINT"]["RATE"]["value"][0] == 120.0
