"""The blur metric ρ of the collection gate: Crete et al.'s no-reference blur effect.

F. Crete, T. Dolmiere, P. Ladret, M. Nicolas, "The blur effect: perception and
estimation with a new no-reference perceptual blur metric", Proc. SPIE 6492 (2007) —
the metric the paper cites for its threshold ρ = 0.5 (section 3.2).

:func:`blur_effect` returns the same value as ``skimage.measure.blur_effect`` (to within
1e-6; the tests use skimage as the oracle) with skimage's exact conventions:

* grey images are read as ``img_as_float`` (uint8 / 255); colour images are converted
  with skimage's ``rgb2gray`` weights (0.2125 R + 0.7154 G + 0.0721 B) — our frames are
  BGR, so ``blur_effect(bgr)`` equals ``skimage.measure.blur_effect(bgr[..., ::-1],
  channel_axis=-1)``;
* per axis, the re-blurred image is an ``h_size`` moving average along that axis with
  scipy's ``reflect`` border (OpenCV ``BORDER_REFLECT``); sharp and re-blurred gradients
  are the absolute Sobel derivatives (``[1, 0, -1]`` along the axis, ``[1, 2, 1] / 4``
  across it); values are floored at machine epsilon; sums run over ``[2 : size − 1]`` on
  every axis;
* the result is the maximum over the two axes (0 = sharp, 1 = fully blurred).

The fast path (uint8 grey, which is what the gate uses) is exact integer arithmetic in
OpenCV: every intermediate is an integer multiple of ``1 / (4 · 255 · h_size)``, so the
value differs from skimage's float64 result only by rounding (≈1e-12). Colour and float
inputs run a float64 OpenCV path.

The metric depends on resolution (the same scene photographed at half the size looks
sharper), so :class:`BlurMeter` evaluates frames wider than a working width at that width
and records it. Narrower frames are measured at their own size: upscaling adds the
interpolation's blur, which is not in the scene (a sharp real 640×480 webcam frame
measures 0.35 natively and 0.49 upscaled to 1024, at the edge of ρ = 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edge.errors import InputError

EPSILON = float(np.spacing(np.float64(1)))
# skimage.color.rgb2gray weights (ITU-R 709 luma), applied in R, G, B order.
RGB2GRAY_WEIGHTS = (0.2125, 0.7154, 0.0721)
MIN_SIZE = 4  # the sums run over [2, size-1): at least one pixel per axis
SMALL_ROI = 4096  # below this many summed pixels the numpy route is used
_SMOOTH = np.array([1.0, 2.0, 1.0], np.float32)
_CENTRE = np.array([0.0, 1.0, 0.0], np.float32)


def _check(image: np.ndarray, h_size: int) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        raise InputError(
            f"blur metric needs an H×W grey or H×W×3 BGR image, got shape {image.shape}"
        )
    if image.shape[0] < MIN_SIZE or image.shape[1] < MIN_SIZE:
        raise InputError(
            f"blur metric needs an image of at least {MIN_SIZE}×{MIN_SIZE} pixels, "
            f"got {image.shape[1]}×{image.shape[0]}"
        )
    if not isinstance(h_size, int | np.integer) or h_size < 1:
        raise InputError(f"blur metric h_size must be a positive integer, got {h_size!r}")
    if image.size and image.dtype.kind == "f" and not np.isfinite(image).all():
        raise InputError("blur metric: the image contains NaN or infinite values")
    return image


def _finish(m1: float, m2: float, zeros: int, h_size: int) -> float:
    """The per-axis value ``|M1 − M2| / M1`` from the integer sums (see the docstring)."""
    if m1 == 0:
        # Every sharp gradient is floored at ε and never exceeds the (≥ ε) re-blurred one:
        # M2 = 0 and the metric is |M1 − 0| / M1 = 1, as in skimage.
        return 1.0
    m1_f = m1 / (4.0 * 255.0) + zeros * EPSILON
    m2_f = m2 / (4.0 * 255.0 * h_size)
    return abs(m1_f - m2_f) / m1_f


def _window(h_size: int) -> tuple[int, int]:
    """scipy's moving-average window ``[i − a, i + b]`` for ``size = h_size``."""
    a = h_size // 2
    return a, h_size - 1 - a


def _blur_uint8_numpy(gray: np.ndarray, h_size: int) -> float:
    """Integer evaluation in numpy (int64): small images and very large ``h_size``."""
    h, w = gray.shape
    a, b = _window(h_size)
    g = gray.astype(np.int64)
    n_roi = (h - 3) * (w - 3)
    values = []
    for axis in (0, 1):
        ga = g if axis == 0 else g.T
        n = ga.shape[0]
        sm = ga[:, :-2] + 2 * ga[:, 1:-1] + ga[:, 2:]  # columns 1 … W−2
        sm = sm[:, 1:]  # columns 2 … W−2: the summed range across the axis
        p = np.pad(sm, ((max(0, a - 1), b), (0, 0)), mode="symmetric")  # = scipy "reflect"
        off = max(0, a - 1) + 2

        def rows(k: int, p: np.ndarray = p, off: int = off, n: int = n) -> np.ndarray:
            return p[off + k : off + k + n - 3]

        sharp = np.abs(rows(1) - rows(-1))
        reblur = np.abs(rows(b) + rows(b + 1) - rows(-a - 1) - rows(-a))
        m1 = float(sharp.sum())
        m2 = float(np.maximum(0, h_size * sharp - reblur).sum())
        values.append(_finish(m1, m2, int(n_roi - np.count_nonzero(sharp)), h_size))
    return float(max(values))


def _blur_uint8_gray(gray: np.ndarray, h_size: int) -> float:
    """Exact integer evaluation for a uint8 grey image (see the module docstring).

    Along an axis the Sobel derivative is ``sm[i+1] − sm[i−1]`` where ``sm`` is the image
    smoothed across the axis with ``[1, 2, 1]``; the derivative of the moving sum over
    ``[i−a, i+b]`` (scipy's window) telescopes to ``sm[i+b] + sm[i+b+1] − sm[i−a−1] −
    sm[i−a]``, so re-blurring costs three additions instead of a box filter. Every value
    is an integer with ``|·| ≤ 4·255·h_size``; int16 holds that for ``h_size ≤ 32``.
    """
    h, w = gray.shape
    n_roi = (h - 3) * (w - 3)
    if n_roi < SMALL_ROI or 4 * 255 * h_size > 32767:
        return _blur_uint8_numpy(gray, h_size)
    a, b = _window(h_size)
    pad_lo = max(0, a - 1)
    off = pad_lo + 2
    values = []
    for axis in (0, 1):
        # A 3×3 kernel takes OpenCV's vectorised path (a 1×3 one is 3× slower here).
        if axis == 0:
            sm = cv2.sepFilter2D(gray, cv2.CV_16S, _SMOOTH, _CENTRE)
            p = cv2.copyMakeBorder(sm, pad_lo, b, 0, 0, cv2.BORDER_REFLECT)
            n, across = h, slice(2, w - 1)

            def rows(k: int, p: np.ndarray = p, n: int = n, across: slice = across) -> np.ndarray:
                return p[off + k : off + k + n - 3, across]
        else:
            sm = cv2.sepFilter2D(gray, cv2.CV_16S, _CENTRE, _SMOOTH)
            p = cv2.copyMakeBorder(sm, 0, 0, pad_lo, b, cv2.BORDER_REFLECT)
            n, across = w, slice(2, h - 1)

            def rows(k: int, p: np.ndarray = p, n: int = n, across: slice = across) -> np.ndarray:
                return p[across, off + k : off + k + n - 3]

        sharp = cv2.absdiff(rows(1), rows(-1))
        # pair sums q[k] = sm[k] + sm[k+1] (one pass over the padded rows): the re-blurred
        # derivative is q[i+b] − q[i−a−1]
        if axis == 0:
            q = cv2.add(p[:-1], p[1:])

            def qrows(k: int, q: np.ndarray = q, n: int = n, across: slice = across) -> np.ndarray:
                return q[off + k : off + k + n - 3, across]
        else:
            q = cv2.add(p[:, :-1], p[:, 1:])

            def qrows(k: int, q: np.ndarray = q, n: int = n, across: slice = across) -> np.ndarray:
                return q[across, off + k : off + k + n - 3]

        reblur = cv2.absdiff(qrows(b), qrows(-a - 1))
        m1 = cv2.sumElems(sharp)[0]
        # max(0, h·|sharp| − |reblur|): uint16 subtraction saturates at 0.
        t = cv2.subtract(cv2.multiply(sharp.view(np.uint16), h_size), reblur.view(np.uint16))
        m2 = cv2.sumElems(t)[0]
        values.append(_finish(m1, m2, n_roi - cv2.countNonZero(sharp), h_size))
    return float(max(values))


def _blur_float(image: np.ndarray, h_size: int) -> float:
    """float64 evaluation (colour converted with skimage's weights, floats as they are)."""
    h, w = image.shape
    roi = (slice(2, h - 1), slice(2, w - 1))
    blur_values = []
    for axis in (0, 1):
        dx, dy = (0, 1) if axis == 0 else (1, 0)
        ksize_box = (1, h_size) if axis == 0 else (h_size, 1)
        sharp = np.abs(cv2.Sobel(image, cv2.CV_64F, dx, dy, ksize=3, scale=0.25)[roi])
        box = cv2.boxFilter(
            image, cv2.CV_64F, ksize_box, normalize=True, borderType=cv2.BORDER_REFLECT
        )
        reblur = np.abs(cv2.Sobel(box, cv2.CV_64F, dx, dy, ksize=3, scale=0.25)[roi])
        np.maximum(sharp, EPSILON, out=sharp)
        np.maximum(reblur, EPSILON, out=reblur)
        m1 = float(sharp.sum())
        m2 = float(np.maximum(0.0, sharp - reblur).sum())
        blur_values.append(abs(m1 - m2) / m1)
    return float(max(blur_values))


def _to_float_gray(image: np.ndarray) -> np.ndarray:
    """skimage's ``img_as_float`` + ``rgb2gray`` for a BGR(A) or grey image, float64."""
    if image.dtype == np.uint8:
        scale = 1.0 / 255.0
    elif image.dtype == np.uint16:
        scale = 1.0 / 65535.0
    elif image.dtype.kind == "f" or image.dtype == bool:
        scale = 1.0
    else:
        raise InputError(
            f"blur metric: unsupported image dtype {image.dtype} (use uint8, uint16 or float)"
        )
    img = image.astype(np.float64) * scale
    if img.ndim == 3:
        b, g, r = img[:, :, 0], img[:, :, 1], img[:, :, 2]
        wr, wg, wb = RGB2GRAY_WEIGHTS
        img = wr * r + wg * g + wb * b
    return np.ascontiguousarray(img)


def blur_effect(image: np.ndarray, h_size: int = 11) -> float:
    """Crete et al.'s blur effect of ``image`` in [0, 1] (0 sharp, 1 maximally blurred).

    ``image`` is H×W grey or H×W×3 **BGR** (OpenCV order), uint8/uint16/float in [0, 1].
    Equals ``skimage.measure.blur_effect`` (grey) or ``skimage.measure.blur_effect(
    image[..., ::-1], channel_axis=-1)`` (colour) to within 1e-6. The value depends on the
    image resolution; compare thresholds at one resolution (see :class:`BlurMeter`).
    """
    image = _check(image, h_size)
    if image.ndim == 2 and image.dtype == np.uint8:
        return _blur_uint8_gray(np.ascontiguousarray(image), int(h_size))
    return _blur_float(_to_float_gray(image), int(h_size))


@dataclass(frozen=True)
class BlurMeter:
    """The ρ gate's measurement: blur effect of the grey frame at most a working width wide.

    ``working_width`` (pixels) is the width at which ρ applies to larger frames: a wider
    frame is downscaled to it (``INTER_LINEAR``, aspect kept) before measuring; a frame no
    wider is measured as it is (never upscaled: interpolation blur would count as the
    scene's — at 640×480 on pump-plinth half the sharp frames failed ρ = 0.5 upscaled to
    1024, 7 % at native size); 0 always measures at the native resolution.
    (``INTER_AREA`` would be the textbook downscale but costs ~12 ms for 1280 → 1024 here
    against ~0.6 ms; integer factors 2, 4 … use ``INTER_AREA``, which is fast for them.) The grey conversion is OpenCV's (``cv2.COLOR_BGR2GRAY``, as
    :attr:`edge.types.Frame.gray`), so the value equals ``skimage.measure.blur_effect`` of
    that grey image at that size.
    """

    working_width: int = 1024
    h_size: int = 11

    def __post_init__(self) -> None:
        if self.working_width < 0:
            raise InputError(f"blur working width must be ≥ 0 pixels, got {self.working_width}")

    def working_size(self, width: int, height: int) -> tuple[int, int]:
        """``(width, height)`` at which an image of this size is measured."""
        if self.working_width == 0 or width <= self.working_width:
            return width, height
        return self.working_width, max(MIN_SIZE, round(height * self.working_width / width))

    def prepare(self, gray: np.ndarray) -> np.ndarray:
        """The grey image resized to the working size (unchanged if already there)."""
        h, w = gray.shape[:2]
        size = self.working_size(w, h)
        if size == (w, h):
            return gray
        return cv2.resize(gray, size, interpolation=self.interpolation(w))

    def interpolation(self, width: int) -> int:
        """The OpenCV interpolation used to bring a frame of ``width`` to the working width."""
        if self.working_width and width % self.working_width == 0:
            return cv2.INTER_AREA  # integer factor: exact box average, and fast
        return cv2.INTER_LINEAR

    def measure(self, gray: np.ndarray) -> float:
        """Blur effect of a grey uint8 image at the working width."""
        if gray.ndim != 2:
            gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
        return blur_effect(self.prepare(gray), self.h_size)

    def describe(self) -> dict[str, object]:
        """What a dataset manifest records about where ρ applies."""
        return {
            "metric": "crete2007-blur-effect (skimage.measure.blur_effect)",
            "h_size": self.h_size,
            "working_width_px": self.working_width or "native",
            "narrower_frames": "native size (never upscaled)",
            "grey": "cv2.COLOR_BGR2GRAY",
            "resize": "cv2.INTER_AREA for integer factors, else cv2.INTER_LINEAR",
        }
