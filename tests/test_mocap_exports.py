"""glTF, TRC and MOT exports, read back with readers we did not write (pygltflib, trimesh,
pandas; OpenSim itself when it is installed)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pygltflib
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from dotglove.formats import ResultFileError
from dotglove.gltf import export_glb
from dotglove.opensim import export_mot, export_trc, joint_markers
from synth import motion_q

FPS = 30.0
GAP = 4  # a frame without a pose


@pytest.fixture(scope="module")
def motion(hand):
    q = motion_q("random", 12, seed=5, hand=hand)
    q[GAP] = np.nan
    return q


def _accessor(doc: pygltflib.GLTF2, blob: bytes, index: int) -> np.ndarray:
    acc = doc.accessors[index]
    view = doc.bufferViews[acc.bufferView]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    dtype = {pygltflib.FLOAT: np.float32, pygltflib.UNSIGNED_BYTE: np.uint8}.get(
        acc.componentType, np.uint16
    )
    start = view.byteOffset + (acc.byteOffset or 0)
    data = np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start)
    return data.reshape(acc.count, width) if width > 1 else data


def _trs(t, r) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = Rotation.from_quat(r).as_matrix()
    M[:3, 3] = t
    return M


def test_glb_reimports_with_the_joints_frames_and_fingertips_of_the_fk(hand, motion, tmp_path):
    path = export_glb(
        tmp_path / "hand.glb", hand, motion, FPS, statuses=["ok"] * 3 + ["filled"] * 9
    )
    doc = pygltflib.GLTF2().load(str(path))
    blob = doc.binary_blob()
    assert len(doc.skins) == 1 and len(doc.skins[0].joints) == hand.model.njoints - 1
    names = [doc.nodes[j].name for j in doc.skins[0].joints]
    assert names == list(hand.model.names[1:])
    (anim,) = doc.animations
    times = _accessor(doc, blob, anim.samplers[0].input)
    np.testing.assert_allclose(times, np.arange(12) / FPS, atol=1e-6)
    assert anim.extras["no_pose_frames"] == [GAP] and anim.extras["filled_frames"] == list(
        range(3, 12)
    )
    # Per frame: the node tree with the animated TRS, composed from the file's own numbers.
    frames: dict[int, dict[str, np.ndarray]] = {}
    for ch in anim.channels:
        frames.setdefault(ch.target.node, {})[ch.target.path] = _accessor(
            doc, blob, anim.samplers[ch.sampler].output
        )
    parent = {c: i for i, n in enumerate(doc.nodes) for c in (n.children or [])}
    root = doc.nodes[doc.scenes[0].nodes[0]]
    flip = _trs(np.zeros(3), root.rotation)

    def world(i, f):
        n = doc.nodes[i]
        t = frames.get(i, {}).get("translation", [n.translation or [0.0, 0, 0]] * 12)[f]
        r = frames.get(i, {}).get("rotation", [n.rotation or [0.0, 0, 0, 1]] * 12)[f]
        local = _trs(t, r)
        return local if i not in parent else world(parent[i], f) @ local

    tips = [
        next(i for i, n in enumerate(doc.nodes) if n.name == f"{d}_tip")
        for d in ("thumb", "index", "middle", "ring", "little")
    ]
    for f in range(12):
        q = motion[f] if f != GAP else motion[GAP - 1]  # a frame without a pose holds
        fk = (flip[:3, :3] @ hand.tip_positions(q).T).T
        got = np.array([world(i, f)[:3, 3] for i in tips])
        assert np.abs(got - fk).max() < 0.0005
    # trimesh (another reader) sees the skinned mesh and the scene graph.
    scene = trimesh.load(str(path), force="scene")
    (mesh,) = scene.geometry.values()
    assert (
        len(mesh.vertices) == doc.accessors[doc.meshes[0].primitives[0].attributes.POSITION].count
    )
    assert "index_dip" in scene.graph.nodes


def test_glb_refuses_what_it_cannot_write(hand, tmp_path):
    with pytest.raises(ResultFileError, match="up"):
        export_glb(tmp_path / "a.glb", hand, hand.rest_q()[None], FPS, up="z")
    with pytest.raises(ResultFileError, match="at least one frame"):
        export_glb(tmp_path / "a.glb", hand, np.zeros((0, 27)), FPS)
    with pytest.raises(ResultFileError, match="cannot write"):
        export_glb(tmp_path / "no" / "a.glb", hand, hand.rest_q()[None], FPS)


def test_trc_follows_opensims_header_and_holds_the_virtual_markers(hand, motion, tmp_path):
    path = export_trc(tmp_path / "hand.trc", hand, motion, FPS)
    lines = path.read_text().split("\n")
    assert lines[0].split("\t") == ["PathFileType", "4", "(X/Y/Z)", "hand.trc"]
    keys = lines[1].split("\t")
    assert keys == [
        "DataRate",
        "CameraRate",
        "NumFrames",
        "NumMarkers",
        "Units",
        "OrigDataRate",
        "OrigDataStartFrame",
        "OrigNumFrames",
    ]
    meta = dict(zip(keys, lines[2].split("\t"), strict=True))
    names, xyz = joint_markers(hand, motion)
    assert (float(meta["DataRate"]), int(meta["NumFrames"]), int(meta["NumMarkers"])) == (
        FPS,
        12,
        21,
    )
    assert meta["Units"] == "mm" and len(set(names)) == 21
    cols = lines[3].split("\t")
    assert cols[:2] == ["Frame#", "Time"] and [c for c in cols[2:] if c] == list(names)
    assert lines[4].split("\t")[2:5] == ["X1", "Y1", "Z1"] and lines[5] == ""
    table = pd.read_csv(path, sep="\t", skiprows=6, header=None)
    assert table.shape == (12, 2 + 3 * 21)
    np.testing.assert_array_equal(table[0], np.arange(1, 13))
    values = table.iloc[:, 2:].to_numpy().reshape(12, 21, 3)
    want = xyz * np.array([1.0, -1.0, -1.0]) * 1e3  # y up, mm
    np.testing.assert_allclose(values[np.arange(12) != GAP], want[np.arange(12) != GAP], atol=1e-4)
    assert np.isnan(values[GAP]).all()
    np.testing.assert_allclose(
        values[0, names.index("index_tip")],
        hand.tip_positions(motion[0])[1] * [1e3, -1e3, -1e3],
        atol=1e-4,
    )


def test_mot_follows_opensims_header_and_holds_the_angles_in_degrees(hand, motion, tmp_path):
    path = export_mot(tmp_path / "hand.mot", hand, motion, FPS, up="camera")
    lines = path.read_text().split("\n")
    assert lines[:6] == [
        "hand",
        "version=1",
        "nRows=12",
        "nColumns=27",
        "inDegrees=yes",
        "endheader",
    ]
    table = pd.read_csv(path, sep="\t", skiprows=6)
    assert list(table.columns[:7]) == [
        "time",
        "wrist_tx",
        "wrist_ty",
        "wrist_tz",
        "wrist_rx",
        "wrist_ry",
        "wrist_rz",
    ]
    assert list(table.columns[7:]) == list(hand.joint_names) and len(table) == 12
    ok = np.arange(12) != GAP
    # A frame without a pose holds the last one.
    np.testing.assert_array_equal(table.iloc[GAP, 1:], table.iloc[GAP - 1, 1:])
    np.testing.assert_allclose(table["time"], np.arange(12) / FPS, atol=1e-6)
    np.testing.assert_allclose(
        table.iloc[:, 7:].to_numpy()[ok], np.degrees(motion[ok, 7:]), atol=1e-5
    )
    np.testing.assert_allclose(
        table[["wrist_tx", "wrist_ty", "wrist_tz"]].to_numpy()[ok], motion[ok, :3], atol=1e-6
    )
    R = Rotation.from_euler(
        "XYZ", table[["wrist_rx", "wrist_ry", "wrist_rz"]].to_numpy()[ok], degrees=True
    )
    np.testing.assert_allclose(
        R.as_matrix(), Rotation.from_quat(motion[ok, 3:7]).as_matrix(), atol=1e-6
    )


def _opensim_env() -> dict[str, str] | None:
    """An environment whose python imports opensim (a separate process: OpenSim and CasADi
    cannot load in one), or None."""
    env = dict(os.environ)
    extra = os.environ.get("DOTGLOVE_OPENSIM_PATH")
    if extra:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [extra, env.get("PYTHONPATH")]))
    probe = subprocess.run([sys.executable, "-c", "import opensim"], env=env, capture_output=True)
    return env if probe.returncode == 0 else None


def test_opensim_reads_the_trc_and_the_mot(hand, motion, tmp_path):
    env = _opensim_env()
    if env is None:
        pytest.skip("opensim is not installed (set DOTGLOVE_OPENSIM_PATH to its site folder)")
    trc = export_trc(tmp_path / "hand.trc", hand, motion, FPS)
    mot = export_mot(tmp_path / "hand.mot", hand, motion, FPS)
    script = textwrap.dedent(
        f"""
        import json, math, opensim as osim
        t = osim.TimeSeriesTableVec3({str(trc)!r})
        s = osim.Storage({str(mot)!r})
        m = osim.TimeSeriesTable({str(mot)!r})
        print(json.dumps({{
            "rows": t.getNumRows(), "markers": list(t.getColumnLabels()),
            "units": t.getTableMetaDataAsString("Units"),
            "tip": [t.getRowAtIndex(0)[8][k] for k in range(3)],
            "gap": [math.isnan(t.getRowAtIndex({GAP})[0][k]) for k in range(3)],
            "mot_rows": s.getSize(), "degrees": s.isInDegrees(),
            "labels": [s.getColumnLabels().get(k) for k in range(s.getColumnLabels().getSize())],
            "pip": m.getDependentColumn("index_pip")[0],
        }}))
        """
    )
    done = subprocess.run(  # in tmp_path: OpenSim writes opensim.log where it runs
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout.strip().splitlines()[-1])
    names, xyz = joint_markers(hand, motion)
    assert doc["rows"] == 12 and doc["markers"] == list(names) and doc["units"] == "mm"
    assert names[8] == "index_tip"
    np.testing.assert_allclose(doc["tip"], xyz[0, 8] * [1e3, -1e3, -1e3], atol=1e-3)
    assert doc["gap"] == [True] * 3 and doc["mot_rows"] == 12 and doc["degrees"]
    assert doc["labels"][7:] == list(hand.joint_names)
    assert doc["pip"] == pytest.approx(np.degrees(motion[0, hand.q_index("index_pip")]), abs=1e-4)


_VALIDATE_JS = """
const fs = require('fs');
const validator = require('gltf-validator');
validator.validateBytes(new Uint8Array(fs.readFileSync(process.argv[1])))
  .then((r) => console.log(JSON.stringify(r.issues)))
  .catch((e) => { console.error(e); process.exit(1); });
"""


def test_the_khronos_validator_finds_no_error_or_warning(hand, motion, tmp_path):
    """Runs the Khronos glTF validator (npm ``gltf-validator``) when node has it: set
    DOTGLOVE_GLTF_VALIDATOR to the ``node_modules`` folder that holds it."""
    modules = os.environ.get("DOTGLOVE_GLTF_VALIDATOR")
    if not modules or not shutil.which("node"):
        pytest.skip("the Khronos validator is not installed (npm install gltf-validator)")
    path = export_glb(tmp_path / "hand.glb", hand, motion, FPS)
    env = {**os.environ, "NODE_PATH": modules}
    done = subprocess.run(
        ["node", "-e", _VALIDATE_JS, str(path)], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    issues = json.loads(done.stdout)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
