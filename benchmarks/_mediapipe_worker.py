"""MediaPipe Hands behind a pipe, for ``benchmarks/peer_bench.py``; runs in the peer venv.

MediaPipe 0.10.14 needs NumPy < 2 and so cannot share the project's interpreter: the
benchmark starts this script with the Python of a virtual environment of its own and
talks to it over stdin/stdout. It imports nothing of the project.

Protocol (one JSON line per message; images as raw bytes right after their line):

* parent → worker, first line: ``{"model_complexity": 1, "min_detection_confidence":
  0.5, "min_tracking_confidence": 0.5, "static_image_mode": false}``; the worker answers
  ``{"ready": true, "mediapipe": VERSION}``.
* ``{"cmd": "image", "stream": NAME, "width": W, "height": H}`` followed by ``H*W*3``
  bytes of a BGR uint8 image. Each stream (``"left"``, ``"right"``) has its own
  ``Hands`` tracker, as a video of one camera would. Answer: ``{"ms": T, "hand": bool,
  "score": s, "label": "Left"|"Right", "image": [[x, y, z] × 21], "world": [[x, y, z] ×
  21]}`` with MediaPipe's normalised image landmarks (``x``, ``y`` in image widths and
  heights from the top-left *corner*, ``z`` relative depth) and its metric world
  landmarks [m]; ``T`` is the wall time of ``Hands.process`` [ms].
* ``{"cmd": "reset"}``: new trackers for every stream (a new take). Answer ``{"ok": true}``.
* ``{"cmd": "quit"}``: exit.
"""

from __future__ import annotations

import json
import os
import sys
import time

os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe logs to stderr; keep it short
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

import mediapipe as mp  # after the logging variables
import numpy as np


def _send(out, doc: dict) -> None:
    out.write((json.dumps(doc) + "\n").encode())
    out.flush()


def _points(landmarks) -> list[list[float]]:
    return [[lm.x, lm.y, lm.z] for lm in landmarks.landmark]


def main() -> int:
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    config = json.loads(inp.readline())
    hands_kw = {
        "static_image_mode": bool(config.get("static_image_mode", False)),
        "max_num_hands": 1,
        "model_complexity": int(config.get("model_complexity", 1)),
        "min_detection_confidence": float(config.get("min_detection_confidence", 0.5)),
        "min_tracking_confidence": float(config.get("min_tracking_confidence", 0.5)),
    }
    trackers: dict = {}
    _send(out, {"ready": True, "mediapipe": mp.__version__})
    while True:
        line = inp.readline()
        if not line:
            return 0
        msg = json.loads(line)
        cmd = msg.get("cmd")
        if cmd == "quit":
            return 0
        if cmd == "reset":
            for t in trackers.values():
                t.close()
            trackers.clear()
            _send(out, {"ok": True})
            continue
        if cmd != "image":
            _send(out, {"error": f"unknown command {cmd!r}"})
            continue
        w, h = int(msg["width"]), int(msg["height"])
        buf = inp.read(w * h * 3)
        if len(buf) != w * h * 3:
            return 1
        rgb = np.ascontiguousarray(np.frombuffer(buf, np.uint8).reshape(h, w, 3)[..., ::-1])
        stream = str(msg["stream"])
        if stream not in trackers:
            trackers[stream] = mp.solutions.hands.Hands(**hands_kw)
        t0 = time.perf_counter()
        res = trackers[stream].process(rgb)
        ms = (time.perf_counter() - t0) * 1e3
        if not res.multi_hand_landmarks:
            _send(out, {"ms": ms, "hand": False})
            continue
        cls = res.multi_handedness[0].classification[0]
        _send(
            out,
            {
                "ms": ms,
                "hand": True,
                "score": cls.score,
                "label": cls.label,
                "image": _points(res.multi_hand_landmarks[0]),
                "world": _points(res.multi_hand_world_landmarks[0]),
            },
        )


if __name__ == "__main__":
    sys.exit(main())
