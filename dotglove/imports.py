"""``dotglove import``: other systems' recordings and calibrations into the project's files.

A real user has files like these; each action turns one kind into what the rest of the
project reads::

    dotglove import markers recording.tsv --out markers.c3d      # TSV, C3D, TRC, STB .mat
    dotglove import rig camera_params.json --out rig.yaml        # STB's rectified pair
    dotglove import rig camera_parameters/ --unit-mm 40 --size 720x720 --out rig.yaml
    dotglove import take --left cam0.mp4 --right cam1.mp4 --rig camera_parameters/ \\
        --unit-mm 40 --out takes/room                           # videos, images or folders

Marker files are read by :func:`capture.markers.read_markers` and written as C3D or TRC
(by the output's extension); calibrations by :func:`capture.calibfiles.read_calibration`.
A take from two ``.mp4`` videos keeps them byte for byte (``left.mp4``, ``right.mp4``: no
second lossy encoding); images (files or folders) become PNG sequences.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from handmodel import DotGloveError

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class ImportRefused(DotGloveError):
    """An import that cannot be done (the message says why)."""


def _size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ImportRefused(f"--size must be WIDTHxHEIGHT in pixels, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise ImportRefused(f"--size must be positive, got {text!r}")
    return w, h


def _frames_arg(text: str | None) -> tuple[int, int | None]:
    if text is None:
        return 0, None
    a, sep, b = text.partition(":")
    try:
        start = int(a) if a else 0
        stop = int(b) if b else None
    except ValueError:
        raise ImportRefused(f"--frames must be START:STOP, got {text!r}") from None
    if not sep:
        raise ImportRefused(f"--frames must be START:STOP, got {text!r}")
    return start, stop


def _cmd_markers(args: argparse.Namespace) -> int:
    from capture.markers import read_markers, read_stb_keypoints, write_markers

    src = Path(args.source)
    rec = (
        read_stb_keypoints(src, fps=args.fps)
        if src.suffix.lower() == ".mat" and args.fps
        else read_markers(src)
    )
    if args.markers:
        rec = rec.select([n.strip() for n in args.markers.split(",") if n.strip()])
    start, stop = _frames_arg(args.frames)
    if start or stop is not None:
        rec = rec.frames(start, stop)
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True)
    write_markers(rec, out)
    sys.stdout.write(f"{rec.summary()}\nwrote {out}\n")
    return 0


def _cmd_rig(args: argparse.Namespace) -> int:
    from capture import save_rig
    from capture.calibfiles import read_calibration

    unit_m = None if args.unit_mm is None else args.unit_mm * 1e-3
    rig = read_calibration(
        args.source, image_size=_size(args.size), unit_m=unit_m, camera=args.camera
    )
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True)
    save_rig(rig, out)
    w, h = rig.image_size
    sys.stdout.write(
        f"rig {w}x{h} px, baseline {rig.baseline_m * 1e3:.1f} mm, "
        f"fx {rig.K_left[0, 0]:.1f} / {rig.K_right[0, 0]:.1f} px, "
        f"{'with' if rig.has_distortion else 'no'} distortion\nwrote {out}\n"
    )
    return 0


class _Frames:
    """The frames of one camera: a video, an image file or a folder of images."""

    def __init__(self, path: Path, side: str) -> None:
        self.path = path
        if path.is_dir():
            self.files = sorted(p for p in path.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
            if not self.files:
                raise ImportRefused(f"--{side} folder {str(path)!r} holds no images")
            self.video = None
        elif path.suffix.lower() in _IMAGE_SUFFIXES:
            self.files, self.video = [path], None
        elif path.is_file():
            cap = cv2.VideoCapture(str(path))
            if not cap.isOpened():
                raise ImportRefused(f"--{side} {str(path)!r} is not a readable video")
            self.video = cap
            self.files = []
        else:
            raise ImportRefused(f"--{side} {str(path)!r} does not exist")

    def first(self) -> np.ndarray:
        if self.video is None:
            return self.read(0)
        ok, img = self.video.read()
        self.video.set(cv2.CAP_PROP_POS_FRAMES, 0)
        if not ok:
            raise ImportRefused(f"cannot decode the first frame of {str(self.path)!r}")
        return img

    def read(self, i: int) -> np.ndarray:
        img = cv2.imread(str(self.files[i]), cv2.IMREAD_COLOR)
        if img is None:
            raise ImportRefused(f"cannot read image {str(self.files[i])!r}")
        return img

    def __len__(self) -> int:
        if self.video is not None:
            return int(self.video.get(cv2.CAP_PROP_FRAME_COUNT))
        return len(self.files)

    @property
    def fps(self) -> float:
        return float(self.video.get(cv2.CAP_PROP_FPS) or 0.0) if self.video is not None else 0.0


def import_take(
    out: str | Path,
    rig_source: str | Path,
    left: str | Path,
    right: str | Path,
    *,
    unit_m: float | None = None,
    camera: str = "BB2Stereo",
    fps: float | None = None,
    source: str = "import",
) -> Path:
    """Make a take folder from two cameras' frames and any readable calibration.

    Parameters
    ----------
    out : path
        Take folder to create (must not exist or be empty).
    rig_source : path
        A calibration :func:`capture.calibfiles.read_calibration` reads; the image size
        is taken from the frames.
    left, right : path
        Each a video, an image file or a folder of images (sorted by name).
    unit_m : float, optional
        Length of one calibration unit [m] (``c*.dat`` calibrations need it).
    fps : float, optional
        Frame rate [Hz]; default the videos' (30 Hz for images).
    source : str
        ``source`` field of ``take.json``.
    """
    from capture import TakeError, save_rig
    from capture.calibfiles import read_calibration
    from capture.take import TAKE_FORMAT, TAKE_VERSION, TakeWriter

    out = Path(out)
    lf, rf = _Frames(Path(left), "left"), _Frames(Path(right), "right")
    if len(lf) != len(rf):
        raise ImportRefused(f"the left camera has {len(lf)} frames, the right {len(rf)}")
    l0, r0 = lf.first(), rf.first()
    if l0.shape != r0.shape:
        raise ImportRefused(
            f"left frames are {l0.shape[1]}x{l0.shape[0]} px, right {r0.shape[1]}x{r0.shape[0]}"
        )
    size = (int(l0.shape[1]), int(l0.shape[0]))
    rig = read_calibration(rig_source, image_size=size, unit_m=unit_m, camera=camera)
    rate = float(fps or lf.fps or 30.0)
    meta: dict[str, Any] = {
        "source": source,
        "origin": {"left": str(left), "right": str(right), "rig": str(rig_source)},
    }
    both_mp4 = lf.video is not None and rf.video is not None
    if both_mp4 and Path(left).suffix.lower() == Path(right).suffix.lower() == ".mp4":
        if out.exists() and any(out.iterdir()):
            raise TakeError(f"take folder {str(out)!r} exists and is not empty")
        out.mkdir(parents=True, exist_ok=True)
        save_rig(rig, out / "rig.yaml")
        shutil.copyfile(left, out / "left.mp4")
        shutil.copyfile(right, out / "right.mp4")
        doc = {
            "format": TAKE_FORMAT,
            "version": TAKE_VERSION,
            "fps": rate,
            "n_frames": len(lf),
            "layout": "video",
            **meta,
        }
        (out / "take.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        return out
    writer = TakeWriter(out, rig, rate, "png", meta)
    n = len(lf)
    for i in range(n):
        if lf.video is not None:
            ok_l, li = lf.video.read()
            ok_r, ri = rf.video.read()
            if not (ok_l and ok_r):
                raise ImportRefused(f"cannot decode frame {i} of the videos")
        else:
            li, ri = lf.read(i), rf.read(i)
        writer.add(li, ri)
    return writer.close()


def _cmd_take(args: argparse.Namespace) -> int:
    from capture import read_take

    unit_m = None if args.unit_mm is None else args.unit_mm * 1e-3
    path = import_take(
        args.out, args.rig, args.left, args.right, unit_m=unit_m, camera=args.camera, fps=args.fps
    )
    take = read_take(path)
    w, h = take.rig.image_size
    sys.stdout.write(
        f"wrote take {path}: {take.n_frames} frames of {w}x{h} px at {take.fps:g} Hz, "
        f"baseline {take.rig.baseline_m * 1e3:.1f} mm\n"
    )
    return 0


def register(sub: Any) -> argparse.ArgumentParser:
    """Add the ``import`` subcommand (actions ``markers``, ``rig``, ``take``)."""
    text = "turn other systems' marker files, calibrations and videos into the project's files"
    p = sub.add_parser("import", help=text, description=text)
    actions = p.add_subparsers(dest="import_command", metavar="ACTION", required=True)

    text = "a marker file (Qualisys .tsv, .c3d, .trc, STB .mat) as C3D or TRC"
    m = actions.add_parser("markers", help=text, description=text)
    m.add_argument("source", help="the marker file")
    m.add_argument("--out", required=True, help="file to write: .c3d or .trc")
    m.add_argument("--markers", default=None, help="comma-separated subset of markers to keep")
    m.add_argument("--frames", default=None, metavar="START:STOP", help="keep these frames")
    m.add_argument("--fps", type=float, default=None, help="frame rate of an STB .mat (30)")
    m.set_defaults(func=_cmd_markers)

    units = "length of one calibration-board unit [mm] (c*.dat calibrations need it)"
    cams = "entry of an STB camera_params.json (BB2Stereo)"
    text = "a calibration (STB camera_params.json, c*.dat folder, rig YAML) as the rig YAML"
    r = actions.add_parser("rig", help=text, description=text)
    r.add_argument("source", help="camera_params.json, a folder of c*.dat files, or a rig YAML")
    r.add_argument("--out", required=True, help="rig YAML to write")
    r.add_argument("--unit-mm", type=float, default=None, help=units)
    r.add_argument("--size", default=None, metavar="WxH", help="image size [px]")
    r.add_argument("--camera", default="BB2Stereo", help=cams)
    r.set_defaults(func=_cmd_rig)

    text = "two cameras' videos or images and their calibration as a take folder"
    t = actions.add_parser("take", help=text, description=text)
    t.add_argument("--left", required=True, help="left camera: video, image or image folder")
    t.add_argument("--right", required=True, help="right camera, likewise")
    t.add_argument("--rig", required=True, help="calibration (any that `import rig` reads)")
    t.add_argument("--out", required=True, help="take folder to write (new or empty)")
    t.add_argument("--unit-mm", type=float, default=None, help=units)
    t.add_argument("--camera", default="BB2Stereo", help=cams)
    t.add_argument("--fps", type=float, default=None, help="frame rate [Hz] (the videos')")
    t.set_defaults(func=_cmd_take)
    return p
