"""``dotglove track --live``: track a real stereo camera as it streams.

Two devices (``--camera 0 1``) or one side-by-side device (``--camera 0``, left half |
right half), opened with OpenCV; any path OpenCV can open (a video file) works as a
device too, which is how this is tested. Writes ``poses.jsonl`` as ``track`` does, logs
the frame rate every second, and with ``--view`` shows the hand in the meshcat viewer.
Ctrl-C (or SIGTERM) stops after the frame in hand.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from contextlib import ExitStack
from pathlib import Path

from capture import StereoCamera, load_rig
from dotglove.formats import PosesWriter
from dotglove.keypoints import with_keypoints21
from dotglove.offline import poses_header, stop_on_signals
from dotglove.outputs import OutputLock
from dotglove.pipeline import Pipeline, PipelineOptions
from dotglove.present import view_of_result
from handmodel import DotGloveError, load_glove, load_hand

log = logging.getLogger(__name__)


def run_live(args: argparse.Namespace, options: PipelineOptions) -> int:
    """The ``track --live`` command (``options`` from the same flags as offline ``track``)."""
    if not args.camera:
        raise DotGloveError("track --live needs --camera DEVICE [DEVICE]")
    if not args.rig:
        raise DotGloveError("track --live needs --rig rig.yaml (see `dotglove calibrate`)")
    rig = load_rig(args.rig)
    hand, glove = load_hand(), load_glove(args.glove)
    pipeline = Pipeline(rig, hand=hand, glove=glove, options=options)
    out = Path(args.out)
    kp21 = bool(getattr(args, "keypoints21", False))
    header = poses_header(
        hand, glove, fps=0.0, n_frames=-1, source=f"live {args.camera}", keypoints21=kp21
    )
    frames, t_start, t_report, busy = 0, time.perf_counter(), time.perf_counter(), 0.0
    with ExitStack() as stack:
        stack.enter_context(OutputLock(out))
        if (out / "poses.jsonl").exists() and not getattr(args, "overwrite", False):
            raise DotGloveError(
                f"{str(out)!r} already holds a poses.jsonl; pass --overwrite to replace it or "
                "choose another --out"
            )
        camera = StereoCamera(list(args.camera))
        stack.callback(camera.close)
        viewer = None
        if getattr(args, "view", False):
            from viewer import LiveViewer

            viewer = stack.enter_context(LiveViewer(hand, glove, rig=rig))
            sys.stdout.write(f"viewer: {viewer.url}\n")
        writer = stack.enter_context(PosesWriter(out / "poses.jsonl", header))
        flag = stack.enter_context(stop_on_signals())
        while not flag["stop"]:
            pair = camera.read()
            if pair is None:
                break
            if frames == 0 and pair[0].shape[1::-1] != tuple(rig.image_size):
                w, h = rig.image_size
                raise DotGloveError(
                    f"the camera delivers {pair[0].shape[1]}x{pair[0].shape[0]} px images but "
                    f"the rig is for {w}x{h} px; is {args.rig} the calibration of this camera?"
                )
            t0 = time.perf_counter()
            res = pipeline.process(pair[0], pair[1], frame=frames, time_s=t0 - t_start)
            busy += time.perf_counter() - t0
            writer.write(with_keypoints21(res.record(), hand) if kp21 else res.record())
            if viewer is not None and (view := view_of_result(res)) is not None:
                viewer.show(view)
            frames += 1
            if time.perf_counter() - t_report >= 1.0:
                t_report = time.perf_counter()
                sys.stderr.write(f"\r{frames} frames, {frames / busy:.1f} fps, {res.status}   ")
    fps = frames / busy if busy > 0 else 0.0
    sys.stdout.write(
        f"\ntracked {frames} frames at {fps:.1f} fps (pipeline); poses in {out / 'poses.jsonl'}\n"
    )
    return 0
