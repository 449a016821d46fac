"""Image effects of the simulated camera, each switchable and seeded.

Order in the camera (``plugins/sim/camera.py``): sub-exposure renders averaged (motion
blur) → defocus (disc) → exposure gain (auto exposure, bias) with clipping → sensor noise
(shot + read) → 8-bit quantisation → JPEG. Image values are treated as proportional to
the collected light (a linear sensor response; the textures are authored in display
values, which only changes how contrast looks, not the geometry).

All randomness comes from a ``numpy.random.Generator`` the caller seeds per frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np

from edge import ConfigError


@dataclass(frozen=True)
class EffectSettings:
    """What the camera does to a rendered view.

    ``exposure_s``: exposure time (s); with ``motion_blur`` the view is averaged over
    sub-exposure poses spread evenly over it, at most ``max_subframes``, about one per
    ``subframe_px`` pixels of the largest image motion during the exposure (1.5 px: the
    blur's measured length stays within ~6 % of the true motion, as with 0.75 px, at half
    the renders; ~2.8 px spacing reaches 12 %). ``defocus_px``: radius of the disc blur
    (pixels, 0 = sharp). ``noise``: shot noise (Poisson, approximated as Gaussian with
    variance = electrons) and read noise ``read_noise_e`` (electrons RMS) for a sensor whose
    white level is ``full_well_e`` electrons, of which ``isp_noise_factor`` (σ) is left in
    the frames the camera delivers: a webcam's image processor demosaics, denoises and
    compresses before the frame leaves it. The measured factor is 0.2: the three real
    webcam frames in ``../shared/data`` have σ 0.35, 0.46 and 0.50 grey levels in their
    flattest half (Immerkær's estimator, mean 0.44); the raw sensor model gives 1.40 on the
    main job's benchmark view, a factor of 0.2 gives 0.46 (``bench/bench_blur.py``). Pixel
    noise matters for the blur metric ρ: with the raw sensor noise a frame smeared by 15 px
    measured ρ 0.47–0.52, so the ρ = 0.5 gate hardly ever acted; with 0.2 it measures 0.70.
    The default stays 1 (the raw sensor noise) because the shipped localization model
    (``models/registry/pump-room``) was trained and its card measured on such frames
    (with 0.2 its median error on the card's test views rises from 80 to 92 mm); the main
    job sets 0.2 (``configs/demo.toml``). ``auto_exposure``: gain follows the metered
    mean brightness towards ``ae_target`` (fraction of white) with time constant
    ``ae_time_constant_s``, limited to ``ae_gain_range``; ``exposure_bias_ev`` multiplies
    the gain by ``2**bias`` (negative = under-, positive = over-exposed, clipped at white).
    ``jpeg_quality``: 1–100 compresses each frame, 0 = off.
    """

    motion_blur: bool = True
    exposure_s: float = 1.0 / 120.0
    max_subframes: int = 24
    subframe_px: float = 1.5
    defocus_px: float = 0.0
    noise: bool = True
    full_well_e: float = 6000.0
    read_noise_e: float = 3.0
    isp_noise_factor: float = 1.0
    auto_exposure: bool = True
    ae_target: float = 0.45
    ae_time_constant_s: float = 0.35
    ae_gain_range: tuple[float, float] = (0.4, 2.5)
    exposure_bias_ev: float = 0.0
    jpeg_quality: int = 0

    def __post_init__(self) -> None:
        if self.exposure_s < 0:
            raise ConfigError(f"sim camera: exposure_s must be ≥ 0 seconds, got {self.exposure_s}")
        if self.defocus_px < 0:
            raise ConfigError(f"sim camera: defocus_px must be ≥ 0, got {self.defocus_px}")
        if not 0 <= self.jpeg_quality <= 100:
            raise ConfigError(
                f"sim camera: jpeg_quality must be 0 (off) or 1–100, got {self.jpeg_quality}"
            )
        if self.max_subframes < 1:
            raise ConfigError("sim camera: max_subframes must be ≥ 1")
        if not 0.0 <= self.isp_noise_factor <= 1.0:
            raise ConfigError(
                f"sim camera: isp_noise_factor must be in [0, 1], got {self.isp_noise_factor}"
            )


def subexposure_times(t_mid_s: float, exposure_s: float, n: int) -> np.ndarray:
    """``n`` instants spread evenly over the exposure ``[t − e/2, t + e/2]`` (both ends
    included, so the blur spans the whole motion during the exposure)."""
    if n <= 1 or exposure_s <= 0:
        return np.array([t_mid_s])
    return np.linspace(t_mid_s - 0.5 * exposure_s, t_mid_s + 0.5 * exposure_s, n)


def image_motion_px(
    pose: Callable[[float], tuple[np.ndarray, np.ndarray]],
    K: np.ndarray,
    size: tuple[int, int],
    t0: float,
    t1: float,
    depth_m: float = 1.0,
    anchors_world: Sequence[np.ndarray] = (),
) -> float:
    """Largest image displacement (pixels) between times ``t0`` and ``t1`` of the points
    seen at the image corners and centre at ``depth_m`` from the camera at ``t0``, and of
    ``anchors_world`` (e.g. the object reference point)."""
    R0, C0 = pose(t0)
    R1, C1 = pose(t1)
    w, h = size
    pix = np.array(
        [[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1], [(w - 1) / 2, (h - 1) / 2]], float
    )
    rays = np.column_stack([pix, np.ones(len(pix))]) @ np.linalg.inv(K).T
    pts = [C0 + R0 @ (r * depth_m) for r in rays]
    pts += [np.asarray(a, float) for a in anchors_world]
    best = 0.0
    for P in pts:
        x0 = R0.T @ (P - C0)
        x1 = R1.T @ (P - C1)
        if x0[2] <= 1e-3 or x1[2] <= 1e-3:
            continue
        u0 = K @ (x0 / x0[2])
        u1 = K @ (x1 / x1[2])
        best = max(best, float(np.hypot(*(u1[:2] - u0[:2]))))
    return best


def subframe_count(motion_px: float, settings: EffectSettings) -> int:
    """How many sub-exposure renders make a smooth blur of ``motion_px`` pixels."""
    if not settings.motion_blur or settings.exposure_s <= 0:
        return 1
    n = int(np.clip(math.ceil(motion_px / settings.subframe_px) + 1, 1, settings.max_subframes))
    return n if n % 2 == 1 else n + 1  # odd: the middle sub-exposure is at mid exposure


def average(images: Sequence[np.ndarray]) -> np.ndarray:
    """Mean of equally sized images (0..255) as float32 (0..255).

    uint8 images (the renderer's output) are summed exactly in a uint16 accumulator (no
    overflow up to 257 images) and scaled once: ~4× cheaper than ``cv2.accumulate``."""
    if not len(images):
        raise ValueError("average: needs at least one image")
    first = images[0]
    if first.dtype == np.uint8 and len(images) <= 257:
        acc = np.zeros(first.shape, np.uint16)
        for im in images:
            if im.shape != first.shape or im.dtype != np.uint8:
                raise ValueError("average: images differ in shape or dtype")
            np.add(acc, im, out=acc)
        return np.multiply(acc, np.float32(1.0 / len(images)), dtype=np.float32)
    facc = np.zeros(first.shape, np.float32)
    for im in images:
        cv2.accumulate(im, facc)
    facc *= np.float32(1.0 / len(images))
    return facc


def disc_kernel(radius_px: float) -> np.ndarray:
    """Normalised disc (pillbox) kernel of ``radius_px`` with anti-aliased rim (4× super-
    sampled coverage)."""
    r = float(radius_px)
    n = math.ceil(r)
    ss = 4
    g = (np.arange((2 * n + 1) * ss) + 0.5) / ss - (n + 0.5)
    xx, yy = np.meshgrid(g, g)
    inside = (xx * xx + yy * yy <= r * r).astype(np.float32)
    k = inside.reshape(2 * n + 1, ss, 2 * n + 1, ss).mean(axis=(1, 3))
    return cast("np.ndarray", k / k.sum())


def defocus(img: np.ndarray, radius_px: float) -> np.ndarray:
    """Disc blur (thin-lens circle of confusion of ``radius_px``); float32 out."""
    img = img.astype(np.float32, copy=False)
    if radius_px <= 0.25:
        return img
    return cv2.filter2D(img, -1, disc_kernel(radius_px), borderType=cv2.BORDER_REFLECT)


def _mean_value(image: np.ndarray) -> float:
    """Mean over all pixels and channels (0..255): the exposure meter (``cv2.mean`` sums
    in double precision, 4× cheaper than averaging a 64×48 ``INTER_AREA`` thumbnail, and
    equal to it when the image size is a multiple of the thumbnail's)."""
    ch = 1 if image.ndim == 2 else image.shape[2]
    if ch <= 4:
        return float(sum(cv2.mean(image)[:ch]) / ch)
    return float(np.mean(image))


def _flat(img: np.ndarray) -> np.ndarray:
    """A 2-D single-channel view of an H×W×C image (scalars then apply to every channel
    of OpenCV's element-wise operations); a copy only if ``img`` is not contiguous."""
    img = np.ascontiguousarray(img)
    return img.reshape(img.shape[0], -1) if img.ndim == 3 else img


class AutoExposure:
    """First-order auto exposure: the gain moves towards ``target / metered mean`` with
    time constant ``ae_time_constant_s`` (a camera's AE lag: brightness visibly changes
    when the view turns from the dark floor to a bright wall)."""

    def __init__(self, settings: EffectSettings) -> None:
        self.settings = settings
        self.gain = 1.0
        self._t: float | None = None

    def update(self, image: np.ndarray, t_s: float) -> float:
        """Meter ``image`` (float or uint8, 0..255) at time ``t_s``; return the gain to
        apply to it (the gain set from earlier frames, then updated)."""
        s = self.settings
        bias = 2.0**s.exposure_bias_ev
        if not s.auto_exposure:
            return cast("float", bias)
        gain = self.gain
        mean = _mean_value(image) / 255.0
        wanted = float(np.clip(s.ae_target / max(mean, 1e-3), *s.ae_gain_range))
        if self._t is None:
            self.gain = wanted  # converged at start
            gain = wanted
        else:
            dt = max(0.0, t_s - self._t)
            a = 1.0 - math.exp(-dt / s.ae_time_constant_s)
            self.gain = self.gain + a * (wanted - self.gain)
        self._t = t_s
        return cast("float", gain * bias)


def apply_gain(img: np.ndarray, gain: float) -> np.ndarray:
    """Scale by the exposure gain and clip to 0..255 (over-exposure saturates at white).
    float32, same shape as ``img``."""
    src = _flat(img.astype(np.float32, copy=False))
    out = np.multiply(src, np.float32(gain), dtype=np.float32)  # (cv2.multiply: 2× slower)
    cv2.min(out, 255.0, dst=out)
    cv2.max(out, 0.0, dst=out)
    return cast("np.ndarray", out.reshape(img.shape))


class NoiseBank:
    """Standard normal fields for many frames at the cost of one: a seeded field
    :data:`BANK_MARGIN` pixels larger than the frame, of which each frame takes a window at
    a random offset with a random sign (drawing 2.4 M normals per 1024×768×3 frame costs
    ~40 ms; a window costs nothing). Windows of different frames are shifted copies of one
    field — independent per pixel within a frame, which is what detectors see."""

    BANK_MARGIN = 256

    def __init__(self, seed: int, shape: tuple[int, int, int]) -> None:
        h, w, c = shape
        rng = np.random.default_rng([int(seed), 0x5EED])
        self.shape = shape
        self.bank = rng.standard_normal(
            (h + self.BANK_MARGIN, w + self.BANK_MARGIN, c), dtype=np.float32
        )
        self._negated = -self.bank  # so that a negative window is a view, not a copy

    def field(self, rng: np.random.Generator) -> np.ndarray:
        """A standard normal H×W×C float32 window (a read-only view into the bank)."""
        h, w, _ = self.shape
        dy, dx = (int(v) for v in rng.integers(0, self.BANK_MARGIN + 1, size=2))
        bank = self.bank if rng.random() < 0.5 else self._negated
        win = bank[dy : dy + h, dx : dx + w]
        win.flags.writeable = False
        return win


def sensor_noise(img: np.ndarray, z: np.ndarray, settings: EffectSettings) -> np.ndarray:
    """Shot + read noise: value ``v`` (0..255) holds ``e = v/255 · full_well`` electrons;
    the sensor's noise has σ_e = √(e + read²) electrons, of which ``isp_noise_factor`` is
    left in the output, drawn as ``z · σ`` from the given standard normal field ``z`` (same
    shape as ``img``). float32, clipped to 0..255."""
    if z.shape != img.shape:
        raise ValueError(f"sensor_noise: noise field {z.shape} does not match image {img.shape}")
    # in image units: σ² = k²·(v·255/full_well + (read·255/full_well)²), k = isp_noise_factor
    gain = 255.0 / settings.full_well_e
    k2 = settings.isp_noise_factor**2
    src = _flat(img.astype(np.float32, copy=False))
    out = cv2.addWeighted(src, k2 * gain, src, 0.0, k2 * (settings.read_noise_e * gain) ** 2)  # σ²
    cv2.sqrt(out, dst=out)
    out3 = out.reshape(img.shape)
    np.multiply(out3, z, out=out3)  # z may be a strided window of a larger bank
    np.add(out, src, out=out)
    cv2.min(out, 255.0, dst=out)
    cv2.max(out, 0.0, dst=out)
    return out.reshape(img.shape)


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Round to 8 bits (nearest, saturating at 0 and 255)."""
    if img.dtype == np.uint8:
        return img
    src = _flat(img.astype(np.float32, copy=False))
    return cv2.add(src, 0.0, dtype=cv2.CV_8U).reshape(img.shape)


def jpeg(img: np.ndarray, quality: int) -> np.ndarray:
    """Encode and decode as JPEG at ``quality`` (1–100); ``quality`` 0 returns ``img``."""
    if quality <= 0:
        return img
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("cv2.imencode failed to write JPEG")
    out = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if out is None:
        raise RuntimeError("cv2.imdecode failed to read back the JPEG")
    return out
