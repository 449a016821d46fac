"""The blur metric ρ against blur length (issue 10): what the ρ gate sees of the simulator's
blur, beside the metric's published response and the real photos. Run from the repository
root::

    .venv/bin/python -m bench.bench_blur                               # table
    .venv/bin/python -m bench.bench_blur --plot docs/img/blur-rho-vs-length.png --json r.json

One view of the ``pump-plinth`` scene (the main job's) (1024×768, 65°, exposure locked, the camera 1.0 m from
the object looking at it, as a kept sample of the 1 m shell) is rendered

* with **motion blur** of 0–15 px: the camera pans about its y axis during the 1/120 s
  exposure at the rate that moves the image centre by that many pixels, rendered the
  simulator's way (sub-exposure views averaged, :mod:`plugins.sim.effects`) — with the
  camera's noise, without it, with the raw-sensor noise the simulator had before
  (``isp_noise_factor`` = 1), and with sub-exposures 6× denser than the simulator's (the
  continuous-exposure reference for the discretisation);
* as the sharp view convolved with an ideal **line kernel** of that length (continuous
  horizontal motion, the same everywhere in the image) and the camera's noise added;
* with **defocus** of radius 0–4 px (the simulator's disc), plotted at the disc's diameter.

Beside them: the metric's **published response** — scikit-image's gallery example for
``skimage.measure.blur_effect`` (Crete et al. 2007's metric: the astronaut photo blurred by
uniform filters of growing size, plotted at the filter size) — and the **real photos** of
``../shared/data`` (real webcam frames of printed markers, at rest): their own ρ and their
response to the same line kernels, at their native resolution. ρ is measured as the gate
does (:class:`edge.collection.blur.BlurMeter` at the 1024 px working width; the real photos
also at their native width, since upscaling a 640 px frame to 1024 blurs it).

The noise figure printed for each image is Immerkær's estimator (J. Immerkær, "Fast noise
variance estimation", CVIU 64, 1996: the 3×3 Laplacian-difference mask, σ = √(π/2)·mean|r|/6)
over the flattest half of the image (by smoothed gradient), in grey levels.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from edge import geometry
from edge.collection.blur import BlurMeter
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from plugins.sim import effects
from plugins.sim.camera import SimCamera
from plugins.sim.scene import Scene
from plugins.sim.trajectory.base import look_at_fast

LENGTHS = tuple(range(16))  # motion blur, px
DEFOCUS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)  # disc radius, px
REAL_PHOTOS = (
    "pupil_apriltags/test_image.png",
    "pupil_apriltags/test_image_multiple_01.png",
    "nyartoolkit_hiro/320x240ABGR.png",
)
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real-markers"
VIEW_OFFSET_M = (0.55, -0.75, 0.45)  # camera from the object's reference point (world)
_MASK = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def noise_sigma(gray: np.ndarray, flat_share: float = 0.5) -> float:
    """Immerkær's noise σ (grey levels) over the flattest ``flat_share`` of the pixels."""
    g = gray.astype(np.float32)
    r = np.abs(cv2.filter2D(g, -1, _MASK, borderType=cv2.BORDER_REFLECT))[2:-2, 2:-2]
    s = cv2.GaussianBlur(g, (0, 0), 2.0)
    grad = np.abs(cv2.Sobel(s, cv2.CV_32F, 1, 0)) + np.abs(cv2.Sobel(s, cv2.CV_32F, 0, 1))
    grad = grad[2:-2, 2:-2]
    flat = grad <= np.quantile(grad, flat_share)
    return float(math.sqrt(math.pi / 2) * r[flat].mean() / 6.0)


def line_kernel(length_px: int) -> np.ndarray:
    """Horizontal motion-blur kernel of a continuous streak ``length_px`` long (the box of
    that width sampled at pixel centres: ``length + 1`` taps, the end taps half weight)."""
    if length_px <= 0:
        return np.ones((1, 1), np.float32)
    k = np.ones((1, length_px + 1), np.float32)
    k[0, 0] = k[0, -1] = 0.5
    return cast("np.ndarray", k / k.sum())


class Pan:
    """A camera at rest at ``C`` panning about its own y axis at ``rate`` rad/s around the
    orientation ``R0`` (``Trajectory`` protocol, enough for :meth:`SimCamera.render_frame`)."""

    fps = 10.0
    static_views = False
    duration_s = math.inf

    def __init__(self, R0: np.ndarray, C: np.ndarray) -> None:
        self.R0, self.C, self.rate = R0, C, 0.0

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.R0 @ geometry.rodrigues(np.array([0.0, self.rate * t, 0.0])), self.C

    def frame_times(self, n: int | None = None) -> np.ndarray:
        return np.zeros(n or 1)


def sim_camera(host: PluginHost, **options: Any) -> tuple[SimCamera, Pan]:
    scene = Scene.load("pump-plinth")
    c = scene.reference_m
    eye = c + np.asarray(VIEW_OFFSET_M)
    pan = Pan(look_at_fast(eye, c), eye)
    opts = {"trajectory": "guided", "auto_exposure": False, "isp_noise_factor": 0.2, **options}
    cam = SimCamera.with_scene(PluginContext(host=host), scene, pan, **opts)
    cam.open()
    return cam, pan


def grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img


def motion_curve(cam: SimCamera, pan: Pan, meter: BlurMeter) -> list[float]:
    """ρ of the view panned by each of :data:`LENGTHS` px over the exposure."""
    f = float(cam.intrinsics.K[0, 0])
    out = []
    for k, length in enumerate(LENGTHS):
        pan.rate = length / (f * cam.settings.exposure_s)
        img, _, _ = cam.render_frame(0.0, k)
        out.append(meter.measure(grey(img)))
    pan.rate = 0.0
    return out


def study(host: PluginHost) -> dict[str, Any]:
    meter = BlurMeter(1024)
    res: dict[str, Any] = {"lengths_px": list(LENGTHS), "defocus_radius_px": list(DEFOCUS)}
    cam, pan = sim_camera(host)
    res["sim_motion"] = motion_curve(cam, pan, meter)
    sharp_noisy, _, _ = cam.render_frame(0.0, 0)
    res["sim_noise_sigma"] = noise_sigma(grey(sharp_noisy))
    defocus = []
    for r in DEFOCUS:
        cam.settings = replace(cam.settings, defocus_px=r)
        img, _, _ = cam.render_frame(0.0, 0)
        defocus.append(meter.measure(grey(img)))
    res["sim_defocus"] = defocus
    clean, pan_c = sim_camera(host, noise=False)
    res["sim_motion_no_noise"] = motion_curve(clean, pan_c, meter)
    clean.settings = replace(clean.settings, subframe_px=clean.settings.subframe_px / 6.0,
                             max_subframes=200)  # fmt: skip
    res["sim_motion_dense_no_noise"] = motion_curve(clean, pan_c, meter)
    raw, pan_r = sim_camera(host)
    raw.settings = replace(raw.settings, isp_noise_factor=1.0)
    res["sim_motion_raw_sensor_noise"] = motion_curve(raw, pan_r, meter)
    res["sim_raw_noise_sigma"] = noise_sigma(grey(raw.render_frame(0.0, 0)[0]))
    # the ideal line kernel on the noise-free view, then the camera's noise
    clean.settings = replace(clean.settings, subframe_px=1.5, max_subframes=24)
    base, _, _ = clean.render_frame(0.0, 0)
    w, h = clean.intrinsics.size
    bank = effects.NoiseBank(0, (h, w, 3))
    ideal = []
    for k, length in enumerate(LENGTHS):
        blurred = cv2.filter2D(base.astype(np.float32), -1, line_kernel(length),
                               borderType=cv2.BORDER_REFLECT)  # fmt: skip
        z = bank.field(np.random.default_rng([0, k]))
        out = effects.to_uint8(effects.sensor_noise(blurred, z, cam.settings))
        ideal.append(meter.measure(grey(out)))
    res["sim_line_kernel"] = ideal
    res["published"] = published_response()
    res["real"] = real_photos(meter)
    return res


def published_response() -> dict[str, Any]:
    """scikit-image's gallery example for ``blur_effect`` (astronaut, ``rgb2gray``, uniform
    filters of size k on both axes, ``h_size`` 11), recomputed; k = 0 is the photo."""
    import scipy.ndimage as ndi
    from skimage import color, data, measure

    img = color.rgb2gray(data.astronaut())
    sizes = list(range(0, 16))
    vals = [
        float(measure.blur_effect(img if k < 2 else ndi.uniform_filter(img, size=k))) for k in sizes
    ]
    return {"filter_size_px": sizes, "rho": vals}


def real_photos(meter: BlurMeter, root: Path = SHARED_DATA) -> list[dict[str, Any]]:
    """ρ of the real photos in ``root`` (native width and the working width), their noise
    and their response to the line kernels at native width."""
    out = []
    for rel in REAL_PHOTOS:
        g = cv2.imread(str(root / rel), cv2.IMREAD_GRAYSCALE)
        if g is None:
            continue
        native = BlurMeter(0)
        curve = [
            native.measure(
                np.clip(cv2.filter2D(g.astype(np.float32), -1, line_kernel(n),
                                     borderType=cv2.BORDER_REFLECT) + 0.5, 0, 255).astype(np.uint8)
            )
            for n in LENGTHS
        ]  # fmt: skip
        out.append({
            "photo": rel, "size": [int(g.shape[1]), int(g.shape[0])],
            "rho_native": curve[0], "rho_working_width": meter.measure(g),
            "noise_sigma": noise_sigma(g), "line_kernel_native": curve,
        })  # fmt: skip
    return out


# -- the picture -------------------------------------------------------------------------

PLOT_W, PLOT_H = 980, 620
_LEFT, _RIGHT, _TOP, _BOTTOM = 70, 300, 40, 60


def _xy(x: float, y: float) -> tuple[int, int]:
    """Plot coordinates (x: 0–15 px, y: ρ 0.2–1.0) → image pixels (×16 for sub-pixel)."""
    w = PLOT_W - _LEFT - _RIGHT
    h = PLOT_H - _TOP - _BOTTOM
    u = _LEFT + w * x / 15.0
    v = _TOP + h * (1.0 - (y - 0.2) / 0.8)
    return round(u * 16), round(v * 16)


def _curve(
    img: np.ndarray,
    xs: list[float],
    ys: list[float],
    colour: tuple[int, int, int],
    thick: int = 2,
    dashed: bool = False,
) -> None:
    pts = [_xy(x, y) for x, y in zip(xs, ys) if 0 <= x <= 15]
    for i, (a, b) in enumerate(itertools.pairwise(pts)):
        if dashed and i % 2:
            continue
        cv2.line(img, a, b, colour, thick, cv2.LINE_AA, shift=4)
    for p in pts:
        cv2.circle(img, p, 3 * 16, colour, -1, cv2.LINE_AA, shift=4)


def _text(
    img: np.ndarray,
    s: str,
    org: tuple[int, int],
    scale: float = 0.45,
    colour: tuple[int, int, int] = (30, 30, 30),
    thick: int = 1,
) -> None:
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thick, cv2.LINE_AA)


def plot(res: dict[str, Any], path: str | Path) -> Path:
    """ρ against blur length as a PNG (drawn with OpenCV)."""
    img = np.full((PLOT_H, PLOT_W, 3), 255, np.uint8)
    for x in range(16):
        u = _xy(x, 0.2)[0] // 16
        cv2.line(img, (u, _TOP), (u, PLOT_H - _BOTTOM), (235, 235, 235), 1)
        _text(img, str(x), (u - 5, PLOT_H - _BOTTOM + 18))
    for k in range(9):
        y = 0.2 + 0.1 * k
        v = _xy(0, y)[1] // 16
        cv2.line(img, (_LEFT, v), (PLOT_W - _RIGHT, v), (235, 235, 235), 1)
        _text(img, f"{y:.1f}", (_LEFT - 32, v + 5))
    cv2.rectangle(img, (_LEFT, _TOP), (PLOT_W - _RIGHT, PLOT_H - _BOTTOM), (120, 120, 120), 1)
    v = _xy(0, 0.5)[1]
    cv2.line(
        img, (_LEFT * 16, v), ((PLOT_W - _RIGHT) * 16, v), (0, 0, 200), 1, cv2.LINE_AA, shift=4
    )
    _text(img, "rho = 0.5 (the gate)", (_LEFT + 6, v // 16 - 6), colour=(0, 0, 200))
    _text(img, "blur length (px): motion streak / defocus disc diameter / uniform filter size",
          (_LEFT, PLOT_H - 18))  # fmt: skip
    _text(img, "blur metric rho (Crete et al.; BlurMeter at 1024 px, real photos at native size)",
          (_LEFT, 24), scale=0.5)  # fmt: skip
    xs = [float(x) for x in res["lengths_px"]]
    series = [
        ("sim: motion blur (camera noise)", xs, res["sim_motion"], (200, 60, 0), 3, False),
        ("sim: ideal line kernel + noise", xs, res["sim_line_kernel"], (230, 160, 60), 2, True),
        ("sim: motion blur, no noise", xs, res["sim_motion_no_noise"], (120, 120, 120), 2, False),
        ("sim: motion, raw sensor noise", xs, res["sim_motion_raw_sensor_noise"], (0, 140, 255), 2,
         True),
        ("sim: defocus (x = diameter)", [2 * r for r in res["defocus_radius_px"]],
         res["sim_defocus"], (0, 150, 0), 2, False),
        ("published: skimage example", [float(k) for k in res["published"]["filter_size_px"]],
         res["published"]["rho"], (140, 0, 140), 2, False),
    ]  # fmt: skip
    reds = [(40, 40, 200), (60, 90, 220), (90, 140, 240)]
    for i, r in enumerate(res["real"]):
        name = r["photo"].split("/")[-1]
        series.append((f"real: {name}", xs, r["line_kernel_native"], reds[i % 3], 1, False))
    for i, (label, sx, sy, colour, thick, dashed) in enumerate(series):
        _curve(img, sx, sy, colour, thick, dashed)
        y0 = _TOP + 14 + 22 * i
        cv2.line(img, (PLOT_W - _RIGHT + 12, y0 - 4), (PLOT_W - _RIGHT + 40, y0 - 4), colour, 2)
        _text(img, label, (PLOT_W - _RIGHT + 46, y0), scale=0.42)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return path


def print_table(res: dict[str, Any]) -> None:
    print(f"noise sigma (grey levels, flat half): sim {res['sim_noise_sigma']:.2f}, "
          f"sim with the raw sensor noise {res['sim_raw_noise_sigma']:.2f}, real photos "
          + ", ".join(f"{r['photo'].split('/')[-1]} {r['noise_sigma']:.2f}" for r in res["real"]))  # fmt: skip
    cols = ["sim_motion", "sim_line_kernel", "sim_motion_no_noise", "sim_motion_dense_no_noise",
            "sim_motion_raw_sensor_noise"]  # fmt: skip
    print("| blur px | " + " | ".join(cols) + " | published (filter size) | "
          + " | ".join(r["photo"].split("/")[-1] for r in res["real"]) + " |")  # fmt: skip
    print("|" + " --- |" * (len(cols) + 2 + len(res["real"])))
    pub = dict(zip(res["published"]["filter_size_px"], res["published"]["rho"]))
    for i, n in enumerate(res["lengths_px"]):
        row = [f"{res[c][i]:.3f}" for c in cols]
        row.append(f"{pub[n]:.3f}" if n in pub else "")
        row += [f"{r['line_kernel_native'][i]:.3f}" for r in res["real"]]
        print(f"| {n} | " + " | ".join(row) + " |")
    print("defocus radius px -> rho: " + ", ".join(
        f"{r:g}: {v:.3f}" for r, v in zip(res["defocus_radius_px"], res["sim_defocus"])))  # fmt: skip

    def crossing(xs: list[float], ys: list[float], level: float = 0.5) -> str:
        for (x0, y0), (x1, y1) in itertools.pairwise(zip(xs, ys)):
            if y0 <= level < y1:
                return f"{x0 + (level - y0) / (y1 - y0) * (x1 - x0):.1f} px"
        return "never"

    xs = [float(x) for x in res["lengths_px"]]
    pub = res["published"]
    print("rho crosses 0.5 at: sim motion " + crossing(xs, res["sim_motion"])
          + ", sim defocus radius " + crossing(res["defocus_radius_px"], res["sim_defocus"])
          + ", sim with the raw sensor noise " + crossing(xs, res["sim_motion_raw_sensor_noise"])
          + ", published (filter size) " + crossing(pub["filter_size_px"], pub["rho"])
          + ", real photos " + ", ".join(crossing(xs, r["line_kernel_native"])
                                         for r in res["real"]))  # fmt: skip
    for r in res["real"]:
        print(f"real {r['photo']} {r['size'][0]}x{r['size'][1]}: rho {r['rho_native']:.3f} native, "
              f"{r['rho_working_width']:.3f} at 1024 px")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plot", help="write the rho-versus-blur picture (PNG) here")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    res = study(PluginHost(load=["sim", "aruco"]))
    print_table(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    if args.plot:
        p = plot(res, args.plot)
        print(f"plot: {p} ({p.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
