"""The live path: threaded capture, the OpenXR joints, the stream message and its transports.

Readers we did not write: ``websockets``' client, ``python-osc``'s server, an LSL
resolver and inlet, ``jsonschema`` against the committed schema.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import socket
import threading
import time
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from capture import CameraError, StereoCapture, read_take, write_take
from dotglove.cli import main
from dotglove.formats import PoseRecord, PosesWriter, TwoHandRecord, read_poses
from dotglove.live import LiveStats, run_loop
from dotglove.pipeline import Pipeline
from dotglove.replay import read_recording, replay, replay_messages
from dotglove.stream import (
    SCHEMA_PATH,
    OscSink,
    Streamer,
    StreamError,
    frame_message,
    hand_entry,
    hands_message,
    open_sink,
)
from dotglove.xrhand import R_XR_CV, WEBXR_NAMES, XR_JOINTS, XrHandMapper
from handmodel import DIGITS, MIRROR, DotGloveError, load_hand, mirror_configuration
from synth import motion_q

SCHEMA = json.loads(SCHEMA_PATH.read_text())
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


@pytest.fixture(scope="module")
def video_take(tmp_path_factory):
    """A 6-frame rendered pinch as one video per camera (the devices of the live tests)."""
    root = tmp_path_factory.mktemp("live")
    assert (
        main(["synth", "--motion", "pinch", "--frames", "6", "--out", str(root / "t"), "-q"]) == 0
    )
    take = read_take(root / "t")
    write_take(root / "v", take.iter_frames(), take.rig, take.fps, layout="video")
    return root / "v"


def _videos(folder):
    return [str(folder / "left.mp4"), str(folder / "right.mp4")]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- capture -----------------------------------------------------------------------------------


def test_capture_in_step_hands_out_every_pair(video_take):
    with StereoCapture(_videos(video_take), pace_fps=0) as cap:
        pairs = []
        while (pair := cap.latest(timeout_s=10)) is not None:
            pairs.append(pair)
    assert len(pairs) == 6 and cap.dropped == 0
    take = read_take(video_take)
    for i, p in enumerate(pairs):
        left, right = take.frame(i)
        assert p.seq == i and np.array_equal(p.left, left) and np.array_equal(p.right, right)
        assert p.arrival_s >= max(p.left_arrival_s, p.right_arrival_s) - 1e-12


def test_capture_drops_stale_pairs_and_hands_out_the_freshest(tmp_path):
    n = 40
    for side in ("left", "right"):  # PNG sequences: lossless, so the pixels name the frame
        (tmp_path / side).mkdir()
        for i in range(n):
            cv2.imwrite(
                str(tmp_path / side / f"{i:03d}.png"), np.full((48, 64, 3), i * 6, np.uint8)
            )
    devices = [str(tmp_path / side / "%03d.png") for side in ("left", "right")]
    with StereoCapture(devices, 200.0) as cap:
        got = []
        while (pair := cap.latest(timeout_s=5)) is not None:
            got.append(pair)
            time.sleep(0.02)  # a consumer four frame periods slow
    assert cap.dropped > 0 and len(got) + cap.dropped <= n
    assert sum(p.dropped for p in got) == cap.dropped
    assert 0 < cap.dropped_share < 1
    index = [p.left_index for p in got]
    assert index == sorted(set(index))  # always newer, never an old one
    assert np.all(np.diff(index) - 1 == [p.dropped for p in got[1:]])
    shown = [float(p.left.mean()) / 6 for p in got]  # the images are those frames
    assert np.array_equal(shown, index)
    assert all(abs(p.skew_s) < 0.02 for p in got)  # paired by arrival time


def test_capture_refuses_bad_devices(tmp_path):
    with pytest.raises(CameraError):
        StereoCapture([str(tmp_path / "none.mp4")])
    with pytest.raises(CameraError):
        StereoCapture(["a", "b", "c"])


# -- joints -------------------------------------------------------------------------------------


def test_xr_joints_follow_the_openxr_conventions(hand):
    mapper = XrHandMapper(hand)
    q = motion_q("grasp_sequence", 40)[25]
    j = mapper.joints(q)
    assert len(XR_JOINTS) == 26 and XR_JOINTS[0] == "palm" and XR_JOINTS[1] == "wrist"
    assert XR_JOINTS[5] == "thumb_tip" and XR_JOINTS[25] == "little_tip"
    assert sum(v is not None for v in WEBXR_NAMES.values()) == 25
    assert len(set(WEBXR_NAMES.values())) == 26  # 25 WebXR names and None for the palm
    at = {n: i for i, n in enumerate(XR_JOINTS)}
    # Tips are the model's fingertips, in the OpenXR-convention camera frame.
    tips = hand.tip_positions(q) @ R_XR_CV.T
    assert np.allclose(j.position_m[[at[f"{d}_tip"] for d in DIGITS]], tips, atol=1e-9)
    assert np.allclose(np.linalg.norm(j.orientation_xyzw, axis=1), 1.0)
    R = Rotation.from_quat(j.orientation_xyzw).as_matrix()
    assert np.allclose(np.linalg.det(R), 1.0)
    # +Z of a phalanx joint points back along its bone, toward the wrist.
    for d in DIGITS:
        chain = ["metacarpal", "proximal", "distal", "tip"]
        if d != "thumb":
            chain.insert(2, "intermediate")
        for a, b in itertools.pairwise(chain):
            back = j.position_m[at[f"{d}_{a}"]] - j.position_m[at[f"{d}_{b}"]]
            z = R[at[f"{d}_{a}"]][:, 2]
            assert z @ back / np.linalg.norm(back) > 0.99, (d, a)
    # +Y out of the back of the hand: opposite the palm's normal (wrist z, palmar).
    palmar = R_XR_CV @ hand.placements(q, ("palm",))["palm"].rotation[:, 2]
    assert R[at["wrist"]][:, 1] @ palmar < -0.99
    assert R[at["palm"]][:, 1] @ palmar < -0.95
    assert np.all(j.radius_m > 0.004) and np.all(j.radius_m < 0.03)


@pytest.fixture(scope="module")
def left():
    return load_hand(side="left")


def test_xr_joints_of_each_hand_follow_its_own_openxr_convention(hand, left):
    """XR_EXT_hand_tracking: +Y dorsal, +Z toward the wrist, X = Y × Z on either hand,
    so +X points to the little finger on the right hand and to the thumb on the left;
    the left hand at the mirror image of a right pose (a plane of any direction) has the
    right's joints mirrored, frames M R diag(-1, 1, 1)."""
    rng = np.random.default_rng(3)
    at = {n: i for i, n in enumerate(XR_JOINTS)}
    for k, q in enumerate(motion_q("grasp_sequence", 40)[[5, 25, 35]]):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        Mw = np.eye(3) - 2 * np.outer(n, n)  # a reflection, in the OpenCV camera frame
        jr = XrHandMapper(hand).joints(q)
        jl = XrHandMapper(left).joints(mirror_configuration(q, Mw))
        assert jr.side == "right" and jl.side == "left"
        Mx = R_XR_CV @ Mw @ R_XR_CV.T  # the same reflection in the OpenXR-convention frame
        assert np.allclose(jl.position_m, jr.position_m @ Mx.T, atol=1e-9)
        assert np.allclose(jl.radius_m, jr.radius_m)
        Rr = Rotation.from_quat(jr.orientation_xyzw).as_matrix()
        Rl = Rotation.from_quat(jl.orientation_xyzw).as_matrix()
        assert np.allclose(np.linalg.det(Rl), 1.0)
        assert np.allclose(Rl, Mx @ Rr @ np.diag([-1.0, 1.0, 1.0]), atol=1e-9), k
        for j, sign in ((jr, 1.0), (jl, -1.0)):
            ulnar = j.position_m[at["little_proximal"]] - j.position_m[at["index_proximal"]]
            ulnar /= np.linalg.norm(ulnar)
            R = Rotation.from_quat(j.orientation_xyzw).as_matrix()
            for name in ("wrist", "palm", "middle_proximal", "middle_metacarpal"):
                assert sign * (R[at[name]][:, 0] @ ulnar) > 0.5, (j.side, name)


# -- messages ----------------------------------------------------------------------------------


def _message(model, q, frame=0, status="ok", **kw):
    mapper = XrHandMapper(model)
    return frame_message(
        frame=frame,
        capture_time_s=time.time(),
        latency_ms=1.5,
        status=status,
        q=q,
        joints=None if q is None else mapper.joints(q),
        **kw,
    )


def test_messages_validate_against_the_schema(hand):
    q = motion_q("fist", 10)[5]
    digits = {d: {"status": "tracked", "tip_sigma_mm": 1.2, "dots": 30} for d in DIGITS}
    for msg in (
        _message(hand, q),
        _message(hand, None, status="no_hand"),
        _message(hand, q, digits=digits, skew_ms=3.0, right_delay_ms=16.7),
    ):
        VALIDATOR.validate(json.loads(json.dumps(msg)))
    bad = json.loads(json.dumps(_message(hand, q)))
    bad["joints"] = bad["joints"][:25]
    assert not VALIDATOR.is_valid(bad)
    swapped = json.loads(json.dumps(_message(hand, q)))
    swapped["joints"][2], swapped["joints"][3] = swapped["joints"][3], swapped["joints"][2]
    assert not VALIDATOR.is_valid(swapped)
    names = [
        p["properties"]["name"]["const"]
        for p in SCHEMA["$defs"]["joints"]["oneOf"][1]["prefixItems"]
    ]
    assert names == list(XR_JOINTS)


def test_messages_name_their_hand_and_old_ones_still_validate(hand, left):
    q = motion_q("fist", 10)[5]
    right_msg = _message(hand, q)
    left_msg = _message(left, mirror_configuration(q, MIRROR))
    assert right_msg["hand"] == "right" and left_msg["hand"] == "left"
    assert right_msg["version"] == left_msg["version"] == 1
    no_pose = frame_message(
        frame=0, capture_time_s=0.0, latency_ms=0.0, status="lost", q=None, joints=None,
        hand="left",
    )  # fmt: skip
    for msg in (right_msg, left_msg, no_pose):
        VALIDATOR.validate(json.loads(json.dumps(msg)))
    assert no_pose["hand"] == "left" and no_pose["joints"] is None
    old = json.loads(json.dumps(right_msg))
    del old["hand"]  # a message from before the left hand: still version 1, still valid
    VALIDATOR.validate(old)
    for bad_hand in ("both", "Left", None):
        bad = {**json.loads(json.dumps(right_msg)), "hand": bad_hand}
        assert not VALIDATOR.is_valid(bad), bad_hand
    with pytest.raises(StreamError, match="left hand in a message of the right"):
        _message(left, q, hand="right")
    with pytest.raises(StreamError, match="'right' or 'left'"):
        _message(hand, q, hand="both")


def _hands_message(hand, left, q_right, q_left, frame=0, status_left="ok"):
    mappers = {"right": XrHandMapper(hand), "left": XrHandMapper(left)}
    entries = {
        s: hand_entry(status=st, q=q, joints=None if q is None else mappers[s].joints(q))
        for s, st, q in (("right", "ok", q_right), ("left", status_left, q_left))
    }
    return hands_message(
        frame=frame, capture_time_s=12.5, latency_ms=3.0, hands=entries, skew_ms=0.5
    )


def test_two_hand_messages_carry_a_joint_set_per_hand(hand, left):
    q = motion_q("pinch", 5)[4]
    msg = json.loads(json.dumps(_hands_message(hand, left, q, mirror_configuration(q, MIRROR))))
    VALIDATOR.validate(msg)
    assert msg["version"] == 2 and list(msg["hands"]) == ["right", "left"]
    for h in msg["hands"].values():
        assert set(h) == {"status", "digits", "joints", "q"}
        assert [j["name"] for j in h["joints"]] == list(XR_JOINTS)
    # The left's joints are the left hand's: the mirror image of the right's.
    pr = np.array([j["position"] for j in msg["hands"]["right"]["joints"]])
    pl = np.array([j["position"] for j in msg["hands"]["left"]["joints"]])
    assert np.allclose(pl, pr * [-1.0, 1.0, 1.0], atol=2e-5)
    lost = json.loads(json.dumps(_hands_message(hand, left, q, None, status_left="lost")))
    VALIDATOR.validate(lost)
    assert lost["hands"]["left"]["joints"] is None
    for breakage in (
        lambda m: m["hands"].pop("left"),
        lambda m: m["hands"].update(both=m["hands"]["right"]),
        lambda m: m.update(version=1),
        lambda m: m.update(joints=m["hands"]["right"]["joints"]),
        lambda m: m.update(hand="right"),
        lambda m: m["hands"]["right"]["joints"].pop(),
        lambda m: m["hands"]["left"].pop("status"),
    ):
        bad = json.loads(json.dumps(msg))
        breakage(bad)
        assert not VALIDATOR.is_valid(bad)
    one = json.loads(json.dumps(_message(hand, q)))
    assert not VALIDATOR.is_valid({**one, "version": 2})  # version 2 is the hands layout
    assert not VALIDATOR.is_valid({**one, "hands": msg["hands"]})
    with pytest.raises(StreamError, match="right and left"):
        hands_message(frame=0, capture_time_s=0.0, latency_ms=0.0, hands={"right": {}})


def test_stream_urls_are_checked():
    for url in ("http://x:1", "ws://nohost", "osc://127.0.0.1:0", "ws://127.0.0.1:99999"):
        with pytest.raises(StreamError):
            open_sink(url)


# -- transports --------------------------------------------------------------------------------


class _OscReceiver:
    """python-osc's own UDP server on the loopback, collecting what arrives (in order)."""

    def __init__(self) -> None:
        from pythonosc.dispatcher import Dispatcher
        from pythonosc.osc_server import BlockingOSCUDPServer

        self.frames: list[tuple] = []
        self.joints: dict[int, set[str]] = {}
        self.json: list[dict] = []
        self.hand: list[str] = []
        # two hands: per hand, its frames and {frame: joint names}
        self.hand_frames: dict[str, list[tuple]] = {}
        self.hand_joints: dict[str, dict[int, set[str]]] = {}
        self.hand_json: list[dict] = []
        d = Dispatcher()
        d.map("/dotglove/frame", lambda _a, *args: self.frames.append(args))
        d.map("/dotglove/hand", lambda _a, side: self.hand.append(side))
        d.map("/dotglove/joint/*", self._joint)
        d.map("/dotglove/*/frame", self._hand_frame)
        d.map("/dotglove/*/joint/*", self._hand_joint)
        d.map("/dotglove/*/json", lambda a, text: self.hand_json.append(json.loads(text)))
        d.map("/dotglove/json", lambda _a, text: self.json.append(json.loads(text)))
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)  # one thread: in order
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def _joint(self, address: str, *values: float) -> None:
        assert len(values) == 8
        frame = self.frames[-1][0] if self.frames else -1
        self.joints.setdefault(frame, set()).add(address.rsplit("/", 1)[1])

    def _hand_frame(self, address: str, *args) -> None:
        self.hand_frames.setdefault(address.split("/")[2], []).append(args)

    def _hand_joint(self, address: str, *values: float) -> None:
        assert len(values) == 8
        side = address.split("/")[2]
        frame = self.hand_frames[side][-1][0]
        self.hand_joints.setdefault(side, {}).setdefault(frame, set()).add(address.split("/")[-1])

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@contextlib.contextmanager
def _connected(ws):
    """A websockets client of the stream's server, once the server counts it."""
    from websockets.sync.client import connect

    with connect(ws.url) as client:
        deadline = time.time() + 10
        while ws.clients < 1 and time.time() < deadline:
            time.sleep(0.02)
        yield client


def test_live_tracking_streams_every_frame_to_websocket_and_osc(video_take):
    take = read_take(video_take)
    osc = _OscReceiver()
    received: list[dict] = []
    try:
        with Streamer(["ws://127.0.0.1:0", f"osc://127.0.0.1:{osc.port}"]) as streamer:
            with _connected(streamer.sinks[0]) as client:
                pipeline = Pipeline(take.rig, fps=take.fps)
                with StereoCapture(_videos(video_take), pace_fps=0) as cap:
                    stats = run_loop(cap, pipeline, streamer)
                while len(received) < stats.frames:
                    received.append(json.loads(client.recv(timeout=10)))
        deadline = time.time() + 5
        while len(osc.json) < 6 and time.time() < deadline:
            time.sleep(0.02)
    finally:
        osc.close()
    assert isinstance(stats, LiveStats) and stats.frames == 6 and stats.dropped == 0
    assert [m["frame"] for m in received] == list(range(6))
    for m in received:
        VALIDATOR.validate(m)
        assert [j["name"] for j in m["joints"]] == list(XR_JOINTS)
        assert m["latency_ms"] > 0
    assert sum(m["status"] == "ok" for m in received) >= 5  # mp4 is lossy, as in test_app
    ok = [m for m in received if m["status"] == "ok"]
    assert all(set(m["digits"]) == set(DIGITS) for m in ok)  # the pipeline's confidence
    assert len(stats.latency_ms) == 6 and all(x > 0 for x in stats.process_ms)
    assert [f[0] for f in osc.frames] == list(range(6))
    assert all(osc.joints[f] == set(XR_JOINTS) for f in range(6))
    assert [m["frame"] for m in osc.json] == list(range(6))
    assert osc.json[3]["joints"] == received[3]["joints"]


def test_osc_bundle_is_read_by_python_osc(hand, left):
    from pythonosc.osc_bundle import OscBundle

    msg = _message(hand, motion_q("pinch", 5)[4], frame=7)
    bundle = OscBundle(OscSink.bundle(msg, json.dumps(msg)).dgram)
    addresses = [m.address for m in bundle]
    assert addresses[0] == "/dotglove/frame" and addresses[-1] == "/dotglove/json"
    assert len([a for a in addresses if a.startswith("/dotglove/joint/")]) == 26
    first = next(iter(bundle))
    assert first.params[0] == 7 and abs(first.params[1] - msg["capture_time_s"]) < 1e-6
    assert [m.params for m in bundle if m.address == "/dotglove/hand"] == [["right"]]
    # Two hands: each hand's addresses under its own prefix, the whole message once.
    q = motion_q("pinch", 5)[4]
    both = _hands_message(hand, left, q, q, frame=8, status_left="lost")
    bundles = [OscBundle(b.dgram) for b in OscSink.bundles(both, json.dumps(both))]
    assert len(bundles) == 2  # one per hand, each the size of a one-hand bundle
    assert all(b.size <= len(OscSink.bundle(msg, json.dumps(msg)).dgram) + 200 for b in bundles)
    for side, b, status in zip(("right", "left"), bundles, ("ok", "lost"), strict=True):
        addresses = [m.address for m in b]
        assert (
            addresses[0] == f"/dotglove/{side}/frame" and addresses[-1] == f"/dotglove/{side}/json"
        )
        assert all(a.startswith(f"/dotglove/{side}/") for a in addresses)
        assert len([a for a in addresses if a.startswith(f"/dotglove/{side}/joint/")]) == 26
        first = next(iter(b))
        assert first.params[::3] == [8, status]
        doc = json.loads(next(m for m in b if m.address.endswith("/json")).params[0])
        VALIDATOR.validate(doc)
        assert doc["hand"] == side and doc["version"] == 1
        assert doc["joints"] == both["hands"][side]["joints"]


# liblsl's discovery would otherwise multicast to the site's network: keep it on the
# loopback (ResolveScope "machine" is 127.0.0.1 only once IPv6 is off). liblsl reads this
# file at its first use in the process, which is this test.
LSL_LOOPBACK_CFG = """[ports]
IPv6 = disable
[multicast]
ResolveScope = machine
[lab]
KnownPeers = {127.0.0.1}
"""


def _lsl_sample(pylsl, name: str, hands: tuple[str, ...], msg: dict) -> tuple[dict, list]:
    """``msg`` through an outlet of ``hands`` and a resolver's inlet: the message read
    back and the hands the stream's description lists."""
    with Streamer([f"lsl://{name}"], hands=hands) as streamer:
        found = pylsl.resolve_byprop("name", name, timeout=10)
        assert len(found) == 1 and found[0].type() == "HandPose"
        assert found[0].channel_format() == pylsl.cf_string
        inlet = pylsl.StreamInlet(found[0])
        inlet.open_stream(timeout=10)
        sample = None
        for _ in range(50):  # the inlet connects asynchronously: resend until one lands
            streamer.send(dict(msg))
            sample, _ts = inlet.pull_sample(timeout=0.2)
            if sample is not None:
                break
        listed = inlet.info(timeout=10).desc().child("hands")
        sides, child = [], listed.first_child()
        while not child.empty():
            sides.append(child.child_value())
            child = child.next_sibling()
        inlet.close_stream()
    assert sample is not None
    return json.loads(sample[0]), sides


def test_lsl_outlet_is_found_by_a_resolver(hand, left, tmp_path_factory, monkeypatch):
    cfg = tmp_path_factory.mktemp("lsl") / "lsl_api.cfg"
    cfg.write_text(LSL_LOOPBACK_CFG)
    monkeypatch.setenv("LSLAPICFG", str(cfg))
    pylsl = pytest.importorskip("pylsl")
    name = f"dotglove-test-{os.getpid()}"
    q = motion_q("pinch", 3)[2]
    got, sides = _lsl_sample(pylsl, name, ("right",), _message(hand, q, frame=2))
    VALIDATOR.validate(got)
    assert got["frame"] == 2 and len(got["joints"]) == 26 and sides == ["right"]
    both = _hands_message(hand, left, q, mirror_configuration(q, MIRROR), frame=3)
    got, sides = _lsl_sample(pylsl, f"{name}-both", ("right", "left"), both)
    VALIDATOR.validate(got)
    assert got["version"] == 2 and got["hands"] == json.loads(json.dumps(both["hands"]))
    assert sides == ["right", "left"]


# -- replay ------------------------------------------------------------------------------------


def _records(n: int = 8) -> list[PoseRecord]:
    Q = motion_q("fist", n)
    return [PoseRecord(frame=i, time_s=i / 30, status="ok", q=Q[i]) for i in range(n)]


def test_replay_streams_a_recording_at_its_rate(hand, tmp_path, capsys):
    from websockets.sync.client import connect

    records = _records(8)
    with Streamer(["ws://127.0.0.1:0"]) as streamer, connect(streamer.sinks[0].url) as client:
        while streamer.sinks[0].clients < 1:
            time.sleep(0.02)
        t0 = time.perf_counter()
        n = replay(records, streamer, speed=2.0)
        elapsed = time.perf_counter() - t0
        got = [json.loads(client.recv(timeout=5)) for _ in range(n)]
    assert n == 8 and elapsed >= 7 / 30 / 2 - 0.01  # the last frame is due 117 ms in
    assert [m["frame"] for m in got] == list(range(8))
    assert np.allclose([m["capture_time_s"] for m in got], [r.time_s for r in records])
    for m in got:
        VALIDATOR.validate(m)
    mapper = XrHandMapper(hand)
    assert replay_messages(records, mapper)[5]["joints"] == got[5]["joints"]
    # The command: a folder with poses.jsonl, one message per record to an OSC receiver.
    out = tmp_path / "out"
    with PosesWriter(out / "poses.jsonl", {"joint_names": list(hand.joint_names)}) as w:
        for r in records:
            w.write(r)
    osc = _OscReceiver()
    try:
        assert (
            main(["replay", str(out), "--stream", f"osc://127.0.0.1:{osc.port}", "--speed", "4"])
            == 0
        )
        deadline = time.time() + 5
        while len(osc.json) < 8 and time.time() < deadline:
            time.sleep(0.02)
    finally:
        osc.close()
    assert [m["frame"] for m in osc.json] == list(range(8))
    assert osc.hand == ["right"] * 8 and all(m["hand"] == "right" for m in osc.json)
    assert "replayed 8 frames" in capsys.readouterr().out
    assert main(["replay", str(out)]) == 2
    assert main(["replay", str(out), "--stream", "bogus://x"]) == 2


def _two_hand_records(n: int = 6, apart_m: float = 0.08) -> list[TwoHandRecord]:
    """Both hands making a fist, ``2 apart_m`` apart: the left the right's mirror image."""
    Q = motion_q("fist", n)
    out = []
    for i in range(n):
        qr, ql = Q[i].copy(), mirror_configuration(Q[i], MIRROR)
        qr[0] += apart_m
        ql[0] -= apart_m
        status_left = "lost" if i == 2 else "ok"
        hands = {
            "right": PoseRecord(frame=i, time_s=i / 30, status="ok", q=qr),
            "left": PoseRecord(
                frame=i, time_s=i / 30, status=status_left, q=None if i == 2 else ql
            ),
        }
        out.append(TwoHandRecord(i, i / 30, hands))
    return out


def _write_two_hands(path, hand, records) -> None:
    header = {
        "joint_names": list(hand.joint_names),
        "hands": {s: {"hand": {"side": s}} for s in ("right", "left")},
    }
    with PosesWriter(path, header) as w:
        for r in records:
            w.write(r)


def test_replay_streams_both_hands_of_a_two_hand_recording(hand, left, tmp_path, capsys):
    from websockets.sync.client import connect

    records = _two_hand_records(6)
    out = tmp_path / "both"
    _write_two_hands(out / "poses.jsonl", hand, records)
    back, mappers = read_recording(out / "poses.jsonl")
    assert [r.frame for r in back] == list(range(6)) and set(mappers) == {"right", "left"}
    assert mappers["left"].hand.side == "left"
    osc = _OscReceiver()
    port = _free_port()
    got: list[dict] = []

    def client() -> None:
        deadline = time.time() + 20
        while time.time() < deadline:
            try:
                with connect(f"ws://127.0.0.1:{port}") as ws:
                    got.extend(json.loads(ws.recv(timeout=10)) for _ in range(6))
                    return
            except OSError:  # the server is not up yet
                time.sleep(0.05)

    worker = threading.Thread(target=client)
    worker.start()
    try:
        streams = ["--stream", f"ws://127.0.0.1:{port}", "--stream", f"osc://127.0.0.1:{osc.port}"]
        assert main(["replay", str(out), *streams, "--speed", "4", "--wait-clients", "1"]) == 0
        worker.join(timeout=20)
        deadline = time.time() + 5
        while len(osc.hand_json) < 12 and time.time() < deadline:
            time.sleep(0.02)
    finally:
        osc.close()
    assert "replayed 6 frames" in capsys.readouterr().out
    assert [m["frame"] for m in got] == list(range(6))
    expected = replay_messages(records, {"right": XrHandMapper(hand), "left": XrHandMapper(left)})
    for m, e in zip(got, expected, strict=True):
        VALIDATOR.validate(m)
        assert m["version"] == 2 and m["hands"] == e["hands"]
    assert got[2]["hands"]["left"] == {"status": "lost", "digits": None, "joints": None, "q": None}
    tips = [
        got[4]["hands"][s]["joints"][XR_JOINTS.index("index_tip")]["position"]
        for s in ("right", "left")
    ]
    assert tips[0][0] > 0.03 and tips[1][0] < -0.03  # each hand where its record put it
    assert [(m["frame"], m["hand"]) for m in osc.hand_json] == [
        (f, s) for f in range(6) for s in ("right", "left")
    ]
    for m in osc.hand_json:
        VALIDATOR.validate(m)
        assert m["joints"] == got[m["frame"]]["hands"][m["hand"]]["joints"]
    assert [f[0] for f in osc.hand_frames["right"]] == list(range(6))
    assert [f[3] for f in osc.hand_frames["left"]] == ["ok", "ok", "lost", "ok", "ok", "ok"]
    assert all(osc.hand_joints["right"][f] == set(XR_JOINTS) for f in range(6))
    assert sorted(osc.hand_joints["left"]) == [0, 1, 3, 4, 5]
    assert not osc.frames and not osc.joints and not osc.json  # no one-hand addresses
    with pytest.raises(DotGloveError, match="a mapper per hand"):
        replay_messages(records, XrHandMapper(hand))


def test_live_command_streams_and_reports_latency(video_take, tmp_path, capsys):
    port = _free_port()
    out = tmp_path / "live"
    args = [
        "track",
        "--live",
        "--camera",
        *_videos(video_take),
        "--rig",
        str(video_take / "rig.yaml"),
    ]
    code = main(
        [*args, "--out", str(out), "--camera-fps", "0", "--stream", f"ws://127.0.0.1:{port}"]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert f"streaming to ws://127.0.0.1:{port}" in text and "tracked 6 frames (0 dropped)" in text
    doc = json.loads((out / "live.json").read_text())
    assert doc["frames"] == 6 and doc["dropped_share"] == 0.0 and doc["latency_ms"]["p99"] > 0


@pytest.fixture(scope="module")
def both_video_take(tmp_path_factory):
    """A 5-frame rendered two-hand pinch (hands apart), one video per camera."""
    root = tmp_path_factory.mktemp("live_both")
    args = ["synth", "--motion", "pinch", "--frames", "5", "--hands", "both"]
    assert main([*args, "--out", str(root / "t"), "-q"]) == 0
    take = read_take(root / "t")
    write_take(root / "v", take.iter_frames(), take.rig, take.fps, layout="video")
    return root / "v"


def test_live_loop_streams_both_hands_in_one_message(both_video_take, hand, left):
    from dotglove.twohands import TwoHandPipeline

    take = read_take(both_video_take)
    results, received = [], []
    with Streamer(["ws://127.0.0.1:0"], hands=("right", "left")) as streamer:
        with _connected(streamer.sinks[0]) as client:
            pipeline = TwoHandPipeline(take.rig, fps=take.fps)
            with StereoCapture(_videos(both_video_take), pace_fps=0) as cap:
                stats = run_loop(cap, pipeline, streamer, on_result=results.append)
            pipeline.close()
            while len(received) < stats.frames:
                received.append(json.loads(client.recv(timeout=10)))
    assert stats.frames == 5 and stats.dropped == 0
    assert [m["frame"] for m in received] == list(range(5))
    mappers = {"right": XrHandMapper(hand), "left": XrHandMapper(left)}
    for m, res in zip(received, results, strict=True):
        VALIDATOR.validate(m)
        assert m["version"] == 2 and m["latency_ms"] > 0 and m["right_delay_ms"] == 0
        for s in ("right", "left"):
            h, r = m["hands"][s], res.hands[s]
            assert h["status"] == r.status
            if r.q is not None:  # the joints of that hand's model at its fitted pose
                assert h["joints"] == mappers[s].joints(r.q).as_json()
                assert set(h["digits"]) == set(DIGITS)
    ok = {s: sum(m["hands"][s]["status"] == "ok" for m in received) for s in ("right", "left")}
    assert min(ok.values()) >= 4, ok  # mp4 is lossy, as in the one-hand test
    # each hand where it is: the right's wrist right of the left's (x right)
    wrist = {s: received[-1]["hands"][s]["joints"][1]["position"][0] for s in ("right", "left")}
    assert wrist["right"] > wrist["left"] + 0.05


def test_live_command_tracks_both_hands(both_video_take, tmp_path, capsys):
    osc = _OscReceiver()
    out = tmp_path / "live"
    args = ["track", "--live", "--hands", "both", "--camera", *_videos(both_video_take)]
    args += ["--rig", str(both_video_take / "rig.yaml"), "--camera-fps", "0"]
    try:
        code = main([*args, "--out", str(out), "--stream", f"osc://127.0.0.1:{osc.port}"])
        deadline = time.time() + 5
        while len(osc.hand_json) < 10 and time.time() < deadline:
            time.sleep(0.02)
    finally:
        osc.close()
    assert code == 0
    assert "tracked 5 frames (0 dropped)" in capsys.readouterr().out
    assert json.loads((out / "live.json").read_text())["frames"] == 5
    # poses.jsonl: a two-hand file, each hand readable on its own
    records, mappers = read_recording(out / "poses.jsonl")
    assert [r.frame for r in records] == list(range(5)) and set(mappers) == {"right", "left"}
    # OSC: per frame a bundle per hand, its one-hand message what poses.jsonl holds
    assert [(m["frame"], m["hand"]) for m in osc.hand_json] == [
        (f, s) for f in range(5) for s in ("right", "left")
    ]
    for m in osc.hand_json:
        VALIDATOR.validate(m)
        rec = records[m["frame"]].hands[m["hand"]]
        assert m["status"] == rec.status
        if rec.q is not None:  # poses.jsonl rounds q to 1e-7, the message joints to 1e-5
            j = mappers[m["hand"]].joints(rec.q)
            assert [x["name"] for x in m["joints"]] == list(XR_JOINTS)
            assert np.allclose([x["position"] for x in m["joints"]], j.position_m, atol=2e-5)
            assert np.allclose(
                [x["orientation"] for x in m["joints"]], j.orientation_xyzw, atol=2e-5
            )
    assert not osc.json and not osc.frames  # no one-hand addresses
    # a glove file per hand and each hand's 21 keypoints, as track --hands both
    models = Path(__file__).resolve().parents[1] / "models"
    gloves = ["--glove", str(models / "glove.json")]
    gloves += ["--glove-left", str(models / "glove_left.json")]
    kp = tmp_path / "kp"
    assert main([*args, "--out", str(kp), "--keypoints21", *gloves]) == 0
    header = json.loads((kp / "poses.jsonl").read_text().splitlines()[0])
    assert header["keypoints21"] and set(header["hands"]) == {"right", "left"}
    for side in ("right", "left"):
        _, recs = read_poses(kp / "poses.jsonl", hand=side)
        posed = [r for r in recs if r.tips_m is not None]
        assert len(recs) == 5 and posed
        for r in posed:
            np.testing.assert_allclose(r.keypoints21_m[[4, 8, 12, 16, 20]], r.tips_m, atol=1e-6)
    wrong = ["--glove-left", str(models / "glove.json")]  # a right glove on the left hand
    assert main([*args, "--out", str(tmp_path / "wrong"), *wrong]) == 2
    one_hand = [a for a in args if a not in ("--hands", "both")]
    assert main([*one_hand, "--out", str(tmp_path / "one"), *gloves]) == 2  # no left hand
    assert "--glove-left is the left glove of --hands both" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "view"), "--view"]) == 0  # both in one scene
    assert "viewer: http://127.0.0.1:" in capsys.readouterr().out
    assert main([*args, "--out", str(tmp_path / "refused"), "--estimate-delay"]) == 2
    assert "--estimate-delay is not built for track --live --hands both" in capsys.readouterr().err
