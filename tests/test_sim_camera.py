"""The ``sim`` camera plugin: registration and options, effects, guided hints, and the
``watchpose sim render`` dataset written to disk and read back."""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np
import pytest
from test_sim_render import _FixturePlugin, host, make_scene  # noqa: F401  (fixture)

from edge.errors import ConfigError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.types import Intrinsics, NavigationHint
from plugins.sim import effects
from plugins.sim.camera import SimCamera, open_cameras, truth_to_json
from plugins.sim.export import register, write_dataset


def small(host, **kw) -> SimCamera:  # noqa: F811
    opts = {"trajectory": "traditional", "frames": 3, "width": 200, "height": 150, **kw}
    return SimCamera.with_scene(PluginContext(host=host), make_scene(), None, **opts)


def test_plugin_registers_sim_camera_and_validates_options():
    h = PluginHost(load=["sim"])
    reg = h.registration("camera", "sim")
    assert reg.factory is SimCamera
    assert "sim-imu" in h.available("motion_source")
    ctx = PluginContext(host=h)
    cam = h.create(
        "camera", "sim", ctx, {"scene": "narrow-bay", "frames": 2, "width": 320, "height": 240}
    )
    assert isinstance(cam, SimCamera) and cam.live is False
    with pytest.raises(ConfigError, match="unknown key 'camera.sim.colour'"):
        h.create("camera", "sim", ctx, {"colour": 1})
    with pytest.raises(ConfigError, match="frames"):
        h.create("camera", "sim", ctx, {"frames": "many"})
    with pytest.raises(ConfigError, match="hfov_deg"):
        SimCamera(ctx, hfov_deg=200.0)
    with pytest.raises(ConfigError, match="distortion"):
        SimCamera(ctx, distortion="a,b")
    with pytest.raises(ConfigError, match="scene 'nowhere'"):
        SimCamera(ctx, scene="nowhere").open()


def test_camera_protocol_timestamps_and_truth_keys(host):  # noqa: F811
    cam = small(host)
    intr = cam.open()
    assert isinstance(intr, Intrinsics) and intr.size == (200, 150)
    assert cam in open_cameras()
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    assert len(frames) == 3 == cam.frame_count()
    ts = [f.t_ns for f in frames]
    assert ts == sorted(ts) and len(set(ts)) == 3
    for f in frames:
        assert f.image.shape == (150, 200, 3) and f.image.dtype == np.uint8
        assert f.intrinsics is intr and f.source == "sim"
        tr = f.truth
        assert round(tr["t_s"] * 1e9) == f.t_ns
        assert {"camera_world", "T_cam_object", "rigs", "elements", "exposure"} <= set(tr)
        el = tr["elements"]["test-rig/big"]
        assert el["corners_px"].shape == (4, 2) and el["R"].shape == (3, 3)
        # T_cam←element of a concentric element equals T_cam←MCS of its rig
        rig = tr["rigs"]["test-rig"]
        assert np.allclose(rig["R"], el["R"]) and np.allclose(rig["t"], el["t"])
        # camera pose in the MCS: position = −Rᵀt
        assert np.allclose(rig["camera_pose_mcs"][:3], -rig["R"].T @ rig["t"])
        json.dumps(truth_to_json(tr))  # JSON-ready
    cam.close()
    cam.close()  # twice is fine
    assert cam not in open_cameras()


def test_effects_switch_and_are_seeded(host):  # noqa: F811
    plain = small(host, noise=False, motion_blur=False, auto_exposure=False)
    plain.open()
    base = plain.read().image.astype(np.float64)
    noisy = small(host, noise=True, motion_blur=False, auto_exposure=False)
    noisy.open()
    n_img = noisy.read().image.astype(np.float64)
    resid = n_img - base
    # the output noise: isp_noise_factor of the shot + read noise of a 6000 e⁻ sensor, plus
    # the 8-bit rounding (variance 1/12)
    st = effects.EffectSettings()
    g = 255.0 / st.full_well_e
    var = st.isp_noise_factor**2 * (base * g + (st.read_noise_e * g) ** 2) + 1.0 / 12.0
    assert resid.std() == pytest.approx(float(np.sqrt(var.mean())), rel=0.15)
    # the delivered frame keeps isp_noise_factor of it (0.2: what real webcam frames show)
    quiet = small(host, noise=True, motion_blur=False, auto_exposure=False, isp_noise_factor=0.2)
    quiet.open()
    q_resid = quiet.read().image.astype(np.float64) - base
    var_q = 0.04 * (base * g + (st.read_noise_e * g) ** 2) + 1.0 / 12.0
    assert q_resid.std() == pytest.approx(float(np.sqrt(var_q.mean())), rel=0.15)
    under = small(host, noise=False, motion_blur=False, auto_exposure=False, exposure_bias_ev=-1.0)
    under.open()
    assert under.read().image.mean() == pytest.approx(base.mean() / 2, rel=0.05)
    over = small(host, noise=False, motion_blur=False, auto_exposure=False, exposure_bias_ev=2.0)
    over.open()
    assert np.mean(over.read().image >= 255) > 0.3  # clipped highlights
    blurred = small(host, noise=False, motion_blur=False, auto_exposure=False, defocus_px=3.0)
    blurred.open()
    lap = lambda im: cv2.Laplacian(cv2.cvtColor(im, cv2.COLOR_BGR2GRAY), cv2.CV_64F).var()  # noqa: E731
    assert lap(blurred.read().image) < 0.3 * lap(base.astype(np.uint8))
    jp = small(host, noise=False, motion_blur=False, auto_exposure=False, jpeg_quality=20)
    jp.open()
    j_img = jp.read().image.astype(np.float64)
    assert 0.3 < np.abs(j_img - base).mean() < 10


def test_auto_exposure_follows_brightness_with_lag():
    ae = effects.AutoExposure(effects.EffectSettings(ae_time_constant_s=0.5))
    dark = np.full((48, 64), 40, np.uint8)
    bright = np.full((48, 64), 200, np.uint8)
    g0 = ae.update(dark, 0.0)
    assert g0 == pytest.approx(2.5)  # wanted 0.45 · 255 / 40 = 2.87, clipped to the range's 2.5
    mid = effects.AutoExposure(effects.EffectSettings(ae_time_constant_s=0.5))
    assert mid.update(np.full((48, 64), 100, np.uint8), 0.0) == pytest.approx(0.45 * 255 / 100)
    gains = [ae.update(bright, 0.1 * k) for k in range(1, 40)]
    assert gains[0] > gains[5] > gains[-1]  # eases down, not in one step
    assert gains[-1] == pytest.approx(0.45 * 255 / 200, rel=0.02)


def test_disc_kernel_is_normalised_disc():
    k = effects.disc_kernel(4.0)
    assert k.shape == (9, 9) and k.sum() == pytest.approx(1.0)
    assert k[4, 4] > 0 and k[0, 0] == 0


def test_guided_camera_follows_hints_sent_through_the_hook(host):  # noqa: F811
    h = PluginHost(load=["sim", "aruco"])  # the sim plugin's hook receives the hint
    if "aruco" not in h.marker_families():
        h.register(_FixturePlugin(), "test-aruco-family")
    cam = SimCamera.with_scene(
        PluginContext(host=h),
        make_scene(),
        None,
        trajectory="guided",
        frames=0,
        width=160,
        height=120,
        noise=False,
        motion_blur=False,
    )
    cam.open()
    assert cam.frame_count() is None  # endless until the session stops
    hint = NavigationHint(
        shell_m=1.0,
        direction=np.array([0.0, -1.0, 0.0]),
        position_m=np.array([0.0, -1.0, 0.3]),
        angle_rad=1.0,
        coverage=0.1,
    )
    h.fire("watchpose_navigation_updated", hint=hint)
    assert cam.current_hint() is hint
    for _ in range(3):
        assert cam.read() is not None
    cam.close()
    h.fire("watchpose_navigation_updated", hint=None)
    assert cam.current_hint() is hint  # closed cameras no longer receive hints


def test_sim_render_writes_a_dataset_that_reads_back(host, tmp_path):  # noqa: F811
    cam = small(host, frames=3, render_clean=True)
    out = tmp_path / "ds"
    n = write_dataset(
        cam,
        out,
        {"scene": "test", "trajectory": "traditional", "render_clean": True},
        progress=False,
    )
    assert n == 3
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["format"] == "watchpose-sim-dataset/1" and manifest["frames"] == 3
    assert "metres" in manifest["units"]["length"]
    intr = Intrinsics.load(out / "intrinsics.json")
    assert intr.size == (200, 150)
    lines = (out / "truth.jsonl").read_text().splitlines()
    assert len(lines) == 3
    for line in lines:
        rec = json.loads(line)
        img = cv2.imread(str(out / rec["image"]))
        assert img.shape == (150, 200, 3)
        assert (out / "clean" / f"{rec['index']:06d}.png").exists()
        el = rec["elements"]["test-rig/big"]
        R, t = np.array(el["R"]), np.array(el["t"])
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
        # the stored corners are the projection of the stored pose
        from edge.rig import square_corners

        uv, _ = cv2.projectPoints(
            square_corners(el["size_m"]), cv2.Rodrigues(R)[0], t, intr.K, intr.dist
        )
        if el["in_view"]:
            assert np.allclose(uv.reshape(4, 2), np.array(el["corners_px"]), atol=1e-6)
    assert "truth.jsonl" in (out / "README.md").read_text()
    with pytest.raises(Exception, match="not empty"):
        write_dataset(small(host), out, {}, progress=False)


def test_sim_render_command_line_is_documented():
    parser = argparse.ArgumentParser(prog="watchpose")
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(
        [
            "sim",
            "render",
            "--scene",
            "narrow-bay",
            "--trajectory",
            "random",
            "--frames",
            "4",
            "--out",
            "/tmp/x",
        ]
    )
    assert args.frames == 4 and args.scene == "narrow-bay" and callable(args.func)
    text = sub.choices["sim"].format_help()
    assert "render" in text
