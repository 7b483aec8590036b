"""``dotglove batch``: takes in their own processes, a broken take reported while the others
finish, chunked takes stitched, and the same work through a Dask LocalCluster."""

from __future__ import annotations

import csv
import itertools
import json

import pytest

from dotglove import batch
from dotglove.batch import BatchError, Job, _owner, _run_job_on_worker, chunks, run_batch
from dotglove.cli import main
from dotglove.formats import read_poses
from dotglove.lanes import Done


@pytest.fixture(scope="module")
def takes(tmp_path_factory):
    root = tmp_path_factory.mktemp("batch_takes")
    for name, motion, n in (("pinch", "pinch", 5), ("long", "open_palm", 12)):
        assert (
            main(["synth", "--motion", motion, "--frames", str(n), "--out", str(root / name), "-q"])
            == 0
        )
    broken = root / "broken"
    (broken / "left").mkdir(parents=True)
    (broken / "right").mkdir()
    (broken / "rig.yaml").write_bytes((root / "pinch" / "rig.yaml").read_bytes())
    return root


def test_chunks_cover_the_take_and_switch_in_the_middle_of_each_overlap():
    assert chunks(12, 30.0, 0.2, 0.1) == [(0, 9), (6, 12)]
    assert chunks(9, 30.0, 0.2, 0.1) == [(0, 9)]
    ranges = chunks(100, 10.0, 3.0, 1.0)
    assert ranges[0] == (0, 40) and ranges[-1][1] == 100
    assert all(b[0] - a[0] == 30 and a[1] - b[0] == 10 for a, b in itertools.pairwise(ranges))
    owners = [_owner(ranges, f) for f in range(100)]
    assert owners == sorted(owners) and owners[34] == 0 and owners[35] == 1
    for f, k in enumerate(owners):
        a, b = ranges[k]
        assert min(f - a if k else 99, b - 1 - f if k < len(ranges) - 1 else 99) >= 4
    with pytest.raises(BatchError, match="shorter"):
        chunks(100, 10.0, 1.0, 1.0)


def test_batch_goes_on_past_a_broken_take_and_stitches_a_chunked_one(takes, tmp_path, capsys):
    out = tmp_path / "out"
    argv = [str(takes / n) for n in ("pinch", "broken", "long")]
    flags = ["--chunk-s", "0.2", "--overlap-s", "0.1", "--up", "y", "--keypoints21"]
    code = main(["batch", *argv, "--out", str(out), "--jobs", "2", *flags])
    text = capsys.readouterr().out
    assert code == 1  # one take failed
    assert "2 of 3 takes tracked" in text and "has no frames" in text
    with open(out / "batch.csv", newline="") as fh:
        rows = {r["take"].rsplit("/", 1)[-1]: r for r in csv.DictReader(fh)}
    assert rows["pinch"]["result"] == "ok" and int(rows["pinch"]["frames"]) == 5
    assert int(rows["pinch"]["ok"]) + int(rows["pinch"]["filled"]) == 5
    assert rows["broken"]["result"] == "failed" and "has no frames" in rows["broken"]["message"]
    assert rows["long"]["result"] == "ok" and int(rows["long"]["frames"]) == 12
    assert float(rows["pinch"]["wall_s"]) > 0
    # The chunked take: two chunks tracked on their own, one stitched result.
    header, records = read_poses(out / "long" / "poses.jsonl")
    assert header["chunks"] == [[0, 9], [6, 12]] and [r.frame for r in records] == list(range(12))
    _, first = read_poses(out / "long" / "chunks" / "000" / "poses.jsonl")
    _, second = read_poses(out / "long" / "chunks" / "001" / "poses.jsonl")
    assert (records[6].q == first[6].q).all() and (records[8].q == second[2].q).all()
    for name in ("poses_causal.jsonl", "hand.glb", "hand.bvh", "summary.json"):
        assert (out / "long" / name).is_file(), name
    # The stitched exports are in the world frame asked for, as each chunk's are (frame 0
    # is the first chunk's).
    row = (out / "long" / "chunks" / "000" / "hand.trc").read_text().splitlines()[6]
    assert (out / "long" / "hand.trc").read_text().splitlines()[6] == row
    wrist_z_mm = float(row.split("\t")[4])
    assert wrist_z_mm < -100  # y up: z toward the viewer, the hand in front of the camera
    assert header["keypoints21"] and records[0].keypoints21_m is not None
    assert (out / "pinch" / "hand.glb").is_file()


def test_the_same_batch_runs_on_a_dask_cluster(takes, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        rows = run_batch(
            [str(takes / "pinch"), str(takes / "broken")],
            tmp_path / "out",
            scheduler=cluster.scheduler_address,
        )
    assert [r.result for r in rows] == ["ok", "failed"]
    assert rows[0].frames == 5 and "has no frames" in rows[1].message
    _, records = read_poses(tmp_path / "out" / "pinch" / "poses.jsonl")
    assert len(records) == 5
    with pytest.raises(BatchError, match="cannot reach"):
        run_batch([str(takes / "pinch")], tmp_path / "x", scheduler="tcp://127.0.0.1:9")


def test_children_side_by_side_run_one_thread_and_dask_children_keep_glibc_defaults(
    takes, tmp_path, monkeypatch
):
    calls = []

    def fake_run(self, argv):
        calls.append((json.loads(argv[-1]), self.env))
        return Done(1, "stopped by the test")

    monkeypatch.setattr(batch.Lane, "run", fake_run)
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")  # what a Dask nanny sets
    for jobs, n, two_stage in ((2, 2, False), (1, 2, True), (2, 1, True)):
        calls.clear()
        rows = run_batch([str(takes / "pinch")] * n, tmp_path / f"{jobs}_{n}", jobs=jobs)
        assert rows[0].result == "failed" and rows[0].message == "stopped by the test"
        assert calls[0][0]["two_stage"] is two_stage and calls[0][1] is None
    calls.clear()
    _run_job_on_worker(Job(str(takes / "pinch"), str(tmp_path / "dask")))
    assert batch._close_worker_lanes() == 1
    env = calls[0][1]
    assert "MALLOC_TRIM_THRESHOLD_" not in env and env["PATH"] == batch.os.environ["PATH"]


def test_a_batch_forks_its_children_from_warm_lanes_and_a_single_take_starts_cold(takes, tmp_path):
    # Three takes on one lane: each child its own process, forked by the same lane, which
    # paid the imports once (a forked child's CPU starts at the fork).
    out = tmp_path / "warm"
    rows = run_batch([str(takes / "pinch")] * 3, out, jobs=1)
    assert [r.result for r in rows] == ["ok"] * 3
    cold = batch.run_job(Job(str(takes / "pinch"), str(tmp_path / "cold"), options={}))
    assert cold.result == "ok" and cold.frames == 5
    assert max(r.cpu_s for r in rows) < cold.cpu_s
    _, warm_records = read_poses(out / "pinch_3" / "poses.jsonl")
    _, cold_records = read_poses(tmp_path / "cold" / "poses.jsonl")
    assert all((a.q == b.q).all() for a, b in zip(warm_records, cold_records, strict=True))


def test_batch_refuses_a_subject_with_a_glove(takes, tmp_path, capsys):
    argv = ["batch", str(takes / "pinch"), "--out", str(tmp_path / "o")]
    code = main([*argv, "--subject", "me.json", "--glove", "g.json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("dotglove: error: --subject")
