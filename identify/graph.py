"""Data graph and model graph (method.md §3, §4)."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ._cameras import StereoCameras, check_cameras
from ._errors import IdentifyError
from ._hue import PAPER_HUES_DEG, hue_class
from ._kernels import segments_inside, sorted_csr
from .extract import ExtractParams, extract_dots
from .stereo import Dots3D, StereoParams, match_stereo

__all__ = [
    "DataGraph",
    "ModelGraph",
    "build_data_graph",
    "combine_model_graphs",
    "edges_to_csr",
    "enroll_model_graph",
    "neighbour_edges",
]

_log = logging.getLogger(__name__)
_EMPTY_SLOT_HUE_DEG = 1.0e4
# fixed slots per (node, hue class) scored branch-free; the glove has 2.3 on average
_MAIN_SLOTS = 4


def neighbour_edges(xyz_m: np.ndarray, d_th_m: float) -> tuple[np.ndarray, np.ndarray]:
    """All pairs of points closer than ``d_th_m`` (KD-tree, method.md §3).

    Parameters
    ----------
    xyz_m : (N, 3) float64 [m]
    d_th_m : float [m]

    Returns
    -------
    edges : (E, 2) int64, ``edges[:, 0] < edges[:, 1]``, lexicographically sorted.
    d_m : (E,) float64 edge lengths [m].
    """
    xyz_m = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3)
    if len(xyz_m) < 2:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    e = cKDTree(xyz_m).query_pairs(d_th_m, output_type="ndarray").astype(np.int64)
    if e.size == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    e = e[np.argsort(e[:, 0] * len(xyz_m) + e[:, 1])]
    d = np.linalg.norm(xyz_m[e[:, 0]] - xyz_m[e[:, 1]], axis=1)
    return e, d


def edges_to_csr(
    edges: np.ndarray, d_m: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Symmetric CSR adjacency of an undirected edge list.

    Each node's neighbours are sorted by distance (then index), so anything summed over
    them does not depend on the order in which nodes were given.

    Returns
    -------
    indptr : (n + 1,) int64
    indices : (2E,) int64 neighbour node of each entry
    nbr_d_m : (2E,) float64 distance [m] of each entry
    """
    return sorted_csr(
        np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2),
        np.ascontiguousarray(d_m, dtype=np.float64),
        int(n),
    )


@dataclass(frozen=True)
class DataGraph:
    """Graph of the triangulated dots of one stereo frame (method.md §3).

    Attributes
    ----------
    dots : Dots3D
        The nodes (N dots).
    edges : (E, 2) int64
        Undirected neighbour edges, ``i < j``.
    d_m : (E,) float64
        3-D edge lengths [m].
    indptr, indices, nbr_d_m : CSR adjacency
        ``indices[indptr[j]:indptr[j + 1]]`` are the neighbours N^D(j) of node j, sorted by
        distance, with distances ``nbr_d_m`` [m].
    d_th_m : float
        Neighbour distance threshold d_th [m].
    """

    dots: Dots3D
    edges: np.ndarray
    d_m: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    nbr_d_m: np.ndarray
    d_th_m: float

    @property
    def xyz_m(self) -> np.ndarray:
        """(N, 3) node positions [m] in the left camera frame."""
        return self.dots.xyz_cam_m

    @property
    def hue_deg(self) -> np.ndarray:
        """(N,) node hues [deg]."""
        return self.dots.hue_deg

    def __len__(self) -> int:
        return len(self.dots)

    def degree(self) -> np.ndarray:
        """(N,) number of neighbours of each node."""
        return np.diff(self.indptr)

    def with_edges(self, keep: np.ndarray) -> DataGraph:
        """The same nodes with only the edges where ``keep`` (E,) bool is True (e.g. the
        edges between two gloves' dots cut, as the glove mask cuts those between fingers)."""
        keep = np.asarray(keep, dtype=bool).reshape(-1)
        if keep.shape != (len(self.edges),):
            raise IdentifyError(
                f"with_edges needs one bool per edge ({len(self.edges)}); received {keep.shape}"
            )
        edges, d = self.edges[keep], self.d_m[keep]
        indptr, indices, nbr_d = edges_to_csr(edges, d, len(self))
        return DataGraph(self.dots, edges, d, indptr, indices, nbr_d, self.d_th_m)

    def subgraph(self, index: np.ndarray) -> DataGraph:
        """The graph of the nodes at ``index`` ((K,) int, increasing): node ``index[k]``
        becomes node k, with the edges between two of them."""
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        if index.size and (np.any(np.diff(index) <= 0) or index[0] < 0 or index[-1] >= len(self)):
            raise IdentifyError(f"subgraph needs increasing node indices in [0, {len(self)})")
        new = np.full(len(self), -1, dtype=np.int64)
        new[index] = np.arange(index.size)
        e = new[self.edges] if len(self.edges) else np.zeros((0, 2), dtype=np.int64)
        keep = (e >= 0).all(axis=1)
        edges, d = e[keep], self.d_m[keep]
        indptr, indices, nbr_d = edges_to_csr(edges, d, index.size)
        return DataGraph(self.dots.take(index), edges, d, indptr, indices, nbr_d, self.d_th_m)


def build_data_graph(
    dots: Dots3D,
    d_th_m: float = 0.020,
    glove_masks: tuple[np.ndarray, np.ndarray] | None = None,
    cams: StereoCameras | None = None,
    *,
    mask_step_px: float = 2.0,
) -> DataGraph:
    """Link triangulated dots closer than ``d_th_m`` (method.md §3).

    Neighbours come from a KD-tree. With ``glove_masks``, an edge is deleted when its
    segment between the two dots' centroids leaves the glove mask in either image (so
    dots on different fingers are not linked). The segment is sampled every
    ``mask_step_px`` in the distorted image, i.e. the straight image segment between
    the centroids stands in for the projection of the 3-D segment.

    Parameters
    ----------
    dots : Dots3D
    d_th_m : float
        Neighbour threshold d_th [m] (paper: 20 mm).
    glove_masks : (mask_left, mask_right) of (H, W) bool, optional
    cams : StereoCameras, optional
        When given, the masks must have the rig's image size.
    mask_step_px : float
        Sampling step along projected edges [px].

    Returns
    -------
    DataGraph
    """
    if not d_th_m > 0:
        raise IdentifyError(f"d_th_m must be > 0 [m]; received {d_th_m!r}")
    n = len(dots)
    edges, d = neighbour_edges(dots.xyz_cam_m, d_th_m)
    if glove_masks is not None:
        if len(glove_masks) != 2:
            raise IdentifyError(
                f"glove_masks must be (mask_left, mask_right); received {len(glove_masks)} items"
            )
        ml, mr = (np.asarray(m, dtype=bool) for m in glove_masks)
        if ml.ndim != 2 or ml.shape != mr.shape:
            raise IdentifyError(
                f"glove masks must be 2-D of equal shape; received {ml.shape}, {mr.shape}"
            )
        if cams is not None:
            cam = check_cameras(cams)
            cam.check_image_shape(ml.shape, "the glove mask")
        if edges.size:
            keep = np.ones(len(edges), dtype=bool)
            for uv, m in ((dots.uv_left_px, ml), (dots.uv_right_px, mr)):
                segments_inside(
                    np.ascontiguousarray(uv, dtype=np.float64), edges, m, mask_step_px, keep
                )
            edges, d = edges[keep], d[keep]
    indptr, indices, nbr_d = edges_to_csr(edges, d, n)
    return DataGraph(
        dots=dots,
        edges=edges,
        d_m=d,
        indptr=indptr,
        indices=indices,
        nbr_d_m=nbr_d,
        d_th_m=float(d_th_m),
    )


@dataclass(frozen=True)
class ModelGraph:
    """Model graph of the glove (method.md §4).

    Attributes
    ----------
    ids : (M,) int64
        Stable dot ids.
    xyz_m : (M, 3) float64
        Rest-pose positions [m] in any fixed frame per component.
    hue_deg : (M,) float64
        Dot hues [deg].
    component : (M,) int64
        0 palm side, 1 back side; no edges between components.
    edges : (E, 2) int64
        Neighbour edges (within ``d_th_m``, same component only), ``i < j``; indices
        into the arrays above (not ids).
    d_m : (E,) float64
        Edge lengths [m].
    indptr, indices, nbr_d_m : CSR adjacency, as in :class:`DataGraph`.
    d_th_m : float

    The neighbour tables eq. (1)/(2) read (:meth:`padded_hue_table`) are built once, with
    the graph, for the paper's hue classes; other class sets are built on each call.
    """

    ids: np.ndarray
    xyz_m: np.ndarray
    hue_deg: np.ndarray
    component: np.ndarray
    edges: np.ndarray
    d_m: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    nbr_d_m: np.ndarray
    d_th_m: float
    _paper_tables: tuple = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        # Derived once at construction (the graph never changes afterwards).
        if not self._paper_tables:
            object.__setattr__(self, "_paper_tables", self._padded(PAPER_HUES_DEG))

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def from_arrays(
        cls,
        ids: np.ndarray,
        xyz_m: np.ndarray,
        hue_deg: np.ndarray,
        component: np.ndarray,
        d_th_m: float = 0.020,
    ) -> ModelGraph:
        """Model graph from dot arrays (e.g. the glove file's rest pose).

        Parameters
        ----------
        ids : (M,) int
        xyz_m : (M, 3) [m]
        hue_deg : (M,) [deg]
        component : (M,) int, 0 palm / 1 back (any non-negative ints are accepted)
        d_th_m : float, neighbour threshold [m]
        """
        ids = np.asarray(ids).astype(np.int64).reshape(-1)
        xyz_m = np.asarray(xyz_m, dtype=np.float64)
        hue = np.asarray(hue_deg, dtype=np.float64).reshape(-1) % 360.0
        comp = np.asarray(component).astype(np.int64).reshape(-1)
        m = ids.size
        if xyz_m.shape != (m, 3) or hue.shape != (m,) or comp.shape != (m,):
            raise IdentifyError(
                "ModelGraph.from_arrays needs ids (M,), xyz_m (M, 3), hue_deg (M,), "
                f"component (M,); received {ids.shape}, {xyz_m.shape}, {hue.shape}, {comp.shape}"
            )
        if not np.all(np.isfinite(xyz_m)) or not np.all(np.isfinite(hue)):
            raise IdentifyError("ModelGraph.from_arrays: xyz_m and hue_deg must be finite")
        if np.unique(ids).size != m:
            raise IdentifyError("ModelGraph.from_arrays: ids must be unique")
        if not d_th_m > 0:
            raise IdentifyError(f"d_th_m must be > 0 [m]; received {d_th_m!r}")
        edges, d = neighbour_edges(xyz_m, d_th_m)
        if edges.size:
            same = comp[edges[:, 0]] == comp[edges[:, 1]]
            edges, d = edges[same], d[same]
        return cls._from_edges(ids, xyz_m, hue, comp, edges, d, d_th_m)

    def with_edges(self, keep: np.ndarray) -> ModelGraph:
        """The same nodes with only the edges where ``keep`` (E,) bool is True (e.g. the
        edges an enrollment's glove mask would keep, §3-§4)."""
        keep = np.asarray(keep, dtype=bool).reshape(-1)
        if keep.shape != (len(self.edges),):
            raise IdentifyError(
                f"with_edges needs one bool per edge ({len(self.edges)}); received {keep.shape}"
            )
        return ModelGraph._from_edges(
            self.ids,
            self.xyz_m,
            self.hue_deg,
            self.component,
            self.edges[keep],
            self.d_m[keep],
            self.d_th_m,
        )

    @classmethod
    def _from_edges(cls, ids, xyz_m, hue, comp, edges, d, d_th_m) -> ModelGraph:
        indptr, indices, nbr_d = edges_to_csr(edges, d, ids.size)
        return cls(
            ids=ids,
            xyz_m=xyz_m,
            hue_deg=hue,
            component=comp,
            edges=edges,
            d_m=d,
            indptr=indptr,
            indices=indices,
            nbr_d_m=nbr_d,
            d_th_m=float(d_th_m),
        )

    def hue_tables(self, classes_deg: Sequence[float] = PAPER_HUES_DEG) -> tuple:
        """Per-node neighbour tables grouped by hue class.

        Returns
        -------
        node_class : (M,) int64
            Hue class of each model node.
        ptr : (M, K + 1) int64
            Neighbours of node i with class k are entries ``ptr[i, k]:ptr[i, k + 1]``.
        nbr_d_m : (2E,) float64
            Their distances [m].
        nbr_hue_offset_deg : (2E,) float64
            Their hues as signed offsets [deg] in [-180, 180) from their class centre.
        """
        cls_arr = np.asarray([float(c) for c in classes_deg])
        k = cls_arr.size
        node_class = hue_class(self.hue_deg, cls_arr)
        owner = np.repeat(np.arange(len(self)), np.diff(self.indptr))
        nbr_cls = node_class[self.indices]
        order = np.lexsort((self.nbr_d_m, nbr_cls, owner))
        flat_key = owner[order] * k + nbr_cls[order]
        starts = np.searchsorted(flat_key, np.arange(len(self) * k + 1))
        ptr = np.empty((len(self), k + 1), dtype=np.int64)
        ptr[:, :k] = starts[:-1].reshape(len(self), k)
        ptr[:, k] = starts[k::k] if len(self) else np.zeros(0, dtype=np.int64)
        return (
            node_class,
            ptr,
            np.ascontiguousarray(self.nbr_d_m[order]),
            np.ascontiguousarray(
                (self.hue_deg[self.indices[order]] - cls_arr[nbr_cls[order]] + 180.0) % 360.0
                - 180.0
            ),
        )

    def padded_hue_table(
        self, classes_deg: Sequence[float] = PAPER_HUES_DEG
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Neighbours per node and hue class in fixed-width slots (built with the graph for
        the paper's classes).

        Returns
        -------
        main : (M, K, 4, 2) float64
            ``[i, k, w]`` = (hue offset [deg] from class k's centre, distance [m]) of the
            w-th neighbour of node i in class k, by distance, for w < 4. Unused slots
            hold a hue offset of 1e4 deg (never the max of eq. (1)/(2)).
        extra : (M, K, X, 2) float64
            Neighbours w >= 4 (rare: ~4 % of (node, class) cells of the glove), X >= 1.
        n_extra : (M, K) int64
            How many slots of ``extra`` each cell uses.
        """
        if tuple(float(c) for c in classes_deg) == tuple(PAPER_HUES_DEG) and self._paper_tables:
            return self._paper_tables
        return self._padded(classes_deg)

    def _padded(self, classes_deg: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        _, ptr, nd, off = self.hue_tables(classes_deg)
        m, k1 = ptr.shape
        cnt = np.diff(ptr, axis=1)
        width = max(int(cnt.max()) if cnt.size else 0, _MAIN_SLOTS + 1)
        table = np.zeros((m, k1 - 1, width, 2))
        table[..., 0] = _EMPTY_SLOT_HUE_DEG
        # slot of every tabled entry: its rank within its (node, class) run
        flat_run = np.repeat(np.arange(cnt.size), cnt.ravel())
        slot = np.arange(flat_run.size) - np.repeat(ptr[:, :-1].ravel(), cnt.ravel())
        node, cls = np.divmod(flat_run, k1 - 1)
        table[node, cls, slot, 0] = off
        table[node, cls, slot, 1] = nd
        return (
            np.ascontiguousarray(table[:, :, :_MAIN_SLOTS]),
            np.ascontiguousarray(table[:, :, _MAIN_SLOTS:]),
            np.maximum(cnt - _MAIN_SLOTS, 0).astype(np.int64),
        )


def combine_model_graphs(graphs: Sequence[ModelGraph]) -> ModelGraph:
    """One model graph of several (several gloves in view), side by side (§4).

    Each graph keeps its nodes, edges and components; there is no edge between two of
    them (as between the paper's palm and back graphs), so eq. (1)/(2) scores a data
    node against every graph's dots at once and each label's id says which graph it
    came from. The graphs' ids must be disjoint and their ``d_th_m`` equal.
    """
    graphs = list(graphs)
    if not graphs:
        raise IdentifyError("combine_model_graphs needs at least one model graph")
    ids = np.concatenate([g.ids for g in graphs])
    if np.unique(ids).size != ids.size:
        raise IdentifyError("combine_model_graphs: the graphs share dot ids; ids must differ")
    d_th = {g.d_th_m for g in graphs}
    if len(d_th) != 1:
        raise IdentifyError(f"combine_model_graphs: the graphs' d_th_m differ: {sorted(d_th)}")
    node0 = np.cumsum([0] + [len(g) for g in graphs])
    comp0 = np.cumsum([0] + [int(g.component.max()) + 1 if len(g) else 0 for g in graphs])
    return ModelGraph._from_edges(
        ids,
        np.concatenate([g.xyz_m for g in graphs]).reshape(-1, 3),
        np.concatenate([g.hue_deg for g in graphs]),
        np.concatenate([g.component + c for g, c in zip(graphs, comp0, strict=False)]),
        np.concatenate([g.edges + n for g, n in zip(graphs, node0, strict=False)]).reshape(-1, 2),
        np.concatenate([g.d_m for g in graphs]),
        d_th.pop(),
    )


def enroll_model_graph(
    pairs: Sequence[tuple[np.ndarray, np.ndarray]],
    cams: StereoCameras,
    *,
    d_th_m: float = 0.020,
    extract_params: ExtractParams | None = None,
    stereo_params: StereoParams | None = None,
) -> ModelGraph:
    """Enroll a glove from stereo pairs of the flat hand (method.md §4).

    Each pair is processed exactly like a data frame: extract dots in both images
    (§2), match and triangulate them (§3), link neighbours within ``d_th_m`` whose
    projected edge stays inside the glove mask (§3). Pair c becomes component c
    (0 palm side, 1 back side); there are no edges between components.

    Parameters
    ----------
    pairs : sequence of (left_bgr, right_bgr)
        Normally two: palm side, then back side.
    cams : StereoCameras
    d_th_m : float
        Neighbour threshold [m].
    extract_params, stereo_params : optional

    Returns
    -------
    ModelGraph
        ``ids`` are 0..M-1 in enrollment order; ``xyz_m`` of component c is in the left
        camera frame of pair c.
    """
    if len(pairs) == 0:
        raise IdentifyError("enroll_model_graph needs at least one (left, right) pair")
    ids, xyz, hue, comp, edges, dists = [], [], [], [], [], []
    offset = 0
    for c, pair in enumerate(pairs):
        if len(pair) != 2:
            raise IdentifyError(
                f"enroll_model_graph: pair {c} must be (left_bgr, right_bgr); "
                f"received {len(pair)} items"
            )
        left, right = (extract_dots(img, extract_params) for img in pair)
        dots = match_stereo(left, right, cams, stereo_params)
        g = build_data_graph(dots, d_th_m, (left.glove_mask, right.glove_mask), cams)
        n = len(dots)
        _log.info("enroll_model_graph: side %d: %d dots, %d edges", c, n, len(g.edges))
        ids.append(np.arange(offset, offset + n))
        xyz.append(dots.xyz_cam_m)
        hue.append(dots.hue_deg)
        comp.append(np.full(n, c, dtype=np.int64))
        edges.append(g.edges + offset)
        dists.append(g.d_m)
        offset += n
    return ModelGraph._from_edges(
        np.concatenate(ids).astype(np.int64),
        np.concatenate(xyz),
        np.concatenate(hue),
        np.concatenate(comp),
        np.concatenate(edges).reshape(-1, 2).astype(np.int64),
        np.concatenate(dists),
        d_th_m,
    )
