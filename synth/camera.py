"""What a real camera does to the rendered colours: ISP, chroma subsampling, compression.

The renderer (:mod:`synth.render`) produces exact sRGB colours. A real camera does not:
it has a Bayer mosaic that is demosaiced, channel cross-talk and a colour-correction
matrix, a white balance that is never exactly right, its own tone curve, vignetting,
sharpening (halos), an exposure that drifts over a take, read noise, and it delivers
YUYV 4:2:2 or MJPEG 4:2:0 (USB webcams) or H.264 (phones). :class:`CameraModel` applies
all of that after rendering, each part a knob whose default is "off"; with every knob
off the image is returned unchanged (byte for byte).

Order of the stages (one camera)::

    rendered sRGB → linear light
      × exposure × drift(frame) × vignetting(x, y)
      → cross-talk → colour matrix → white-balance gains      (linear RGB, clipped)
    → tone curve: sRGB encoding, then gamma and contrast        (8-bit levels)
    → Bayer mosaic (RGGB) + read noise → demosaicing
    → sharpening (unsharp mask on luma: halos)
    → chroma subsampling + JPEG or H.264 (or subsampling alone: YUYV)

Simplification: the mosaic and the read noise come after the tone curve, so that the
noise σ is in output levels [DN] (what an 8-bit frame shows after the camera's own
processing) rather than in sensor electrons.

Deterministic for a seed: the noise of frame ``f`` of camera ``c`` is drawn from
``default_rng([seed, c, f])``, the drift is a fixed function of the frame index, and
H.264 (libx264 through PyAV, one thread) is deterministic for the same sequence of frames.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, fields, replace
from fractions import Fraction
from typing import Any

import cv2
import numpy as np

from synth.errors import RenderError

__all__ = ["CAMERA_PRESETS", "CameraModel", "CameraStream", "camera_preset"]

log = logging.getLogger(__name__)

_CHROMA = ("444", "422", "420")
_CODECS = ("none", "jpeg", "h264")
_BAYER = {
    "none": None,
    "bilinear": cv2.COLOR_BayerRGGB2BGR,
    "ea": cv2.COLOR_BayerRGGB2BGR_EA,
    "vng": cv2.COLOR_BayerRGGB2BGR_VNG,
}
_JPEG_SAMPLING = {
    "444": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
    "422": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_422,
    "420": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420,
}
_H264_PIX = {"444": "yuv444p", "422": "yuv422p", "420": "yuv420p"}
_TONE_LEVELS = 4096  # the linear image is quantised to 12 bits for the tone-curve table


@dataclass(frozen=True)
class CameraModel:
    """A camera's processing after the rendered image, every knob off by default.

    Attributes
    ----------
    exposure : float
        Gain on linear light (×0.6 under-exposes, ×1.5 over-exposes and clips the glove).
    exposure_drift : float
        Relative amplitude of a smooth drift of the exposure over a take (auto exposure
        hunting): the gain of frame f is ``exposure · (1 + exposure_drift · s(f))`` with
        ``s`` a seeded sum of three sinusoids in [-1, 1].
    drift_period_frames : float
        Longest period of the drift [frames].
    vignetting : float
        Light fall-off at the image corners, relative: gain ``1 - vignetting · r²`` with
        r = 1 at the corners.
    cross_talk : float
        Share of each linear channel that leaks into each of the other two (sensor
        cross-talk: desaturates); negative values saturate (an over-correcting matrix).
    colour_matrix_rgb : tuple of 9 floats or None
        A colour-correction matrix on linear RGB (row-major, rows are the output R, G, B),
        applied after the cross-talk; None is the identity.
    wb_gains_rgb : (float, float, float)
        White-balance gains on linear R, G, B: the error of the camera's white balance
        (1, 1, 1 is a neutral white; (0.9, 1, 1.08) casts blue, "red -10 %, blue +8 %").
    gamma : float
        Extra tone-curve exponent on the encoded level x in [0, 1]: ``x ** (1 / gamma)``
        (> 1 brightens the mid tones).
    contrast : float
        Contrast about mid grey after the gamma: ``0.5 + contrast · (x - 0.5)``, clipped.
    bayer : {"none", "bilinear", "ea", "vng"}
        RGGB mosaic and OpenCV's demosaicing (bilinear, edge-aware or VNG).
    noise_sigma_dn : float
        Read noise [8-bit DN], per photosite (on the mosaic when there is one).
    sharpen : float
        Unsharp-mask amount on luma (0 off; 0.5-1 is a typical webcam's halo).
    sharpen_sigma_px : float
        Gaussian radius of the unsharp mask [px].
    chroma : {"444", "422", "420"}
        Chroma subsampling of the delivered frame: "422" is YUYV (and MJPEG 4:2:2),
        "420" MJPEG / H.264's usual. Without a codec the chroma is averaged over 2×1 or
        2×2 pixels and interpolated back (bilinear).
    codec : {"none", "jpeg", "h264"}
        Compression: JPEG (``cv2.imencode``) or H.264 (libx264 through PyAV, no B-frames,
        one frame in, one frame out).
    quality : int
        1..100. JPEG quality; for H.264 the constant rate factor is
        ``round((100 - quality) · 0.51)`` (quality 55 → CRF 23, x264's default).
    seed : int
        Seed of the noise and of the drift's phases.
    name : str
        The preset this model came from ("" for a custom one); recorded in take.json.
    """

    exposure: float = 1.0
    exposure_drift: float = 0.0
    drift_period_frames: float = 150.0
    vignetting: float = 0.0
    cross_talk: float = 0.0
    colour_matrix_rgb: tuple[float, ...] | None = None
    wb_gains_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gamma: float = 1.0
    contrast: float = 1.0
    bayer: str = "none"
    noise_sigma_dn: float = 0.0
    sharpen: float = 0.0
    sharpen_sigma_px: float = 1.0
    chroma: str = "444"
    codec: str = "none"
    quality: int = 90
    seed: int = 0
    name: str = ""

    def __post_init__(self) -> None:
        ranges = {
            "exposure": (0.05, 20.0),
            "exposure_drift": (0.0, 0.9),
            "drift_period_frames": (2.0, 1e6),
            "vignetting": (0.0, 0.9),
            "cross_talk": (-0.3, 0.3),
            "gamma": (0.2, 5.0),
            "contrast": (0.2, 5.0),
            "noise_sigma_dn": (0.0, 50.0),
            "sharpen": (0.0, 5.0),
            "sharpen_sigma_px": (0.3, 10.0),
        }
        for f in fields(self):
            if f.name in ranges:
                lo, hi = ranges[f.name]
                v = getattr(self, f.name)
                if not (isinstance(v, int | float) and lo <= v <= hi):
                    raise RenderError(
                        f"CameraModel.{f.name} must be a number in [{lo}, {hi}], got {v!r}"
                    )
        choices = {"bayer": tuple(_BAYER), "chroma": _CHROMA, "codec": _CODECS}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise RenderError(
                    f"CameraModel.{name} must be one of {', '.join(allowed)}, "
                    f"got {getattr(self, name)!r}"
                )
        q = self.quality
        if not (isinstance(q, int) and 1 <= q <= 100):
            raise RenderError(f"CameraModel.quality must be an integer in [1, 100], got {q!r}")
        g = self.wb_gains_rgb
        if len(g) != 3 or not all(isinstance(x, int | float) and 0.2 <= x <= 5.0 for x in g):
            raise RenderError(f"CameraModel.wb_gains_rgb must be 3 numbers in [0.2, 5], got {g!r}")
        m = self.colour_matrix_rgb
        if m is not None and (len(m) != 9 or not np.all(np.isfinite(np.asarray(m, float)))):
            raise RenderError(f"CameraModel.colour_matrix_rgb must be 9 finite numbers, got {m!r}")
        object.__setattr__(self, "wb_gains_rgb", tuple(float(x) for x in g))
        if m is not None:
            object.__setattr__(self, "colour_matrix_rgb", tuple(float(x) for x in m))

    @property
    def is_identity(self) -> bool:
        """True when every knob is off (the image passes unchanged, byte for byte)."""
        d = CameraModel()
        inert = {"seed", "name", "quality", "drift_period_frames", "sharpen_sigma_px"}
        return all(
            getattr(self, f.name) == getattr(d, f.name) for f in fields(self) if f.name not in inert
        )

    def to_json(self) -> dict[str, Any]:
        """The knobs as a JSON-ready dict (for take.json)."""
        out = asdict(self)
        for k, v in out.items():
            if isinstance(v, tuple):
                out[k] = list(v)
        return out

    def stream(self, camera_index: int) -> CameraStream:
        """A stream of one camera of the rig (0 left, 1 right): frames go through in order."""
        return CameraStream(self, camera_index)


#: The named presets (see :func:`camera_preset`; README "Real cameras").
CAMERA_PRESETS: dict[str, CameraModel] = {
    # A USB/UVC webcam streaming MJPEG with automatic everything: JPEG 75 at 4:2:0, a
    # white balance off by red -10 % / blue +8 %, a brighter tone curve with contrast,
    # Bayer with bilinear demosaicing, read noise, luma sharpening with halos, vignetting
    # and an auto exposure that drifts by ±15 %.
    "webcam": CameraModel(
        exposure_drift=0.15,
        vignetting=0.25,
        cross_talk=0.04,
        wb_gains_rgb=(0.90, 1.0, 1.08),
        gamma=1.1,
        contrast=1.1,
        bayer="bilinear",
        noise_sigma_dn=2.0,
        sharpen=0.6,
        chroma="420",
        codec="jpeg",
        quality=75,
        name="webcam",
    ),
    # A machine-vision camera with fixed exposure and white balance, raw Bayer frames
    # demosaiced on the host (edge-aware), read noise, no compression, 4:4:4.
    "machine-vision": CameraModel(
        vignetting=0.1,
        cross_talk=0.03,
        wb_gains_rgb=(0.97, 1.0, 1.03),
        bayer="ea",
        noise_sigma_dn=1.5,
        name="machine-vision",
    ),
    # A phone recording video: H.264 4:2:0 at CRF 23, a warm white balance, an
    # over-saturating colour matrix, strong sharpening, a contrasty tone curve and a
    # slowly drifting exposure.
    "phone": CameraModel(
        exposure_drift=0.08,
        vignetting=0.15,
        cross_talk=-0.05,
        wb_gains_rgb=(1.06, 1.0, 0.93),
        gamma=1.05,
        contrast=1.15,
        bayer="ea",
        noise_sigma_dn=1.0,
        sharpen=1.0,
        chroma="420",
        codec="h264",
        quality=55,
        name="phone",
    ),
}


def camera_preset(name: str, **overrides: Any) -> CameraModel:
    """The named preset (:data:`CAMERA_PRESETS`), with some knobs overridden."""
    if name not in CAMERA_PRESETS:
        raise RenderError(f"unknown camera preset {name!r}; known: {', '.join(CAMERA_PRESETS)}")
    return replace(CAMERA_PRESETS[name], **overrides)


def _linear_matrix(m: CameraModel) -> np.ndarray | None:
    """3×3 matrix on linear BGR: white balance · colour matrix · cross-talk (None: identity)."""
    c = m.cross_talk
    X = np.full((3, 3), c) + np.eye(3) * (1.0 - 3.0 * c)
    if m.colour_matrix_rgb is not None:
        X = np.asarray(m.colour_matrix_rgb, dtype=np.float64).reshape(3, 3) @ X
    X = np.diag(m.wb_gains_rgb) @ X
    P = np.eye(3)[::-1]  # RGB <-> BGR
    M = P @ X @ P
    return None if np.allclose(M, np.eye(3), rtol=0, atol=1e-12) else M


def _srgb_decode(x: np.ndarray) -> np.ndarray:
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def _srgb_encode(x: np.ndarray) -> np.ndarray:
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


class CameraStream:
    """One camera's processing of a sequence of frames (see :class:`CameraModel`).

    JPEG and the other stages are per frame; H.264 keeps its encoder between frames, so
    frames must be given in take order. Call :meth:`close` at the end (or use ``with``).
    """

    def __init__(self, model: CameraModel, camera_index: int) -> None:
        self.model = model
        self.index = int(camera_index)
        self._matrix = _linear_matrix(model)
        self._needs_linear = (
            self._matrix is not None
            or model.exposure != 1.0
            or model.exposure_drift > 0.0
            or model.vignetting > 0.0
            or model.gamma != 1.0
            or model.contrast != 1.0
        )
        ph = np.random.default_rng([model.seed, self.index, 7]).uniform(0, 2 * np.pi, 3)
        self._drift_phase = ph
        self._vignette: np.ndarray | None = None
        self._h264: Any = None
        levels = np.arange(256) / 255.0
        self._decode_lut = _srgb_decode(levels).astype(np.float32)
        x = np.linspace(0.0, 1.0, _TONE_LEVELS)
        y = np.clip(_srgb_encode(x), 0.0, 1.0) ** (1.0 / model.gamma)
        y = np.clip(0.5 + model.contrast * (y - 0.5), 0.0, 1.0)
        self._tone_lut = y.astype(np.float32) * 255.0

    def __enter__(self) -> CameraStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Free the H.264 encoder and decoder (if any)."""
        self._h264 = None

    def drift(self, frame_index: int) -> float:
        """Exposure gain of frame ``frame_index`` from the drift alone."""
        m = self.model
        if m.exposure_drift == 0.0:
            return 1.0
        t = 2.0 * np.pi * frame_index / m.drift_period_frames
        s = (
            np.sin(t + self._drift_phase[0])
            + 0.5 * np.sin(2.3 * t + self._drift_phase[1])
            + 0.25 * np.sin(5.1 * t + self._drift_phase[2])
        ) / 1.75
        return float(1.0 + m.exposure_drift * s)

    def process(self, bgr: np.ndarray, frame_index: int) -> np.ndarray:
        """The camera's BGR uint8 image of a rendered BGR uint8 image.

        Parameters
        ----------
        bgr : (H, W, 3) uint8
            The rendered image (sRGB, BGR order).
        frame_index : int
            Seeds the noise (with the seed and the camera index) and sets the drift.
        """
        if bgr.dtype != np.uint8 or bgr.ndim != 3 or bgr.shape[2] != 3:
            raise RenderError(f"camera input must be (H, W, 3) uint8, got {bgr.dtype} {bgr.shape}")
        m = self.model
        if m.is_identity:
            return bgr
        img = bgr
        if self._needs_linear:
            img = self._linear_stage(img, frame_index)
        rng = np.random.default_rng([m.seed, self.index, int(frame_index)])
        if m.bayer != "none":
            img = self._bayer(img, rng)
        elif m.noise_sigma_dn > 0.0:
            noise = rng.standard_normal(img.shape, dtype=np.float32) * np.float32(m.noise_sigma_dn)
            img = cv2.add(img, noise, dtype=cv2.CV_8U)
        if m.sharpen > 0.0:
            img = self._sharpen(img)
        if m.codec == "jpeg":
            img = self._jpeg(img)
        elif m.codec == "h264":
            img = self._h264_frame(img)
        elif m.chroma != "444":
            img = _subsample_chroma(img, m.chroma)
        return img

    # -- stages ---------------------------------------------------------------------------
    def _linear_stage(self, bgr: np.ndarray, frame_index: int) -> np.ndarray:
        m = self.model
        lin = cv2.LUT(bgr, self._decode_lut)  # float32 linear light
        gain = m.exposure * self.drift(frame_index)
        if m.vignetting > 0.0:
            lin = cv2.multiply(lin, self._vignette_map(bgr.shape[:2]), scale=gain)
        elif gain != 1.0:
            lin = cv2.multiply(lin, (gain, gain, gain, 0.0))
        if self._matrix is not None:
            lin = cv2.transform(lin, self._matrix.astype(np.float32))
        idx = np.clip(lin * (_TONE_LEVELS - 1) + 0.5, 0, _TONE_LEVELS - 1).astype(np.int32)
        out = np.take(self._tone_lut, idx)
        return np.clip(out + 0.5, 0, 255).astype(np.uint8)

    def _vignette_map(self, shape: tuple[int, int]) -> np.ndarray:
        if self._vignette is None or self._vignette.shape[:2] != shape:
            h, w = shape
            y, x = np.mgrid[0:h, 0:w].astype(np.float32)
            r2 = ((x - (w - 1) / 2) ** 2 + (y - (h - 1) / 2) ** 2) / (
                ((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2
            )
            g = (1.0 - self.model.vignetting * r2).astype(np.float32)
            self._vignette = cv2.merge([g, g, g])
        return self._vignette

    def _bayer(self, bgr: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        h, w = bgr.shape[:2]
        if h % 2 or w % 2:
            raise RenderError(f"a Bayer mosaic needs an even image size, got {w}x{h}")
        raw = np.empty((h, w), np.uint8)
        raw[0::2, 0::2] = bgr[0::2, 0::2, 2]  # R
        raw[0::2, 1::2] = bgr[0::2, 1::2, 1]  # G
        raw[1::2, 0::2] = bgr[1::2, 0::2, 1]  # G
        raw[1::2, 1::2] = bgr[1::2, 1::2, 0]  # B
        if self.model.noise_sigma_dn > 0.0:
            noise = rng.standard_normal((h, w), dtype=np.float32)
            raw = cv2.add(raw, noise * np.float32(self.model.noise_sigma_dn), dtype=cv2.CV_8U)
        return cv2.cvtColor(raw, _BAYER[self.model.bayer])

    def _sharpen(self, bgr: np.ndarray) -> np.ndarray:
        m = self.model
        y = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
        detail = (y - cv2.GaussianBlur(y, (0, 0), m.sharpen_sigma_px)) * np.float32(m.sharpen)
        return cv2.add(bgr, cv2.merge([detail, detail, detail]), dtype=cv2.CV_8U)

    def _jpeg(self, bgr: np.ndarray) -> np.ndarray:
        m = self.model
        ok, buf = cv2.imencode(
            ".jpg",
            bgr,
            [
                cv2.IMWRITE_JPEG_QUALITY,
                m.quality,
                cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
                _JPEG_SAMPLING[m.chroma],
            ],
        )
        if not ok:
            raise RenderError("JPEG encoding failed")
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)

    def _h264_frame(self, bgr: np.ndarray) -> np.ndarray:
        if self._h264 is None:
            self._h264 = _H264(bgr.shape[1], bgr.shape[0], self.model)
        return self._h264.roundtrip(bgr)


def _subsample_chroma(bgr: np.ndarray, chroma: str) -> np.ndarray:
    """Average the chroma over 2×1 (4:2:2) or 2×2 (4:2:0) pixels and interpolate it back."""
    h, w = bgr.shape[:2]
    ycc = cv2.cvtColor(bgr, cv2.COLOR_BGR2YCrCb)
    y, cr, cb = cv2.split(ycc)
    size = ((w + 1) // 2, h if chroma == "422" else (h + 1) // 2)
    up = [
        cv2.resize(cv2.resize(c, size, interpolation=cv2.INTER_AREA), (w, h), cv2.INTER_LINEAR)
        for c in (cr, cb)
    ]
    return cv2.cvtColor(cv2.merge([y, *up]), cv2.COLOR_YCrCb2BGR)


class _H264:
    """libx264 encoder and decoder in memory (PyAV): one frame in, the decoded frame out."""

    def __init__(self, width: int, height: int, model: CameraModel) -> None:
        try:
            import av
        except ImportError as exc:
            raise RenderError(
                "CameraModel(codec='h264') needs PyAV (pip install av); use codec='jpeg' without it"
            ) from exc
        self._av = av
        enc = av.CodecContext.create("libx264", "w")
        enc.width, enc.height = width, height
        enc.pix_fmt = _H264_PIX[model.chroma]
        enc.time_base = Fraction(1, 30)
        crf = round((100 - model.quality) * 0.51)
        enc.options = {
            "crf": str(crf),
            "preset": "veryfast",
            "tune": "zerolatency",
            "threads": "1",
            "bf": "0",
        }
        enc.thread_count = 1
        self.enc = enc
        self.dec = av.CodecContext.create("h264", "r")
        self.dec.thread_count = 1
        self.pts = 0
        self.pix = _H264_PIX[model.chroma]

    def roundtrip(self, bgr: np.ndarray) -> np.ndarray:
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(bgr), format="bgr24")
        frame = frame.reformat(format=self.pix)
        frame.pts = self.pts
        self.pts += 1
        out = None
        for packet in self.enc.encode(frame):
            for decoded in self.dec.decode(packet):
                out = decoded.to_ndarray(format="bgr24")
        if out is None:
            raise RenderError("the H.264 encoder held a frame back (expected zero latency)")
        return out
