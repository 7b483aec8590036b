"""Other systems' stereo calibration files, read into the project's :class:`StereoRig`.

Two formats a real user has, besides OpenCV FileStorage YAML (:func:`capture.rig.load_rig`):

* **STB ``camera_params.json``** (Stereo Hand Pose Tracking Benchmark): a *rectified* pair
  given by ``fx``, ``fy``, principal point ``tx``, ``ty`` [px] and ``baseline`` [mm]. Both
  cameras share the intrinsics, have no distortion and parallel axes; the right camera
  sits ``baseline`` along the left camera's +x, so ``x_right = x_left − (baseline, 0, 0)``
  (checked by projecting STB's 3D keypoints onto both images of ``B1Counting`` frame 0:
  README, "Real recordings"). The file does not give the image size.
* **Per-camera ``.dat`` text files** (``c0.dat``/``c1.dat`` with ``intrinsic:`` 3×3 and
  ``distortion:`` 5 coefficients in OpenCV's order, ``rot_trans_c0.dat``/
  ``rot_trans_c1.dat`` with ``R:`` 3×3 and ``T:`` 3, the *world → camera* transform
  ``x_cam = R x_world + T``), as written by the stereo calibration tutorial of
  TemugeB/handpose3d. World units are those of the calibration board and are not in the
  files: the caller states the length of one unit. Camera 0 becomes the left camera:
  ``R = R1 R0ᵀ``, ``T = (T1 − R T0) · unit``. A ``#`` comment and anything after it in a
  file (``rot_trans_c1.dat`` also holds a cam0 → cam1 block) is ignored, but a stated
  cam0 → cam1 block is compared with the composed one and a disagreement is refused.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np

from capture.errors import RigError
from capture.rig import StereoRig

log = logging.getLogger(__name__)

#: Image size of STB's Bumblebee2 (``BB``) images [px].
STB_BB_IMAGE_SIZE = (640, 480)


def read_stb_camera_params(
    path: str | Path,
    *,
    camera: str = "BB2Stereo",
    image_size: tuple[int, int] = STB_BB_IMAGE_SIZE,
) -> StereoRig:
    """The rectified stereo rig of an STB ``camera_params.json``.

    Parameters
    ----------
    path : path
    camera : str
        The entry to read; only stereo entries (with a ``baseline``) can be a rig.
    image_size : (int, int)
        ``(width, height)`` [px]; the file does not say (640×480 for STB's Bumblebee2).
    """
    path = Path(path)
    source = f"STB camera file {str(path)!r}"
    doc = _json(path, source)
    if camera not in doc:
        raise RigError(f"{source} has no entry {camera!r} (it has {sorted(doc)})")
    entry = doc[camera]
    if not isinstance(entry, dict) or "baseline" not in entry:
        raise RigError(
            f"{source}: {camera!r} is not a stereo pair (no baseline); stereo entries: "
            f"{sorted(k for k, v in doc.items() if isinstance(v, dict) and 'baseline' in v)}"
        )
    values = {}
    for key in ("fx", "fy", "tx", "ty", "baseline"):
        v = entry.get(key)
        if not isinstance(v, int | float) or not math.isfinite(v):
            raise RigError(f"{source}: {camera}.{key} must be a number, got {v!r}")
        values[key] = float(v)
    if values["baseline"] <= 0:
        raise RigError(
            f"{source}: {camera}.baseline must be positive [mm], got {values['baseline']}"
        )
    K = np.array(
        [[values["fx"], 0.0, values["tx"]], [0.0, values["fy"], values["ty"]], [0.0, 0.0, 1.0]]
    )
    T = np.array([-values["baseline"] * 1e-3, 0.0, 0.0])
    return StereoRig(K, np.zeros(5), K, np.zeros(5), np.eye(3), T, tuple(image_size))


def _json(path: Path, source: str) -> dict:
    if not path.is_file():
        raise RigError(f"{source} does not exist")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RigError(f"{source} is not readable JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise RigError(f"{source} must hold a JSON object")
    return doc


def _blocks(path: Path) -> list[tuple[str, np.ndarray]]:
    """``(label, numbers)`` blocks of a ``.dat`` file, in order, stopping at a comment."""
    source = f"calibration file {str(path)!r}"
    if not path.is_file():
        raise RigError(f"{source} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RigError(f"{source} is not readable text: {exc}") from exc
    blocks: list[tuple[str, list[float]]] = []
    comment = False
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            comment = True
            blocks.append(("#", []))
            continue
        if s.endswith(":"):
            blocks.append((("#" if comment else "") + s[:-1].strip().lower(), []))
            continue
        if not blocks:
            raise RigError(f"{source}, line {n}: numbers before a label (intrinsic:, R:, …)")
        try:
            blocks[-1][1].extend(float(x) for x in s.split())
        except ValueError:
            raise RigError(f"{source}, line {n}: not a number: {s!r}") from None
    return [(label, np.asarray(v)) for label, v in blocks]


def _block(blocks: list[tuple[str, np.ndarray]], label: str, size: int, source: str) -> np.ndarray:
    for name, values in blocks:
        if name == label:
            if values.size != size:
                raise RigError(f"{source}: {label} has {values.size} numbers, expected {size}")
            return values
    raise RigError(f"{source} has no {label}: block (has {[b for b, _ in blocks if b]})")


def read_dat_camera(
    folder: str | Path, index: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(K, dist, R_cam_world, T_cam_world)`` of camera ``index`` in ``folder``.

    From ``c{index}.dat`` and ``rot_trans_c{index}.dat``; world units as in the files.
    """
    folder = Path(folder)
    intr = folder / f"c{index}.dat"
    extr = folder / f"rot_trans_c{index}.dat"
    bi, be = _blocks(intr), _blocks(extr)
    K = _block(bi, "intrinsic", 9, str(intr)).reshape(3, 3)
    dist = _block(bi, "distortion", 5, str(intr))
    R = _block(be, "r", 9, str(extr)).reshape(3, 3)
    T = _block(be, "t", 3, str(extr))
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise RigError(f"{extr}: R is not a rotation matrix")
    return K, dist, R, T


def read_dat_calibration(
    folder: str | Path, *, unit_m: float, image_size: tuple[int, int]
) -> StereoRig:
    """The rig of ``c0/c1.dat`` + ``rot_trans_c0/c1.dat`` in ``folder`` (camera 0 left).

    Parameters
    ----------
    folder : path
        Holds the four files.
    unit_m : float
        Length of one world (calibration board) unit [m]; the files do not say.
    image_size : (int, int)
        ``(width, height)`` [px]; the files do not say either.
    """
    if not (isinstance(unit_m, int | float) and math.isfinite(unit_m) and unit_m > 0):
        raise RigError(f"the world unit must be a positive length [m], got {unit_m!r}")
    folder = Path(folder)
    if not folder.is_dir():
        raise RigError(f"calibration folder {str(folder)!r} does not exist")
    K0, d0, R0, T0 = read_dat_camera(folder, 0)
    K1, d1, R1, T1 = read_dat_camera(folder, 1)
    R = R1 @ R0.T
    T = T1 - R @ T0
    # rot_trans_c1.dat of handpose3d also states cam0 -> cam1 after a comment: check it
    extra = [b for b in _blocks(folder / "rot_trans_c1.dat") if b[0] in ("#r", "#t")]
    stated = dict(extra)
    if stated.get("#r", np.zeros(0)).size == 9 and stated.get("#t", np.zeros(0)).size == 3:
        dr = np.linalg.norm(stated["#r"].reshape(3, 3) - R)
        dt = np.linalg.norm(stated["#t"] - T)
        if dr > 1e-4 or dt > 1e-4 * max(1.0, float(np.linalg.norm(T))):
            raise RigError(
                f"{folder}: the stated cam0 -> cam1 transform differs from the one composed of "
                f"the two world -> camera transforms (|ΔR| {dr:.2g}, |ΔT| {dt:.2g} units)"
            )
        log.debug("%s: stated cam0 -> cam1 agrees with the composed one", folder)
    return StereoRig(K0, d0, K1, d1, R, T * unit_m, tuple(image_size))


def read_calibration(
    path: str | Path,
    *,
    image_size: tuple[int, int] | None = None,
    unit_m: float | None = None,
    camera: str = "BB2Stereo",
) -> StereoRig:
    """A rig from any calibration this project reads, chosen by what ``path`` is.

    * ``*.yaml``/``*.yml``/``*.xml``: OpenCV FileStorage (:func:`capture.rig.load_rig`);
      ``image_size`` then must agree with the file's when given.
    * ``*.json``: STB ``camera_params.json`` (entry ``camera``; ``image_size`` default
      640×480).
    * a folder holding ``c0.dat`` (or one of the four ``.dat`` files): per-camera ``.dat``
      files; ``unit_m`` and ``image_size`` are required (the files state neither).
    """
    from capture.rig import load_rig

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml", ".xml"):
        rig = load_rig(path)
        if image_size is not None and tuple(image_size) != rig.image_size:
            raise RigError(
                f"rig file {str(path)!r} is for {rig.image_size[0]}x{rig.image_size[1]} px "
                f"images, the frames are {image_size[0]}x{image_size[1]} px"
            )
        return rig
    if suffix == ".json":
        return read_stb_camera_params(
            path, camera=camera, image_size=image_size or STB_BB_IMAGE_SIZE
        )
    folder = path.parent if suffix == ".dat" else path
    if (folder / "c0.dat").is_file():
        if unit_m is None:
            raise RigError(
                f"{folder}: c*.dat calibrations are in calibration-board units, which the "
                "files do not state; give the length of one unit (--unit-mm)"
            )
        if image_size is None:
            raise RigError(f"{folder}: c*.dat calibrations do not state the image size (--size)")
        return read_dat_calibration(folder, unit_m=unit_m, image_size=image_size)
    raise RigError(
        f"cannot tell what calibration {str(path)!r} is: expected a rig .yaml, an STB "
        "camera_params.json or a folder with c0.dat/c1.dat and rot_trans_c0.dat/rot_trans_c1.dat"
    )
