"""The ``sim`` camera: a scene rendered along a handheld trajectory, with ground truth.

``Frame.truth`` keys (metres, radians, pixels; ``T_a←b`` as ``R`` 3×3, ``t`` (3,) with
``X_a = R·X_b + t``; pixels in OpenCV's convention, pixel (0, 0) centre at (0, 0)):

* ``t_s`` — trajectory time of the middle of the exposure (s); ``Frame.t_ns`` is the same.
* ``camera_world`` — ``{"R": R_world←cam, "position_m": camera centre in the world}``.
* ``T_cam_object`` — ``{"R", "t"}``: the object frame (origin at the reference point =
  ball centre, axes = world axes turned by the object's yaw).
* ``rigs`` — per rig name: ``{"R", "t"}`` = ``T_cam←MCS`` and ``"camera_pose_mcs"``, the
  7-vector ``[x, y, z, qw, qx, qy, qz]`` (m) of :class:`edge.types.CameraPose`.
* ``elements`` — per ``"<rig>/<element>"``: ``rig``, ``element``, ``family``, ``id``,
  ``size_m``, ``R``/``t`` = ``T_cam←element``, ``corners_px`` (4×2, TL, TR, BR, BL,
  through the lens distortion), ``corners_visible`` (4 bools: the corner is in the image and
  not hidden), ``in_view`` (all four corners in front of the camera and inside the image),
  ``visible`` (in view and no corner hidden), ``visible_fraction`` (share of a 7×7 grid of
  points on the element that is in the image and not hidden).
* ``exposure`` — ``{"exposure_s", "gain", "subframes"}``.
* ``clean_image`` — only with ``render_clean``: the same view and effects without the
  printed markers (uint8 like ``Frame.image``; the truth for inpainting).
"""

from __future__ import annotations

import math
import threading
import weakref
from typing import Any, cast

import numpy as np

from edge import CameraError, CameraPose, ConfigError, Frame, Intrinsics, NavigationHint, geometry
from edge.markers import Rig, square_corners
from plugins.sim import effects
from plugins.sim.hint_pacing import HintPacer
from plugins.sim.reference_points import SIM_FRAME_POINTS, ReferenceClicker
from plugins.sim.render import Renderer, SceneModel
from plugins.sim.scene import Scene, builtin_rigs, load_rig

DEFAULT_HFOV_DEG = 65.0  # a typical 1080p USB webcam's horizontal field (paper's device)

_open_lock = threading.Lock()
_open_cameras: weakref.WeakSet[SimCamera] = weakref.WeakSet()


def forward_hint(hint: NavigationHint) -> int:
    """Give ``hint`` (MCS coordinates) to every open sim camera; returns how many got it."""
    cams = open_cameras()
    for cam in cams:
        cam.set_hint(hint)
    return len(cams)


def open_cameras() -> list[SimCamera]:
    with _open_lock:
        return list(_open_cameras)


def _parse_distortion(text: str) -> np.ndarray:
    if not text.strip():
        return np.zeros(5)
    try:
        vals = [float(x) for x in text.replace(",", " ").split()]
    except ValueError:
        raise ConfigError(
            f"sim camera: distortion must be numbers 'k1,k2,p1,p2[,k3]', got {text!r}"
        ) from None
    if len(vals) not in (4, 5, 8):
        raise ConfigError(
            f"sim camera: distortion needs 4, 5 or 8 OpenCV coefficients, got {len(vals)}"
        )
    return np.array(vals)


class SimCamera:
    """Simulated handheld camera (``Camera`` protocol, ``live = False``).

    Options (the config schema): ``scene`` built-in name or TOML path; ``trajectory``
    traditional | random | guided | scripted (``path``: waypoint file for scripted);
    ``frames`` (0 = the whole trajectory; required > 0 … or endless for guided); ``fps``
    (0 = the trajectory's own rate); ``width``/``height`` (px); ``hfov_deg`` horizontal
    field of view; ``distortion`` OpenCV coefficients "k1,k2,p1,p2[,k3]" (empty = none);
    ``seed``; effects ``motion_blur``, ``exposure_s``, ``defocus_px``, ``noise``,
    ``auto_exposure``, ``exposure_bias_ev``, ``jpeg_quality`` (0 = off); ``render_clean``
    adds the marker-free view to the truth; ``speed_mps`` (0 = trajectory default);
    ``rig``: the rig to print instead of the scene's primary rig, at the same place — a rig
    file or a built-in name ``aruco`` | ``apriltag`` | ``artoolkit`` (that tracker family's
    default Nestmarker, :func:`plugins.sim.scene.builtin_rigs`); empty = the session's rig
    (``ctx.rig``, from ``watchpose collect --rig FILE``) if it has one, else the scene's own.
    ``reference_clicks`` makes the camera click the object's reference points itself in
    ``watchpose calibrate-object`` (set by ``--from-sim``; the
    :class:`edge.host.interfaces.ReferencePointSource` methods below), with
    ``click_noise_px`` of Gaussian noise per axis (:mod:`plugins.sim.reference_points`).
    ``rush_prob`` (guided only): the share of the operator's moves made in a hurry
    (:class:`plugins.sim.trajectory.GuidedOperator`), 0 = never. ``isp_noise_factor``: the
    share (σ) of the raw sensor noise left in the delivered frames
    (:class:`plugins.sim.effects.EffectSettings`; 0.2 measured on real webcam frames).
    """

    live = False
    object_frame_points = SIM_FRAME_POINTS
    truth_name = "the simulator's truth"

    def __init__(
        self,
        ctx: Any,
        scene: str = "pump-room",
        trajectory: str = "traditional",
        path: str = "",
        frames: int = 0,
        fps: float = 0.0,
        width: int = 1024,
        height: int = 768,
        hfov_deg: float = DEFAULT_HFOV_DEG,
        distortion: str = "",
        seed: int = 0,
        motion_blur: bool = True,
        exposure_s: float = 1.0 / 120.0,
        defocus_px: float = 0.0,
        noise: bool = True,
        auto_exposure: bool = True,
        exposure_bias_ev: float = 0.0,
        jpeg_quality: int = 0,
        render_clean: bool = False,
        speed_mps: float = 0.0,
        rig: str = "",
        hint_lag_frames: int = 3,
        reference_clicks: bool = False,
        click_noise_px: float = 0.3,
        rush_prob: float = 0.0,
        isp_noise_factor: float = 1.0,
    ) -> None:
        if width < 16 or height < 16:
            raise ConfigError(f"sim camera: width and height must be ≥ 16 px, got {width}×{height}")
        if not 10.0 <= hfov_deg <= 150.0:
            raise ConfigError(f"sim camera: hfov_deg must be within 10–150°, got {hfov_deg}")
        if hint_lag_frames == 1 or hint_lag_frames < 0:
            raise ConfigError(
                "sim camera: hint_lag_frames must be 0 (the latest hint) or ≥ 2 (frames "
                f"between the frame a hint comes from and the one it acts on), got {hint_lag_frames}"
            )
        if frames < 0:
            raise ConfigError(
                f"sim camera: frames must be ≥ 0 (0 = whole trajectory), got {frames}"
            )
        if fps < 0 or speed_mps < 0:
            raise ConfigError("sim camera: fps and speed_mps must be ≥ 0 (0 = default)")
        self.ctx = ctx
        self.scene_name = scene
        self.trajectory_kind = trajectory
        self.path = path
        self.frames = int(frames)
        self.fps = float(fps)
        self.seed = int(seed)
        self.render_clean = bool(render_clean)
        self.speed_mps = float(speed_mps)
        if not 0.0 <= rush_prob <= 1.0:
            raise ConfigError(f"sim camera: rush_prob must be in [0, 1], got {rush_prob}")
        if rush_prob > 0 and trajectory != "guided":
            raise ConfigError(
                f"sim camera: rush_prob is an option of the guided operator, not of {trajectory!r}"
            )
        self.rush_prob = float(rush_prob)
        self.print_rig: Rig | None = load_rig(rig) if rig.strip() else getattr(ctx, "rig", None)
        if click_noise_px < 0:
            raise ConfigError(f"sim camera: click_noise_px must be ≥ 0, got {click_noise_px}")
        self.clicks_reference_points = bool(reference_clicks)
        self._clicker = ReferenceClicker(click_noise_px, seed=self.seed)
        self.settings = effects.EffectSettings(
            motion_blur=motion_blur,
            exposure_s=float(exposure_s),
            defocus_px=float(defocus_px),
            noise=noise,
            auto_exposure=auto_exposure,
            exposure_bias_ev=float(exposure_bias_ev),
            jpeg_quality=int(jpeg_quality),
            isp_noise_factor=float(isp_noise_factor),
        )
        base = Intrinsics.from_fov(width, height, hfov_deg)
        self.intrinsics = Intrinsics(K=base.K, dist=_parse_distortion(distortion), size=base.size)
        self.scene: Scene | None = None
        self._scene_ready = False  # the print rig is in the scene
        self.trajectory: Any = None
        self.model: SceneModel | None = None
        self.renderer: Renderer | None = None
        self.hints = HintPacer(hint_lag_frames)
        self._index = 0
        self._rendering = 0  # index of the frame read() is drawing
        self._times: np.ndarray | None = None
        self._ae: effects.AutoExposure | None = None
        self._opened = False
        self._mid_view: Any = None
        self._noise_bank: effects.NoiseBank | None = None

    @classmethod
    def with_scene(
        cls, ctx: Any, scene: Scene, trajectory_obj: Any | None = None, **options: Any
    ) -> SimCamera:
        """A camera on an in-memory :class:`Scene` and optionally a ready trajectory
        object (``Trajectory`` protocol); without one, ``options["trajectory"]`` names the
        kind to build for the scene."""
        cam = cls(ctx, **options)
        cam.scene = scene
        cam.trajectory = trajectory_obj
        return cam

    # -- hints (guided operator) --------------------------------------------------------

    def set_hint(self, hint: NavigationHint | None) -> None:
        """A navigation hint (MCS) from the frame being processed; thread-safe (hooks fire
        on the processing thread)."""
        self.hints.publish(hint)

    def current_hint(self) -> NavigationHint | None:
        """The hint the guided operator acts on while the current frame is rendered: with
        ``hint_lag_frames`` ≥ 2 in a session, the newest one from ``hint_lag_frames``
        frames before (:mod:`plugins.sim.hint_pacing`); else the latest."""
        return self.hints.hint_for(self._rendering)

    # -- Camera protocol ---------------------------------------------------------------

    def _load_scene(self) -> Scene:
        """The scene (loaded once, unless given), with the rig to print in place of its
        primary one."""
        if not self._scene_ready:
            scene = self.scene if self.scene is not None else Scene.load(self.scene_name)
            self.scene = scene.with_primary_rig(self.print_rig) if self.print_rig else scene
            self._scene_ready = True
        assert self.scene is not None
        return self.scene

    @property
    def preferred_tracker(self) -> str:
        """The tracker for the rig this camera prints (``KnowsItsMarker``): with the
        session's rig (``--rig``) the built-in rig of the same marker families, else the
        built-in rig it equals (each tracker family's default Nestmarker, named like its
        tracker); "" for any other rig (a scene with its own marker: name the tracker and
        give ``--rig``)."""
        rig = self._load_scene().primary.rig
        from_session = self.print_rig is not None and self.print_rig is getattr(
            self.ctx, "rig", None
        )
        families = {e.family.split(":", 1)[0] for e in rig.elements}
        for name, path in builtin_rigs().items():
            builtin = Rig.load(path)
            if from_session:
                if families <= {e.family.split(":", 1)[0] for e in builtin.elements}:
                    return name
            elif builtin.to_dict() == rig.to_dict():
                return name
        return ""

    def open(self) -> Intrinsics:
        if self._opened:
            return self.intrinsics
        scene = self._load_scene()
        if self.trajectory is None:
            from plugins.sim.trajectory import make_trajectory

            kw: dict[str, Any] = {}
            if self.fps > 0:
                kw["fps"] = self.fps
            if self.path:
                kw["path"] = self.path
            elif self.trajectory_kind == "scripted":
                raise ConfigError("sim camera: trajectory 'scripted' needs path = <waypoint file>")
            if self.rush_prob > 0:
                kw["rush_prob"] = self.rush_prob
            self.trajectory = make_trajectory(
                self.trajectory_kind,
                scene.layout(),
                seed=self.seed,
                speed_mps=self.speed_mps or None,
                hint_source=self.current_hint,
                **kw,
            )
        host = getattr(self.ctx, "host", None)
        if host is None:
            raise ConfigError("sim camera: needs a plugin host (ctx.host) for marker artwork")
        self.model = SceneModel.build(scene, host)
        self.renderer = Renderer(self.model, self.intrinsics)
        duration = float(getattr(self.trajectory, "duration_s", math.inf))
        if self.frames > 0 or math.isfinite(duration):
            self._times = np.asarray(
                self.trajectory.frame_times(self.frames or None), dtype=np.float64
            )
        else:
            self._times = None  # endless (guided without a frame count)
        self._index = 0
        self._ae = effects.AutoExposure(self.settings)
        self._opened = True
        with _open_lock:
            _open_cameras.add(self)
        return self.intrinsics

    def frame_count(self) -> int | None:
        """Frames this camera will deliver (None = endless)."""
        return None if self._times is None else len(self._times)

    def _time(self, k: int) -> float | None:
        if self._times is not None:
            return float(self._times[k]) if k < len(self._times) else None
        fps = float(getattr(self.trajectory, "fps", 30.0)) or 30.0
        return k / fps

    def read(self) -> Frame | None:
        if not self._opened:
            raise CameraError("sim camera: read() before open()")
        self._rendering = self._index
        t = self._time(self._index)
        if t is None:
            return None
        k = self._index
        self._index += 1
        image, clean, info = self.render_frame(t, k)
        truth = self.truth(t, view=self._mid_view)
        truth["exposure"] = info
        if clean is not None:
            truth["clean_image"] = clean
        from plugins.sim.trajectory import t_ns_of

        return Frame(
            image=image,
            t_ns=t_ns_of(t),
            intrinsics=self.intrinsics,
            source="sim",
            index=k,
            exposure_s=self.settings.exposure_s,
            truth=truth,
        )

    def close(self) -> None:
        self.hints.stop()
        with _open_lock:
            _open_cameras.discard(self)
        self._opened = False

    # -- ReferencePointSource (calibrate-object --from-sim) -------------------------------

    def marker_pose_truth(self, frame: Frame) -> tuple[np.ndarray, np.ndarray] | None:
        """The true ``T_cam←MCS`` of the scene's first rig in ``frame`` (metres)."""
        return self._clicker.marker_pose(frame)

    def click_reference_points(self, frame: Frame) -> dict[str, tuple[float, float]] | None:
        """The reference points a person would click in ``frame`` (pixels by name), or
        None to pass it over; see :class:`plugins.sim.reference_points.ReferenceClicker`."""
        return self._clicker.click(frame)

    def object_frame_truth(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The true ``T_MCS←object`` (metres), known once a frame was clicked."""
        return self._clicker.object_frame()

    # -- rendering ---------------------------------------------------------------------

    def render_frame(
        self, t: float, index: int
    ) -> tuple[np.ndarray, np.ndarray | None, dict[str, Any]]:
        """The frame at trajectory time ``t`` with every enabled effect; the clean twin if
        ``render_clean``. Deterministic in ``(seed, index, t)``."""
        s = self.settings
        assert self.renderer is not None and self.scene is not None
        if getattr(self.trajectory, "static_views", False) or not s.motion_blur:
            n = 1
        else:
            motion = effects.image_motion_px(
                self.trajectory.pose,
                self.intrinsics.K,
                self.intrinsics.size,
                t - 0.5 * s.exposure_s,
                t + 0.5 * s.exposure_s,
                anchors_world=[self.scene.reference_m, self.scene.primary.t_world_mcs],
            )
            n = effects.subframe_count(motion, s)
        times = effects.subexposure_times(t, s.exposure_s, n)
        poses = [self.trajectory.pose(float(ti)) for ti in times]
        rng = np.random.default_rng([self.seed, index])
        z = None
        if s.noise:
            if self._noise_bank is None:
                w, h = self.intrinsics.size
                self._noise_bank = effects.NoiseBank(self.seed, (h, w, 3))
            z = self._noise_bank.field(rng)
        img, gain = self._develop(poses, z, clean=False, t=t, meter=True)
        clean = None
        if self.render_clean:
            clean, _ = self._develop(poses, z, clean=True, t=t, meter=False, gain=gain)
        return img, clean, {"exposure_s": s.exposure_s, "gain": gain, "subframes": n}

    def _develop(
        self,
        poses: list[tuple[np.ndarray, np.ndarray]],
        z: np.ndarray | None,
        *,
        clean: bool,
        t: float,
        meter: bool,
        gain: float | None = None,
    ) -> tuple[np.ndarray, float]:
        s = self.settings
        assert self.renderer is not None and self._ae is not None
        outs = [self.renderer.render(R, C, clean=clean) for R, C in poses]
        if not clean:  # odd count: the middle sub-exposure is the mid-exposure view
            self._mid_view = outs[len(outs) // 2]
        views = [o.image for o in outs]
        simple = (
            len(views) == 1
            and s.defocus_px <= 0.25
            and z is None
            and not s.auto_exposure
            and s.exposure_bias_ev == 0.0
        )
        if simple:
            return effects.jpeg(views[0], s.jpeg_quality), 1.0
        img = effects.average(views) if len(views) > 1 else views[0].astype(np.float32)
        img = effects.defocus(img, s.defocus_px)
        if gain is None:
            gain = self._ae.update(img, t) if meter else 1.0
        img = effects.apply_gain(img, gain)
        if z is not None:
            img = effects.sensor_noise(img, z, s)
        return effects.jpeg(effects.to_uint8(img), s.jpeg_quality), float(gain)

    # -- ground truth ------------------------------------------------------------------

    def truth(self, t: float, view: Any = None) -> dict[str, Any]:
        """Ground truth at trajectory time ``t`` (mid exposure); keys in the module doc.
        ``view`` is the sharp :class:`RenderOutput` at ``t`` if already rendered."""
        assert self.renderer is not None and self.scene is not None and self.model is not None
        R_wc, C = self.trajectory.pose(t)
        R_cw, t_cw = geometry.invert(R_wc, C)
        if view is None:
            view = self.renderer.render(R_wc, C)  # sharp view for the occlusion test
        w, h = self.intrinsics.size
        out: dict[str, Any] = {
            "t_s": float(t),
            "camera_world": {"R": R_wc.copy(), "position_m": np.asarray(C, float).copy()},
        }
        T_wo = self.scene.T_world_object
        Ro, to = geometry.compose(R_cw, t_cw, T_wo[:3, :3], T_wo[:3, 3])
        out["T_cam_object"] = {"R": Ro, "t": to}
        rigs = {}
        for pl in self.scene.rigs:
            Rr, tr = geometry.compose(R_cw, t_cw, pl.R_world_mcs, pl.t_world_mcs)
            rigs[pl.rig.name] = {
                "R": Rr,
                "t": tr,
                "camera_pose_mcs": CameraPose.from_cam_marker(Rr, tr).as_vector("m"),
            }
        out["rigs"] = rigs
        g = (np.arange(7) + 0.5) / 7 - 0.5
        gx, gy = np.meshgrid(g, g)
        elements = {}
        for el in self.model.elements:
            Re, te = geometry.compose(R_cw, t_cw, el.R_world, el.t_world)
            corners_cam = square_corners(el.element.size_m) @ Re.T + te
            in_front = corners_cam[:, 2] > self.renderer.near_m
            px = self.renderer.project(corners_cam) if np.all(in_front) else np.full((4, 2), np.nan)
            inside = (
                np.all(in_front)
                & (px[:, 0] >= -0.5)
                & (px[:, 0] <= w - 0.5)
                & (px[:, 1] >= -0.5)
                & (px[:, 1] <= h - 0.5)
            )
            unocc = self.renderer.unoccluded(view, corners_cam, el.face_index, R_cw, t_cw)
            corner_vis = inside & unocc
            s = el.element.size_m
            grid = np.stack([gx.ravel() * s, gy.ravel() * s, np.zeros(gx.size)], axis=1)
            grid_cam = grid @ Re.T + te
            g_front = grid_cam[:, 2] > self.renderer.near_m
            g_ok = np.zeros(len(grid), bool)
            if np.any(g_front):
                gpx = np.full((len(grid), 2), np.nan)
                gpx[g_front] = self.renderer.project(grid_cam[g_front])
                g_in = g_front & (gpx[:, 0] >= -0.5) & (gpx[:, 0] <= w - 0.5)
                g_in &= (gpx[:, 1] >= -0.5) & (gpx[:, 1] <= h - 0.5)
                g_ok = g_in & self.renderer.unoccluded(view, grid_cam, el.face_index, R_cw, t_cw)
            in_view = bool(np.all(inside))
            elements[el.key] = {
                "rig": el.rig,
                "element": el.element.name,
                "family": el.element.family,
                "id": el.element.marker_id,
                "size_m": el.element.size_m,
                "R": Re,
                "t": te,
                "corners_px": px,
                "corners_visible": corner_vis,
                "in_view": in_view,
                "visible": bool(in_view and np.all(corner_vis)),
                "visible_fraction": float(np.mean(g_ok)),
            }
        out["elements"] = elements
        return out


def truth_to_json(truth: dict[str, Any]) -> dict[str, Any]:
    """A JSON-ready copy of ``Frame.truth`` (arrays → lists; the clean image dropped)."""

    def conv(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items() if k != "clean_image"}
        if isinstance(v, np.ndarray):
            return (
                [conv(x) for x in v]
                if v.ndim > 1
                else [
                    None if (isinstance(x, float) and not math.isfinite(x)) else x
                    for x in v.tolist()
                ]
            )
        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, list | tuple):
            return [conv(x) for x in v]
        return v

    return cast("dict[str, Any]", conv(truth))
