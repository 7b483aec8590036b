"""``dotglove demo``: render a short take, track it, score it, and show it.

The embedded default: three clips (wrist rotation palm-up ↔ palm-down, fist close/open, a
pinch) rendered by ``synth`` with the committed hand and glove, tracked by the full
pipeline, scored against the rendered truth. Writes the tracked results (``poses.jsonl``,
NPZ, C3D, BVH), ``overlay.mp4`` (left camera with dots, labels and the fitted skeleton),
``overlay.png`` (one frame of it), ``viewer.html`` (the 3D replay) and ``summary.json``.

``--hands both`` (:func:`run_demo_both`): one two-hand clip instead, both hands clapping
(:data:`DEMO_CLIPS_BOTH`, ``synth.record_two_hands_to``), tracked by
:func:`dotglove.track_both.track_two_hands` and scored per hand; the same files, the
exports per hand in ``right/`` and ``left/``, both hands in the overlay and the replay.
"""

from __future__ import annotations

import json
import logging
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from capture import Take, Truth
from dotglove.evaluate import frame_truth
from dotglove.offline import format_summary as format_one_hand
from dotglove.offline import track_take
from dotglove.pipeline import FrameResult, PipelineOptions
from dotglove.present import (
    OverlayWriter,
    TwoHandOverlayWriter,
    view_of_result,
    write_hands_html,
    write_html,
)
from handmodel import DotGloveError, load_glove, load_hand
from synth import record

log = logging.getLogger(__name__)

DEMO_CLIPS: tuple[tuple[str, int], ...] = (("wrist_rotation", 60), ("fist", 45), ("pinch", 45))


def concat_takes(takes: list[Take]) -> Take:
    """One in-memory take of several clips of the same rig (truth concatenated)."""
    left, right = [], []
    for t in takes:
        for i in range(t.n_frames):
            a, b = t.frame(i)
            left.append(a)
            right.append(b)
    truths = [t.truth for t in takes]
    truth = None
    if all(tr is not None for tr in truths):
        first = truths[0]
        truth = Truth(
            joint_names=first.joint_names,
            q=np.vstack([tr.q for tr in truths]),
            dot_ids=first.dot_ids,
            xyz_cam_m=np.vstack([tr.xyz_cam_m for tr in truths]),
            visible_left=np.vstack([tr.visible_left for tr in truths]),
            visible_right=np.vstack([tr.visible_right for tr in truths]),
            uv_left_px=np.vstack([tr.uv_left_px for tr in truths]),
            uv_right_px=np.vstack([tr.uv_right_px for tr in truths]),
        )
    return Take.from_arrays(
        takes[0].rig,
        left,
        right,
        takes[0].fps,
        truth,
        meta={"clips": [t.meta.get("motion") for t in takes]},
    )


def run_demo(
    out_dir: str | Path,
    *,
    clips: tuple[tuple[str, int], ...] | None = None,
    seed: int = 0,
    live: bool = False,
    progress: bool = True,
    side: str = "right",
) -> dict[str, Any]:
    """Render, track, score and write everything; returns the summary (JSON-ready).

    ``side``: the hand rendered and tracked (the left wears the left glove); ``"both"``:
    :func:`run_demo_both`. ``clips``: default :data:`DEMO_CLIPS` (both hands:
    :data:`DEMO_CLIPS_BOTH`).
    """
    if side == "both":
        clips = DEMO_CLIPS_BOTH if clips is None else clips
        return run_demo_both(out_dir, clips=clips, seed=seed, live=live, progress=progress)
    clips = DEMO_CLIPS if clips is None else clips
    out = Path(out_dir)
    hand, glove = load_hand(side=side), load_glove(side=side)
    take = concat_takes(
        [record(m, n, seed=seed + k, hand=hand, glove=glove) for k, (m, n) in enumerate(clips)]
    )
    truth = take.truth
    if truth is None:  # a rendered take always has truth; guard the invariant anyway
        raise DotGloveError("the demo take has no truth")
    views = []
    middle = take.n_frames // 2
    with ExitStack() as stack:
        overlays = stack.enter_context(OverlayWriter(out, hand, take.rig, "video", take.fps))
        live_viewer = None
        if live:
            from viewer import LiveViewer

            live_viewer = stack.enter_context(
                LiveViewer(hand, glove, rig=take.rig, color_mode="correct")
            )
            log.warning("live viewer at %s", live_viewer.url)

        def on_frame(result: FrameResult, left: np.ndarray | None, _right: object) -> None:
            f = result.frame
            view = view_of_result(result, frame_truth(truth, f), truth.q[f])
            if view is not None:
                views.append(view)
                if live_viewer is not None:
                    live_viewer.show(view)
            img = overlays.add(result, left)
            if img is not None and f == middle:
                cv2.imwrite(str(out / "overlay.png"), img)

        summary = track_take(
            take,
            out,
            options=PipelineOptions(),
            hand=hand,
            glove=glove,
            progress=progress,
            on_frame=on_frame,
        )
    html = write_html(
        out / "viewer.html", hand, glove, views[::2], take.rig, take.fps / 2, **_REPLAY
    )
    return _finish(
        out, summary.to_json(), overlays.path, html, [f"{m} ({n} frames)" for m, n in clips]
    )


# The replay of a demo: every other frame (half the rate), labels scored against the truth.
_REPLAY = {"color_mode": "correct", "title": "dotglove demo"}


def _finish(out: Path, doc: dict, overlay: Path, html: Path, clips: list[str]) -> dict[str, Any]:
    """The summary with the demo's own outputs and clips, written to ``summary.json``."""
    doc["outputs"]["overlay"] = str(overlay)
    doc["outputs"]["viewer"] = str(html)
    doc["clips"] = clips
    (out / "summary.json").write_text(json.dumps(doc, indent=2) + "\n")
    return doc


#: The two-hand demo: both hands facing the cameras, turning to face each other, and a
#: clap (``synth.CONTACT_MOTIONS``; 2 s).
DEMO_CLIPS_BOTH: tuple[tuple[str, int], ...] = (("clapping", 60),)


def run_demo_both(
    out_dir: str | Path,
    *,
    clips: tuple[tuple[str, int], ...] = DEMO_CLIPS_BOTH,
    seed: int = 0,
    live: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """:func:`run_demo` for both hands: render one two-hand clip (a contact motion or a
    one-hand motion side by side), track both hands, score each against its truth and
    write the results, the overlay and the replay of both; returns the summary."""
    import tempfile

    from capture import read_take
    from dotglove.outputs import OutputLock
    from dotglove.track_both import track_two_hands, two_hand_models, two_hand_truths
    from synth import record_two_hands_to

    if live:
        raise DotGloveError("--live shows one hand, so far: run the demo without --hands both")
    if len(clips) != 1:
        raise DotGloveError(f"the two-hand demo renders one clip, got {len(clips)}: {clips}")
    ((motion, n_frames),) = clips
    out = Path(out_dir)
    models = two_hand_models()  # the committed hands and gloves, as tracked
    hands = {s: hand for s, (hand, _) in models.items()}
    views: list[dict] = []
    middle = n_frames // 2
    with OutputLock(out), tempfile.TemporaryDirectory(prefix=".demo-take-", dir=out) as tmp:
        folder = record_two_hands_to(
            Path(tmp) / "take", motion, n_frames, seed=seed, progress=False
        )
        take = read_take(folder)
        truths = two_hand_truths(take, folder)
        if set(truths) != set(hands):  # rendered takes always have both; guard anyway
            raise DotGloveError(f"the demo take has truth for {sorted(truths)} only")
        with TwoHandOverlayWriter(out, hands, take.rig, "video", take.fps) as overlays:

            def on_frame(result: Any, left: np.ndarray | None, _right: object) -> None:
                f = result.frame
                row = {
                    s: view_of_result(r, frame_truth(truths[s], f), truths[s].q[f])
                    for s, r in result.hands.items()
                }
                if any(v is not None for v in row.values()):
                    views.append(row)
                img = overlays.add(result, left)
                if img is not None and f == middle:
                    cv2.imwrite(str(out / "overlay.png"), img)

            doc = track_two_hands(
                take,
                out,
                overwrite=True,
                progress=progress,
                truths=truths,
                hands=models,
                on_frame=on_frame,
            )
    html = write_hands_html(
        out / "viewer.html", models, views[::2], take.rig, take.fps / 2, **_REPLAY
    )
    return _finish(out, doc, overlays.path, html, [f"{motion} ({n_frames} frames, both hands)"])


def format_summary(doc: dict[str, Any]) -> str:
    """The demo's summary for a person: one hand's table, or one per hand."""
    if "hands" in doc:
        from dotglove.track_both import format_two_hands

        return format_two_hands(doc)
    return format_one_hand(doc)


__all__ = [
    "DEMO_CLIPS",
    "DEMO_CLIPS_BOTH",
    "concat_takes",
    "format_summary",
    "run_demo",
    "run_demo_both",
]
