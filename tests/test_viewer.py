"""viewer/: data validation, scene contents, replay export, overlays, server lifecycle."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import umsgpack

from viewer import (
    CameraView,
    FrameView,
    HandScene,
    LiveViewer,
    StereoRig,
    ViewerError,
    animate_hands,
    dot_colors,
    draw_overlay,
    export_hands_html,
    export_html,
    hue_rgb,
    skeleton_points,
    stand_in_frame,
    write_overlay_pngs,
    write_overlay_video,
)
from viewer._meshcat import meshcat as meshcat_pkg
from viewer.replay import RecordingWindow, animate, recording_visualizer
from viewer.scene import DOTS, R_MESHCAT_CV, frustum_segments, look_from

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
# Palm toward the camera, fingers up (-y), wrist 0.4 m in front of the left camera.
R_FACING = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.fixture(scope="module")
def q(hand):
    return hand.configuration(
        hand.neutral_q()[7:], R_world_wrist=R_FACING, p_world_wrist_m=[0, 0.08, 0.4]
    )


@pytest.fixture(scope="module")
def frame(hand, glove, q):
    return stand_in_frame(hand, glove, q)


def rig():
    return StereoRig(K, K, np.eye(3), np.array([-0.06, 0.0, 0.0]), (640, 480))


def decoded(window: RecordingWindow) -> list[dict]:
    return [umsgpack.unpackb(c) for c in window.commands]


def floats(packed) -> np.ndarray:
    return np.frombuffer(packed["array"].data, dtype=np.float32).reshape(-1, packed["itemSize"])


# -- FrameView / StereoRig --------------------------------------------------------------------


def test_frameview_rejects_bad_shapes_and_names_them(q):
    with pytest.raises(ViewerError, match=r"dots_hue_deg must have shape \(2,\)"):
        FrameView(q=q, dots_xyz_cam_m=np.zeros((2, 3)), dots_hue_deg=np.zeros(3))
    with pytest.raises(ViewerError, match=r"q must have shape \(27,\)"):
        FrameView(q=q[:7], dots_xyz_cam_m=np.zeros((0, 3)), dots_hue_deg=np.zeros(0))
    with pytest.raises(ViewerError, match="labels must be integers"):
        FrameView(q=q, dots_xyz_cam_m=np.zeros((1, 3)), dots_hue_deg=[0.0], labels=[0.5])
    with pytest.raises(ViewerError, match="NaN"):
        FrameView(q=q, dots_xyz_cam_m=[[np.nan, 0, 0]], dots_hue_deg=[0.0])
    bad_q = q.copy()
    bad_q[3:7] = [0, 0, 0, 2]
    with pytest.raises(ViewerError, match="unit length"):
        FrameView(q=bad_q, dots_xyz_cam_m=np.zeros((0, 3)), dots_hue_deg=np.zeros(0))


def test_frameview_is_frozen_and_copies(q):
    xyz = np.zeros((1, 3))
    f = FrameView(q=q, dots_xyz_cam_m=xyz, dots_hue_deg=[10.0])
    xyz[0, 0] = 1.0
    assert f.dots_xyz_cam_m[0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        f.dots_xyz_cam_m[0, 0] = 2.0


def test_stereo_rig_accepts_duck_typed_objects_and_rejects_incomplete_ones():
    class Calib:
        K_left = K_right = K
        R = np.eye(3)
        T = ((-0.06,), (0.0,), (0.0,))
        image_size = (640, 480)

    r = StereoRig.from_any(Calib())
    assert r.T.shape == (3,) and r.image_size == (640, 480)

    class Broken:
        K_left = K

    with pytest.raises(ViewerError, match="lacks one"):
        StereoRig.from_any(Broken())


# -- colours and geometry ---------------------------------------------------------------------


def test_hue_rgb_primaries():
    np.testing.assert_allclose(
        hue_rgb([0, 120, 240, 360]), [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]]
    )
    np.testing.assert_allclose(hue_rgb(60), [1, 1, 0])


def test_dot_colours_by_mode(q):
    f = FrameView(
        q=q,
        dots_xyz_cam_m=np.zeros((3, 3)),
        dots_hue_deg=[0.0, 120.0, 240.0],
        labels=[5, -1, 7],
        correct=[True, False, False],
        outlier=[False, False, True],
    )
    c = dot_colors(f, "correct")
    assert c[0][1] > c[0][0] and c[2][0] > c[2][1]  # green right, red wrong
    assert np.ptp(c[1]) == 0  # unlabelled: grey
    o = dot_colors(f, "outlier")
    assert o[2][0] > o[2][1] and o[0][1] > o[0][0]
    with pytest.raises(ViewerError, match=r"needs FrameView.correct"):
        dot_colors(FrameView(q=q, dots_xyz_cam_m=np.zeros((0, 3)), dots_hue_deg=[]), "correct")
    with pytest.raises(ViewerError, match="colour mode must be one of"):
        dot_colors(f, "rainbow")


def test_cylinders_lie_between_their_end_spheres(hand, q):
    """The hpp-fcl (z) to three.js (y) cylinder axis fix: each phalanx cylinder's axis
    runs from its proximal to its distal sphere, and its centre is their midpoint."""
    poses = dict(HandScene(hand).geometry_poses(q))
    links = {n[:-2] for n in poses if n.endswith("_0") and n != "palm_0"}
    assert len(links) == 15
    for link in links:
        T = poses[f"{link}_0"]
        a, b = poses[f"{link}_1"][:3, 3], poses[f"{link}_2"][:3, 3]
        np.testing.assert_allclose(T[:3, 3], (a + b) / 2, atol=1e-9)
        axis = (b - a) / np.linalg.norm(b - a)
        assert abs(T[:3, 1] @ axis) == pytest.approx(1.0, abs=1e-9)


def test_scene_root_puts_target_at_origin_with_up_as_z():
    T = look_from([0.0, 0.0, 0.4])
    np.testing.assert_allclose(T @ [0, 0, 0.4, 1], [0, 0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R_MESHCAT_CV @ [0, -1, 0], [0, 0, 1])  # OpenCV up -> z
    assert np.linalg.det(R_MESHCAT_CV) == pytest.approx(1.0)


def test_frustum_corners_project_to_image_corners():
    seg = frustum_segments(K, (640, 480), 0.05)
    far = seg[np.abs(seg[:, 2] - 0.05) < 1e-12]
    uv = (far @ K.T)[:, :2] / 0.05
    corners = {tuple(np.round(p, 6)) for p in uv}
    assert corners == {(0.0, 0.0), (640.0, 0.0), (640.0, 480.0), (0.0, 480.0)}
    assert np.count_nonzero(np.all(seg == 0, axis=1)) == 4  # four rays from the centre


def test_right_frustum_apex_is_the_right_camera_centre(hand):
    vis, window = recording_visualizer()
    HandScene(hand, rig=rig()).setup(vis)
    right = next(c for c in decoded(window) if c["path"].endswith("cameras/right"))
    pts = floats(right["object"]["geometries"][0]["data"]["attributes"]["position"])
    np.testing.assert_allclose(pts[0], [0.06, 0.0, 0.0], atol=1e-6)  # C = -R^T T


def test_show_sends_dots_in_their_hue_and_model_links(hand, glove, frame):
    vis, window = recording_visualizer()
    scene = HandScene(hand, glove)
    scene.setup(vis)
    n_setup = len(window.commands)
    scene.show(vis, frame)
    cmds = decoded(window)[n_setup:]
    dots = next(c for c in cmds if c["type"] == "set_object" and c["path"].endswith(DOTS))
    attrs = dots["object"]["geometries"][0]["data"]["attributes"]
    np.testing.assert_allclose(floats(attrs["position"]), frame.dots_xyz_cam_m, atol=1e-6)
    np.testing.assert_allclose(floats(attrs["color"]), hue_rgb(frame.dots_hue_deg), atol=1e-6)
    links = next(
        c for c in cmds if c["path"].endswith("dotglove/links") and c["type"] == "set_object"
    )
    seg = floats(links["object"]["geometries"][0]["data"]["attributes"]["position"])
    assert len(seg) == 2 * frame.n_dots
    transforms = [c for c in cmds if c["type"] == "set_transform"]
    assert len(transforms) == len(hand.visual.geometryObjects)
    ghost = [c for c in cmds if c["type"] == "set_property" and c["path"].endswith("ghost")]
    assert ghost[-1]["value"] is False


def test_glove_supplies_model_dots_when_the_frame_has_none(hand, glove, q, frame):
    labels_only = FrameView(
        q=q,
        dots_xyz_cam_m=frame.dots_xyz_cam_m,
        dots_hue_deg=frame.dots_hue_deg,
        labels=frame.labels,
    )
    objs = HandScene(hand, glove).dot_objects(labels_only)
    model = floats(objs["model"].geometry.lower(None)["data"]["attributes"]["position"])
    np.testing.assert_allclose(model, frame.model_xyz, atol=1e-6)
    assert "model" not in HandScene(hand).dot_objects(labels_only)


# -- replay -----------------------------------------------------------------------------------


def test_replay_animation_steps_visibility_and_pose(hand, glove, q, frame, tmp_path):
    q2 = q.copy()
    q2[hand.q_index("index_pip")] = 1.4
    frames = [frame, stand_in_frame(hand, glove, q2), frame]
    vis, window = recording_visualizer()
    anim = animate(vis, HandScene(hand), frames, fps=10)
    clips = {p.lower(): c.lower() for p, c in anim.clips.items()}
    vis1 = {t["name"]: t for t in clips["/meshcat/dotglove/frames/00001"]["tracks"]}
    assert [(k["time"], k["value"]) for k in vis1[".visible"]["keys"]] == [
        (0, False),
        (1, True),
        (2, False),
    ]
    tip = clips["/meshcat/dotglove/hand/index_distal_2"]["tracks"]
    pos = next(t for t in tip if t["name"] == ".position")["keys"]
    assert np.linalg.norm(np.subtract(pos[0]["value"], pos[1]["value"])) > 0.01
    np.testing.assert_allclose(pos[0]["value"], pos[2]["value"])
    path = export_html(hand, frames, tmp_path / "take.html", fps=10)
    html = path.read_text()
    viewer_js = (Path(meshcat_pkg.__file__).parent / "viewer/dist/main.min.js").read_text()
    assert viewer_js in html  # the viewer itself is embedded
    page = html.replace(viewer_js, "")
    has_src = "src=" in page or "connect(" in page
    assert not has_src  # loads nothing, talks to no server
    assert page.count("handle_command_bytearray") == 1
    assert page.count('",\n"') == len(window.commands) - 1  # every recorded command


def test_two_hands_animate_under_their_own_nodes_and_a_hand_without_a_pose_hides(
    hand, glove, q, frame
):
    from handmodel import load_glove, load_hand

    left, left_glove = load_hand(side="left"), load_glove(side="left")
    ql = q.copy()
    ql[0] -= 0.16
    lf = replace(stand_in_frame(left, left_glove, ql), q_truth=ql)
    scenes = [HandScene(hand, glove, name="right"), HandScene(left, left_glove, name="left")]
    take = [{"right": frame, "left": lf}, {"right": frame, "left": None}]
    vis, window = recording_visualizer()
    anim = animate_hands(vis, scenes, take, fps=10)
    clips = {p.lower(): c.lower() for p, c in anim.clips.items()}
    tracks = {p: {t["name"]: t["keys"] for t in c["tracks"]} for p, c in clips.items()}
    keys = {
        p: [(k["time"], k["value"]) for k in t[".visible"]]
        for p, t in tracks.items()
        if ".visible" in t
    }
    assert keys["/meshcat/dotglove/left/hand"] == [(0, True), (1, False)]
    assert keys["/meshcat/dotglove/left/ghost"] == [(0, True), (1, False)]
    assert "/meshcat/dotglove/right/hand" not in keys  # posed in every frame
    assert "/meshcat/dotglove/right/ghost" not in keys  # the right has no truth
    for scene, qs in ((scenes[0], q), (scenes[1], ql)):  # each hand posed as itself
        for name, T in scene.geometry_poses(qs):
            pos = tracks[f"/meshcat/dotglove/{scene.name}/hand/{name}"][".position"][0]
            np.testing.assert_allclose(pos["value"], T[:3, 3], atol=1e-6)
    objects = {c["path"] for c in decoded(window) if c["type"] == "set_object"}
    for s in ("right", "left"):
        assert f"/meshcat/dotglove/frames/00000/{s}/dots" in objects
    assert "/meshcat/dotglove/frames/00001/right/dots" in objects
    assert not any(p.startswith("/meshcat/dotglove/frames/00001/left") for p in objects)
    # every hand drawn once, the shared view (cameras, background) by the first
    hands = {p.split("/")[3] for p in objects if "/hand/" in p}
    assert hands == {"right", "left"}


def test_two_hand_replays_reject_malformed_takes(hand, frame, tmp_path):
    vis, _ = recording_visualizer()
    twins = [HandScene(hand, name="right"), HandScene(hand, name="right")]
    with pytest.raises(ViewerError, match="distinct names"):
        animate_hands(vis, twins, [{"right": frame}], fps=10)
    with pytest.raises(ViewerError, match="at least one hand"):
        export_hands_html({"right": hand}, [{"right": None}], tmp_path / "x.html")
    with pytest.raises(ViewerError, match="must map hands"):
        export_hands_html({"right": hand}, [{"left": frame}], tmp_path / "x.html")
    with pytest.raises(ViewerError, match="node name"):
        HandScene(hand, name="a/b")


def test_export_html_rejects_empty_takes_and_missing_directories(hand, frame, tmp_path):
    with pytest.raises(ViewerError, match="at least one frame"):
        export_html(hand, [], tmp_path / "x.html")
    with pytest.raises(ViewerError, match="missing"):
        export_html(hand, [frame], tmp_path / "nope" / "x.html")
    with pytest.raises(ViewerError, match="not a FrameView"):
        export_html(hand, [frame, "frame"], tmp_path / "x.html")


# -- overlays ---------------------------------------------------------------------------------


def test_overlay_draws_dots_where_they_project_and_the_skeleton(hand, q, frame):
    cam = CameraView(K, np.zeros(5), np.zeros(3), np.zeros(3))
    uv = cam.project(frame.dots_xyz_cam_m)
    np.testing.assert_allclose(
        uv, (frame.dots_xyz_cam_m @ K.T)[:, :2] / frame.dots_xyz_cam_m[:, 2:]
    )
    black = np.zeros((480, 640, 3), np.uint8)
    one = draw_overlay(black, dots_uv_px=uv[:1], dots_hue_deg=[0.0], dot_radius_px=5)
    ys, xs = np.nonzero(one.any(axis=2))
    assert np.hypot(xs.mean() - uv[0, 0], ys.mean() - uv[0, 1]) < 1.0  # a ring around it
    assert one[..., 2].max() > 200 and one[..., 0].max() == 0  # red hue -> BGR red only
    assert black.max() == 0  # the input is not drawn on
    skel = draw_overlay(black, hand=hand, q=q, camera=cam)
    wrist = cam.project(skeleton_points(hand, q)["wrist"])[0]
    assert skel[round(wrist[1]), round(wrist[0])].any()
    with pytest.raises(ViewerError, match="needs all of hand, q and camera"):
        draw_overlay(black, hand=hand, q=q)


def test_overlay_video_and_pngs_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(5)]
    n = write_overlay_video(frames, tmp_path / "o.mp4", fps=10)
    cap = cv2.VideoCapture(str(tmp_path / "o.mp4"))
    read = 0
    while cap.read()[0]:
        read += 1
    cap.release()
    assert n == read == 5
    paths = write_overlay_pngs(frames, tmp_path)
    np.testing.assert_array_equal(cv2.imread(str(paths[3])), frames[3])
    with pytest.raises(ViewerError, match="not"):
        write_overlay_video([frames[0], frames[0][:10]], tmp_path / "bad.mp4")


# -- live server lifecycle --------------------------------------------------------------------


def gone(pid: int) -> bool:
    """No such process, or only a zombie awaiting its reaper."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_server_stops_on_exit(hand, frame):
    with LiveViewer(hand) as viewer:
        proc = viewer.server_process
        assert proc.poll() is None and not gone(proc.pid)
        assert viewer.url.startswith("http://127.0.0.1:")
        viewer.show(frame)
    assert proc.poll() is not None and gone(proc.pid)
    with pytest.raises(ViewerError, match="not running"):
        viewer.show(frame)


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_server_stops_when_the_body_raises(hand, error):
    with pytest.raises(error), LiveViewer(hand) as viewer:
        proc = viewer.server_process
        raise error("tracking failed")
    assert proc.poll() is not None and gone(proc.pid)


def test_server_exits_when_its_parent_is_killed():
    """kill -9 of the tracker skips every cleanup; the server's watchdog still ends it."""
    script = textwrap.dedent(
        """
        import time
        from handmodel import load_hand
        from viewer import LiveViewer
        v = LiveViewer(load_hand())
        v.open()
        print(v.server_process.pid, flush=True)
        time.sleep(60)
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        server_pid = int(parent.stdout.readline())
        assert not gone(server_pid)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 15.0
        while not gone(server_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert gone(server_pid)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        parent.stdout.close()
