"""Offscreen stereo renderer of the gloved hand (moderngl on EGL, no display needed).

Why moderngl/EGL: it runs headless on Mesa's llvmpipe (present on these machines), has a
real depth buffer for exact self-occlusion and renders the 20k-triangle skin in a few
milliseconds; skinning runs in the vertex shader (16 link matrices as uniforms).

How the dots are printed: every fragment carries its *rest-pose* position and normal as
interpolated vertex attributes. The fragment looks up the nearby dots of that rest
position in a 3D grid and becomes a dot when it lies within the dot radius of a dot
centre (and faces the same way, so a dot on one finger never bleeds onto its
neighbour). Since the dots live in rest coordinates they stretch and fold exactly like
the skinned skin around them, which is what a printed glove does.

Image formation: Lambertian skin (white glove, coloured dots with per-dot and within-dot
hue variation) lit by a point light near the cameras with inverse-square fall-off, an
exposure gain, sRGB encoding; then the background, lens distortion (render a pinhole
image that covers the distorted view, then ``cv2.remap``), defocus blur and sensor
noise. Images are BGR uint8, as OpenCV reads them.

Why one file (~700 lines): the shaders, the uniforms and buffers the renderer fills for
them and the options they read are one contract; split, a change to one side would be a
change to three files that must agree.
"""

from __future__ import annotations

import colorsys
import logging
import math
from dataclasses import dataclass, fields

import cv2
import numpy as np
from scipy.spatial import cKDTree

from capture.errors import CaptureError
from capture.rig import StereoRig
from capture.take import read_take
from handmodel import Glove, HandModel, HandSurface
from synth.camera import CameraModel
from synth.errors import RenderError
from synth.skin import _check_sizes, blend, skin_transforms

log = logging.getLogger(__name__)

_BACKGROUNDS = ("black", "grey", "clutter", "real")
_NEAR_M, _FAR_M = 0.02, 5.0
_GRID_CELL_M = 0.0015
_SLOTS = 4  # dots a grid cell can list
_FACING_MIN = 0.1  # cos of the steepest view angle at which a dot still counts as seen
_DEPTH_TOL_M = 0.003  # a dot is occluded if the surface seen is this much nearer

#: sRGB albedo of bare skin for ``RenderOptions(bare_hand=True)``: three tones from light
#: to dark (diffuse skin colours, sRGB 0..1), named for ``dotglove synth --skin-tone``.
SKIN_TONES: dict[str, tuple[float, float, float]] = {
    "light": (0.87, 0.70, 0.60),
    "medium": (0.76, 0.55, 0.42),
    "dark": (0.45, 0.31, 0.23),
}
_SKIN_MOTTLE = 0.06  # relative albedo variation of bare skin, centimetre scale


@dataclass(frozen=True)
class RenderOptions:
    """Image realism knobs; the defaults mimic the paper's set-up.

    Attributes
    ----------
    background : {"black", "grey", "clutter", "real"}
        ``"black"``: the paper's black cloth (a dark, slightly noisy level);
        ``"grey"``: a uniform mid grey; ``"clutter"``: a seeded random scene of coloured
        shapes 1.5 m away (seen with the matching disparity in both cameras), which puts
        saturated, dot-like colours outside the glove; ``"real"``: the frames of a real
        recording (``background_take``) behind the glove, frame ``i`` of the render over
        frame ``i mod N`` of the recording — the false dots a real room produces (render
        through that recording's rig, so that its scene keeps its own stereo geometry).
    background_take : str or None
        With ``background="real"``: the take folder (``capture.read_take``) whose frames
        are the background; its image size must be the rig's.
    hue_jitter_deg : float
        Hue variation within and between dots [deg, on the paper's 0..360 scale, where
        dot hues are 30 apart]. Each dot gets a fixed offset in ±jitter/2 and a smooth
        within-dot variation of ±jitter/2, so every pixel stays within ±jitter of its
        nominal hue. The paper measured up to 15 within a dot; default 10. At most 15.
    dot_saturation, dot_value : float
        HSV saturation and value of the printed dot colours (sRGB, 0..1).
    glove_albedo : float
        Grey level of the white glove (sRGB, 0..1).
    ambient : float
        Share of light that arrives from everywhere (no shadowing), 0..1.
    light_offset_m : (float, float, float)
        Point light position relative to the midpoint of the cameras [m], camera axes
        (default 5 cm above: y is down).
    exposure : float
        Gain on the linear radiance (1: a white surface facing the light at 40 cm is
        near full scale; > 1 saturates the glove like an over-exposed camera).
    noise_sigma_dn : float
        Read noise, standard deviation [8-bit DN].
    shot_noise : float
        Photon noise gain: variance grows by ``shot_noise × value`` [DN²/DN].
    defocus_sigma_px : float
        Gaussian defocus blur [px] (0 = sharp). The default softens pixel-level aliasing.
    motion_blur_samples : int
        Sub-frames averaged over the shutter (1 = off). Needs the previous pose.
    shutter_fraction : float
        Exposure time as a fraction of the frame interval (motion blur length).
    dot_radius_m : float or None
        Printed dot radius [m]; None: the glove's (2.5 mm).
    hand_length_m, hand_breadth_m : float or None
        Hand size for :func:`synth.record` (None: the glove's / the default hand). The
        renderer itself draws the hand it is given.
    bare_hand : bool
        Draw the bare hand instead of the glove: skin of colour ``skin_rgb``, no dots,
        for markerless trackers (``benchmarks/peer_bench.py``). Same surface, pose,
        lighting, background and noise, so silhouette and truth (dot positions and
        visibility, which then say where the glove's dots *would* be) are those of the
        gloved render; the per-pixel dot ids are all -1.
    skin_rgb : (float, float, float)
        sRGB albedo of the bare skin, 0..1 (default :data:`SKIN_TONES` ``"medium"``);
        used only with ``bare_hand``.
    seed : int
        Seed of every random choice (background, per-dot hue, noise).
    camera : CameraModel or None
        A real camera's processing after rendering (:mod:`synth.camera`: white balance,
        tone curve, Bayer, chroma subsampling, JPEG / H.264, ...); None (default) or an
        all-off model leaves the rendered image as it is.
    """

    background: str = "black"
    background_take: str | None = None
    hue_jitter_deg: float = 10.0
    dot_saturation: float = 0.8
    dot_value: float = 0.85
    glove_albedo: float = 0.92
    ambient: float = 0.25
    light_offset_m: tuple[float, float, float] = (0.0, -0.05, 0.0)
    exposure: float = 1.0
    noise_sigma_dn: float = 2.0
    shot_noise: float = 0.05
    defocus_sigma_px: float = 0.6
    motion_blur_samples: int = 1
    shutter_fraction: float = 0.5
    dot_radius_m: float | None = None
    hand_length_m: float | None = None
    hand_breadth_m: float | None = None
    bare_hand: bool = False
    skin_rgb: tuple[float, float, float] = SKIN_TONES["medium"]
    seed: int = 0
    camera: CameraModel | None = None

    def __post_init__(self) -> None:
        if self.background not in _BACKGROUNDS:
            raise RenderError(
                f"background must be one of {', '.join(_BACKGROUNDS)}, got {self.background!r}"
            )
        if (self.background == "real") != (self.background_take is not None):
            raise RenderError(
                'background="real" and background_take go together (the take of real frames '
                f"to show behind the glove); got {self.background!r} and "
                f"{self.background_take!r}"
            )
        ranges = {
            "hue_jitter_deg": (0.0, 15.0),
            "dot_saturation": (0.05, 1.0),
            "dot_value": (0.05, 1.0),
            "glove_albedo": (0.05, 1.0),
            "ambient": (0.0, 1.0),
            "exposure": (0.01, 100.0),
            "noise_sigma_dn": (0.0, 100.0),
            "shot_noise": (0.0, 10.0),
            "defocus_sigma_px": (0.0, 20.0),
            "shutter_fraction": (0.0, 1.0),
        }
        for f in fields(self):
            if f.name in ranges:
                lo, hi = ranges[f.name]
                v = getattr(self, f.name)
                if not (isinstance(v, int | float) and lo <= v <= hi):
                    raise RenderError(f"{f.name} must be a number in [{lo}, {hi}], got {v!r}")
        n = self.motion_blur_samples
        if not (isinstance(n, int) and 1 <= n <= 64):
            raise RenderError(f"motion_blur_samples must be an integer in [1, 64], got {n!r}")
        r = self.dot_radius_m
        if r is not None and not (isinstance(r, int | float) and 0.0005 <= r <= 0.004):
            raise RenderError(f"dot_radius_m must be in [0.0005, 0.004] m or None, got {r!r}")
        if len(self.light_offset_m) != 3:
            raise RenderError(f"light_offset_m must be 3 numbers, got {self.light_offset_m!r}")
        if self.camera is not None and not isinstance(self.camera, CameraModel):
            raise RenderError(
                f"camera must be a synth.camera.CameraModel or None, got {type(self.camera)}"
            )
        if not isinstance(self.bare_hand, bool):
            raise RenderError(f"bare_hand must be True or False, got {self.bare_hand!r}")
        rgb = self.skin_rgb
        if not (len(rgb) == 3 and all(isinstance(c, int | float) and 0.0 <= c <= 1.0 for c in rgb)):
            raise RenderError(f"skin_rgb must be 3 numbers in [0, 1] (sRGB), got {rgb!r}")


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """One rendered stereo frame and its ground truth.

    Attributes
    ----------
    left_bgr, right_bgr : (H, W, 3) uint8
        Images as OpenCV reads them.
    xyz_cam_m : (M, 3) float64
        Dot centres in the left camera frame [m], glove id order.
    visible_left, visible_right : (M,) bool
        Dot centre faces the camera and is not occluded (depth test).
    uv_left_px, uv_right_px : (M, 2) float64
        Dot centres projected with lens distortion [px]. With desynchronised cameras
        (``Renderer.render(q_right=...)``) the right camera's visibility and projections
        are those of the pose it saw; ``xyz_cam_m`` stays the left's.
    ids_left, ids_right : (H, W) int32 or None
        Dot index (into the glove's arrays) seen at each pixel, -1 off the dots; only
        when asked for (``ids=True``).
    """

    left_bgr: np.ndarray
    right_bgr: np.ndarray
    xyz_cam_m: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray
    uv_left_px: np.ndarray
    uv_right_px: np.ndarray
    ids_left: np.ndarray | None = None
    ids_right: np.ndarray | None = None
    second: HandTruth | None = None


@dataclass(frozen=True)
class HandTruth:
    """The truth of the second hand of a two-hand render (``Renderer(second=...)``).

    Attributes
    ----------
    xyz_cam_m : (M2, 3) float64
        Its dot centres in the left camera frame [m], its glove's id order.
    visible_left, visible_right : (M2,) bool
        Facing the camera and not occluded — by either hand (one depth buffer).
    uv_left_px, uv_right_px : (M2, 2) float64
        Projections with lens distortion [px].
    """

    xyz_cam_m: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray
    uv_left_px: np.ndarray
    uv_right_px: np.ndarray


_VERTEX = """
#version 330
uniform mat4 bones[16];
uniform mat4 proj;
in vec3 in_rest;
in vec3 in_nrest;
in vec4 in_bone;
in vec4 in_weight;
out vec3 v_rest;
out vec3 v_nrest;
out vec3 v_pos;
out vec3 v_normal;
void main() {
    mat4 M = in_weight.x * bones[int(in_bone.x)] + in_weight.y * bones[int(in_bone.y)]
           + in_weight.z * bones[int(in_bone.z)] + in_weight.w * bones[int(in_bone.w)];
    vec4 p = M * vec4(in_rest, 1.0);
    v_pos = p.xyz;
    v_normal = mat3(M) * in_nrest;
    v_rest = in_rest;
    v_nrest = in_nrest;
    gl_Position = proj * p;
}
"""

_FRAGMENT = """
#version 330
uniform sampler3D grid;       // RGBA32F: up to 4 dot indices + 1 (0 = empty)
uniform sampler2D dots;       // row 0: centre.xyz, hue; row 1: normal.xyz, unused
uniform vec3 grid_origin;
uniform float grid_cell;
uniform float radius;
uniform vec3 light_pos;       // camera frame [m]
uniform float ambient;
uniform float exposure;
uniform float glove_albedo;
uniform float dot_sat;
uniform float dot_val;
uniform float jitter_deg;     // within-dot amplitude (half the total)
uniform float seed;
uniform float id_offset;      // dots of the gloves drawn before this one
#ifdef BARE_HAND
uniform vec3 skin_rgb;        // sRGB albedo of the bare skin
uniform float skin_mottle;    // relative albedo variation over the skin
#endif
in vec3 v_rest;
in vec3 v_nrest;
in vec3 v_pos;
in vec3 v_normal;
layout(location = 0) out vec4 out_bgra;
layout(location = 1) out float out_id;

float hash(vec3 p) {
    return fract(sin(dot(p, vec3(12.9898, 78.233, 37.719)) + seed) * 43758.5453);
}
float value_noise(vec3 x) {  // smooth noise in [0, 1], period ~1 cell
    vec3 i = floor(x);
    vec3 f = x - i;
    f = f * f * (3.0 - 2.0 * f);
    float a = mix(mix(hash(i), hash(i + vec3(1, 0, 0)), f.x),
                  mix(hash(i + vec3(0, 1, 0)), hash(i + vec3(1, 1, 0)), f.x), f.y);
    float b = mix(mix(hash(i + vec3(0, 0, 1)), hash(i + vec3(1, 0, 1)), f.x),
                  mix(hash(i + vec3(0, 1, 1)), hash(i + vec3(1, 1, 1)), f.x), f.y);
    return mix(a, b, f.z);
}
vec3 hsv2rgb(float h, float s, float v) {
    vec3 k = mod(vec3(5.0, 3.0, 1.0) + h / 60.0, 6.0);
    return v - v * s * clamp(min(k, 4.0 - k), 0.0, 1.0);
}
void main() {
#ifdef BARE_HAND
    // No glove: skin albedo with a faint centimetre-scale mottle, no dots (id stays 0).
    float id = 0.0;
    float mottle = 1.0 + skin_mottle * (2.0 * value_noise(v_rest * 150.0) - 1.0);
    vec3 albedo = pow(clamp(skin_rgb * mottle, 0.0, 1.0), vec3(2.2));
#else
    vec3 nrest = normalize(v_nrest);
    ivec3 cell = ivec3(floor((v_rest - grid_origin) / grid_cell));
    vec4 cand = texelFetch(grid, cell, 0);
    float id = 0.0;
    float hue = 0.0;
    for (int k = 0; k < 4; ++k) {
        float c = cand[k];
        if (c < 0.5) break;
        int d = int(c) - 1;
        vec4 centre = texelFetch(dots, ivec2(d, 0), 0);
        vec4 dn = texelFetch(dots, ivec2(d, 1), 0);
        if (dot(dn.xyz, nrest) > 0.3 && distance(v_rest, centre.xyz) < radius) {
            id = float(d + 1);
            hue = centre.w;
        }
    }
    vec3 albedo;
    if (id > 0.0) {
        float h = hue + jitter_deg * (2.0 * value_noise(v_rest * 700.0) - 1.0);
        albedo = pow(hsv2rgb(mod(h, 360.0), dot_sat, dot_val), vec3(2.2));
    } else {
        albedo = vec3(pow(glove_albedo, 2.2));
    }
#endif
    vec3 n = normalize(v_normal);  // only outside faces survive culling: n points out
    vec3 to_light = light_pos - v_pos;
    float d2 = dot(to_light, to_light);
    float lambert = max(dot(n, to_light * inversesqrt(d2)), 0.0) * (0.16 / d2);
    vec3 rgb = albedo * (ambient + (1.0 - ambient) * lambert) * exposure;
    rgb = pow(clamp(rgb, 0.0, 1.0), vec3(1.0 / 2.2));
    out_bgra = vec4(rgb.b, rgb.g, rgb.r, 1.0);
    out_id = id > 0.0 ? id + id_offset : 0.0;  // a second glove's dots follow the first's
}
"""


def _fragment_source(bare_hand: bool) -> str:
    """The fragment shader, with ``BARE_HAND`` defined for a bare-hand render.

    A preprocessor switch rather than a uniform, so the glove's shader is unchanged
    and its renders keep their bytes.
    """
    if not bare_hand:
        return _FRAGMENT
    version, rest = _FRAGMENT.lstrip("\n").split("\n", 1)
    return f"{version}\n#define BARE_HAND\n{rest}"


def _projection(K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """OpenGL clip matrix of an OpenCV camera (pixel centres at integers).

    Window ``y`` runs with the image's ``v`` (the picture is upside down for OpenGL), so
    that buffer row 0 read back is image row 0 and no flip is needed.
    """
    w, h = size
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    n, f = _NEAR_M, _FAR_M
    return np.array(
        [
            [2 * fx / w, 2 * s / w, 2 * (cx + 0.5) / w - 1, 0.0],
            [0.0, 2 * fy / h, 2 * (cy + 0.5) / h - 1, 0.0],
            [0.0, 0.0, (f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )


@dataclass(frozen=True, eq=False)
class _Camera:
    """A camera as rendered: its pinhole render target and the map to the real image."""

    name: str
    K_render: np.ndarray
    size_render: tuple[int, int]
    view: np.ndarray  # (4, 4) left-camera frame -> this camera
    maps: tuple[np.ndarray, np.ndarray] | None  # cv2.remap maps, None without distortion


def _virtual_camera(rig: StereoRig, name: str) -> _Camera:
    K, dist, R, t = rig.camera(name)
    view = np.eye(4)
    view[:3, :3], view[:3, 3] = R, t
    if not np.any(dist):
        return _Camera(name, K, rig.image_size, view, None)
    w, h = rig.image_size
    # Undistort a dense border of the real image to find the pinhole view covering it.
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=-1).reshape(-1, 1, 2)
    und = cv2.undistortPointsIter(
        pts, K, dist, None, None, (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    ).reshape(h, w, 2)
    fx, fy = K[0, 0], K[1, 1]
    lo, hi = und.reshape(-1, 2).min(axis=0), und.reshape(-1, 2).max(axis=0)
    wv = math.ceil((hi[0] - lo[0]) * fx) + 3
    hv = math.ceil((hi[1] - lo[1]) * fy) + 3
    if wv > 4 * w or hv > 4 * h:
        raise RenderError(
            f"the {name} camera's distortion {dist.tolist()} spreads the view over "
            f"{wv}x{hv} px; cannot render it"
        )
    Kv = np.array([[fx, 0.0, 1.0 - lo[0] * fx], [0.0, fy, 1.0 - lo[1] * fy], [0.0, 0.0, 1.0]])
    map_x = (und[..., 0] * fx + Kv[0, 2]).astype(np.float32)
    map_y = (und[..., 1] * fy + Kv[1, 2]).astype(np.float32)
    return _Camera(name, Kv, (wv, hv), view, (map_x, map_y))


class Renderer:
    """Renders stereo frames of a gloved hand with ground truth.

    Parameters
    ----------
    hand : HandModel
    glove : Glove
        Made for the same hand size.
    rig : StereoRig
    options : RenderOptions, optional
    second : (HandModel, Glove), optional
        A second hand in the same view (its glove's ids disjoint from the first's): both
        are drawn into one depth buffer, so each occludes the other, and
        :meth:`render` (``q_second``) returns its truth as ``RenderedFrame.second``.
        Without it every render is what it was (same bytes).

    One OpenGL context per renderer; call :meth:`close` (or use ``with``) to free it.

    Raises
    ------
    RenderError
        If no OpenGL context can be created (no EGL/Mesa), or the inputs do not fit.
    """

    def __init__(
        self,
        hand: HandModel,
        glove: Glove,
        rig: StereoRig,
        options: RenderOptions | None = None,
        *,
        second: tuple[HandModel, Glove] | None = None,
    ) -> None:
        _check_sizes(hand, glove)
        if second is not None:
            _check_sizes(*second)
            if np.intersect1d(glove.ids, second[1].ids).size:
                raise RenderError(
                    "the two gloves share dot ids; give the second hand a glove of its own "
                    "(e.g. the left glove, ids 1000-1999)"
                )
        self.hand, self.glove, self.rig = hand, glove, rig
        self.second = second
        self.options = opt = options or RenderOptions()
        self.radius_m = float(opt.dot_radius_m or glove.dot_radius_m)
        self.mesh = HandSurface(hand.dims, hand.side).mesh()
        self.cameras = {name: _virtual_camera(rig, name) for name in ("left", "right")}
        rng = np.random.default_rng(opt.seed)
        self._dot_hue = glove.hue_deg + rng.uniform(-0.5, 0.5, len(glove)) * opt.hue_jitter_deg
        # (hand, glove, mesh, hues) per drawn hand; the second's jitter has its own stream
        # so the first hand's render, and the background after it, keep their bytes.
        self._parts = [(hand, glove, self.mesh, self._dot_hue)]
        if second is not None:
            h2, g2 = second
            jitter = np.random.default_rng([opt.seed, 2]).uniform(-0.5, 0.5, len(g2))
            mesh2 = HandSurface(h2.dims, h2.side).mesh()
            self._parts.append((h2, g2, mesh2, g2.hue_deg + jitter * opt.hue_jitter_deg))
        self._backgrounds = _backgrounds(rig, opt, rng)
        self._real = _RealBackground(opt.background_take, rig) if opt.background_take else None
        self._noise_bank = _noise_bank(rig, rng) if opt.noise_sigma_dn or opt.shot_noise else None
        cam_model = opt.camera
        self._streams = (
            {name: cam_model.stream(k) for k, name in enumerate(("left", "right"))}
            if cam_model is not None and not cam_model.is_identity
            else None
        )
        try:
            import moderngl

            self.ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as exc:  # moderngl raises plain Exception when EGL is missing
            raise RenderError(
                f"cannot create an offscreen OpenGL context (EGL, e.g. Mesa llvmpipe): {exc}"
            ) from exc
        try:
            self._setup_gl()
        except Exception:
            self.ctx.release()
            raise

    # -- GL resources -------------------------------------------------------------------
    def _setup_gl(self) -> None:
        import moderngl

        ctx, opt = self.ctx, self.options
        self.prog = ctx.program(
            vertex_shader=_VERTEX, fragment_shader=_fragment_source(opt.bare_hand)
        )
        # One vertex array and one pair of dot textures per hand (texture units 2k, 2k + 1).
        self._gl = []
        offset = 0
        for k, (_hand, glove, mesh, hue) in enumerate(self._parts):
            order = np.argsort(-mesh.weights, axis=1)[:, :4]
            w = np.take_along_axis(mesh.weights, order, axis=1)
            w /= w.sum(axis=1, keepdims=True)
            attrs = np.hstack([mesh.vertices_m, mesh.normals, order.astype(float), w])
            vbo = ctx.buffer(attrs.astype("f4").tobytes())
            ibo = ctx.buffer(mesh.faces.astype("i4").tobytes())
            vao = ctx.vertex_array(
                self.prog,
                [(vbo, "3f 3f 4f 4f", "in_rest", "in_nrest", "in_bone", "in_weight")],
                index_buffer=ibo,
            )
            grid, origin = _dot_grid(glove.p_rest_m, self.radius_m)
            grid_tex = ctx.texture3d(grid.shape[2::-1], 4, grid.tobytes(), dtype="f4")
            grid_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            table = np.zeros((2, len(glove), 4), dtype="f4")
            table[0, :, :3], table[0, :, 3] = glove.p_rest_m, hue
            table[1, :, :3] = glove.n_rest
            dot_tex = ctx.texture((len(glove), 2), 4, table.tobytes(), dtype="f4")
            dot_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            grid_tex.use(2 * k)
            dot_tex.use(2 * k + 1)
            per_hand = {
                "grid": 2 * k,
                "dots": 2 * k + 1,
                "grid_origin": tuple(origin),
                "id_offset": float(offset),
            }
            self._gl.append((vao, per_hand))
            offset += len(glove)
        self.vao = self._gl[0][0]
        uniforms = {
            **self._gl[0][1],
            "grid_cell": _GRID_CELL_M,
            "radius": self.radius_m,
            "ambient": opt.ambient,
            "exposure": opt.exposure,
            "glove_albedo": opt.glove_albedo,
            "dot_sat": opt.dot_saturation,
            "dot_val": opt.dot_value,
            "jitter_deg": 0.5 * opt.hue_jitter_deg,
            "seed": float(opt.seed % 1000),
            "skin_rgb": tuple(float(c) for c in opt.skin_rgb),
            "skin_mottle": _SKIN_MOTTLE,
        }
        for name, value in uniforms.items():
            if name in self.prog:  # the compiler drops what a shader variant does not use
                self.prog[name].value = value
        light = 0.5 * self.rig.centre_m("right") + np.asarray(opt.light_offset_m, dtype=float)
        self._light_world = light
        self.fbos = {}
        for name, cam in self.cameras.items():
            colour = ctx.renderbuffer(cam.size_render, 4)
            ids = ctx.renderbuffer(cam.size_render, 1, dtype="f4")
            depth = ctx.depth_texture(cam.size_render)
            self.fbos[name] = (ctx.framebuffer([colour, ids], depth), depth)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        # Faces wind counter-clockwise from outside; the y flip of :func:`_projection`
        # mirrors the window, so outside faces arrive clockwise: cull the "front" ones.
        ctx.front_face = "ccw"
        ctx.cull_face = "front"

    def close(self) -> None:
        """Release the OpenGL context."""
        for stream in (getattr(self, "_streams", None) or {}).values():
            stream.close()
        if getattr(self, "ctx", None) is not None:
            self.ctx.release()
            self.ctx = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- rendering ----------------------------------------------------------------------
    def render(
        self,
        q: np.ndarray,
        *,
        q_prev: np.ndarray | None = None,
        frame_index: int = 0,
        ids: bool = False,
        q_right: np.ndarray | None = None,
        q_right_prev: np.ndarray | None = None,
        q_second: np.ndarray | None = None,
        q_second_prev: np.ndarray | None = None,
    ) -> RenderedFrame:
        """Render one stereo frame.

        Parameters
        ----------
        q : (27,) array
            Configuration (wrist in the left camera frame). The truth is at this pose.
        q_prev : (27,) array, optional
            Pose one frame earlier; with ``motion_blur_samples > 1`` the image integrates
            the motion over the ``shutter_fraction`` of the interval that ends at ``q``.
        frame_index : int
            Seeds this frame's sensor noise (with ``options.seed``): same index, same noise.
            With ``options.camera`` it also seeds the camera's noise and drift; a camera
            with H.264 needs the frames rendered in take order.
        ids : bool
            Also return per-pixel dot index images (for tests and evaluation).
        q_right, q_right_prev : (27,) array, optional
            The pose the right camera sees (and one frame before it), when the cameras are
            not synchronised; default ``q`` and ``q_prev``. The truth's positions stay at
            ``q``; ``visible_right`` and ``uv_right_px`` are those of the right's pose.
        q_second, q_second_prev : (27,) array, optional
            The second hand's configuration (and one frame before it): required with a
            second hand, refused without one. Not with ``q_right`` (not built).
        """
        if self.ctx is None:
            raise RenderError("this renderer was closed")
        # Another renderer's context may be current (two renderers alive at once).
        with self.ctx:
            return self._render(
                q, q_prev, frame_index, ids, q_right, q_right_prev, q_second, q_second_prev
            )

    def _render(
        self,
        q: np.ndarray,
        q_prev: np.ndarray | None,
        frame_index: int,
        ids: bool,
        q_right: np.ndarray | None,
        q_right_prev: np.ndarray | None,
        q_second: np.ndarray | None,
        q_second_prev: np.ndarray | None,
    ) -> RenderedFrame:
        if (q_second is None) != (self.second is None):
            raise RenderError(
                "q_second is needed exactly when the renderer has a second hand"
                f" (it has {'one' if self.second else 'none'})"
            )
        if q_second is not None and q_right is not None:
            raise RenderError("desynchronised cameras with two hands are not supported")
        opt = self.options
        per_camera = {
            "left": self._poses(q, q_prev),
            "right": self._poses(
                q if q_right is None else q_right, q_prev if q_right is None else q_right_prev
            ),
        }
        second_poses = None
        if self.second is not None:
            second_poses = self._poses(q_second, q_second_prev, self.second[0])
            g2 = self.second[1]
            xyz2, nrm2 = blend(second_poses[-1], g2.weights, g2.p_rest_m, g2.n_rest)
        transforms = per_camera["left"]
        xyz, nrm = blend(transforms[-1], self.glove.weights, self.glove.p_rest_m, self.glove.n_rest)
        xyz_seen = {"left": (xyz, nrm)}
        if q_right is None:
            per_camera["right"] = transforms
            xyz_seen["right"] = (xyz, nrm)
        else:
            A = per_camera["right"][-1]
            xyz_seen["right"] = blend(A, self.glove.weights, self.glove.p_rest_m, self.glove.n_rest)
        rng = np.random.default_rng([opt.seed, frame_index])
        out: dict[str, tuple] = {}
        second_seen: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name, cam in self.cameras.items():
            transforms = per_camera[name]
            xyz_cam, nrm_cam = xyz_seen[name]
            acc = None
            # The depth buffer (and so the background mask) always comes from the last pose.
            for i, A in enumerate(transforms):
                last = A is transforms[-1]
                # The second hand's exposure samples, aligned on the last (its truth pose).
                both = [A]
                if second_poses is not None:
                    both.append(second_poses[max(0, len(second_poses) - len(transforms) + i)])
                bgr, id_img, depth = self._draw(cam, both, want_depth=last, want_ids=ids and last)
                if acc is None:
                    acc = bgr.astype(np.float32) if len(transforms) > 1 else bgr
                else:
                    acc += bgr
                if depth is not None:
                    z_buf, ids_img = depth, id_img
            if len(transforms) > 1:
                acc = np.clip(acc / len(transforms), 0, 255).astype(np.uint8)
            visible = self._visible(cam, xyz_cam, nrm_cam, z_buf)
            if second_poses is not None:
                second_seen[name] = (
                    self._visible(cam, xyz2, nrm2, z_buf),
                    self.rig.project(xyz2, name),
                )
            image = self._finish(cam, acc, z_buf, rng, frame_index)
            if self._streams is not None:
                image = self._streams[name].process(image, frame_index)
            id_out = None
            if ids:
                id_out = ids_img
                if cam.maps is not None:
                    id_out = cv2.remap(ids_img, *cam.maps, cv2.INTER_NEAREST)
                id_out = id_out.astype(np.int32) - 1
            out[name] = (image, visible, self.rig.project(xyz_cam, name), id_out)
        return RenderedFrame(
            left_bgr=out["left"][0],
            right_bgr=out["right"][0],
            xyz_cam_m=xyz,
            visible_left=out["left"][1],
            visible_right=out["right"][1],
            uv_left_px=out["left"][2],
            uv_right_px=out["right"][2],
            ids_left=out["left"][3],
            ids_right=out["right"][3],
            second=None
            if second_poses is None
            else HandTruth(
                xyz_cam_m=xyz2,
                visible_left=second_seen["left"][0],
                visible_right=second_seen["right"][0],
                uv_left_px=second_seen["left"][1],
                uv_right_px=second_seen["right"][1],
            ),
        )

    def _poses(
        self, q: np.ndarray, q_prev: np.ndarray | None, hand: HandModel | None = None
    ) -> list[np.ndarray]:
        """Skin transforms of the poses one exposure integrates (one without motion blur)."""
        hand = hand or self.hand
        q = hand.check_q(q, enforce_limits=False)
        poses = [q]
        if self.options.motion_blur_samples > 1 and q_prev is not None:
            q_prev = hand.check_q(q_prev, enforce_limits=False)
            n = self.options.motion_blur_samples
            s = 1.0 - self.options.shutter_fraction * np.linspace(1.0, 0.0, n)
            poses = [_interpolate(q_prev, q, float(si)) for si in s]
        return [skin_transforms(hand, p) for p in poses]

    def _draw(
        self, cam: _Camera, transforms: list[np.ndarray], want_depth: bool, want_ids: bool
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Rasterise every hand (skin transforms of each, in ``self._parts`` order) into one
        depth buffer: BGR image (pinhole, render size), ids + 1 (the second glove's after
        the first's) and window depth (1 = empty)."""
        fbo, depth_tex = self.fbos[cam.name]
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)  # the id attachment stores index + 1
        self.prog["proj"].write(_projection(cam.K_render, cam.size_render).T.astype("f4").tobytes())
        light = cam.view[:3, :3] @ self._light_world + cam.view[:3, 3]
        self.prog["light_pos"].value = tuple(light)
        for (vao, per_hand), A in zip(self._gl, transforms, strict=True):
            for name, value in per_hand.items():
                if name in self.prog:
                    self.prog[name].value = value
            bones = np.einsum("ij,kjl->kil", cam.view, A).astype("f4")
            self.prog["bones"].write(np.ascontiguousarray(bones.transpose(0, 2, 1)).tobytes())
            vao.render()
        w, h = cam.size_render
        bgr = np.empty((h, w, 3), np.uint8)
        fbo.read_into(bgr, components=3, attachment=0, alignment=1)
        id_img = depth = None
        if want_ids:
            id_img = np.empty((h, w), np.float32)
            fbo.read_into(id_img, components=1, attachment=1, dtype="f4")
        if want_depth:
            d = np.empty((h, w), np.float32)
            depth_tex.read_into(d)
            depth = d
        return bgr, id_img, depth

    def _visible(
        self, cam: _Camera, xyz: np.ndarray, nrm: np.ndarray, z_buf: np.ndarray
    ) -> np.ndarray:
        """Dot centres that face the camera and pass the depth test."""
        R, t = cam.view[:3, :3], cam.view[:3, 3]
        p = xyz @ R.T + t
        n = nrm @ R.T
        facing = -np.sum(n * p, axis=1) / np.linalg.norm(p, axis=1) > _FACING_MIN
        K = cam.K_render
        u = np.rint(K[0, 0] * p[:, 0] / p[:, 2] + K[0, 1] * p[:, 1] / p[:, 2] + K[0, 2])
        v = np.rint(K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2])
        w, h = cam.size_render
        inside = (p[:, 2] > _NEAR_M) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        vis = np.zeros(len(p), dtype=bool)
        i = np.flatnonzero(facing & inside)
        d = z_buf[v[i].astype(int), u[i].astype(int)].astype(np.float64)
        n_m, f_m = _NEAR_M, _FAR_M
        z = (2 * f_m * n_m) / ((f_m + n_m) - (2 * d - 1) * (f_m - n_m))  # window depth -> [m]
        vis[i] = (d < 1.0) & (z > p[i, 2] - _DEPTH_TOL_M)
        if cam.maps is not None:  # also inside the real (distorted) image
            uv = self.rig.project(xyz, cam.name)
            W, H = self.rig.image_size
            vis &= (uv[:, 0] > -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] > -0.5)
            vis &= uv[:, 1] < H - 0.5
        return vis

    def _finish(
        self,
        cam: _Camera,
        bgr: np.ndarray,
        depth: np.ndarray,
        rng: np.random.Generator,
        frame_index: int = 0,
    ) -> np.ndarray:
        """Background, distortion, defocus and sensor noise: the camera's BGR uint8 image."""
        opt = self.options
        empty = (depth >= 1.0).view(np.uint8)
        if cam.maps is not None:
            bgr = cv2.remap(bgr, *cam.maps, cv2.INTER_LINEAR)
            empty = cv2.remap(empty, *cam.maps, cv2.INTER_NEAREST, borderValue=1)
        # Coverage is binary (no multisampling): where nothing was drawn, the background.
        if self._real is not None:
            background = self._real.frame(frame_index, cam.name)
        else:
            background = self._backgrounds[cam.name]
        cv2.copyTo(background, empty, bgr)
        if opt.defocus_sigma_px > 0:
            bgr = cv2.GaussianBlur(bgr, (0, 0), opt.defocus_sigma_px)
        if self._noise_bank is not None:
            bgr = _add_noise(bgr, self._noise_bank, opt, rng)
        return bgr

    def __del__(self) -> None:
        self.close()


def _interpolate(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """Pose a fraction ``s`` of the way from ``q0`` to ``q1`` (normalised quaternion lerp)."""
    q = q0 + s * (q1 - q0)
    quat = q0[3:7] if np.dot(q0[3:7], q1[3:7]) >= 0 else -q0[3:7]
    quat = quat + s * (q1[3:7] - quat)
    q[3:7] = quat / np.linalg.norm(quat)
    return q


def _dot_grid(p_rest_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """3D grid (Z, Y, X, 4) of the dots (index + 1) that may cover a point of each cell."""
    reach = radius_m + _GRID_CELL_M * math.sqrt(3.0) / 2 + 1e-6
    lo = p_rest_m.min(axis=0) - reach - _GRID_CELL_M
    hi = p_rest_m.max(axis=0) + reach + _GRID_CELL_M
    shape = np.ceil((hi - lo) / _GRID_CELL_M).astype(int)
    axes = [lo[k] + (np.arange(shape[k]) + 0.5) * _GRID_CELL_M for k in range(3)]
    Z, Y, X = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    centres = np.stack([X, Y, Z], axis=-1).reshape(-1, 3)
    d, j = cKDTree(p_rest_m).query(centres, k=_SLOTS + 1, distance_upper_bound=reach)
    if np.isfinite(d[:, _SLOTS]).any():
        raise RenderError(
            f"dots are too dense for the renderer's grid ({_SLOTS + 1} dots within "
            f"{reach * 1e3:.1f} mm of a point); use a smaller dot radius"
        )
    ids = np.where(np.isfinite(d[:, :_SLOTS]), j[:, :_SLOTS] + 1, 0).astype("f4")
    return ids.reshape(shape[2], shape[1], shape[0], _SLOTS), lo


class _RealBackground:
    """Frames of a real take behind the glove (``background="real"``), read lazily."""

    def __init__(self, path: str, rig: StereoRig) -> None:
        try:
            self.take = read_take(path)
        except CaptureError as exc:
            raise RenderError(f"background take: {exc}") from exc
        if self.take.rig.image_size != rig.image_size:
            raise RenderError(
                f"background take {path!r} has {self.take.rig.image_size} px frames, the rig "
                f"renders {rig.image_size}"
            )
        self._cached: tuple[int, tuple[np.ndarray, np.ndarray]] | None = None

    def frame(self, frame_index: int, camera: str) -> np.ndarray:
        i = frame_index % self.take.n_frames
        if self._cached is None or self._cached[0] != i:
            self._cached = (i, self.take.frame(i))
        return self._cached[1][0 if camera == "left" else 1]


def _backgrounds(
    rig: StereoRig, opt: RenderOptions, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    w, h = rig.image_size
    if opt.background == "real":
        return {}
    if opt.background == "black":
        # Black cloth is not zero: a dark, slightly uneven level.
        level = 6.0 + 3.0 * cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 20)
        bg = np.repeat(level[..., None], 3, axis=2).round().astype(np.uint8)
        return {"left": bg, "right": bg}
    if opt.background == "grey":
        bg = np.full((h, w, 3), 110, dtype=np.uint8)
        return {"left": bg, "right": bg}
    # Clutter 1.5 m away: one wide canvas, cropped with the matching disparity.
    disparity = round(rig.K_left[0, 0] * rig.baseline_m / 1.5)
    canvas = np.zeros((h, w + disparity, 3), dtype=np.uint8)
    canvas[:] = rng.integers(30, 120, size=3)
    for _ in range(60):
        colour = [int(c) for c in rng.integers(0, 256, size=3)]
        if rng.random() < 0.5:
            x0, y0 = int(rng.integers(0, w + disparity)), int(rng.integers(0, h))
            x1, y1 = x0 + int(rng.integers(20, 200)), y0 + int(rng.integers(20, 200))
            cv2.rectangle(canvas, (x0, y0), (x1, y1), colour, -1)
        else:
            centre = (int(rng.integers(0, w + disparity)), int(rng.integers(0, h)))
            axes = (int(rng.integers(5, 80)), int(rng.integers(5, 80)))
            cv2.ellipse(canvas, centre, axes, float(rng.uniform(0, 180)), 0, 360, colour, -1)
    canvas = cv2.GaussianBlur(canvas, (0, 0), 1.5)
    return {"left": canvas[:, disparity:].copy(), "right": canvas[:, :w].copy()}


_BANK = 4
_BANK_PAD = 64


def _noise_bank(rig: StereoRig, rng: np.random.Generator) -> np.ndarray:
    """Unit Gaussian noise, a few frames taller than the image; frames crop it at random.

    Drawing 1M normals per image costs more than rendering it; random crops of a small
    bank give independent-looking noise per frame at the cost of a memory copy.
    """
    w, h = rig.image_size
    return rng.standard_normal((_BANK, h + _BANK_PAD, w, 3), dtype=np.float32)


def _add_noise(
    bgr: np.ndarray, bank: np.ndarray, opt: RenderOptions, rng: np.random.Generator
) -> np.ndarray:
    h, _w = bgr.shape[:2]
    k, dy = (int(x) for x in rng.integers(0, [_BANK, _BANK_PAD]))
    noise = bank[k, dy : dy + h]  # whole rows: a contiguous view, no copy
    sigma_lut = np.sqrt(opt.noise_sigma_dn**2 + opt.shot_noise * np.arange(256)).astype(np.float32)
    noise_dn = cv2.multiply(noise, cv2.LUT(bgr, sigma_lut))
    return cv2.add(bgr, noise_dn, dtype=cv2.CV_8U)  # rounds and saturates to 0..255


def dot_colours_bgr(glove: Glove, opt: RenderOptions | None = None) -> np.ndarray:
    """Nominal printed colour of each dot as BGR uint8 (M, 3), for legends and tests."""
    opt = opt or RenderOptions()
    rgb = [colorsys.hsv_to_rgb(h / 360.0, opt.dot_saturation, opt.dot_value) for h in glove.hue_deg]
    return (np.asarray(rgb)[:, ::-1] * 255 + 0.5).astype(np.uint8)
