"""The blur metric ρ equals skimage.measure.blur_effect (the oracle) to within 1e-6."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from skimage.measure import blur_effect as sk_blur_effect

from edge.collection.blur import BlurMeter, blur_effect
from edge.errors import InputError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
TOL = 1e-6


def _textured(h: int, w: int, seed: int, sigma: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h, w), dtype=np.uint8)
    if sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    return img


def _scene(h: int, w: int) -> np.ndarray:
    """Shapes with hard edges and a gradient: a natural-ish image with flat regions."""
    img = np.tile(np.linspace(40, 200, w, dtype=np.float64), (h, 1)).astype(np.uint8)
    cv2.rectangle(img, (w // 5, h // 5), (w // 2, h // 2), 0, -1)
    cv2.circle(img, (2 * w // 3, 2 * h // 3), min(h, w) // 6, 255, -1)
    cv2.line(img, (0, h - 1), (w - 1, 0), 128, 3)
    return img


GREY_CASES = [
    ("noise 37x53", _textured(37, 53, 1, 0.0)),
    ("smooth 101x77", _textured(101, 77, 2, 2.0)),
    ("very blurred 240x320", _textured(240, 320, 3, 6.0)),
    ("scene 479x641 odd", _scene(479, 641)),
    ("scene 768x1024", _scene(768, 1024)),
    ("tiny 4x4", _textured(4, 4, 4, 0.0)),
    ("tiny 6x9", _textured(6, 9, 5, 0.0)),
    ("flat", np.full((50, 70), 93, np.uint8)),
    ("flat rows (vertical stripes)", np.tile(np.arange(120, dtype=np.uint8), (90, 1))),
    ("black", np.zeros((64, 64), np.uint8)),
    ("one bright pixel", np.pad(np.full((1, 1), 255, np.uint8), 40)),
]


@pytest.mark.parametrize("name,img", GREY_CASES, ids=[c[0] for c in GREY_CASES])
def test_grey_matches_skimage(name: str, img: np.ndarray) -> None:
    assert abs(blur_effect(img) - sk_blur_effect(img)) <= TOL


@pytest.mark.parametrize("h_size", [1, 2, 3, 4, 8, 12, 33, 40])
def test_other_filter_sizes_match_skimage(h_size: int) -> None:
    for img in (_scene(123, 157), _textured(70, 90, 9, 1.0), _textured(5, 7, 9, 0.0)):
        assert abs(blur_effect(img, h_size) - sk_blur_effect(img, h_size=h_size)) <= TOL


def test_colour_bgr_matches_skimage_rgb() -> None:
    rng = np.random.default_rng(7)
    bgr = cv2.GaussianBlur(rng.integers(0, 256, (121, 163, 3), dtype=np.uint8), (0, 0), 1.2)
    expected = sk_blur_effect(bgr[..., ::-1], channel_axis=-1)
    assert abs(blur_effect(bgr) - expected) <= TOL
    # colour weights matter: swapping to RGB order gives a different grey image
    assert blur_effect(bgr[..., ::-1].copy()) != pytest.approx(blur_effect(bgr), abs=1e-9)


def test_float_and_uint16_match_skimage() -> None:
    rng = np.random.default_rng(8)
    f = cv2.GaussianBlur(rng.random((80, 60)), (0, 0), 1.5)
    assert abs(blur_effect(f) - sk_blur_effect(f)) <= TOL
    u16 = (f * 65535).astype(np.uint16)
    assert abs(blur_effect(u16) - sk_blur_effect(u16)) <= TOL


def test_real_photos_match_skimage() -> None:
    root = SHARED / "data" / "real-markers"
    if not root.is_dir():
        pytest.skip("shared real-marker photos not present")
    paths = sorted(p for p in root.rglob("*") if p.suffix.lower() in {".jpg", ".jpeg", ".png"})
    assert paths, f"no photos under {root}"
    for p in paths[:4]:
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        assert bgr is not None, p
        gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        assert abs(blur_effect(gray) - sk_blur_effect(gray)) <= TOL, p
        small = cv2.resize(bgr, (bgr.shape[1] // 4 | 1, bgr.shape[0] // 4 | 1))
        expected = sk_blur_effect(small[..., ::-1], channel_axis=-1)
        assert abs(blur_effect(small) - expected) <= TOL, p


def test_blur_orders_images_by_sharpness() -> None:
    img = _textured(240, 320, 11, 0.0)
    values = [blur_effect(cv2.GaussianBlur(img, (0, 0), s)) for s in (0.5, 1.5, 3.0, 6.0)]
    assert values == sorted(values)
    assert values[0] < 0.5 < values[-1]


def test_bad_input_is_one_clear_error() -> None:
    with pytest.raises(InputError, match="at least 4"):
        blur_effect(np.zeros((3, 10), np.uint8))
    with pytest.raises(InputError, match="grey or"):
        blur_effect(np.zeros((10, 10, 2), np.uint8))
    with pytest.raises(InputError, match="NaN"):
        blur_effect(np.full((10, 10), np.nan))
    with pytest.raises(InputError, match="h_size"):
        blur_effect(np.zeros((10, 10), np.uint8), h_size=0)


def test_meter_measures_at_working_width() -> None:
    img = _scene(720, 1280)
    meter = BlurMeter(working_width=1024)
    assert meter.working_size(1280, 720) == (1024, 576)
    small = cv2.resize(img, (1024, 576), interpolation=cv2.INTER_LINEAR)
    assert meter.measure(img) == pytest.approx(sk_blur_effect(small), abs=TOL)
    native = BlurMeter(working_width=0)
    assert native.measure(img) == pytest.approx(sk_blur_effect(img), abs=TOL)
    assert meter.describe()["working_width_px"] == 1024
    half = BlurMeter(working_width=640)
    area = cv2.resize(img, (640, 360), interpolation=cv2.INTER_AREA)
    assert half.measure(img) == pytest.approx(sk_blur_effect(area), abs=TOL)
    # a narrower frame is measured at its own size, never upscaled (which would add blur)
    assert meter.working_size(640, 480) == (640, 480)
    assert meter.measure(area) == pytest.approx(sk_blur_effect(area), abs=TOL)
    assert meter.measure(area) < sk_blur_effect(
        cv2.resize(area, (1024, 576), interpolation=cv2.INTER_LINEAR)
    )
