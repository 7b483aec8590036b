"""Camera devices: stereo frames from two devices or one side-by-side device.

Any path OpenCV can open (a video file) works as a device too, which is how the live
path is tested without cameras.

:class:`StereoCapture` is the live capture: one thread per device calls ``grab()`` —
which returns when the device has a frame: that moment is the image's *arrival time* —
then ``retrieve()`` (the decode). So both cameras are grabbed first and retrieved after,
and neither camera's decode delays the other's grab. The consumer always gets the
freshest pair: the newest left image with the right image nearest to it in arrival time,
once both cameras have delivered since the last pair; older pairs are dropped (and
counted), never queued, so a slow frame never makes the next one late.

A video file has no clock of its own: its thread releases frame ``k`` at ``k / fps``
after the start (the file's rate unless ``pace_fps`` says otherwise), as a camera would,
and skips a frame it is more than a frame late for (a camera's driver drops it);
``pace_fps=0`` instead hands out every frame in step with the consumer (nothing dropped:
for tests and offline use).

:class:`StereoCamera` is the plain sequential reader (grab both, then retrieve both).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from capture.errors import CameraError

log = logging.getLogger(__name__)

#: Clock of arrival times [s]: monotonic, sub-microsecond (``time.perf_counter``).
clock = time.perf_counter

_RING = 4  # frames kept per camera to pair by arrival time


def _open(device: str) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(int(device) if device.isdigit() else device)
    if not cap.isOpened():
        raise CameraError(f"cannot open camera {device!r}")
    if device.isdigit():
        # A camera's driver queue would hand out old frames first: keep one where allowed.
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
    return cap


def _split(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = image.shape[1] // 2
    return image[:, :w], image[:, w : 2 * w]


class StereoCamera:
    """Frames from two devices or one side-by-side device, read in the caller's thread."""

    def __init__(self, devices: list[str]) -> None:
        if len(devices) not in (1, 2):
            raise CameraError(f"--camera takes one (side by side) or two devices, got {devices}")
        self.caps = [_open(d) for d in devices]
        self.devices = devices

    def read(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The next pair, or None at the end of a stream (grab both, then retrieve both)."""
        if not all(cap.grab() for cap in self.caps):
            return None
        frames = []
        for cap in self.caps:
            ok, img = cap.retrieve()
            if not ok:
                return None
            frames.append(img)
        if len(frames) == 1:
            return _split(frames[0])
        return frames[0], frames[1]

    def close(self) -> None:
        for cap in self.caps:
            cap.release()


@dataclass(frozen=True)
class StereoFrame:
    """A stereo pair as the live capture hands it out.

    Attributes
    ----------
    left, right : (H, W, 3) uint8
        BGR images.
    left_arrival_s, right_arrival_s : float
        When each image's ``grab()`` returned, on :data:`clock` [s].
    left_device_s, right_device_s : float or None
        The device's own timestamp of the image [s] (``CAP_PROP_POS_MSEC``: a V4L2
        buffer time for cameras, the stream time for files), None where it gives none.
    seq : int
        Pairs handed out before this one.
    dropped : int
        Pairs dropped (superseded before the consumer asked) since the previous one.
    left_index, right_index : int
        Each image's index in its device's stream.
    """

    left: np.ndarray
    right: np.ndarray
    left_arrival_s: float
    right_arrival_s: float
    left_device_s: float | None
    right_device_s: float | None
    seq: int
    dropped: int
    left_index: int = 0
    right_index: int = 0

    @property
    def arrival_s(self) -> float:
        """When the pair was complete: the later of the two arrivals [s]."""
        return max(self.left_arrival_s, self.right_arrival_s)

    @property
    def skew_s(self) -> float:
        """Capture skew: right arrival minus left arrival [s]."""
        return self.right_arrival_s - self.left_arrival_s


@dataclass(frozen=True)
class _Image:
    image: np.ndarray
    arrival_s: float
    device_s: float | None
    index: int


class _Grabber(threading.Thread):
    """One device's capture thread: grab (stamp), retrieve, publish into a ring."""

    def __init__(self, device: str, pace_fps: float | None, owner: StereoCapture) -> None:
        super().__init__(name=f"capture {device}", daemon=True)
        self.device = device
        self.cap = _open(device)
        self.owner = owner
        is_file = not device.isdigit()
        if pace_fps is None and is_file:
            pace_fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 30.0)
        self.pace_fps = pace_fps if is_file else None  # cameras pace themselves
        self.lockstep = is_file and pace_fps == 0
        self.ring: deque[_Image] = deque(maxlen=_RING)
        self.count = 0
        self.ended = False
        self.error: str | None = None
        self.consumed = -1  # index of the newest image the consumer took (lockstep)

    def run(self) -> None:
        owner = self.owner
        try:
            while not owner._stop.is_set():
                if self.lockstep:
                    with owner._cond:
                        owner._cond.wait_for(
                            lambda: owner._stop.is_set() or self.consumed >= self.count - 1
                        )
                    if owner._stop.is_set():
                        break
                elif self.pace_fps:
                    due = owner.start_s + self.count / self.pace_fps
                    wait = due - clock()
                    if wait > 0 and owner._stop.wait(wait):
                        break
                    if wait < -1.0 / self.pace_fps:
                        # More than a frame late (a starved thread): skip this frame as a
                        # camera's driver would, rather than decode a backlog.
                        if not self.cap.grab():
                            break
                        with owner._cond:
                            self.count += 1
                        continue
                if not self.cap.grab():
                    break
                arrival = clock()
                ms = self.cap.get(cv2.CAP_PROP_POS_MSEC)
                ok, image = self.cap.retrieve()
                if not ok or image is None:
                    break
                item = _Image(image, arrival, ms * 1e-3 if ms and ms > 0 else None, self.count)
                with owner._cond:
                    self.ring.append(item)
                    self.count += 1
                    owner._cond.notify_all()
        except cv2.error as exc:  # a device that fails mid-stream ends its stream
            self.error = f"camera {self.device!r} failed: {exc}"
            log.warning("%s", self.error)
        finally:
            with owner._cond:
                self.ended = True
                owner._cond.notify_all()


class StereoCapture:
    """Threaded live capture of a stereo pair (see the module docstring).

    Parameters
    ----------
    devices : list of str
        Two devices (indices or paths) or one side-by-side device.
    pace_fps : float, optional
        Rate at which video-file devices release frames [Hz] (default: the file's own);
        0: in step with the consumer, dropping nothing. Cameras pace themselves.

    Use as a context manager (or call :meth:`close`); :meth:`latest` gives pairs.
    """

    def __init__(self, devices: list[str], pace_fps: float | None = None) -> None:
        if len(devices) not in (1, 2):
            raise CameraError(f"--camera takes one (side by side) or two devices, got {devices}")
        if pace_fps is not None and not (
            isinstance(pace_fps, int | float) and 0 <= pace_fps <= 1000
        ):
            raise CameraError(f"camera pace must be a rate in [0, 1000] Hz, got {pace_fps!r}")
        self.devices = list(devices)
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self.grabbers: list[_Grabber] = []
        try:
            for d in self.devices:
                self.grabbers.append(_Grabber(d, pace_fps, self))
        except CameraError:
            self.close()
            raise
        self.handed = 0
        self.dropped = 0
        self._last = [-1] * len(self.grabbers)  # newest index handed out, per camera
        self.start_s = clock()
        for g in self.grabbers:
            g.start()

    def __enter__(self) -> StereoCapture:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def dropped_share(self) -> float:
        """Dropped pairs over all pairs the cameras delivered (0 before any)."""
        total = self.handed + self.dropped
        return self.dropped / total if total else 0.0

    def _fresh(self) -> bool:
        return all(g.count - 1 > last for g, last in zip(self.grabbers, self._last, strict=True))

    def latest(self, timeout_s: float = 5.0) -> StereoFrame | None:
        """The freshest pair newer than the last one handed out.

        Blocks until both cameras have delivered a new image; None when a stream ended
        (or nothing came within ``timeout_s``: a stalled camera).
        """
        with self._cond:
            ready = self._cond.wait_for(
                lambda: self._fresh() or any(g.ended for g in self.grabbers), timeout_s
            )
            if not ready or not self._fresh():
                if not ready:
                    log.warning("no new stereo pair within %.1f s", timeout_s)
                return None
            newest = [g.ring[-1] for g in self.grabbers]
            if len(self.grabbers) == 2:
                # The right image nearest in arrival to the newest left, among the new ones.
                t_left = newest[0].arrival_s
                new_right = [r for r in self.grabbers[1].ring if r.index > self._last[1]]
                newest[1] = min(new_right, key=lambda r: abs(r.arrival_s - t_left))
            dropped = newest[0].index - self._last[0] - 1
            self._last = [im.index for im in newest]
            for g, im in zip(self.grabbers, newest, strict=True):
                g.consumed = im.index
            self._cond.notify_all()
        self.dropped += dropped
        seq = self.handed
        self.handed += 1
        if len(newest) == 1:
            left, right = _split(newest[0].image)
            im = newest[0]
            return StereoFrame(
                left,
                right,
                im.arrival_s,
                im.arrival_s,
                im.device_s,
                im.device_s,
                seq,
                dropped,
                im.index,
                im.index,
            )
        lft, rgt = newest
        return StereoFrame(
            lft.image,
            rgt.image,
            lft.arrival_s,
            rgt.arrival_s,
            lft.device_s,
            rgt.device_s,
            seq,
            dropped,
            lft.index,
            rgt.index,
        )

    def close(self) -> None:
        """Stop the threads and release the devices (idempotent)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        for g in self.grabbers:
            if g.is_alive():
                g.join(timeout=2.0)
            g.cap.release()
