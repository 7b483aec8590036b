"""A meshcat scene of one hand: posed geometry, dots, model dots, residual lines, cameras.

The scene draws into anything that behaves like ``meshcat.Visualizer`` (indexing by path,
``set_object``, ``set_transform``, ``set_property``), so the live viewer and the replay
exporter share it. Two hands in one view are two scenes, each under its own ``name``
(``dotglove/right/hand`` …; one hand keeps ``dotglove/hand``), the first of which draws
the view and the cameras. Everything lives under one node, ``/meshcat/dotglove``, whose transform
turns the world (= left camera, OpenCV: x right, y down, z forward) into meshcat's z-up
world and puts the point the viewer looks at on meshcat's origin, because meshcat's orbit
controls always circle the origin.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from handmodel import HandModel
from viewer._meshcat import geometry as mg
from viewer.frame import DIGIT_COLOURS_RGB, FrameView, StereoRig, ViewerError

COLOR_MODES = ("hue", "correct", "outlier")

ROOT = "dotglove"
HAND = f"{ROOT}/hand"
GHOST = f"{ROOT}/ghost"
DOTS = f"{ROOT}/dots"
MODEL = f"{ROOT}/model"
LINKS = f"{ROOT}/links"
CAMERAS = f"{ROOT}/cameras"

# meshcat axes in OpenCV camera axes: x_mc = z_cv (forward), y_mc = -x_cv, z_mc = -y_cv (up).
R_MESHCAT_CV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# hpp-fcl cylinders run along z, three.js cylinders along y.
_CYLINDER_FIX = np.array(pin.SE3(pin.utils.rotate("x", np.pi / 2), np.zeros(3)).homogeneous)

_GREEN = (0.1, 0.75, 0.2)
_RED = (0.9, 0.1, 0.1)
_GREY = (0.55, 0.55, 0.55)


def hue_rgb(hue_deg: ArrayLike) -> np.ndarray:
    """Fully saturated, full-value RGB in [0, 1] of hues [deg]; shape (..., 3)."""
    h = (np.asarray(hue_deg, dtype=float) % 360.0) / 60.0
    c = np.stack([np.abs(h - 3.0) - 1.0, 2.0 - np.abs(h - 2.0), 2.0 - np.abs(h - 4.0)], axis=-1)
    return np.clip(c, 0.0, 1.0)


def dot_colors(frame: FrameView, mode: str) -> np.ndarray:
    """(N, 3) RGB in [0, 1] of the detected dots in a colour mode.

    ``"hue"``: their measured hue. ``"correct"``: green for a right label, red for a wrong
    one, grey for unlabelled. ``"outlier"``: red for outliers, green for inliers.
    """
    if mode not in COLOR_MODES:
        raise ViewerError(f"colour mode must be one of {COLOR_MODES}, got {mode!r}")
    if mode == "hue":
        return hue_rgb(frame.dots_hue_deg)
    field = "correct" if mode == "correct" else "outlier"
    flags = getattr(frame, field)
    if flags is None:
        raise ViewerError(f"colour mode {mode!r} needs FrameView.{field}, which is None")
    good = flags if mode == "correct" else ~flags
    rgb = np.where(good[:, None], _GREEN, _RED)
    if mode == "correct":
        rgb[~frame.labelled()] = _GREY
    return rgb


def look_from(target_cam_m: ArrayLike) -> np.ndarray:
    """T_meshcat_cam (4, 4): the scene root's transform, ``target_cam_m`` [m] to the origin."""
    T = np.eye(4)
    T[:3, :3] = R_MESHCAT_CV
    T[:3, 3] = -R_MESHCAT_CV @ np.asarray(target_cam_m, dtype=float)
    return T


def frustum_segments(K: np.ndarray, image_size: tuple[int, int], depth_m: float) -> np.ndarray:
    """(16, 3) segment end points [m] of a camera frustum in its own frame.

    Four rays from the centre to the image corners at ``depth_m``, and the image rectangle.
    """
    w, h = image_size
    uv1 = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], dtype=float)
    corners = (np.linalg.solve(K, uv1.T)).T
    corners *= depth_m / corners[:, 2:3]
    seg = []
    for i in range(4):
        seg += [np.zeros(3), corners[i], corners[i], corners[(i + 1) % 4]]
    return np.array(seg)


def _lines(points: np.ndarray, rgb: np.ndarray, linewidth: float = 1.0) -> mg.LineSegments:
    return mg.LineSegments(
        mg.PointsGeometry(points.T.astype(np.float32), rgb.T.astype(np.float32)),
        mg.LineBasicMaterial(vertexColors=True, linewidth=linewidth),
    )


def _points(points: np.ndarray, rgb: np.ndarray, size_m: float) -> mg.Points:
    # An empty buffer confuses three.js's bounding-sphere code; park one point far away.
    if len(points) == 0:
        points, rgb = np.full((1, 3), 1e3), np.zeros((1, 3))
    return mg.PointCloud(points.T.astype(np.float32), rgb.T.astype(np.float32), size=size_m)


class HandScene:
    """Builds and updates the meshcat objects of one hand.

    Parameters
    ----------
    hand : HandModel
        The hand whose visual geometry is drawn.
    glove : handmodel.Glove, optional
        When given, frames with labels but no ``model_xyz`` get their model dots from the
        glove's rigid attachment (``T_world_link * p_link_m``) at the frame's ``q``.
    rig : StereoRig or duck-typed object, optional
        Cameras to draw as frusta (``K_left``, ``K_right``, ``R``, ``T``, ``image_size``).
    color_mode : {"hue", "correct", "outlier"}
        How detected dots and their residual lines are coloured.
    target_cam_m : (3,) array
        Point [m] in the world (left camera) frame the view centres and orbits on.
    view_offset_cam_m : (3,) array
        Viewer camera position [m] relative to ``target_cam_m``, world axes.
    dot_size_m : float
        Drawn size of a detected dot [m]; model dots are drawn at 60 % of it.
    frustum_depth_m : float
        Length of the drawn frusta [m].
    name : str
        The hand's node under the scene root (``"right"``, ``"left"`` for two hands in
        one view); empty: the one hand's ``dotglove/hand``, ``dotglove/dots`` ….
    """

    def __init__(
        self,
        hand: HandModel,
        glove: Any = None,
        *,
        rig: Any = None,
        color_mode: str = "hue",
        target_cam_m: ArrayLike = (0.0, 0.0, 0.4),
        view_offset_cam_m: ArrayLike = (-0.12, -0.08, -0.25),
        dot_size_m: float = 0.006,
        frustum_depth_m: float = 0.05,
        hand_rgb: int = 0xE8C39E,
        ghost_rgb: int = 0x3090FF,
        ghost_opacity: float = 0.3,
        name: str = "",
    ) -> None:
        if color_mode not in COLOR_MODES:
            raise ViewerError(f"colour mode must be one of {COLOR_MODES}, got {color_mode!r}")
        target = np.asarray(target_cam_m, dtype=float)
        offset = np.asarray(view_offset_cam_m, dtype=float)
        if target.shape != (3,) or offset.shape != (3,) or np.linalg.norm(offset) < 1e-3:
            raise ViewerError(
                f"target_cam_m and view_offset_cam_m must be 3-vectors, the offset non-zero; "
                f"got {target!r} and {offset!r}"
            )
        if dot_size_m <= 0 or frustum_depth_m <= 0:
            raise ViewerError(
                f"dot_size_m and frustum_depth_m must be > 0, got {dot_size_m}, {frustum_depth_m}"
            )
        if not isinstance(name, str) or "/" in name:
            raise ViewerError(f"name must be a node name without '/', got {name!r}")
        self.hand = hand
        self.glove = glove
        self.name = name
        base = f"{ROOT}/{name}" if name else ROOT
        self.hand_node, self.ghost_node = f"{base}/hand", f"{base}/ghost"
        self.dots_node, self.model_node = f"{base}/dots", f"{base}/model"
        self.links_node = f"{base}/links"
        self.rig = None if rig is None else StereoRig.from_any(rig)
        self.color_mode = color_mode
        self.target_cam_m = target
        self.view_offset_cam_m = offset
        self.dot_size_m = float(dot_size_m)
        self.frustum_depth_m = float(frustum_depth_m)
        self.hand_rgb = hand_rgb
        self.ghost_rgb = ghost_rgb
        self.ghost_opacity = float(ghost_opacity)
        self._geom_data = hand.visual.createData()
        self._data = hand.model.createData()
        self.hand_rgb_f = tuple(((hand_rgb >> sh) & 0xFF) / 255.0 for sh in (16, 8, 0))
        self._coloured = False  # whether the last frame shown coloured any digit

    # -- geometry -------------------------------------------------------------------------

    @property
    def geometry_names(self) -> tuple[str, ...]:
        """Names of the hand's visual geometry objects, one meshcat node each."""
        return tuple(g.name for g in self.hand.visual.geometryObjects)

    def geometry_poses(self, q: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """``(name, T_world_node (4, 4))`` of every visual geometry at ``q`` [m]."""
        q = self.hand.check_q(q, enforce_limits=False)
        pin.forwardKinematics(self.hand.model, self._data, q)
        pin.updateGeometryPlacements(self.hand.model, self._data, self.hand.visual, self._geom_data)
        out = []
        for i, g in enumerate(self.hand.visual.geometryObjects):
            T = self._geom_data.oMg[i].homogeneous
            if isinstance(g.geometry, pin.hppfcl.Cylinder):
                T = T @ _CYLINDER_FIX
            out.append((g.name, T))
        return out

    def _meshcat_geometry(self, g: pin.GeometryObject) -> mg.Geometry:
        G = g.geometry
        if isinstance(G, pin.hppfcl.Cylinder):
            return mg.Cylinder(2.0 * G.halfLength, G.radius)
        if isinstance(G, pin.hppfcl.Sphere):
            return mg.Sphere(G.radius)
        if isinstance(G, pin.hppfcl.Box):
            return mg.Box(2.0 * np.asarray(G.halfSide))
        raise ViewerError(
            f"geometry {g.name!r} is a {type(G).__name__}; drawable: cylinder, sphere, box"
        )

    # -- scene set-up ---------------------------------------------------------------------

    def setup(self, vis: Any) -> None:
        """Create every object once: background, view, hand, hidden ghost, frusta."""
        self.setup_view(vis)
        self.setup_hand(vis)
        if self.rig is not None:
            self._draw_cameras(vis)

    def setup_view(self, vis: Any) -> None:
        """The objects every hand of a view shares: background, viewer camera, root."""
        vis["/Grid"].set_property("visible", False)
        vis["/Axes"].set_property("visible", False)
        vis["/Background"].set_property("top_color", [0.97, 0.97, 0.97])
        vis["/Background"].set_property("bottom_color", [0.80, 0.82, 0.85])
        offset_mc = R_MESHCAT_CV @ self.view_offset_cam_m
        # The camera node is rotated +90° about x (three.js is y-up): local = (X, Z, -Y).
        vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [offset_mc[0], offset_mc[2], -offset_mc[1]]
        )
        vis[ROOT].set_transform(look_from(self.target_cam_m))

    def setup_hand(self, vis: Any) -> None:
        """This hand's geometry and its hidden ghost (the second hand of a view: only this)."""
        hand_mat = mg.MeshPhongMaterial(color=self.hand_rgb, reflectivity=0.3)
        ghost_mat = mg.MeshPhongMaterial(
            color=self.ghost_rgb, opacity=self.ghost_opacity, transparent=True
        )
        for g in self.hand.visual.geometryObjects:
            geom = self._meshcat_geometry(g)
            vis[f"{self.hand_node}/{g.name}"].set_object(geom, hand_mat)
            vis[f"{self.ghost_node}/{g.name}"].set_object(geom, ghost_mat)
        vis[self.ghost_node].set_property("visible", False)

    def _draw_cameras(self, vis: Any) -> None:
        rig = self.rig
        left = frustum_segments(rig.K_left, rig.image_size, self.frustum_depth_m)
        # x_right = R x_left + T  =>  x_left = R^T (x_right - T)
        right_own = frustum_segments(rig.K_right, rig.image_size, self.frustum_depth_m)
        right = (right_own - rig.T) @ rig.R
        for name, seg, rgb in (("left", left, (0.0, 0.6, 0.8)), ("right", right, (0.9, 0.5, 0.0))):
            vis[f"{CAMERAS}/{name}"].set_object(_lines(seg, np.tile(rgb, (len(seg), 1)), 2.0))

    # -- per frame ------------------------------------------------------------------------

    def pose(self, vis: Any, q: np.ndarray, node: str | None = None) -> None:
        """Set the transforms of the hand's geometry under ``node`` (default: the hand's,
        :attr:`hand_node`) to configuration ``q``.

        ``vis`` may also be a frame of a ``meshcat.animation.Animation``.
        """
        node = self.hand_node if node is None else node
        for name, T in self.geometry_poses(q):
            vis[f"{node}/{name}"].set_transform(T)

    def dot_objects(self, frame: FrameView) -> dict[str, mg.Object]:
        """The frame's point clouds and residual lines, keyed by ``"dots"``, ``"model"``,
        ``"links"`` (the last two only when the frame has model positions)."""
        rgb = dot_colors(frame, self.color_mode)
        out: dict[str, mg.Object] = {
            "dots": _points(frame.dots_xyz_cam_m, rgb, self.dot_size_m),
        }
        model_xyz = frame.model_xyz
        if model_xyz is None and frame.labels is not None and self.glove is not None:
            model_xyz = np.zeros((frame.n_dots, 3))
            keep = frame.labelled()
            model_xyz[keep] = glove_positions(self.hand, self.glove, frame.q, frame.labels[keep])
        if model_xyz is not None:
            keep = frame.labelled()
            model = model_xyz[keep]
            out["model"] = _points(model, np.full((len(model), 3), 0.15), 0.6 * self.dot_size_m)
            seg = np.empty((2 * len(model), 3))
            seg[0::2] = frame.dots_xyz_cam_m[keep]
            seg[1::2] = model
            line_rgb = np.repeat(
                rgb[keep] if self.color_mode != "hue" else np.full((len(model), 3), 0.3), 2, axis=0
            )
            out["links"] = _lines(seg, line_rgb) if len(seg) else _points(seg, seg, 1e-6)
        return out

    def digit_colours(self, frame: FrameView) -> list[tuple[str, list[float]]]:
        """``(geometry name, RGBA)`` of every visual geometry, coloured by its digit's
        status in ``frame.digit_status`` (the hand's colour when tracked or unknown)."""
        status = frame.digit_status or {}
        out = []
        for name in self.geometry_names:
            rgb = DIGIT_COLOURS_RGB.get(status.get(name.split("_")[0], "tracked"), self.hand_rgb_f)
            out.append((name, [*map(float, rgb), 1.0]))
        return out

    def show(self, vis: Any, frame: FrameView) -> None:
        """Draw one frame: pose and colour the hand (and the ghost), replace dots, model
        dots, lines."""
        self.pose(vis, frame.q, self.hand_node)
        if frame.digit_status is not None or self._coloured:
            for name, rgba in self.digit_colours(frame):
                vis[f"{self.hand_node}/{name}"].set_property("color", rgba)
            self._coloured = frame.digit_status is not None
        objects = self.dot_objects(frame)
        paths = (("dots", self.dots_node), ("model", self.model_node), ("links", self.links_node))
        for key, path in paths:
            if key in objects:
                vis[path].set_object(objects[key])
            vis[path].set_property("visible", key in objects)
        if frame.q_truth is not None:
            self.pose(vis, frame.q_truth, self.ghost_node)
        vis[self.ghost_node].set_property("visible", frame.q_truth is not None)


#: The skin colour of each hand of a two-hand view: the left a deeper tan, to tell apart.
HAND_RGB = {"right": 0xE8C39E, "left": 0xC99568}


def named_scenes(
    hands: Mapping[str, tuple[HandModel, Any]],
    *,
    rig: Any = None,
    color_mode: str = "hue",
    **scene_options: Any,
) -> list[HandScene]:
    """One :class:`HandScene` per hand of a view (``{name: (HandModel, glove or None)}``,
    two hands: ``"right"``, ``"left"``), each under its own node, with its skin colour
    :data:`HAND_RGB` unless ``scene_options`` gives one."""
    return [
        HandScene(
            hand,
            glove,
            rig=rig,
            color_mode=color_mode,
            name=name,
            **{"hand_rgb": HAND_RGB.get(name, HAND_RGB["right"]), **scene_options},
        )
        for name, (hand, glove) in hands.items()
    ]


def glove_positions(hand: HandModel, glove: Any, q: np.ndarray, ids: ArrayLike) -> np.ndarray:
    """(K, 3) world positions [m] of glove dots ``ids`` attached rigidly to the hand at ``q``."""
    ids = np.asarray(ids, dtype=np.int64)
    order = np.argsort(glove.ids)
    pos = np.searchsorted(glove.ids, ids, sorter=order)
    idx = order[np.clip(pos, 0, len(order) - 1)]
    bad = glove.ids[idx] != ids
    if np.any(bad):
        raise ViewerError(f"labels {ids[bad][:5].tolist()} are not dot ids of the glove")
    T = hand.placements(q)
    names = np.asarray(glove.link_names)[idx]
    out = np.empty((len(ids), 3))
    for name in np.unique(names):
        sel = names == name
        out[sel] = glove.p_link_m[idx[sel]] @ T[name].rotation.T + T[name].translation
    return out


def stand_in_frame(
    hand: HandModel,
    glove: Any,
    q: np.ndarray,
    *,
    visible: Sequence[int] | np.ndarray | None = None,
    noise_m: float = 0.0,
    rng: np.random.Generator | None = None,
) -> FrameView:
    """A :class:`FrameView` with glove dots attached rigidly to the hand at ``q``.

    A stand-in for a fitted result (demos and tests): dots at ``T_world_link * p_link_m``,
    their printed hue, labels = glove ids, model positions = the noise-free dots.

    Parameters
    ----------
    glove : handmodel.Glove
        The glove whose dots are placed.
    visible : int indices, optional
        Which glove dots are "detected"; default: the palmar ones facing the camera (those
        whose normal points toward the camera centre).
    noise_m : float
        Standard deviation [m] of Gaussian noise on the detected positions (needs ``rng``).
    """
    T = hand.placements(q)
    names = np.asarray(glove.link_names)
    xyz = np.empty((len(glove.ids), 3))
    n = np.empty((len(glove.ids), 3))
    for name in np.unique(names):
        sel = names == name
        xyz[sel] = glove.p_link_m[sel] @ T[name].rotation.T + T[name].translation
        n[sel] = glove.n_link[sel] @ T[name].rotation.T
    if visible is None:
        visible = np.flatnonzero(np.einsum("ij,ij->i", n, -xyz) > 0.0)
    visible = np.asarray(visible, dtype=int)
    model = xyz[visible]
    detected = model.copy()
    if noise_m > 0:
        if rng is None:
            raise ViewerError("noise_m > 0 needs an explicit rng (np.random.Generator)")
        detected += rng.normal(0.0, noise_m, detected.shape)
    return FrameView(
        q=q,
        dots_xyz_cam_m=detected,
        dots_hue_deg=glove.hue_deg[visible],
        model_xyz=model,
        labels=glove.ids[visible],
    )
