"""Results as a person sees them: viewer frames, the HTML replay and 2D overlays.

Glue between the application's results (:class:`~dotglove.pipeline.FrameResult`,
``poses.jsonl`` records) and :mod:`viewer`, which knows only plain arrays.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from capture import CaptureError, Take, Truth, load_truth
from capture.take import LEFT_TRUTH_FILE
from dotglove.evaluate import FrameTruth, true_dot_of_detections
from dotglove.formats import HAND_SIDES, PoseRecord, dot_index, poses_hands, poses_side, read_poses
from dotglove.pipeline import FrameResult
from dotglove.twohands import TwoHandResult
from handmodel import DotGloveError, Glove, HandModel, load_glove, load_hand
from identify import StereoCameras
from viewer import (
    CameraView,
    FrameView,
    ViewerError,
    draw_overlay,
    export_hands_html,
    export_html,
)

log = logging.getLogger(__name__)


def _correct(labels: np.ndarray, xyz: np.ndarray, truth: FrameTruth | None) -> np.ndarray | None:
    if truth is None:
        return None
    return (labels >= 0) & (labels == true_dot_of_detections(xyz, truth))


def view_of_result(
    result: FrameResult, truth: FrameTruth | None = None, q_truth: np.ndarray | None = None
) -> FrameView | None:
    """The viewer frame of a live result (None when the frame has no pose)."""
    if result.q is None:
        return None
    xyz = result.dots.xyz_cam_m
    return FrameView(
        q=result.q,
        dots_xyz_cam_m=xyz,
        dots_hue_deg=result.dots.hue_deg,
        labels=result.model_id,
        correct=_correct(result.model_id, xyz, truth),
        outlier=result.outlier,
        q_truth=q_truth,
        digit_status={d: r.status for d, r in result.digits.items()} or None,
    )


def view_of_record(
    rec: PoseRecord,
    glove: Glove,
    truth: FrameTruth | None = None,
    q_truth: np.ndarray | None = None,
    index: dict[int, int] | None = None,
) -> FrameView | None:
    """The viewer frame of one ``poses.jsonl`` record (None when it has no pose).

    ``poses.jsonl`` keeps no hue for unlabelled dots, so a replay shows labelled dots only,
    in their glove hue. ``index``: the glove's id → row (made here when not given).
    """
    if rec.q is None:
        return None
    index = dot_index(glove.ids) if index is None else index
    keep = rec.dots[:, 0] >= 0
    ids = rec.dots[keep, 0].astype(np.int64)
    xyz = rec.dots[keep, 1:]
    hue = glove.hue_deg[[index[int(i)] for i in ids]] if ids.size else np.zeros(0)
    return FrameView(
        q=rec.q,
        dots_xyz_cam_m=xyz,
        dots_hue_deg=hue,
        labels=ids,
        correct=_correct(ids, xyz, truth),
        outlier=np.isin(ids, rec.outliers),
        q_truth=q_truth,
        digit_status={d: v["status"] for d, v in rec.digits.items()} if rec.digits else None,
    )


def views_of_records(
    records: Sequence[PoseRecord],
    glove: Glove,
    truths: Sequence[FrameTruth] | None = None,
    q_truth: np.ndarray | None = None,
    stride: int = 1,
) -> list[FrameView]:
    """Viewer frames of ``poses.jsonl`` records (:func:`view_of_record`), every
    ``stride``-th; frames without a pose are skipped."""
    index = dot_index(glove.ids)
    views = []
    for f in range(0, len(records), max(1, int(stride))):
        truth = truths[f] if truths is not None else None
        qt = None if q_truth is None else q_truth[f]
        view = view_of_record(records[f], glove, truth, qt, index)
        if view is not None:
            views.append(view)
    return views


@dataclass(frozen=True)
class HandRecords:
    """One hand of a result as the viewer reads it: its records, glove and (optional) truth.

    Attributes
    ----------
    records : list of PoseRecord
        Every frame of the hand, in order.
    glove : Glove
        The glove it wore (hues of its labelled dots).
    truths : list of FrameTruth or None
        Per frame, the rendered truth (for the ``correct`` colours).
    q_truth : (F, 27) array or None
        Per frame, the true configuration (drawn as the ghost beside the hand).
    """

    records: Sequence[PoseRecord]
    glove: Glove
    truths: Sequence[FrameTruth] | None = None
    q_truth: np.ndarray | None = None


def views_of_hands(
    hands: Mapping[str, HandRecords], stride: int = 1
) -> list[dict[str, FrameView | None]]:
    """Viewer frames of several hands of one result (``{"right": …, "left": …}``), every
    ``stride``-th: per frame ``{side: FrameView or None}`` (None: that hand has no pose
    then); frames where no hand has a pose are skipped."""
    n = {len(h.records) for h in hands.values()}
    if len(n) != 1:
        raise DotGloveError(f"the hands of one result must have as many frames, got {n}")
    index = {s: dot_index(h.glove.ids) for s, h in hands.items()}
    rows = []
    for f in range(0, n.pop(), max(1, int(stride))):
        row = {
            s: view_of_record(
                h.records[f],
                h.glove,
                None if h.truths is None else h.truths[f],
                None if h.q_truth is None else h.q_truth[f],
                index[s],
            )
            for s, h in hands.items()
        }
        if any(v is not None for v in row.values()):
            rows.append(row)
    return rows


def write_html(
    path: str | Path,
    hand: HandModel,
    glove: Glove,
    views: Sequence[FrameView],
    rig: StereoCameras | None,
    fps: float,
    color_mode: str = "hue",
    title: str = "dotglove",
) -> Path:
    """One self-contained HTML replay (meshcat static export with a time slider)."""
    return export_html(
        hand, list(views), path, fps, glove=glove, rig=rig, color_mode=color_mode, title=title
    )


def write_hands_html(
    path: str | Path,
    hands: Mapping[str, tuple[HandModel, Glove]],
    views: Sequence[Mapping[str, FrameView | None]],
    rig: StereoCameras | None,
    fps: float,
    color_mode: str = "hue",
    title: str = "dotglove",
) -> Path:
    """Both hands of a result in one HTML replay (``hands``: ``{side: (hand, glove)}``;
    ``views``: :func:`views_of_hands`), each hand its own mesh, dots and ghost."""
    return export_hands_html(
        {s: h for s, (h, _) in hands.items()},
        list(views),
        path,
        fps,
        gloves={s: g for s, (_, g) in hands.items()},
        rig=rig,
        color_mode=color_mode,
        title=title,
    )


def _hand_text(result: FrameResult) -> str:
    text = f"{result.status}  {int(np.sum(result.model_id >= 0))} labels"
    unsure = [d for d, r in result.digits.items() if r.status != "tracked"]
    if result.q is not None and unsure:
        text += "  uncertain: " + ",".join(unsure)
    return text


def _draw_hand(
    image_bgr: np.ndarray,
    result: FrameResult,
    hand: HandModel,
    rig: StereoCameras,
    status: str | None,
    skeleton_bgr: tuple[int, int, int] | None = None,
) -> np.ndarray:
    camera = CameraView(np.asarray(rig.K_left), np.asarray(rig.dist_left), np.zeros(3), np.zeros(3))
    q = result.q
    # Every label would cover the hand in text: write one in sixteen.
    sparse = np.where(np.arange(len(result.model_id)) % 16 == 0, result.model_id, -1)
    return draw_overlay(
        image_bgr,
        dots_uv_px=result.dots.uv_left_px,
        dots_hue_deg=result.dots.hue_deg,
        labels=sparse,
        hand=hand if q is not None else None,
        q=q,
        camera=camera if q is not None else None,
        status=status,
        dot_radius_px=3,
        digit_status={d: r.status for d, r in result.digits.items()},
        skeleton_bgr=skeleton_bgr,
    )


def overlay(
    left_bgr: np.ndarray, result: FrameResult, hand: HandModel, rig: StereoCameras
) -> np.ndarray:
    """The left image with detected dots, their labels and the fitted skeleton."""
    return _draw_hand(left_bgr, result, hand, rig, f"frame {result.frame}  {_hand_text(result)}")


#: Each hand's skeleton in a two-hand overlay (BGR): the right the one-hand yellow, the
#: left cyan.
SKELETON_BGR: dict[str, tuple[int, int, int]] = {"right": (0, 230, 255), "left": (255, 200, 0)}


def overlay_two_hands(
    left_bgr: np.ndarray,
    result: TwoHandResult,
    hands: Mapping[str, HandModel],
    rig: StereoCameras,
) -> np.ndarray:
    """The left image with both hands (:class:`~dotglove.twohands.TwoHandResult`): each
    hand's dots, labels and fitted skeleton (in :data:`SKELETON_BGR`), and a status line
    per hand. A dot neither hand claimed is in both hands' dots and drawn once over."""
    img = left_bgr
    lines = [f"frame {result.frame}"]
    for side, r in result.hands.items():
        lines.append(f"{side}  {_hand_text(r)}")
        last = len(lines) == len(result.hands) + 1
        status = "\n".join(lines) if last else None
        img = _draw_hand(img, r, hands[side], rig, status, SKELETON_BGR.get(side))
    return img


#: Overlay video codecs, best first: H.264, then VP9 (both play in browsers), then MPEG-4
#: Part 2 (which browsers do not play), as OpenCV's FFmpeg offers them. OpenCV's wheels
#: ship FFmpeg without an H.264 encoder; VP9 is there, at about 35 ms a 640×480 frame.
VIDEO_CODECS = ("avc1", "vp09", "mp4v")
_codec_cache: dict[tuple[int, int], str] = {}


def video_codec(size: tuple[int, int], fps: float = 30.0) -> str:
    """The first of :data:`VIDEO_CODECS` that OpenCV can encode here (probed once)."""
    if size in _codec_cache:
        return _codec_cache[size]
    import tempfile

    level = cv2.getLogLevel()
    cv2.setLogLevel(0)  # silent: probing a missing encoder logs errors
    try:
        with tempfile.TemporaryDirectory(prefix="dotglove-codec-") as tmp:
            for codec in VIDEO_CODECS:
                w = cv2.VideoWriter(
                    str(Path(tmp) / "probe.mp4"), cv2.VideoWriter_fourcc(*codec), fps, size
                )
                ok = w.isOpened()
                w.release()
                if ok:
                    _codec_cache[size] = codec
                    return codec
    finally:
        cv2.setLogLevel(level)
    raise ViewerError("OpenCV can encode none of the video codecs " + ", ".join(VIDEO_CODECS))


class OverlayWriter:
    """Stream overlay frames to ``overlay.mp4`` or to ``overlay/NNNNNN.png`` as they come.

    Use as a context manager; :meth:`add` takes each result with its left image (frames
    without an image, like unreadable ones, are skipped). The video is H.264 or VP9 where
    OpenCV can encode them (:func:`video_codec`), else MPEG-4; it is written under a
    temporary name and renamed when closed. With ``keep`` (a resumed run) the frames of an
    existing ``overlay.mp4`` are copied first, so the overlay keeps the frames from before
    the resume (re-encoded); PNG overlays of earlier frames simply stay.
    """

    def __init__(
        self,
        out_dir: str | Path,
        hand: HandModel,
        rig: StereoCameras,
        kind: str = "video",
        fps: float = 30.0,
        keep: bool = False,
    ) -> None:
        if kind not in ("video", "png"):
            raise ViewerError(f"overlay kind must be 'video' or 'png', got {kind!r}")
        self.hand, self.rig, self.kind, self.fps = hand, rig, kind, float(fps)
        out = Path(out_dir)
        self.path = out / ("overlay.mp4" if kind == "video" else "overlay")
        self._tmp = out / f".overlay.{os.getpid()}.partial.mp4"
        (self.path if kind == "png" else out).mkdir(parents=True, exist_ok=True)
        self._video: cv2.VideoWriter | None = None
        self.keep = keep
        self.count = 0
        self.kept = 0
        self.codec = ""

    def _open_video(self, w: int, h: int) -> cv2.VideoWriter:
        self.codec = video_codec((w, h), self.fps)
        video = cv2.VideoWriter(
            str(self._tmp), cv2.VideoWriter_fourcc(*self.codec), self.fps, (w, h)
        )
        if not video.isOpened():
            raise ViewerError(f"OpenCV cannot write the video {str(self.path)!r}")
        if self.keep and self.path.is_file():
            cap = cv2.VideoCapture(str(self.path))
            while cap.isOpened():
                ok, img = cap.read()
                if not ok or img is None:
                    break
                if img.shape[:2] == (h, w):
                    video.write(img)
                    self.kept += 1
            cap.release()
            log.info("overlay: kept %d frames from before the resume", self.kept)
            if self.kept == 0:
                log.warning(
                    "overlay: %s from before the resume is unreadable; the overlay starts "
                    "at the resumed frame",
                    self.path,
                )
        return video

    def add(self, result: FrameResult, left_bgr: np.ndarray | None) -> np.ndarray | None:
        """Draw and write one frame; returns the overlay image (None without an image)."""
        if left_bgr is None:
            return None
        img = self.draw(result, left_bgr)
        if self.kind == "png":
            if not cv2.imwrite(str(self.path / f"{result.frame:06d}.png"), img):
                raise ViewerError(f"cannot write {str(self.path / f'{result.frame:06d}.png')!r}")
        else:
            if self._video is None:
                h, w = img.shape[:2]
                self._video = self._open_video(w, h)
            self._video.write(img)
        self.count += 1
        return img

    def draw(self, result: FrameResult, left_bgr: np.ndarray) -> np.ndarray:
        """One frame's overlay image (:func:`overlay`)."""
        return overlay(left_bgr, result, self.hand, self.rig)

    def close(self) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None
            os.replace(self._tmp, self.path)

    def __enter__(self) -> OverlayWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _hand_truth(take: Take, folder: str | Path, side: str, color_mode: str) -> Truth | None:
    """The truth of hand ``side`` in a take (None without one): a two-hand take keeps the
    left's in ``truth_left.npz``. Unreadable, it only costs the decoration, except for the
    ``correct`` colours, which need it."""
    if not take.has_truth:
        return None
    try:
        t = take.truth
        if side == "left" and take.shown_side == "both":
            t = load_truth(Path(folder) / LEFT_TRUTH_FILE)
    except CaptureError as exc:
        if color_mode == "correct":
            raise
        log.warning("showing no truth: %s", exc)
        return None
    return t


def view_result(
    result: str | Path,
    html: str | Path,
    *,
    take: str | Path | None = None,
    rig: str | Path | None = None,
    hand: str | None = None,
    color_mode: str = "hue",
    stride: int = 1,
) -> tuple[Path, int, tuple[str, ...]]:
    """``dotglove view``: a result (``poses.jsonl`` or its folder) as one HTML replay.

    A two-hand result shows both hands in one scene, unless ``hand`` (``"right"``,
    ``"left"``) picks one. ``take``: its folder, for the rig and each hand's truth (the
    ghost, the ``correct`` colours); else ``rig``, a rig YAML, for the cameras. Returns
    the page, its frame count and the hands it shows.
    """
    from capture import load_rig, read_take
    from dotglove.evaluate import frame_truth

    result = Path(result)
    poses = result / "poses.jsonl" if result.is_dir() else result
    both = hand is None and poses_hands(poses) == HAND_SIDES
    the_take = read_take(take) if take is not None else None
    cameras = the_take.rig if the_take is not None else (load_rig(rig) if rig else None)
    hands: dict[str, tuple[HandModel, HandRecords]] = {}
    fps = 30.0
    for want in HAND_SIDES if both else (hand,):
        header, records = read_poses(poses, want)
        side = poses_side(header)
        fps = float(header.get("fps") or 30.0) / stride
        t = None if the_take is None else _hand_truth(the_take, take, side, color_mode)
        if color_mode == "correct" and t is None:
            raise DotGloveError("--color-mode correct needs --take with a truth.npz")
        truths = None if t is None else [frame_truth(t, f) for f in range(t.n_frames)]
        h = HandRecords(records, load_glove(side=side), truths, None if t is None else t.q)
        hands[side] = (load_hand(side=side), h)
    if both:
        views: list = views_of_hands({s: h for s, (_, h) in hands.items()}, stride=stride)
    else:
        ((model, h),) = hands.values()
        views = views_of_records(h.records, h.glove, h.truths, h.q_truth, stride=stride)
    if not views:
        raise DotGloveError(f"{poses} has no frame with a pose to show")
    if both:
        models = {s: (m, h.glove) for s, (m, h) in hands.items()}
        path = write_hands_html(html, models, views, cameras, fps, color_mode=color_mode)
    else:
        path = write_html(html, model, h.glove, views, cameras, fps, color_mode=color_mode)
    return path, len(views), tuple(hands)


class TwoHandOverlayWriter(OverlayWriter):
    """:class:`OverlayWriter` of a two-hand run: :meth:`add` takes a
    :class:`~dotglove.twohands.TwoHandResult` and draws both hands
    (:func:`overlay_two_hands`). ``hands``: ``{"right": HandModel, "left": HandModel}``."""

    def __init__(
        self,
        out_dir: str | Path,
        hands: Mapping[str, HandModel],
        rig: StereoCameras,
        kind: str = "video",
        fps: float = 30.0,
        keep: bool = False,
    ) -> None:
        if set(hands) != set(HAND_SIDES):
            raise ViewerError(f"hands must map {HAND_SIDES} to hand models, got {sorted(hands)}")
        super().__init__(out_dir, hands["right"], rig, kind, fps, keep)
        self.hands = dict(hands)

    def draw(self, result: TwoHandResult, left_bgr: np.ndarray) -> np.ndarray:  # type: ignore[override]
        return overlay_two_hands(left_bgr, result, self.hands, self.rig)


@contextmanager
def two_hand_overlay(
    out_dir: str | Path,
    take: Take,
    kind: str | None,
    hands: Mapping[str, HandModel],
    *,
    keep: bool = False,
) -> Iterator[Callable[[TwoHandResult, np.ndarray | None, np.ndarray | None], None] | None]:
    """The ``on_frame`` of :func:`dotglove.track_both.track_two_hands` that writes the
    two-hand overlay of ``kind`` (``"video"``, ``"png"``; None: yields None, no overlay)
    into ``out_dir``, drawn with ``hands`` (``{side: HandModel}``, those the run tracks).
    ``keep``: a resumed run (:class:`OverlayWriter`)."""
    if kind is None:
        yield None
        return
    with TwoHandOverlayWriter(out_dir, hands, take.rig, kind, take.fps, keep=keep) as writer:

        def on_frame(result: TwoHandResult, left: np.ndarray | None, _right: object) -> None:
            writer.add(result, left)

        yield on_frame
