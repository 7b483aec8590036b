"""Points attached to the hand's links: glove dots, optical mocap markers, keypoints.

The fit and the subject calibration work on any such point set, not only on glove dots:
a :class:`MarkerSet` says which link each point sits on and where (its offset in the
link frame), and optionally how well that offset is known beforehand (the calibration's
prior). The glove is one marker set (:meth:`MarkerSet.from_glove`); markers of another
system are another, e.g. from a mapping file (:meth:`MarkerSet.from_mapping`)::

    {"markers": [{"id": 0, "name": "IDX_TIP", "link": "index_distal",
                  "offset_m": [0.0, 0.018, -0.006], "prior_sigma_m": 0.005}, ...]}

Offsets can be replaced (:meth:`MarkerSet.with_offsets`, ``HandFitter.set_offsets``)
without rebuilding a fitter or its kinematics: they enter the fit as data.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fitting.errors import FitError
from handmodel import SKIN_LINKS, Glove


@dataclass(frozen=True, eq=False)
class MarkerSet:
    """Points fixed on the hand's links.

    Attributes
    ----------
    ids : (M,) int64
        Unique marker ids (the glove's dot ids for a glove).
    link : (M,) int64
        Index into :data:`~handmodel.hand.SKIN_LINKS` of each marker's link.
    offset_m : (M, 3) float64
        Position in the link's frame [m].
    prior_sigma_m : (M,) float64
        Standard deviation of each offset's prior about ``offset_m`` [m] (isotropic), for
        a calibration: how well the offset is known before it. ``inf``: not at all.
    names : tuple of str
        A label per marker (``D0000`` … for glove dots).
    """

    ids: np.ndarray
    link: np.ndarray
    offset_m: np.ndarray
    prior_sigma_m: np.ndarray
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        ids = np.asarray(self.ids)
        if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
            raise FitError(f"MarkerSet.ids must be 1-D integers, got {ids.dtype} {ids.shape}")
        m = ids.size
        if len(np.unique(ids)) != m:
            raise FitError("MarkerSet.ids must be unique")
        link = np.asarray(self.link)
        if link.shape != (m,) or (m and not np.issubdtype(link.dtype, np.integer)):
            raise FitError(f"MarkerSet.link must be ({m},) integers, got {link.dtype} {link.shape}")
        if m and (link.min() < 0 or link.max() >= len(SKIN_LINKS)):
            raise FitError(f"MarkerSet.link must index SKIN_LINKS [0, {len(SKIN_LINKS)})")
        off = np.asarray(self.offset_m, dtype=float)
        if off.shape != (m, 3) or not np.all(np.isfinite(off)):
            raise FitError(f"MarkerSet.offset_m must be ({m}, 3) finite [m], got {off.shape}")
        sig = np.broadcast_to(np.asarray(self.prior_sigma_m, dtype=float), (m,)).copy()
        if np.any(np.isnan(sig)) or np.any(sig <= 0):
            raise FitError("MarkerSet.prior_sigma_m must be positive (inf: no prior)")
        names = tuple(str(n) for n in self.names) or tuple(f"M{int(i):04d}" for i in ids)
        if len(names) != m:
            raise FitError(f"MarkerSet.names must name {m} markers, got {len(names)}")
        for name, value in (
            ("ids", ids.astype(np.int64)),
            ("link", link.astype(np.int64)),
            ("offset_m", off),
            ("prior_sigma_m", sig),
        ):
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        object.__setattr__(self, "names", names)

    def __len__(self) -> int:
        return int(self.ids.size)

    @property
    def link_names(self) -> np.ndarray:
        """(M,) link name of each marker."""
        return np.asarray(SKIN_LINKS)[self.link]

    @classmethod
    def from_glove(cls, glove: Glove, prior_sigma_m: float = math.inf) -> MarkerSet:
        """The glove's dots as a marker set (offsets: the glove's ``p_link_m``)."""
        return cls(
            ids=np.asarray(glove.ids),
            link=np.asarray(glove.link),
            offset_m=np.asarray(glove.p_link_m),
            prior_sigma_m=np.full(len(glove), float(prior_sigma_m)),
            names=tuple(f"D{int(i):04d}" for i in glove.ids),
        )

    @classmethod
    def from_mapping(cls, doc: Mapping[str, Any], source: str = "marker map") -> MarkerSet:
        """A marker set from a mapping document (the module docstring's format)."""
        rows = doc.get("markers") if isinstance(doc, Mapping) else None
        if not isinstance(rows, Sequence) or not rows:
            raise FitError(f"{source}: needs a non-empty list 'markers'")
        ids, links, offs, sig, names = [], [], [], [], []
        for k, row in enumerate(rows):
            try:
                link = str(row["link"])
                if link not in SKIN_LINKS:
                    raise FitError(f"link {link!r} is not one of {', '.join(SKIN_LINKS)}")
                ids.append(int(row.get("id", k)))
                links.append(SKIN_LINKS.index(link))
                offs.append([float(v) for v in row.get("offset_m", (0.0, 0.0, 0.0))])
                sig.append(float(row.get("prior_sigma_m", math.inf)))
                names.append(str(row.get("name", f"M{ids[-1]:04d}")))
            except (KeyError, TypeError, ValueError, FitError) as exc:
                raise FitError(f"{source}: marker {k} is malformed: {exc}") from exc
        return cls(np.array(ids), np.array(links), np.array(offs), np.array(sig), tuple(names))

    def with_offsets(self, offset_m: np.ndarray) -> MarkerSet:
        """The same markers at other offsets (same ids, links, priors)."""
        return MarkerSet(self.ids, self.link, offset_m, self.prior_sigma_m, self.names)

    def rows(self, ids: np.ndarray) -> np.ndarray:
        """Row of each id (raises :class:`FitError` for ids not in the set)."""
        ids = np.asarray(ids)
        order = np.argsort(self.ids, kind="stable")
        sorted_ids = self.ids[order]
        if len(self) == 0:
            if ids.size:
                raise FitError("the marker set is empty")
            return np.zeros(0, dtype=np.int64)
        pos = np.minimum(np.searchsorted(sorted_ids, ids), len(sorted_ids) - 1)
        bad = sorted_ids[pos] != ids
        if np.any(bad):
            raise FitError(
                f"{int(bad.sum())} ids are not markers of the set (first {int(ids[bad][0])})"
            )
        return order[pos]
