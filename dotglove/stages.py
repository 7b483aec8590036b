"""A two-stage pipeline for recorded takes: frame n+1 is read and extracted in a second
thread while frame n is identified and fitted.

Stage 1 (:meth:`Pipeline.extract`: reading, white balance, HSV, dot regions, stereo
matching, triangulation, the data graph) is mostly OpenCV and compiled kernels that
release the GIL; stage 2 (:meth:`Pipeline.process_extracted`: eq. (2), tracking, fit)
runs in the caller's thread. The results are those of the one-thread pipeline except
that frame n+1 is searched in boxes predicted from the track as it stood before frame n
(two frames ahead, so a little larger) and its hues are mapped by the hue classes
learned up to frame n-1 (:class:`identify.HueClasses`; one frame older).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from dotglove.pipeline import Pipeline
from identify import ExtractedPair

Reader = Callable[[int], tuple[np.ndarray, np.ndarray]]


class Prefetch:
    """Reads and extracts the next frame of a take while the caller processes this one.

    Parameters
    ----------
    pipeline : Pipeline
    read : callable
        ``read(i) -> (left_bgr, right_bgr)``; whatever it raises is raised again by
        :meth:`get` for that frame (e.g. ``capture.TakeError`` for an unreadable frame).
    fps : float
        Frame rate of the take [Hz]: frame ``i`` is at ``i / fps`` [s].
    n_frames : int
        Frames ``0 .. n_frames - 1`` exist; nothing is read beyond.
    two_stage : bool
        False reads and extracts each frame when it is asked for (one thread).

    Call :meth:`get` with increasing frame numbers, then :meth:`close` (or use ``with``).
    """

    def __init__(
        self, pipeline: Pipeline, read: Reader, fps: float, n_frames: int, two_stage: bool = True
    ) -> None:
        self.pipeline = pipeline
        self.read = read
        self.fps = float(fps)
        self.n_frames = int(n_frames)
        self._pool = (
            ThreadPoolExecutor(1, thread_name_prefix="dotglove-stage1") if two_stage else None
        )
        self._pending: tuple[int, Future] | None = None

    def _stage1(self, i: int, rois: object, hues: object = False) -> tuple:
        left, right = self.read(i)  # an exception travels with the future
        rois = rois() if callable(rois) else rois
        return left, right, self.pipeline.extract(left, right, rois, hues)

    def get(self, i: int) -> tuple[np.ndarray, np.ndarray, ExtractedPair | str]:
        """Frame ``i``'s images and extracted dots (for :meth:`Pipeline.process_extracted`).

        Schedules frame ``i + 1`` before returning. Raises what ``read(i)`` raised.
        """
        if self._pending is not None and self._pending[0] == i:
            job = self._pending[1]
        else:
            if self._pending is not None:
                self._pending[1].cancel()
            job = Future()
            try:
                job.set_result(self._stage1(i, self.pipeline.regions(i / self.fps)))
            except Exception as exc:  # handed to the caller below, unchanged
                job.set_exception(exc)
        self._pending = None
        if self._pool is not None and i + 1 < self.n_frames:
            # the track still stands before frame i: its prediction reaches two frames,
            # and the hue classes learned up to frame i - 1 map frame i + 1's hues
            rois = self.pipeline.regions((i + 1) / self.fps, ahead=True)  # run there
            hues = self.pipeline.hue_snapshot()
            self._pending = (i + 1, self._pool.submit(self._stage1, i + 1, rois, hues))
        return job.result()

    def close(self) -> None:
        """Stop the second thread (a frame being extracted is finished first)."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def __enter__(self) -> Prefetch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["Prefetch"]
