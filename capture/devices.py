"""Camera devices: stereo frames from two devices or one side-by-side device.

Any path OpenCV can open (a video file) works as a device too, which is how the live
path is tested without cameras.
"""

from __future__ import annotations

import cv2
import numpy as np

from capture.errors import CameraError


def _open(device: str) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(int(device) if device.isdigit() else device)
    if not cap.isOpened():
        raise CameraError(f"cannot open camera {device!r}")
    return cap


class StereoCamera:
    """Frames from two devices or one side-by-side device."""

    def __init__(self, devices: list[str]) -> None:
        if len(devices) not in (1, 2):
            raise CameraError(f"--camera takes one (side by side) or two devices, got {devices}")
        self.caps = [_open(d) for d in devices]
        self.devices = devices

    def read(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The next pair, or None at the end of a stream."""
        frames = []
        for cap in self.caps:
            ok, img = cap.read()
            if not ok:
                return None
            frames.append(img)
        if len(frames) == 1:
            w = frames[0].shape[1] // 2
            return frames[0][:, :w], frames[0][:, w : 2 * w]
        return frames[0], frames[1]

    def close(self) -> None:
        for cap in self.caps:
            cap.release()
