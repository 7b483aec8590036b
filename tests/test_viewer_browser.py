"""viewer/ in a real browser: headless chromium screenshots of the live viewer and the replay.

The hand is "drawn" when the screenshot has many coloured (skin, dots) pixels inside the
box where the hand's geometry projects through meshcat's default camera (75° vertical
field of view, looking at the scene's target from ``view_offset_cam_m``), and few outside;
the background, the controls bar and the frusta are grey or thin.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from handmodel import load_glove
from viewer import (
    FrameView,
    HandScene,
    LiveViewer,
    StereoRig,
    ViewerError,
    export_hands_html,
    export_html,
    stand_in_frame,
)
from viewer.scene import R_MESHCAT_CV

pytestmark = pytest.mark.browser

W, H = 1024, 768
CHROMIUM = shutil.which("chromium")
R_FACING = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def screenshot(url: str, out: Path, tmp: Path) -> np.ndarray:
    """Render ``url`` in headless chromium; return the BGR screenshot."""
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (scripts/test installs it with apt-get)")
    profile = tmp / f"profile-{out.stem}"
    profile.mkdir()
    args = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        f"--window-size={W},{H}",
        "--virtual-time-budget=5000",
        f"--screenshot={out}",
        url,
    ]
    proc = subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        _, err = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # chromium's helpers share its session
        proc.communicate()
        pytest.fail(f"chromium did not finish rendering {url} within 90 s")
    img = cv2.imread(str(out))
    assert img is not None and img.shape == (H, W, 3), err.decode(errors="replace")[-2000:]
    return img


def coloured(img: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels with chroma; the background gradient and the GUI are grey."""
    i = img.astype(int)
    return (i.max(axis=2) - i.min(axis=2)) > 40


def skin(img: np.ndarray) -> np.ndarray:
    """(H, W) bool: the hand's tan (R > G > B, moderately saturated), not a printed dot's
    fully saturated hue."""
    i = img.astype(int)
    b, g, r = i[..., 0], i[..., 1], i[..., 2]
    top, chroma = i.max(axis=2), i.max(axis=2) - i.min(axis=2)
    return (r > g) & (g > b) & (chroma > 25) & (chroma < 0.55 * top)


def expected_box(scene: HandScene, frame: FrameView, pad_px: float = 40.0) -> tuple[int, ...]:
    """(u0, v0, u1, v1) [px] around the hand's geometry centres and the frame's dots, as
    meshcat's camera sees them."""
    centres = np.array([T[:3, 3] for _, T in scene.geometry_poses(frame.q)])
    pts_cv = np.vstack([centres, frame.dots_xyz_cam_m])
    X = (pts_cv - scene.target_cam_m) @ R_MESHCAT_CV.T
    eye = R_MESHCAT_CV @ scene.view_offset_cam_m
    f = -eye / np.linalg.norm(eye)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = X - eye
    z = d @ f
    focal = (H / 2) / np.tan(np.radians(75.0) / 2)
    px = W / 2 + focal * (d @ r) / z
    py = H / 2 - focal * (d @ u) / z
    return (
        int(px.min() - pad_px),
        int(py.min() - pad_px),
        int(px.max() + pad_px),
        int(py.max() + pad_px),
    )


def assert_hand_drawn(img: np.ndarray, box: tuple[int, ...]) -> None:
    u0, v0, u1, v1 = box
    region = np.s_[max(v0, 0) : v1, max(u0, 0) : u1]
    hand_px = int(skin(img)[region].sum())
    assert hand_px > 10000, f"only {hand_px} skin pixels where the hand should be {box}"
    mask = coloured(img)
    inside, total = int(mask[region].sum()), int(mask.sum())
    assert inside > 0.97 * total, f"{total - inside} of {total} coloured pixels outside {box}"


@pytest.fixture(scope="module")
def poses(hand):
    open_q = hand.configuration(
        hand.neutral_q()[7:], R_world_wrist=R_FACING, p_world_wrist_m=[0, 0.08, 0.4]
    )
    fist = {j: 1.4 for j in hand.joint_names if j.endswith(("mcp_flex", "pip", "dip"))}
    fist_q = hand.configuration(fist, R_world_wrist=R_FACING, p_world_wrist_m=[0, 0.08, 0.4])
    return open_q, fist_q


def differing(a: np.ndarray, b: np.ndarray) -> int:
    return int((np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 30).sum())


def test_live_viewer_draws_the_hand_and_follows_the_pose(hand, poses, tmp_path):
    glove = load_glove()
    rig = StereoRig(K, K, np.eye(3), [-0.06, 0.0, 0.0], (640, 480))
    frames = [stand_in_frame(hand, glove, q) for q in poses]
    shots = []
    with LiveViewer(hand, glove, rig=rig) as viewer:
        for i, frame in enumerate(frames):
            viewer.show(frame)
            shots.append(screenshot(viewer.url, tmp_path / f"live{i}.png", tmp_path))
        scene = viewer.scene
    for frame, img in zip(frames, shots, strict=True):
        assert_hand_drawn(img, expected_box(scene, frame))
    assert differing(*shots) > 3000


def test_static_html_draws_the_hand_without_a_server(hand, poses, tmp_path):
    glove = load_glove()
    frames = [stand_in_frame(hand, glove, q) for q in poses]
    scene = HandScene(hand)
    shots = {}
    for name, take, play in (
        ("open", [frames[0]], True),
        ("fist", [frames[1]], True),
        ("played", frames, True),  # plays once and stays on its last frame
        ("paused", frames, False),  # shows frame 0
    ):
        path = export_html(hand, take, tmp_path / f"{name}.html", fps=10, play=play)
        shots[name] = screenshot(path.as_uri(), tmp_path / f"{name}.png", tmp_path)
    assert_hand_drawn(shots["open"], expected_box(scene, frames[0]))
    assert_hand_drawn(shots["fist"], expected_box(scene, frames[1]))
    assert differing(shots["open"], shots["fist"]) > 3000
    # The time slider's animation really moves the hand from frame 0 to the last frame.
    assert differing(shots["played"], shots["fist"]) < 0.2 * differing(
        shots["played"], shots["open"]
    )
    assert differing(shots["paused"], shots["open"]) < 0.2 * differing(
        shots["paused"], shots["fist"]
    )


# -- two hands in one view --------------------------------------------------------------------

SIDES = ("right", "left")


@pytest.fixture(scope="module")
def two_hands():
    """Both hands facing the cameras side by side (the left 16 cm to the image's left),
    each a stand-in with its truth 5 cm above it."""
    from handmodel import load_hand

    hands = {s: load_hand(side=s) for s in SIDES}
    gloves = {s: load_glove(side=s) for s in SIDES}
    wrist = {"right": [0.07, 0.08, 0.42], "left": [-0.09, 0.08, 0.42]}
    frames = {}
    for s, h in hands.items():
        q = h.configuration(h.neutral_q()[7:], R_world_wrist=R_FACING, p_world_wrist_m=wrist[s])
        truth = q.copy()
        truth[1] -= 0.05  # y is down: the ghost above the hand
        frames[s] = replace(stand_in_frame(h, gloves[s], q), q_truth=truth)
    return hands, gloves, frames


def hand_boxes(hands, frames) -> dict[str, tuple[int, ...]]:
    boxes = {s: expected_box(HandScene(hands[s], name=s), frames[s]) for s in SIDES}
    assert boxes["left"][2] < boxes["right"][0]  # apart on screen, or the test proves nothing
    return boxes


def skin_in(img: np.ndarray, box: tuple[int, ...]) -> int:
    u0, v0, u1, v1 = box
    return int(skin(img)[max(v0, 0) : v1, max(u0, 0) : u1].sum())


def ghost_blue_above(img: np.ndarray, box: tuple[int, ...], height_px: int = 100) -> int:
    """Pixels of the translucent blue ghost in the band just above a hand's box (where
    the ghost's fingers are and neither the hand nor its printed dots)."""
    u0, v0, u1, _ = box
    i = img[max(v0 - height_px, 0) : max(v0, 0), max(u0, 0) : u1].astype(int)
    return int(((i[..., 0] > i[..., 2] + 60) & (i[..., 0] > i[..., 1] + 20)).sum())


def test_dotglove_view_draws_both_hands_of_a_two_hand_result(two_hands, tmp_path):
    """``dotglove view`` of a two-hand ``poses.jsonl``: both hands in one page; with
    ``--hand`` one of them."""
    from dotglove.cli import main
    from dotglove.formats import PoseRecord, PosesWriter, TwoHandRecord

    hands, _, frames = two_hands
    header = {"joint_names": list(hands["right"].joint_names), "fps": 30.0}
    header["hands"] = {s: {"hand": {"side": s}, "glove_dots": 1000} for s in SIDES}
    poses = tmp_path / "poses.jsonl"
    with PosesWriter(poses, header) as w:
        recs = {
            s: PoseRecord(0, 0.0, "ok", f.q, np.column_stack([f.labels, f.dots_xyz_cam_m]))
            for s, f in frames.items()
        }
        w.write(TwoHandRecord(0, 0.0, recs))
    shots = {}
    for name, extra in (("both", []), ("left", ["--hand", "left"])):
        html = tmp_path / f"{name}.html"
        assert main(["view", str(poses), "--html", str(html), *extra]) == 0
        shots[name] = screenshot(html.as_uri(), tmp_path / f"{name}.png", tmp_path)
    boxes = hand_boxes(hands, frames)
    for s in SIDES:
        assert skin_in(shots["both"], boxes[s]) > 10000, s
    mask = coloured(shots["both"])
    inside = sum(int(mask[max(b[1], 0) : b[3], max(b[0], 0) : b[2]].sum()) for b in boxes.values())
    assert inside > 0.97 * int(mask.sum())
    assert skin_in(shots["left"], boxes["left"]) > 10000
    assert skin_in(shots["left"], boxes["right"]) < 500


def test_two_hand_replay_shows_each_ghost_and_hides_a_hand_without_a_pose(two_hands, tmp_path):
    hands, gloves, frames = two_hands
    take = [dict(frames), {"right": frames["right"], "left": None}]  # the left lost
    shots = {}
    for name, play in (("first", False), ("last", True)):
        path = export_hands_html(
            hands, take, tmp_path / f"{name}.html", 10, gloves=gloves, play=play
        )
        shots[name] = screenshot(path.as_uri(), tmp_path / f"{name}.png", tmp_path)
    boxes = hand_boxes(hands, frames)
    for s in SIDES:
        assert skin_in(shots["first"], boxes[s]) > 10000, s
        assert ghost_blue_above(shots["first"], boxes[s]) > 2000, s
    assert skin_in(shots["last"], boxes["right"]) > 10000
    assert ghost_blue_above(shots["last"], boxes["right"]) > 2000
    # the left hand, its dots and its ghost are gone once it has no pose
    assert skin_in(shots["last"], boxes["left"]) < 500
    assert ghost_blue_above(shots["last"], boxes["left"]) < 100
    u0, v0, u1, v1 = boxes["left"]
    assert coloured(shots["last"])[max(v0 - 100, 0) : v1, max(u0, 0) : u1].sum() < 500


def test_live_viewer_of_two_hands_hides_the_one_without_a_pose(two_hands, tmp_path):
    """``track --live --hands both --view``'s viewer: both hands in one live scene, each
    with its ghost; a hand without a view this frame vanishes, and comes back."""
    hands, gloves, frames = two_hands
    shots = []
    with LiveViewer.of_hands({s: (hands[s], gloves[s]) for s in SIDES}) as viewer:
        assert [s.name for s in viewer.scenes] == list(SIDES)
        for i, views in enumerate(
            (dict(frames), {"right": frames["right"], "left": None}, {"left": frames["left"]})
        ):
            viewer.show(views)
            shots.append(screenshot(viewer.url, tmp_path / f"both{i}.png", tmp_path))
        with pytest.raises(ViewerError, match="this viewer's hands"):
            viewer.show({"middle": frames["left"]})
    boxes = hand_boxes(hands, frames)
    for s in SIDES:
        assert skin_in(shots[0], boxes[s]) > 10000, s
        assert ghost_blue_above(shots[0], boxes[s]) > 2000, s
    assert skin_in(shots[1], boxes["right"]) > 10000
    assert skin_in(shots[1], boxes["left"]) < 500
    assert ghost_blue_above(shots[1], boxes["left"]) < 100
    assert skin_in(shots[2], boxes["left"]) > 10000  # back, the right as it was
    assert skin_in(shots[2], boxes["right"]) > 10000
