"""The browser client in a real browser: headless chromium draws a moving hand from a stream.

The page is served by the WebSocket stream's own port; a replay of a moving hand (a fist
closing and opening, no rendering needed) streams to it; two screenshots taken a moment
apart must both show the coloured skeleton, and differ.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from dotglove.formats import PoseRecord
from dotglove.replay import replay
from dotglove.stream import Streamer
from synth import motion_q
from tests.test_viewer_browser import coloured, screenshot

pytestmark = pytest.mark.browser


def _drawn_screenshot(url, tmp_path, name, attempts=3):
    """A screenshot once the page has drawn: under load, chromium's virtual-time budget
    can run out before the stream's first message arrives, so a blank page is retried."""
    for k in range(attempts):
        img = screenshot(url, tmp_path / f"{name}{k}.png", tmp_path)
        if coloured(img).sum() > 2000:
            break
    return img


def test_page_draws_a_moving_hand_from_a_stream(tmp_path):
    Q = motion_q("fist", 300)
    records = [PoseRecord(frame=i, time_s=i / 30, status="ok", q=Q[i]) for i in range(len(Q))]
    stop = threading.Event()
    with Streamer(["ws://127.0.0.1:0"]) as streamer:
        worker = threading.Thread(
            target=replay, args=(records, streamer), kwargs={"loop": True, "stop": stop.is_set}
        )
        worker.start()
        try:
            url = streamer.sinks[0].page_url
            first = _drawn_screenshot(url, tmp_path, "first")
            second = _drawn_screenshot(url, tmp_path, "second")
        finally:
            stop.set()
            worker.join(timeout=10)
    for img in (first, second):
        drawn = coloured(img)
        assert drawn.sum() > 2000, "the page drew no hand"
        _, xs = np.nonzero(drawn)
        assert xs.min() > 50 and xs.max() < img.shape[1] - 50  # the hand, not a banner
    changed = np.any(np.abs(first.astype(int) - second.astype(int)) > 30, axis=2)
    assert changed.sum() > 500, "the hand did not move between the screenshots"


def test_page_draws_both_hands_of_a_two_hand_stream(tmp_path):
    from tests.test_live import _two_hand_records

    records = _two_hand_records(300, apart_m=0.1)
    stop = threading.Event()
    with Streamer(["ws://127.0.0.1:0"], hands=("right", "left")) as streamer:
        worker = threading.Thread(
            target=replay, args=(records, streamer), kwargs={"loop": True, "stop": stop.is_set}
        )
        worker.start()
        try:
            img = _drawn_screenshot(streamer.sinks[0].page_url, tmp_path, "both")
        finally:
            stop.set()
            worker.join(timeout=10)
    drawn = coloured(img)
    w = img.shape[1]
    columns = drawn[60:].sum(axis=0)  # below the status line
    left_half, right_half = columns[: w // 2].sum(), columns[w // 2 :].sum()
    # the right hand (x > 0) right of the image's centre, the left hand left of it, apart
    assert left_half > 1500 and right_half > 1500, (left_half, right_half)
    assert columns[w // 2 - 10 : w // 2 + 10].sum() == 0, "the hands should not meet"
