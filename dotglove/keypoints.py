"""The 21-keypoint hand of MediaPipe Hands and OpenPose, from dotglove's hand model.

Order (MediaPipe's ``HandLandmark``; OpenPose's hand keypoints are the same 21 in the
same order): 0 wrist; thumb 1 CMC, 2 MCP, 3 IP, 4 tip; index 5 MCP, 6 PIP, 7 DIP, 8 tip;
middle 9-12, ring 13-16, little ("pinky") 17-20, each MCP, PIP, DIP, tip.

Each keypoint is the origin of one frame of the hand model (:data:`KEYPOINT21_FRAMES`):

* wrist: the root joint ``wrist``, the wrist joint centre (the palm frame's origin);
* joints: the joint's frame, on the joint's axis at the bone's end (``*_mcp_flex`` for
  an MCP, which sits where ``*_mcp_abd`` does; ``thumb_cmc_flex`` for the CMC);
* tips: the tip frames :data:`handmodel.TIP_FRAMES`, on the distal bone's axis at the
  end of the skin (the far pole of the fingertip's hemisphere).

What the conventions' keypoints are is not the same point. MediaPipe was trained on
people's annotations of images: its joint landmarks sit near the middle of the finger
as seen, not on a joint axis, and its "tip" is about where the skin ends in the image.
The offset between a landmark and our frame is a bias of the convention, not an error
of either tracker; ``benchmarks/peer_bench.py`` measures it per keypoint, in the axes of
our frame (``y`` distal along the bone, ``x`` the flexion axis, ``z`` palmar), and
reports it beside the errors.

:func:`triangulate_pixels` turns a keypoint seen in both images of a calibrated pair into
3D (undistortion and the DLT of :mod:`identify.stereo`), which is how FreeMoCap or
anipose lift a 2D hand tracker to 3D.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from dotglove.formats import PoseRecord
from handmodel import DIGITS, DotGloveError, HandModel
from identify import StereoCameras
from identify.stereo import triangulate, undistort_normalised

#: MediaPipe's landmark names, in order.
KEYPOINT21_NAMES: tuple[str, ...] = (
    "WRIST",
    "THUMB_CMC",
    "THUMB_MCP",
    "THUMB_IP",
    "THUMB_TIP",
    *(
        f"{name}_{joint}"
        for name in ("INDEX_FINGER", "MIDDLE_FINGER", "RING_FINGER", "PINKY")
        for joint in ("MCP", "PIP", "DIP", "TIP")
    ),
)

#: The hand-model frame whose origin is each keypoint, in :data:`KEYPOINT21_NAMES` order.
KEYPOINT21_FRAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc_flex",
    "thumb_mcp",
    "thumb_ip",
    "thumb_tip",
    *(
        frame
        for finger in DIGITS[1:]
        for frame in (f"{finger}_mcp_flex", f"{finger}_pip", f"{finger}_dip", f"{finger}_tip")
    ),
)

#: Indices of the five tips in the 21 keypoints, in :data:`handmodel.DIGITS` order.
TIP_KEYPOINTS: tuple[int, ...] = (4, 8, 12, 16, 20)


def keypoint_placements(hand: HandModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and orientations of the 21 keypoint frames at ``q``.

    Parameters
    ----------
    hand : HandModel
    q : (27,) array
        Configuration; the wrist pose sets the frame of the result (the left camera's
        for a tracked or rendered pose).

    Returns
    -------
    xyz_m : (21, 3) float64
        Keypoint positions [m], :data:`KEYPOINT21_NAMES` order.
    R : (21, 3, 3) float64
        Orientation of each keypoint's frame (columns: its ``x``, ``y``, ``z`` axes).
    """
    T = hand.placements(q, KEYPOINT21_FRAMES)
    xyz = np.array([T[f].translation for f in KEYPOINT21_FRAMES])
    R = np.array([T[f].rotation for f in KEYPOINT21_FRAMES])
    return xyz, R


def keypoints21(hand: HandModel, q: np.ndarray | None) -> np.ndarray | None:
    """The pose as 21 keypoints (21, 3) [m] in MediaPipe/OpenPose order; None without a pose."""
    if q is None:
        return None
    return keypoint_placements(hand, q)[0]


def keypoints21_header() -> dict[str, Any]:
    """The ``"keypoints21"`` block of a ``poses.jsonl`` header: what the 21 points are."""
    return {
        "names": list(KEYPOINT21_NAMES),
        "frames": list(KEYPOINT21_FRAMES),
        "order": "MediaPipe HandLandmark = OpenPose hand",
        "unit": "m",
        "frame": "left camera",
    }


def with_keypoints21(record: PoseRecord, hand: HandModel) -> PoseRecord:
    """``record`` with its pose's 21 keypoints (``keypoints21_m``; None without a pose)."""
    return replace(record, keypoints21_m=keypoints21(hand, record.q))


def triangulate_pixels(
    rig: StereoCameras, uv_left_px: np.ndarray, uv_right_px: np.ndarray
) -> np.ndarray:
    """3D points of pixel correspondences in a calibrated stereo pair.

    Parameters
    ----------
    rig : StereoRig
        The calibrated pair (OpenCV's conventions: ``x_right = R @ x_left + T``, pixel
        centres at integers).
    uv_left_px, uv_right_px : (N, 2) array
        The same points in the left and right image [px] (distorted, as seen).

    Returns
    -------
    (N, 3) float64
        Points in the left camera frame [m]: the least-squares DLT of the undistorted
        rays; NaN rows where an input is NaN.
    """
    uvl = np.asarray(uv_left_px, dtype=float).reshape(-1, 2)
    uvr = np.asarray(uv_right_px, dtype=float).reshape(-1, 2)
    if uvl.shape != uvr.shape:
        raise DotGloveError(
            f"left and right points must have the same shape, got {uvl.shape} and {uvr.shape}"
        )
    out = np.full((len(uvl), 3), np.nan)
    ok = np.all(np.isfinite(uvl), axis=1) & np.all(np.isfinite(uvr), axis=1)
    if not ok.any():
        return out
    xl = undistort_normalised(uvl[ok], np.asarray(rig.K_left), np.asarray(rig.dist_left))
    xr = undistort_normalised(uvr[ok], np.asarray(rig.K_right), np.asarray(rig.dist_right))
    out[ok] = triangulate(xl, xr, np.asarray(rig.R), np.asarray(rig.T))
    return out


__all__ = [
    "KEYPOINT21_FRAMES",
    "KEYPOINT21_NAMES",
    "TIP_KEYPOINTS",
    "keypoint_placements",
    "keypoints21",
    "keypoints21_header",
    "triangulate_pixels",
    "with_keypoints21",
]
