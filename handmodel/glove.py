"""The dot glove: about 1000 coloured dots on the skin, their file format and statistics.

Method.md §1: dots of radius 2.5 mm, colour coded by HSV hue only, 11 hues 30° apart
(yellow, 60°, is left out: too close to the white glove). Dots are placed by Poisson-disc
sampling on the skin of :mod:`handmodel.surface` (dart throwing with a shrinking radius
until the count is reached), and hues are assigned greedily so that near neighbours
rarely share a hue, which is what the identification's neighbour terms feed on.

File format (JSON, ``models/glove.json``)::

    {"format": "dotglove-glove", "version": 1,
     "hand": {"length_m": …, "breadth_m": …, ["segment_scale": [15], "base_offset_m": [15],]
              ["side": "left"]},
     "dot_radius_m": 0.0025, "seed": 0,
     "hues_deg": [0, 30, 90, …], "links": ["palm", "thumb_metacarpal", …],
     "dots": {"id": [M], "hue_index": [M], "link": [M], "side": [M],
              "p_link_m": [M×3], "n_link": [M×3], "p_rest_m": [M×3], "n_rest": [M×3],
              "weights": [M × [[link, w], …]]}}

``p_link_m``/``n_link`` are in the frame of the dot's link, ``p_rest_m``/``n_rest`` in
the wrist frame of the flat rest pose; ``side`` is 0 on the palmar side (the side a
link flexes toward), 1 on the dorsal side; ``weights`` are the skinning weights
(link index into ``links``) that ``synth`` uses to move the dot with the skin. The hand's
``segment_scale`` and ``base_offset_m`` (:class:`~handmodel.hand.HandShape`) are written
only for a hand of other proportions than the parametric one; ``hand.side`` only for a
left glove (absent means right, so every right glove file stays as it was), whose
positions are in the left hand's frames.

The left glove (``models/glove_left.json``) is not the right glove mirrored: eq. (2)
scores colours and neighbour *distances*, which a reflection keeps, so a mirrored glove
would be the right glove to the identification. It has its own dots — placed on the left
skin with another seed (:data:`LEFT_GLOVE_SEED`), so positions and hues differ from the
right glove's everywhere — and ids from :data:`LEFT_FIRST_ID`, so a label names its
glove.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from handmodel.errors import DotGloveError, GloveFileError
from handmodel.hand import SKIN_LINKS, HandDimensions, HandShape, check_side
from handmodel.surface import HandSurface

GLOVE_FORMAT = "dotglove-glove"
GLOVE_VERSION = 1
#: The 11 dot hues [deg, 0..360): every 30° but yellow (method.md §1).
HUES_DEG: tuple[float, ...] = tuple(float(h) for h in range(0, 360, 30) if h != 60)
DEFAULT_GLOVE = Path(__file__).resolve().parents[1] / "models" / "glove.json"
DEFAULT_LEFT_GLOVE = DEFAULT_GLOVE.with_name("glove_left.json")
#: Seed of the committed left glove's dots (the right glove's is 0).
LEFT_GLOVE_SEED = 1
#: First dot id of the committed left glove: its ids are 1000..1999, the right's 0..999.
LEFT_FIRST_ID = 1000
_HUE_REPEL_M = 0.012  # neighbours closer than this should not share a hue
_RELAX_SPACING_M = 0.0068  # about the hexagonal spacing of 1000 dots on the skin
_RELAX_ITERATIONS = 15
MIN_GAP_M = 0.0003  # smallest gap between the edges of two printed dots [m]
MIN_DOTS, MAX_DOTS = 10, 100_000  # a glove file's dot count
MAX_DOT_ID = 1_000_000  # ids index arrays: an absurd id would allocate gigabytes
_ROUND = 9  # decimals kept in metres: files round-trip exactly


@dataclass(frozen=True, eq=False)
class Glove:
    """A dot pattern on a hand.

    Attributes
    ----------
    dims : HandDimensions
        The hand the glove was made for.
    dot_radius_m : float
        Printed dot radius [m].
    ids : (M,) int64
        Stable dot ids (0..M-1 for generated gloves).
    hue_index : (M,) int64
        Index into :data:`HUES_DEG`.
    link : (M,) int64
        Index into :data:`~handmodel.hand.SKIN_LINKS` of the link the dot sits on.
    side : (M,) int64
        0 palmar, 1 dorsal (the paper's two model graphs, method.md §4).
    p_link_m, n_link : (M, 3) float64
        Position [m] and outward normal in the link frame.
    p_rest_m, n_rest : (M, 3) float64
        Position [m] and normal in the wrist frame, flat rest pose.
    weights : (M, L) float64
        Skinning weights over ``SKIN_LINKS``; rows sum to 1.
    seed : int
        The seed it was generated with (-1 if unknown).
    hand_side : {"right", "left"}
        The hand it is worn on; positions are in that hand's link and wrist frames.
    """

    dims: HandDimensions
    dot_radius_m: float
    ids: np.ndarray
    hue_index: np.ndarray
    link: np.ndarray
    side: np.ndarray
    p_link_m: np.ndarray
    n_link: np.ndarray
    p_rest_m: np.ndarray
    n_rest: np.ndarray
    weights: np.ndarray
    seed: int = -1
    hand_side: str = "right"

    def __post_init__(self) -> None:
        check_side(self.hand_side)
        # Frozen all the way down: a glove is shared (caches, fixtures), so its arrays are
        # read-only and a change makes a new glove (dataclasses.replace).
        for name in ("ids", "hue_index", "link", "side", "p_link_m", "n_link", "p_rest_m"):
            getattr(self, name).flags.writeable = False
        self.n_rest.flags.writeable = False
        self.weights.flags.writeable = False

    def __len__(self) -> int:
        return int(self.ids.size)

    @property
    def hue_deg(self) -> np.ndarray:
        """(M,) dot hues [deg]."""
        return np.asarray(HUES_DEG)[self.hue_index]

    @property
    def link_names(self) -> np.ndarray:
        """(M,) link name of each dot."""
        return np.asarray(SKIN_LINKS)[self.link]

    @property
    def on_fingertip(self) -> np.ndarray:
        """(M,) whether each dot is a fingertip dot: on a distal phalanx (thumb included).

        The project's one definition of "fingertip dots", used by every score.
        """
        return np.char.endswith(self.link_names.astype(str), "_distal")

    def fingertip_ids(self) -> np.ndarray:
        """Ids of the fingertip dots (:attr:`on_fingertip`)."""
        return self.ids[self.on_fingertip]


def _poisson_disc(
    points: np.ndarray, n: int, rng: np.random.Generator, r0: float
) -> tuple[np.ndarray, float]:
    """Indices of ``n`` points at least ``r`` apart, ``r`` shrinking from ``r0`` until ``n``."""
    order = rng.permutation(len(points))
    chosen: list[int] = []
    r = r0
    while len(chosen) < n:
        taken = np.zeros(len(points), dtype=bool)
        if chosen:
            d, _ = cKDTree(points[chosen]).query(points, distance_upper_bound=r)
            taken = d < r
        cand = order[~taken[order]]
        tree = cKDTree(points[cand])
        blocked = np.zeros(len(cand), dtype=bool)
        for k in range(len(cand)):
            if blocked[k]:
                continue
            chosen.append(int(cand[k]))
            if len(chosen) == n:
                break
            blocked[tree.query_ball_point(points[cand[k]], r)] = True
        if len(chosen) < n:
            r *= 0.97
    return np.asarray(chosen), r


def _relax(points: np.ndarray, chosen: np.ndarray, d0: float, iterations: int) -> np.ndarray:
    """Spread dots toward even spacing while keeping them on the skin.

    Dart throwing alone saturates: 1000 dots reach only about 5 mm spacing, the printed
    dot's diameter. Each pair closer than ``d0`` pushes apart by half its overlap; each dot
    then snaps to the nearest candidate, so it never leaves the surface.
    """
    cloud = cKDTree(points)
    for _ in range(iterations):
        X = points[chosen]
        pairs = cKDTree(X).query_pairs(d0, output_type="ndarray")
        if len(pairs) == 0:
            break
        v = X[pairs[:, 0]] - X[pairs[:, 1]]
        dist = np.linalg.norm(v, axis=1, keepdims=True)
        push = 0.5 * (d0 - dist) * v / np.maximum(dist, 1e-12)
        disp = np.zeros_like(X)
        np.add.at(disp, pairs[:, 0], push)
        np.add.at(disp, pairs[:, 1], -push)
        _, moved = cloud.query(X + disp)
        _, first = np.unique(moved, return_index=True)
        stay = np.ones(len(moved), dtype=bool)
        stay[first] = False  # two dots on one candidate: the later one stays put
        moved[stay] = chosen[stay]
        if len(np.unique(moved)) < len(moved):
            break
        chosen = moved
    return chosen


def _enforce_spacing(
    points: np.ndarray, chosen: np.ndarray, d_min: float, rng: np.random.Generator
) -> np.ndarray:
    """Move dots closer than ``d_min`` to a neighbour into the largest free spots."""
    chosen = chosen.copy()
    for _ in range(50):
        X = points[chosen]
        d, _ = cKDTree(X).query(X, k=2)
        bad = np.flatnonzero(d[:, 1] < d_min)
        if bad.size == 0:
            return chosen
        i = int(rng.choice(bad))
        others = np.delete(chosen, i)
        free, _ = cKDTree(points[others]).query(points)
        chosen[i] = int(np.argmax(free))
    raise GloveFileError(f"could not keep every pair of dots {d_min * 1e3:.1f} mm apart")


def _assign_hues(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Greedy hues: fewest same-hue near neighbours, then least used, then random."""
    n_h = len(HUES_DEG)
    hue = np.full(len(points), -1)
    counts = np.zeros(n_h)
    tree = cKDTree(points)
    for i in rng.permutation(len(points)):
        nb = [j for j in tree.query_ball_point(points[i], _HUE_REPEL_M) if hue[j] >= 0]
        cost = np.zeros(n_h)
        for j in nb:
            cost[hue[j]] += 1.0 / max(np.linalg.norm(points[i] - points[j]), 1e-4)
        key = cost * 1e6 + counts + rng.random(n_h) * 0.5
        hue[i] = int(np.argmin(key))
        counts[hue[i]] += 1
    return hue


def default_glove_path(side: str = "right") -> Path:
    """The committed glove of one hand: ``models/glove.json`` or ``models/glove_left.json``."""
    return DEFAULT_LEFT_GLOVE if check_side(side) == "left" else DEFAULT_GLOVE


def generate_glove(
    dims: HandDimensions | None = None,
    n_dots: int = 1000,
    dot_radius_m: float = 0.0025,
    seed: int = 0,
    side: str = "right",
    first_id: int = 0,
) -> Glove:
    """Print ``n_dots`` dots on a hand of size ``dims`` and ``side``.

    Parameters
    ----------
    dims : HandDimensions, optional
        Hand size; the default adult male hand if omitted.
    n_dots : int
        Number of dots (the paper's glove has about 1000).
    dot_radius_m : float
        Dot radius [m] (paper: 2.5 mm).
    seed : int
        Seed of the placement and hue assignment; the same seed gives the same glove.
    side : {"right", "left"}
        The hand; a left glove's dots are sampled on the left skin (the committed left
        glove uses :data:`LEFT_GLOVE_SEED`, not the right's seed: see the module docstring).
    first_id : int
        Id of the first dot; ids run ``first_id … first_id + n_dots − 1``.
    """
    from handmodel.model import load_hand  # Pinocchio is the truth for the link frames

    check_side(side)
    if not (isinstance(first_id, int) and 0 <= first_id <= MAX_DOT_ID - n_dots):
        raise GloveFileError(f"first_id must be an integer in [0, {MAX_DOT_ID - n_dots}]")
    if not (isinstance(n_dots, int) and 1 <= n_dots <= 5000):
        raise GloveFileError(f"n_dots must be an integer in [1, 5000], got {n_dots!r}")
    if not (0.0005 <= dot_radius_m <= 0.01):
        raise GloveFileError(f"dot_radius_m must be in [0.0005, 0.01] m, got {dot_radius_m!r}")
    dims = dims or HandDimensions()
    rng = np.random.default_rng(seed)
    surface = HandSurface(dims, side)
    cand = surface.sample(120 * n_dots, rng, margin_m=dot_radius_m * 0.5)
    chosen, _ = _poisson_disc(cand.p_wrist_m, n_dots, rng, r0=0.008)
    chosen = _relax(cand.p_wrist_m, chosen, _RELAX_SPACING_M, _RELAX_ITERATIONS)
    # Printed dots must not touch: keep a gap of at least 0.3 mm between edges.
    chosen = _enforce_spacing(cand.p_wrist_m, chosen, 2 * dot_radius_m + MIN_GAP_M, rng)
    if len(chosen) < n_dots:
        raise GloveFileError(f"could not place {n_dots} dots on the hand")
    p = cand.p_wrist_m[chosen]
    nrm = cand.normal_wrist[chosen]
    link = cand.link[chosen]
    hue = _assign_hues(p, rng)

    hand = load_hand(dims=dims, side=side)
    T = hand.placements(hand.rest_q(), SKIN_LINKS)
    p_link = np.empty_like(p)
    n_link = np.empty_like(nrm)
    for k, name in enumerate(SKIN_LINKS):
        sel = link == k
        R, t = T[name].rotation, T[name].translation
        p_link[sel] = (p[sel] - t) @ R
        n_link[sel] = nrm[sel] @ R
    dot_side = (n_link[:, 2] < 0).astype(np.int64)  # link z points palmar
    return Glove(
        dims=dims,
        dot_radius_m=float(dot_radius_m),
        ids=np.arange(first_id, first_id + n_dots, dtype=np.int64),
        hue_index=hue.astype(np.int64),
        link=link.astype(np.int64),
        side=dot_side,
        p_link_m=np.round(p_link, _ROUND),
        n_link=np.round(n_link, _ROUND),
        p_rest_m=np.round(p, _ROUND),
        n_rest=np.round(nrm, _ROUND),
        weights=np.round(cand.weights[chosen], _ROUND),
        seed=seed,
        hand_side=side,
    )


def hand_document(dims: HandDimensions) -> dict[str, Any]:
    """The ``hand`` object of a glove (or subject) file."""
    doc: dict[str, Any] = {"length_m": dims.length_m, "breadth_m": dims.breadth_m}
    if not dims.shape.is_default:
        doc["segment_scale"] = list(dims.shape.segment_scale)
        doc["base_offset_m"] = list(dims.shape.base_offset_m)
    return doc


def hand_from_document(hand: Any, source: str) -> HandDimensions:
    """:class:`HandDimensions` from a file's ``hand`` object (:func:`hand_document`)."""
    try:
        shape = HandShape()
        if "segment_scale" in hand or "base_offset_m" in hand:
            shape = HandShape(
                tuple(hand.get("segment_scale", shape.segment_scale)),
                tuple(hand.get("base_offset_m", shape.base_offset_m)),
            )
        return HandDimensions(float(hand["length_m"]), float(hand["breadth_m"]), shape)
    except (KeyError, TypeError, ValueError, DotGloveError) as exc:
        raise GloveFileError(f"{source}: the hand's size or shape is bad: {exc}") from exc


def save_glove(glove: Glove, path: str | Path) -> Path:
    """Write ``glove`` as JSON (see the module docstring). Returns the path."""
    path = Path(path)
    path.write_text(json.dumps(glove_document(glove), separators=(",", ":")) + "\n", "utf-8")
    return path


def glove_document(glove: Glove) -> dict[str, Any]:
    """The JSON document of a glove file (what :func:`save_glove` writes)."""
    sparse = [[[int(k), float(w)] for k, w in enumerate(row) if w > 0.0] for row in glove.weights]
    hand = hand_document(glove.dims)
    if glove.hand_side != "right":
        hand["side"] = glove.hand_side
    return {
        "format": GLOVE_FORMAT,
        "version": GLOVE_VERSION,
        "hand": hand,
        "dot_radius_m": glove.dot_radius_m,
        "seed": glove.seed,
        "hues_deg": list(HUES_DEG),
        "links": list(SKIN_LINKS),
        "dots": {
            "id": glove.ids.tolist(),
            "hue_index": glove.hue_index.tolist(),
            "link": glove.link.tolist(),
            "side": glove.side.tolist(),
            "p_link_m": glove.p_link_m.tolist(),
            "n_link": glove.n_link.tolist(),
            "p_rest_m": glove.p_rest_m.tolist(),
            "n_rest": glove.n_rest.tolist(),
            "weights": sparse,
        },
    }


def _array(
    dots: dict[str, Any], key: str, shape_tail: tuple[int, ...], dtype: type, m: int, source: str
) -> np.ndarray:
    if key not in dots:
        raise GloveFileError(f"{source}: dots lack the field {key!r}")
    try:
        a = np.asarray(dots[key], dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise GloveFileError(f"{source}: dots.{key} is not numeric: {exc}") from exc
    if a.shape != (m, *shape_tail):
        raise GloveFileError(
            f"{source}: dots.{key} has shape {a.shape}, expected {(m, *shape_tail)}"
        )
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise GloveFileError(f"{source}: dots.{key} contains NaN or infinite values")
    return a


def load_glove(path: str | Path | None = None, side: str | None = None) -> Glove:
    """Read a glove file (the committed glove of ``side`` if ``path`` is None).

    Parameters
    ----------
    path : path, optional
        A glove file; default ``models/glove.json`` (right) or ``models/glove_left.json``.
    side : {"right", "left"}, optional
        Which hand's committed glove; with a path, the hand the file must be for.

    Raises
    ------
    GloveFileError
        If the file is missing, not JSON, of another format or version, inconsistent, or
        for the other hand than ``side``.
    """
    if path is None:
        want = check_side("right" if side is None else side)
        if not default_glove_path(want).is_file():
            if want == "left":
                return generate_glove(seed=LEFT_GLOVE_SEED, side="left", first_id=LEFT_FIRST_ID)
            return generate_glove()
        path = default_glove_path(want)
    source = f"glove file {str(path)!r}"
    glove = glove_from_document(read_json(path, source, GloveFileError), source)
    if side is not None and check_side(side) != glove.hand_side:
        raise GloveFileError(f"{source} is a {glove.hand_side} glove, not a {side} one")
    return glove


def read_json(path: str | Path, source: str, error: type[Exception]) -> Any:
    """The JSON document of a file, or ``error`` saying it is missing or not JSON."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{source} does not exist")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{source} is not readable JSON: {exc}") from exc


def glove_from_document(doc: Any, source: str = "glove document") -> Glove:
    """A :class:`Glove` from the JSON document of a glove file (see :func:`load_glove`)."""
    if not isinstance(doc, dict) or doc.get("format") != GLOVE_FORMAT:
        raise GloveFileError(f"{source} is not a dotglove glove file (format {GLOVE_FORMAT!r})")
    if doc.get("version") != GLOVE_VERSION:
        raise GloveFileError(
            f"{source} has version {doc.get('version')!r}; this dotglove reads version "
            f"{GLOVE_VERSION}"
        )
    if doc.get("links") != list(SKIN_LINKS):
        raise GloveFileError(
            f"{source} names links {doc.get('links')!r}, expected {list(SKIN_LINKS)}"
        )
    hues = doc.get("hues_deg")
    if not (
        isinstance(hues, list)
        and all(isinstance(h, int | float) and not isinstance(h, bool) for h in hues)
        and [float(h) for h in hues] == list(HUES_DEG)
    ):
        raise GloveFileError(f"{source} uses hues {hues!r}, expected {list(HUES_DEG)}")
    dots = doc.get("dots")
    if not isinstance(dots, dict) or not isinstance(dots.get("id"), list):
        raise GloveFileError(f"{source} has no dots")
    m = len(dots["id"])
    if not MIN_DOTS <= m <= MAX_DOTS:
        raise GloveFileError(f"{source} has {m} dots; a glove has {MIN_DOTS} to {MAX_DOTS}")
    if not all(isinstance(i, int) and not isinstance(i, bool) for i in dots["id"]):
        raise GloveFileError(f"{source}: dots.id must be integers")
    ids = _array(dots, "id", (), np.int64, m, source)
    if ids.min() < 0 or ids.max() > MAX_DOT_ID:
        raise GloveFileError(
            f"{source}: dot ids must lie in [0, {MAX_DOT_ID}], got [{ids.min()}, {ids.max()}]"
        )
    if len(np.unique(ids)) != m:
        raise GloveFileError(f"{source}: dot ids are not unique")
    hue = _array(dots, "hue_index", (), np.int64, m, source)
    link = _array(dots, "link", (), np.int64, m, source)
    for name, a, hi in (("hue_index", hue, len(HUES_DEG)), ("link", link, len(SKIN_LINKS))):
        if m and (a.min() < 0 or a.max() >= hi):
            raise GloveFileError(
                f"{source}: dots.{name} must lie in [0, {hi}), got [{a.min()}, {a.max()}]"
            )
    W = np.zeros((m, len(SKIN_LINKS)))
    raw = dots.get("weights")
    if not isinstance(raw, list) or len(raw) != m:
        raise GloveFileError(f"{source}: dots.weights must list {m} rows")
    try:
        for i, row in enumerate(raw):
            for k, w in row:
                if not 0 <= int(k) < len(SKIN_LINKS):
                    raise IndexError(f"link {k} out of range")
                W[i, int(k)] = float(w)
    except (TypeError, ValueError, IndexError) as exc:
        raise GloveFileError(f"{source}: dots.weights is malformed: {exc}") from exc
    if m and not (np.all(np.isfinite(W)) and np.abs(W.sum(axis=1) - 1.0).max() <= 1e-6):
        raise GloveFileError(f"{source}: skinning weights of a dot must sum to 1")
    dims = hand_from_document(doc.get("hand"), source)
    try:
        radius = float(doc["dot_radius_m"])
        hand_side = doc["hand"].get("side", "right")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise GloveFileError(f"{source}: the dot radius is missing: {exc}") from exc
    if hand_side not in ("right", "left"):
        raise GloveFileError(f"{source}: hand.side must be 'right' or 'left', got {hand_side!r}")
    if not (math.isfinite(radius) and 0.0005 <= radius <= 0.01):
        raise GloveFileError(f"{source}: dot_radius_m must be in [0.0005, 0.01] m, got {radius}")
    seed = doc.get("seed", -1)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= -1):
        raise GloveFileError(f"{source}: seed must be an integer >= -1 (unknown), got {seed!r}")
    side = _array(dots, "side", (), np.int64, m, source)
    if not np.all((side == 0) | (side == 1)):
        raise GloveFileError(f"{source}: dots.side must be 0 (palm) or 1 (back)")
    arrays = {
        k: _array(dots, k, (3,), np.float64, m, source)
        for k in ("p_link_m", "n_link", "p_rest_m", "n_rest")
    }
    for k in ("p_link_m", "p_rest_m"):
        if np.abs(arrays[k]).max() > 1.0:
            raise GloveFileError(f"{source}: dots.{k} lies more than 1 m from the wrist")
    for k in ("n_link", "n_rest"):
        if np.abs(np.linalg.norm(arrays[k], axis=1) - 1.0).max() > 1e-3:
            raise GloveFileError(f"{source}: dots.{k} must be unit normals")
    if np.any(W < 0):
        raise GloveFileError(f"{source}: skinning weights must not be negative")
    return Glove(
        dims=dims,
        dot_radius_m=radius,
        ids=ids,
        hue_index=hue,
        link=link,
        side=side,
        weights=W,
        seed=seed,
        hand_side=hand_side,
        **arrays,
    )


def glove_stats(glove: Glove, d_th_m: float = 0.020) -> dict[str, Any]:
    """Statistics of a dot pattern: count, spacing, neighbours within ``d_th_m``, hues.

    Returns a JSON-ready dict; distances in mm, as a person reads them.
    """
    p = glove.p_rest_m
    tree = cKDTree(p)
    nn, _ = tree.query(p, k=2)
    spacing = nn[:, 1] * 1e3
    nb = np.array([len(x) - 1 for x in tree.query_ball_point(p, d_th_m)])
    per_link = {
        name: round(float(nb[glove.link == k].mean()), 1)
        for k, name in enumerate(SKIN_LINKS)
        if np.any(glove.link == k)
    }
    hues = np.bincount(glove.hue_index, minlength=len(HUES_DEG))
    same = [
        int(np.sum(glove.hue_index[j] == glove.hue_index[i]))
        for i, j in enumerate(tree.query(p, k=2)[1][:, 1:])
    ]
    return {
        "dots": len(glove),
        "dots_per_link": {n: int(np.sum(glove.link == k)) for k, n in enumerate(SKIN_LINKS)},
        "palmar_dorsal": [int(np.sum(glove.side == 0)), int(np.sum(glove.side == 1))],
        "spacing_mm": {
            "min": round(float(spacing.min()), 2),
            "median": round(float(np.median(spacing)), 2),
        },
        f"neighbours_within_{d_th_m * 1e3:g}mm": {
            "mean": round(float(nb.mean()), 1),
            "min": int(nb.min()),
            "per_link": per_link,
        },
        "hue_counts": {f"{h:g}": int(c) for h, c in zip(HUES_DEG, hues, strict=True)},
        "nearest_neighbour_same_hue_share": round(float(np.mean(same)), 3),
        "dot_radius_mm": glove.dot_radius_m * 1e3,
        "area_per_dot_mm2": round(float(math.pi * (np.median(spacing) / 2) ** 2), 1),
    }
