"""The ``sim-imu`` motion source: the simulated IMU of a scene + trajectory, in-process.

Importing this module has no side effects; ``plugins/sim/__init__.py`` re-exports
:func:`watchpose_register_motion_sources`.

Config (``[motion_source.sim-imu]``), the factory's keywords::

    scene = "pump-room"        # built-in scene name or TOML path (plugins.sim.scene)
    trajectory = "traditional" # traditional | random | guided | scripted
    path = ""                  # waypoint file (TOML/JSON) for trajectory = "scripted"
    seed = 0                   # same seed as the sim camera ⇒ the same trajectory
    rate_hz = 200.0
    duration_s = 0.0           # 0: the trajectory's own duration (required for guided)
    realtime = false           # true: pace samples to the wall clock
    gyro_noise_density = 1.75e-4   # rad/s/√Hz     (0 with the next five: a perfect IMU)
    accel_noise_density = 2.9e-3   # m/s²/√Hz
    gyro_bias_sigma = 0.0087       # rad/s
    accel_bias_sigma = 0.05        # m/s²
    gyro_bias_walk = 1e-5          # rad/s/√s
    accel_bias_walk = 1e-4         # m/s²/√s

Samples are :class:`edge.types.ImuSample` in the camera frame, stamped on the trajectory
clock (``t_ns = t_ns_of(k / rate_hz)``), the clock of the sim camera's frames. A camera
that already owns a trajectory (the guided operator follows live hints, so a second copy
would diverge) should share it: :meth:`SimImuSource.from_trajectory`; and pace it with
:meth:`SimImuSource.follow` (the sim camera is not live), else a reader thread runs the
IMU far ahead of the frames.

In a session (``session.motion_source = "sim-imu"``) the loop puts the camera on the
plugin context before building the motion source. When that camera is the ``sim``
camera, the factory pairs with it: :meth:`SimImuSource.open` takes the camera's own
trajectory object (built when the camera opened), so ``scene``, ``trajectory``, ``path``
and ``duration_s`` are then not used (an open-ended guided camera gives an open-ended
IMU); ``seed`` still seeds the IMU noise. The loop paces it to the frames with
:meth:`SimImuSource.follow`.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, cast

from edge import (
    ConfigError,
    ImuSample,
    MotionSourceError,
    PluginContext,
    Registration,
    Subcommands,
    hookimpl,
)
from plugins.sim.imu import ImuNoise, SimImu
from plugins.sim.trajectory import TRAJECTORY_KINDS, Trajectory, make_trajectory

if TYPE_CHECKING:
    from plugins.sim.trajectory import SceneLayout


class SimImuSource:
    """:class:`edge.host.interfaces.MotionSource` over :class:`plugins.sim.imu.SimImu`."""

    def __init__(
        self,
        ctx: PluginContext | None = None,
        *,
        scene: str = "pump-room",
        trajectory: str = "traditional",
        path: str = "",
        seed: int = 0,
        rate_hz: float = 200.0,
        duration_s: float = 0.0,
        realtime: bool = False,
        gyro_noise_density: float = 1.75e-4,
        accel_noise_density: float = 2.9e-3,
        gyro_bias_sigma: float = 0.0087,
        accel_bias_sigma: float = 0.05,
        gyro_bias_walk: float = 1e-5,
        accel_bias_walk: float = 1e-4,
    ) -> None:
        if trajectory not in TRAJECTORY_KINDS:
            raise ConfigError(
                f"motion_source.sim-imu.trajectory: {trajectory!r} is not one of "
                + ", ".join(TRAJECTORY_KINDS)
            )
        if duration_s < 0:
            raise ConfigError(f"motion_source.sim-imu.duration_s must be ≥ 0, got {duration_s}")
        if not rate_hz > 0:
            raise ConfigError(f"motion_source.sim-imu.rate_hz must be > 0, got {rate_hz}")
        self.scene_name = scene
        self.kind = trajectory
        self.path = path
        self.seed = seed
        self.rate_hz = rate_hz
        self.duration_s = duration_s
        self.realtime = realtime
        self.noise = ImuNoise(
            gyro_noise_density=gyro_noise_density,
            accel_noise_density=accel_noise_density,
            gyro_bias_sigma=gyro_bias_sigma,
            accel_bias_sigma=accel_bias_sigma,
            gyro_bias_walk=gyro_bias_walk,
            accel_bias_walk=accel_bias_walk,
        )
        self.trajectory: Trajectory | None = None
        self.imu: SimImu | None = None
        self._it: Iterator[ImuSample] | None = None
        self._t0_wall: float | None = None
        self._pending: ImuSample | None = None
        self._clock: Callable[[], int | None] | None = None
        self._lead_ns = 0
        self.paired_camera: Any = _sim_camera_of(ctx)

    @classmethod
    def from_trajectory(
        cls,
        trajectory: Trajectory,
        *,
        seed: int = 0,
        rate_hz: float = 200.0,
        noise: ImuNoise | None = None,
        duration_s: float = 0.0,
        realtime: bool = False,
    ) -> SimImuSource:
        """A source over an existing trajectory (shared with a sim camera)."""
        src = cls(None, seed=seed, rate_hz=rate_hz, duration_s=duration_s, realtime=realtime)
        if noise is not None:
            src.noise = noise
        src.trajectory = trajectory
        return src

    def follow(self, clock: Callable[[], int | None], lead_s: float = 0.05) -> None:
        """Pace the stream to another source's clock (the sim camera renders slower or
        faster than real time): :meth:`read` releases a sample only once
        ``sample.t_ns <= clock() + lead_s``; ``clock()`` returning None holds everything."""
        self._clock = clock
        self._lead_ns = round(lead_s * 1e9)

    def _due(self, sample: ImuSample, timeout_s: float) -> bool:
        if self._clock is None:
            return True
        deadline = time.monotonic() + timeout_s
        while True:
            now = self._clock()
            if now is not None and sample.t_ns <= now + self._lead_ns:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(min(0.002, max(0.0, deadline - time.monotonic())))

    def _build_trajectory(self) -> Trajectory:
        if self.kind == "scripted":
            if not self.path:
                raise ConfigError("motion_source.sim-imu: trajectory 'scripted' needs path = FILE")
            layout = None
            if self.scene_name:
                layout = self._layout()
            return cast(
                "Trajectory", make_trajectory("scripted", layout, seed=self.seed, path=self.path)
            )
        return cast("Trajectory", make_trajectory(self.kind, self._layout(), seed=self.seed))

    def _layout(self) -> SceneLayout:
        from plugins.sim.scene import Scene  # the render engineer's scene loader

        return Scene.load(self.scene_name).layout()

    def open(self) -> None:
        """Build (or take the paired sim camera's) trajectory and start the sample stream.
        A paired camera must be opened first (its trajectory is built then)."""
        cam = self.paired_camera
        if self.trajectory is None and cam is not None:
            if cam.trajectory is None:
                raise ConfigError(
                    "motion_source.sim-imu: paired with the sim camera, which is not open yet "
                    "(open the camera before the motion source)"
                )
            self.trajectory = cam.trajectory
            self.kind = getattr(cam, "trajectory_kind", self.kind)
        if self.trajectory is None:
            self.trajectory = self._build_trajectory()
        end = self.duration_s or self.trajectory.duration_s
        if not math.isfinite(end) and cam is not None:
            end = math.inf  # paced by the camera's frames, ends with the session
        elif not math.isfinite(end):
            raise ConfigError(
                f"motion_source.sim-imu: trajectory {self.kind!r} is open-ended; set duration_s"
            )
        self.imu = SimImu(self.trajectory, rate_hz=self.rate_hz, noise=self.noise, seed=self.seed)
        self._it = self.imu.samples(0.0, end)
        self._t0_wall = time.monotonic()

    def read(self, timeout_s: float = 0.1) -> ImuSample | None:
        """The next sample; ``None`` at the end of the trajectory. With ``realtime`` it waits
        until the sample's time has come on the wall clock (at most ``timeout_s``; ``None``
        if it has not come by then)."""
        if self._it is None:
            raise ConfigError("sim-imu: read() before open()")
        nxt = self._pending
        if nxt is None:
            nxt = next(self._it, None)
            if nxt is None:
                return None
        if not self._due(nxt, timeout_s):
            self._pending = nxt
            return None
        if self.realtime:
            assert self._t0_wall is not None
            wait = self._t0_wall + nxt.t_ns * 1e-9 - time.monotonic()
            if wait > timeout_s:
                time.sleep(max(0.0, timeout_s))
                self._pending = nxt
                return None
            if wait > 0:
                time.sleep(wait)
        self._pending = None
        return nxt

    def close(self) -> None:
        self._it = None


def _sim_camera_of(ctx: PluginContext | None) -> Any:
    """The session's camera when it is the ``sim`` camera (``ctx.camera``), else None."""
    cam = getattr(ctx, "camera", None) if ctx is not None else None
    if cam is None:
        return None
    from plugins.sim.camera import SimCamera

    return cam if isinstance(cam, SimCamera) else None


def stream_to_pty(
    source: SimImuSource,
    *,
    protocol: str = "wt901",
    baudrate: int = 230400,
    mount: str = "z,-x,-y",
    with_time: bool = True,
    speed: float = 1.0,
    on_port: Callable[[str], None] = print,
    stop: threading.Event | None = None,
) -> int:
    """Play ``source``'s simulated IMU as a device of ``protocol`` (``wt901``,
    ``simplebgc`` or ``wpimu``: :func:`firmware_bridge.emulators.device_on_pty`) on a new
    pseudo-terminal, in real time (``speed`` × wall clock). ``on_port`` is told the
    device path (what a reader opens, e.g. ``[motion_source.wt901] port``). Returns the
    number of samples written; ends with the trajectory (``duration_s``) or when ``stop``
    is set."""
    from firmware_bridge.codec import parse_mount
    from firmware_bridge.emulators import device_on_pty
    from firmware_bridge.pty_pair import PtyPair

    parse_mount(mount)  # a bad mount fails before the scene is loaded
    if baudrate <= 0:
        raise ConfigError(f"--baud must be > 0, got {baudrate}")
    source.open()
    assert source.trajectory is not None and source._it is not None
    traj = source.trajectory
    stop = stop or threading.Event()
    with PtyPair() as pty:
        device = device_on_pty(
            protocol,
            pty,
            source._it,
            rate_hz=source.rate_hz,
            mount=mount,
            attitude=lambda t_ns: traj.pose(t_ns * 1e-9)[0],
            baudrate=baudrate,
            realtime=True,
            speed=speed,
            with_time=with_time,
        )
        on_port(pty.port)
        device.start()
        try:
            while not device.join(0.1):
                if stop.is_set():
                    break
            pty.drain(1.0)  # let a connected reader take the last bytes before closing
        finally:
            device.stop()
            source.close()
        if device.error is not None:
            raise MotionSourceError(f"simulated {protocol} on {pty.port}: {device.error}")
        return cast("int", device.samples_written)


def register_imu_command(sim_subparsers: Subcommands) -> None:
    """Add ``watchpose sim imu-pty`` to the ``sim`` command's sub-parsers."""
    p = sim_subparsers.add_parser(
        "imu-pty",
        help="play the simulated IMU as a serial device (WT901, SimpleBGC, wpimu) on a pty",
        description="Creates a pseudo-terminal, prints its device path and streams the "
        "simulated IMU of SCENE + TRAJECTORY on it in real time as the chosen device would: "
        "WT901 packets (0x50 time, 0x51 acceleration, 0x52 angular rate, 0x53 angle), a "
        "SimpleBGC controller's real-time data once the reader asks for the stream, or the "
        "wpimu firmware's frames. Read it with '--motion-source wt901|simplebgc|wpimu' and "
        "port = the printed path.",
    )
    p.add_argument("--scene", default="pump-room", help="built-in scene or TOML path")
    p.add_argument("--trajectory", default="traditional", help=" | ".join(TRAJECTORY_KINDS))
    p.add_argument("--path", default="", help="waypoint file for --trajectory scripted")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=200.0, help="samples per second (200)")
    p.add_argument(
        "--protocol",
        default="wt901",
        choices=["wt901", "simplebgc", "wpimu"],
        help="the device to play: WitMotion WT901, a SimpleBGC gimbal controller (waits for "
        "the reader's stream request) or the project's wpimu board (its firmware on a "
        "simulated MPU-6050)",
    )
    p.add_argument("--baud", type=int, default=230400, help="nominal baud rate (default 230400)")
    p.add_argument("--mount", default="z,-x,-y", help="camera axis of device x,y,z")
    p.add_argument("--duration", type=float, default=0.0, help="seconds (0 = trajectory's)")
    p.add_argument("--perfect", action="store_true", help="no noise, no bias")
    p.set_defaults(func=_run_imu_pty)


def _run_imu_pty(args: argparse.Namespace) -> int:
    noise: dict[str, Any] = {k: 0.0 for k in _NOISE_KEYS} if args.perfect else {}
    src = SimImuSource(
        None,
        scene=args.scene,
        trajectory=args.trajectory,
        path=args.path,
        seed=args.seed,
        rate_hz=args.rate,
        duration_s=args.duration,
        **noise,
    )

    def announce(port: str) -> None:
        print(port, flush=True)

    try:
        n = stream_to_pty(
            src, protocol=args.protocol, baudrate=args.baud, mount=args.mount, on_port=announce
        )
    except KeyboardInterrupt:
        return 130
    print(f"wrote {n} samples", file=sys.stderr)
    return 0


_NOISE_KEYS = (
    "gyro_noise_density",
    "accel_noise_density",
    "gyro_bias_sigma",
    "accel_bias_sigma",
    "gyro_bias_walk",
    "accel_bias_walk",
)


@hookimpl
def watchpose_register_motion_sources() -> list[Registration]:
    return [
        Registration(
            "sim-imu",
            SimImuSource,
            "simulated IMU (gyro + accelerometer, bias, noise) of a sim scene + trajectory",
        )
    ]
