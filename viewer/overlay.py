"""2D overlays on the camera images: detected dots, their labels, the fitted skeleton.

Images are OpenCV BGR ``uint8`` arrays. The skeleton is the hand's joint centres (link
frame origins) at the fitted ``q``, projected with ``cv2.projectPoints``.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike

from handmodel import DIGITS, FINGERS, HandModel
from viewer.frame import DIGIT_COLOURS_RGB, ViewerError
from viewer.scene import hue_rgb


def _chain(digit: str) -> tuple[str, ...]:
    if digit == "thumb":
        return ("wrist", "thumb_metacarpal", "thumb_proximal", "thumb_distal", "thumb_tip")
    return ("wrist", f"{digit}_proximal", f"{digit}_middle", f"{digit}_distal", f"{digit}_tip")


# Bones as pairs of frame names: each digit from the wrist out, and the knuckle line.
BONES: tuple[tuple[str, str], ...] = (
    *((c[i], c[i + 1]) for c in map(_chain, DIGITS) for i in range(len(c) - 1)),
    *((f"{a}_proximal", f"{b}_proximal") for a, b in itertools.pairwise(FINGERS)),
)
SKELETON_FRAMES: tuple[str, ...] = tuple(dict.fromkeys(f for bone in BONES for f in bone))


@dataclass(frozen=True, eq=False)
class CameraView:
    """One camera, as ``cv2.projectPoints`` wants it.

    Attributes
    ----------
    K : (3, 3) array
        Intrinsics [px].
    dist : (k,) array
        OpenCV distortion coefficients (k in 0, 4, 5, 8, 12, 14).
    rvec : (3,) array
        Rotation world -> camera as a Rodrigues vector [rad]; zeros for the left camera.
    tvec : (3,) array
        Translation world -> camera [m]; zeros for the left camera.
    """

    K: np.ndarray
    dist: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        dist = np.asarray(self.dist, dtype=float).reshape(-1)
        rvec = np.asarray(self.rvec, dtype=float).reshape(-1)
        tvec = np.asarray(self.tvec, dtype=float).reshape(-1)
        if K.shape != (3, 3) or rvec.shape != (3,) or tvec.shape != (3,):
            raise ViewerError(
                f"CameraView needs K (3, 3), rvec (3,), tvec (3,); got {K.shape}, "
                f"{rvec.shape}, {tvec.shape}"
            )
        if dist.size not in (0, 4, 5, 8, 12, 14):
            raise ViewerError(f"dist must have 0, 4, 5, 8, 12 or 14 entries, got {dist.size}")
        for name, value in (("K", K), ("dist", dist), ("rvec", rvec), ("tvec", tvec)):
            object.__setattr__(self, name, value)

    @classmethod
    def from_R_t(
        cls, K: ArrayLike, dist: ArrayLike, R_cam_world: ArrayLike, t_cam_world_m: ArrayLike
    ) -> CameraView:
        """From a rotation matrix, e.g. the right camera of a rig: ``R``, ``T``."""
        rvec, _ = cv2.Rodrigues(np.asarray(R_cam_world, dtype=float))
        return cls(np.asarray(K), np.asarray(dist), rvec.reshape(3), np.asarray(t_cam_world_m))

    def project(self, xyz_world_m: ArrayLike) -> np.ndarray:
        """(N, 2) pixel positions [px] of world points (N, 3) [m]."""
        xyz = np.asarray(xyz_world_m, dtype=float).reshape(-1, 3)
        if len(xyz) == 0:
            return np.zeros((0, 2))
        uv, _ = cv2.projectPoints(xyz, self.rvec, self.tvec, self.K, self.dist)
        return uv.reshape(-1, 2)

    def depth(self, xyz_world_m: ArrayLike) -> np.ndarray:
        """(N,) depth [m] of world points along this camera's z axis."""
        R, _ = cv2.Rodrigues(self.rvec)
        xyz = np.asarray(xyz_world_m, dtype=float).reshape(-1, 3)
        return xyz @ R[2] + self.tvec[2]


def skeleton_points(hand: HandModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """World positions [m] of the skeleton's joints (:data:`SKELETON_FRAMES`) at ``q``."""
    T = hand.placements(q, SKELETON_FRAMES)
    return {name: T[name].translation.copy() for name in SKELETON_FRAMES}


def _bgr(rgb: np.ndarray) -> tuple[int, int, int]:
    r, g, b = (round(255 * float(c)) for c in rgb)
    return (b, g, r)


def _pt(uv: np.ndarray) -> tuple[int, int]:
    return (round(float(uv[0])), round(float(uv[1])))


def draw_overlay(
    image_bgr: np.ndarray,
    *,
    dots_uv_px: ArrayLike | None = None,
    dots_hue_deg: ArrayLike | None = None,
    labels: ArrayLike | None = None,
    hand: HandModel | None = None,
    q: np.ndarray | None = None,
    camera: CameraView | None = None,
    status: str | None = None,
    dot_radius_px: int = 4,
    font_scale: float = 0.3,
    digit_status: dict[str, str] | None = None,
    skeleton_bgr: tuple[int, int, int] | None = None,
) -> np.ndarray:
    """A copy of a camera image with dots, labels, the projected skeleton and a status line.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8 or (H, W) uint8
        The camera image (grey images are converted to BGR).
    dots_uv_px : (N, 2) array, optional
        Detected dot centres [px] in this image.
    dots_hue_deg : (N,) array, optional
        Their hue [deg]; circles are drawn in it (white without it).
    labels : (N,) int array, optional
        Model dot id per dot, -1 for unlabelled (not written).
    hand, q, camera : optional
        Together: draw the skeleton of ``hand`` at ``q`` as seen by ``camera``.
    status : str, optional
        Text in the top left corner (a line per ``\\n``).
    digit_status : dict, optional
        ``{digit: status}``: the bones of ``uncertain`` and ``lost`` digits are drawn in
        :data:`~viewer.frame.DIGIT_COLOURS_RGB` instead of the skeleton's yellow.
    skeleton_bgr : (3,) ints, optional
        The skeleton's bones and joints in this BGR colour instead of yellow (to tell
        two hands apart in one image).
    """
    img = np.asarray(image_bgr)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ViewerError(f"image must be (H, W, 3) or (H, W) uint8, got {img.shape} {img.dtype}")
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()

    if (hand is None) != (q is None) or (q is not None and camera is None):
        raise ViewerError("the skeleton needs all of hand, q and camera")
    if hand is not None and q is not None and camera is not None:
        pts = skeleton_points(hand, q)
        names = list(pts)
        xyz = np.array([pts[n] for n in names])
        uv = dict(zip(names, camera.project(xyz), strict=True))
        front = dict(zip(names, camera.depth(xyz) > 1e-3, strict=True))
        digit_status = digit_status or {}
        bone_bgr = skeleton_bgr or (0, 230, 255)
        for a, b in BONES:
            if front[a] and front[b]:
                digit = b.split("_")[0] if a.split("_")[0] == b.split("_")[0] else None
                rgb = DIGIT_COLOURS_RGB.get(digit_status.get(digit or "", "tracked"))
                core = _bgr(np.asarray(rgb)) if rgb is not None else bone_bgr
                # Dark edge, bright core: visible on the white glove and the black room.
                cv2.line(out, _pt(uv[a]), _pt(uv[b]), (20, 20, 20), 4, cv2.LINE_AA)
                cv2.line(out, _pt(uv[a]), _pt(uv[b]), core, 2, cv2.LINE_AA)
        for n in names:
            if front[n]:
                cv2.circle(out, _pt(uv[n]), 3, skeleton_bgr or (0, 200, 255), -1, cv2.LINE_AA)

    if dots_uv_px is not None:
        uv = np.asarray(dots_uv_px, dtype=float).reshape(-1, 2)
        n = len(uv)
        if dots_hue_deg is not None:
            hue = np.asarray(dots_hue_deg, dtype=float).reshape(-1)
            if hue.shape != (n,):
                raise ViewerError(f"dots_hue_deg must have shape ({n},), got {hue.shape}")
            colours = [_bgr(c) for c in hue_rgb(hue)]
        else:
            colours = [(255, 255, 255)] * n
        lab = None
        if labels is not None:
            lab = np.asarray(labels).reshape(-1)
            if lab.shape != (n,):
                raise ViewerError(f"labels must have shape ({n},), got {lab.shape}")
        for i in range(n):
            if not np.all(np.isfinite(uv[i])):
                continue
            p = _pt(uv[i])
            cv2.circle(out, p, dot_radius_px, colours[i], 1, cv2.LINE_AA)
            if lab is not None and lab[i] >= 0:
                org = (p[0] + dot_radius_px + 1, p[1] - dot_radius_px)
                cv2.putText(
                    out, str(int(lab[i])), org, cv2.FONT_HERSHEY_SIMPLEX, font_scale,
                    (255, 255, 255), 1, cv2.LINE_AA,
                )  # fmt: skip

    for k, line in enumerate((status or "").split("\n")):
        if not line:
            continue
        org = (8, 20 + 18 * k)
        cv2.putText(out, line, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, line, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _frames(frames: Iterable[np.ndarray]) -> Iterable[np.ndarray]:
    for i, f in enumerate(frames):
        f = np.asarray(f)
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
            raise ViewerError(f"frame {i} must be (H, W, 3) uint8 BGR, got {f.shape} {f.dtype}")
        yield f


def write_overlay_video(
    frames: Iterable[np.ndarray], path: str | os.PathLike[str], fps: float = 30.0
) -> int:
    """Write BGR images (all one size) as an MPEG-4 video (``mp4v``); returns the count."""
    if not fps > 0:
        raise ViewerError(f"fps must be > 0, got {fps}")
    path = Path(path)
    writer: cv2.VideoWriter | None = None
    count = 0
    try:
        for f in _frames(frames):
            if writer is None:
                size = (f.shape[1], f.shape[0])
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
                if not writer.isOpened():
                    raise ViewerError(f"OpenCV cannot open {str(path)!r} for writing mp4v video")
            elif (f.shape[1], f.shape[0]) != size:
                raise ViewerError(f"frame {count} is {f.shape[1]}x{f.shape[0]}, not {size}")
            writer.write(f)
            count += 1
    finally:
        if writer is not None:
            writer.release()
    if count == 0:
        raise ViewerError("write_overlay_video got no frames")
    return count


def write_overlay_pngs(
    frames: Iterable[np.ndarray], directory: str | os.PathLike[str], stem: str = "overlay"
) -> Sequence[Path]:
    """Write BGR images as ``<directory>/<stem>_00000.png`` …; returns the paths."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ViewerError(f"directory {str(directory)!r} does not exist")
    paths = []
    for i, f in enumerate(_frames(frames)):
        p = directory / f"{stem}_{i:05d}.png"
        if not cv2.imwrite(str(p), f):
            raise ViewerError(f"OpenCV could not write {str(p)!r}")
        paths.append(p)
    return paths
