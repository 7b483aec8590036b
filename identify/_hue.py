"""Circular hue helpers (degrees, [0, 360)).

Hue scale (method.md §1): the paper spaces its dot hues 30 units apart, H = 30 n for
n = 0..11 minus yellow, i.e. 12 slots around the full circle, so one paper unit is one
standard hue degree. OpenCV's 8-bit hue (0..179) is degrees / 2; every hue in this
package is stored in degrees.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PAPER_HUES_DEG", "hue_class", "hue_distance_deg"]

#: The 11 dot hues of the paper's glove [deg]: every 30 deg except yellow (60 deg).
PAPER_HUES_DEG: tuple[float, ...] = tuple(float(h) for h in range(0, 360, 30) if h != 60)


def hue_distance_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Circular hue distance ``dst(a, b)`` [deg] in [0, 180] (broadcasting)."""
    d = np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) % 360.0
    return np.minimum(d, 360.0 - d)


def hue_class(hue_deg: np.ndarray, classes_deg: np.ndarray) -> np.ndarray:
    """Index of the nearest class hue for every hue.

    Parameters
    ----------
    hue_deg : (N,) array [deg]
    classes_deg : (K,) array [deg]

    Returns
    -------
    (N,) int64 array in [0, K).
    """
    hue_deg = np.asarray(hue_deg, dtype=np.float64).reshape(-1)
    classes_deg = np.asarray(classes_deg, dtype=np.float64).reshape(-1)
    if hue_deg.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.argmin(hue_distance_deg(hue_deg[:, None], classes_deg[None, :]), axis=1).astype(
        np.int64
    )
