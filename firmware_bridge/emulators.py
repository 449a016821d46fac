"""Devices played in software, for the tests and ``watchpose sim imu-pty``: they write to a
:class:`firmware_bridge.pty_pair.PtyPair` what the real device would write to its cable.

* :class:`Mpu6050Model` — the MPU-6050's registers as the wpimu firmware uses them: reset
  values (asleep, WHO_AM_I 0x68), rate and range registers, DATA_RDY in INT_STATUS
  (cleared on read), the 14 big-endian data registers latched from an IMU sample stream,
  scaled with the configured ranges and saturated like the chip. Addressed over a
  ``machine.I2C``-like interface (``readfrom_mem``, ``writeto_mem``).
* :class:`SimClock` — MicroPython's ``time`` for the firmware (``ticks_us`` wrapping at
  2³⁰ like the ports do, ``ticks_diff``, ``sleep_us``) on simulated time, optionally with
  a clock offset and drift against the sample stream's clock, paced to the wall clock or
  to another clock (a session's frames).
* :class:`WpImuBoard` — the real firmware file ``firmware/wpimu_fw.py`` run under CPython
  against the register model, its output on a pty.
* :class:`SimpleBgcEmulator` — a SimpleBGC controller: waits for the host's
  ``CMD_DATA_STREAM_INTERVAL``, confirms it and streams the requested real-time data.
"""

from __future__ import annotations

import errno
import importlib.util
import struct
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from types import ModuleType
from typing import Any, Self

import numpy as np

from edge import ImuSample
from firmware_bridge import simplebgc as bgc
from firmware_bridge.codec import DEFAULT_MOUNT, parse_mount
from firmware_bridge.firmware import FIRMWARE_DIR
from firmware_bridge.pty_pair import PtyPair
from firmware_bridge.wpimu import ACCEL_LSB_PER_G, G_MPS2, GYRO_LSB_PER_DPS

TICKS_PERIOD = 1 << 30


class EndOfStream(Exception):
    """The emulated device has no more samples (the firmware loop ends)."""


def load_firmware() -> ModuleType:
    """``firmware/wpimu_fw.py`` as a module (the file that is compiled for the board)."""
    spec = importlib.util.spec_from_file_location("wpimu_fw", FIRMWARE_DIR / "wpimu_fw.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class SimClock:
    """Simulated time for the firmware. ``now_s`` is the sample stream's time; the device
    clock reads ``(now_s + offset_s) · (1 + drift_ppm · 1e-6)``. ``sleep_us`` advances
    simulated time; with ``realtime`` it also sleeps on the wall clock (÷ ``speed``);
    with ``gate`` it first waits until ``gate(now_ns)`` is True (pacing to frames)."""

    def __init__(
        self,
        start_s: float = 0.0,
        offset_s: float = 0.0,
        drift_ppm: float = 0.0,
        realtime: bool = False,
        speed: float = 1.0,
        gate: Callable[[int], bool] | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.now_s = start_s
        self.offset_s = offset_s
        self.drift = drift_ppm * 1e-6
        self.realtime = realtime
        self.speed = speed
        self.gate = gate
        self.stop = stop or threading.Event()
        self._wall0 = time.monotonic()
        self._sim0 = start_s

    def device_s(self, t_s: float) -> float:
        return (t_s + self.offset_s) * (1.0 + self.drift)

    def ticks_us(self) -> int:
        return int(self.device_s(self.now_s) * 1e6) % TICKS_PERIOD

    @staticmethod
    def ticks_diff(a: int, b: int) -> int:
        half = TICKS_PERIOD // 2
        return ((a - b + half) % TICKS_PERIOD) - half

    def sleep_us(self, us: int) -> None:
        if self.stop.is_set():
            raise EndOfStream
        if self.gate is not None:
            while not self.gate(round(self.now_s * 1e9)):
                if self.stop.wait(0.002):
                    raise EndOfStream
        self.now_s += us * 1e-6
        if self.realtime:
            due = self._wall0 + (self.now_s - self._sim0) / self.speed
            wait = due - time.monotonic()
            if wait > 0 and self.stop.wait(wait):
                raise EndOfStream


class Mpu6050Model:
    """The chip's registers over an I2C-like interface, fed by ``samples`` (camera frame,
    mapped to chip axes with ``R_cam_dev``) on ``clock``'s simulated time."""

    ADDR = 0x68

    def __init__(
        self,
        samples: Iterable[ImuSample],
        clock: SimClock,
        R_cam_dev: np.ndarray | None = None,
        temperature_c: float = 25.0,
    ) -> None:
        self.regs = bytearray(128)
        self.regs[0x6B] = 0x40  # PWR_MGMT_1 reset value: SLEEP
        self.regs[0x75] = 0x68  # WHO_AM_I
        self._it: Iterator[ImuSample] = iter(samples)
        self._next: ImuSample | None = next(self._it, None)
        self.clock = clock
        self.R_dev_cam = (
            parse_mount(DEFAULT_MOUNT) if R_cam_dev is None else np.asarray(R_cam_dev)
        ).T
        self.temperature_c = temperature_c
        self.writes: list[tuple[int, int]] = []
        self.latched: list[ImuSample] = []
        self.saturated = 0
        self.exhausted = False

    @property
    def asleep(self) -> bool:
        return bool(self.regs[0x6B] & 0x40)

    @property
    def rate_hz(self) -> float:
        """Output data rate: gyro rate (1 kHz with the DLPF on, else 8 kHz) / (1 + SMPLRT_DIV)."""
        dlpf = self.regs[0x1A] & 0x07
        base = 1000.0 if 1 <= dlpf <= 6 else 8000.0
        return base / (1 + self.regs[0x19])

    def _check(self, addr: int) -> None:
        if addr != self.ADDR:
            raise OSError(errno.ENODEV, f"no I2C device at 0x{addr:02x}")

    def writeto_mem(self, addr: int, reg: int, buf: bytes) -> None:
        self._check(addr)
        for k, b in enumerate(bytes(buf)):
            r = reg + k
            if r == 0x75:
                continue  # read-only
            self.regs[r] = b
            self.writes.append((r, b))

    def _latch(self, s: ImuSample) -> None:
        fs = (self.regs[0x1B] >> 3) & 3
        afs = (self.regs[0x1C] >> 3) & 3
        g = np.degrees(self.R_dev_cam @ np.asarray(s.gyro, float)) * GYRO_LSB_PER_DPS[fs]
        a = self.R_dev_cam @ np.asarray(s.accel, float) / G_MPS2 * ACCEL_LSB_PER_G[afs]
        raw = []
        for v in (*a, (self.temperature_c - 36.53) * 340.0, *g):
            r = round(float(v))
            if r > 32767 or r < -32768:
                self.saturated += 1
                r = max(-32768, min(32767, r))
            raw.append(r)
        struct.pack_into(">7h", self.regs, 0x3B, *raw)
        self.latched.append(s)

    def _advance(self) -> None:
        """Latch every sample whose time has come; DATA_RDY when one did."""
        if self.asleep:
            return
        while self._next is not None and self._next.t_ns <= round(self.clock.now_s * 1e9):
            self._latch(self._next)
            self.regs[0x3A] |= 0x01
            self._next = next(self._it, None)
        if self._next is None:
            self.exhausted = True

    def readfrom_mem(self, addr: int, reg: int, n: int) -> bytes:
        self._check(addr)
        if reg == 0x3A:
            self._advance()
            if self.exhausted and not self.regs[0x3A] & 1:
                raise EndOfStream
            out = bytes(self.regs[reg : reg + n])
            self.regs[0x3A] &= ~0x01  # DATA_RDY_INT clears on read
            return out
        return bytes(self.regs[reg : reg + n])


class _PtyOut:
    def __init__(self, pty: PtyPair) -> None:
        self.pty = pty
        self.bytes = 0

    def write(self, data: bytes) -> int:
        n = self.pty.write(data)
        self.bytes += n
        return n


class _EmulatedDevice(ABC):
    """A device emulated on a thread that writes to a pty: :meth:`_serve` is its firmware;
    the stream's end (:class:`EndOfStream`) or a closed pty (unplugged) ends it quietly,
    any other failure is kept in :attr:`error` for the test to see."""

    clock: SimClock
    thread_name = "emulated-device"

    def __init__(self) -> None:
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)

    @abstractmethod
    def _serve(self) -> None:
        """The device's firmware: write to the pty until the samples end."""

    def _run(self) -> None:
        try:
            self._serve()
        except EndOfStream:
            pass
        except OSError as exc:  # the pty was closed under us (unplugged)
            if exc.errno not in (errno.EBADF, errno.EIO):
                self.error = exc
        except Exception as exc:
            self.error = exc

    def start(self) -> Self:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self.clock.stop.set()
        self._thread.join(timeout_s)

    def join(self, timeout_s: float | None = None) -> bool:
        self._thread.join(timeout_s)
        return not self._thread.is_alive()


class WpImuBoard(_EmulatedDevice):
    """The wpimu firmware (``firmware/wpimu_fw.py``) on a simulated Pico + MPU-6050,
    writing its frames to ``pty`` on a thread; ends with the sample stream or :meth:`stop`."""

    thread_name = "wpimu-board"

    def __init__(
        self,
        pty: PtyPair,
        samples: Iterable[ImuSample],
        clock: SimClock | None = None,
        R_cam_dev: np.ndarray | None = None,
        rate_hz: int = 200,
    ) -> None:
        self.pty = pty
        self.clock = clock or SimClock()
        self.chip = Mpu6050Model(samples, self.clock, R_cam_dev)
        self.out = _PtyOut(pty)
        self.fw = load_firmware().Firmware(
            self.chip, self.out, self.clock, board="sim-pico", rate_hz=rate_hz
        )
        super().__init__()

    def _serve(self) -> None:
        self.fw.run()

    @property
    def samples_written(self) -> int:
        return int(self.fw.samples)


class SimpleBgcEmulator(_EmulatedDevice):
    """A SimpleBGC controller on ``pty``: after the host's ``CMD_DATA_STREAM_INTERVAL`` it
    answers ``CMD_CONFIRM`` and streams REALTIME_DATA_CUSTOM (ms timestamps on its own
    clock: ``clock`` as in :class:`SimClock`) or REALTIME_DATA_4 for every sample."""

    thread_name = "simplebgc-emulator"

    def __init__(
        self,
        pty: PtyPair,
        samples: Iterable[ImuSample],
        R_cam_dev: np.ndarray | None = None,
        attitude: Callable[[int], tuple[float, float, float]] | None = None,
        clock: SimClock | None = None,
        command_timeout_s: float = 5.0,
    ) -> None:
        self.pty = pty
        self._samples = iter(samples)
        self.R_dev_cam = (
            parse_mount(DEFAULT_MOUNT) if R_cam_dev is None else np.asarray(R_cam_dev)
        ).T
        self.attitude = attitude
        self.clock = clock or SimClock()
        self.command_timeout_s = command_timeout_s
        self.commands: list[bgc.SbgcFrame] = []
        self.stream_cmd: int | None = None
        self.version = 2
        self.samples_written = 0
        super().__init__()

    def _wait_for_stream_request(self) -> bool:
        dec = bgc.SbgcDecoder()
        deadline = time.monotonic() + self.command_timeout_s
        while time.monotonic() < deadline and not self.clock.stop.is_set():
            for f in dec.feed(self.pty.read(0.05)):
                self.commands.append(f)
                if f.cmd == bgc.CMD_DATA_STREAM_INTERVAL and len(f.payload) >= 3:
                    self.stream_cmd = f.payload[0]
                    self.version = f.version
                    self.pty.write(bgc.frame(bgc.CMD_CONFIRM, bytes((f.cmd,)), f.version))
                    return True
        return False

    def _encode(self, s: ImuSample) -> bytes:
        gyro = bgc.to_counts(self.R_dev_cam @ np.asarray(s.gyro, float), bgc.GYRO_UNIT)
        acc = bgc.to_counts(self.R_dev_cam @ np.asarray(s.accel, float), bgc.ACC_UNIT)
        ang = (0, 0, 0)
        if self.attitude is not None:
            ang = bgc.to_counts(np.asarray(self.attitude(s.t_ns), float), bgc.ANGLE_UNIT)
        if self.stream_cmd == bgc.CMD_REALTIME_DATA_CUSTOM:
            ts = int(self.clock.device_s(s.t_ns * 1e-9) * 1000.0)
            payload = bgc.encode_realtime_custom(ts, ang, gyro, acc)
        else:
            payload = bgc.encode_realtime_4(ang, gyro, acc)
        return bgc.frame(self.stream_cmd or bgc.CMD_REALTIME_DATA_4, payload, self.version)

    def _serve(self) -> None:
        if not self._wait_for_stream_request():
            return
        for s in self._samples:
            target = s.t_ns * 1e-9
            if target > self.clock.now_s:
                self.clock.sleep_us(round((target - self.clock.now_s) * 1e6))
            self.pty.write(self._encode(s))
            self.samples_written += 1


PROTOCOLS = ("wt901", "simplebgc", "wpimu")


def device_on_pty(
    protocol: str,
    pty: PtyPair,
    samples: Iterable[ImuSample],
    *,
    rate_hz: float = 200.0,
    mount: str = DEFAULT_MOUNT,
    attitude: Callable[[int], np.ndarray] | None = None,
    baudrate: int = 230400,
    realtime: bool = True,
    speed: float = 1.0,
    gate: Callable[[int], bool] | None = None,
    with_time: bool = True,
) -> Any:
    """A simulated device of ``protocol`` writing ``samples`` (camera frame) to ``pty``
    (not started): a WT901 (``attitude(t_ns)`` = ``R_world←cam`` for its angle packets),
    a SimpleBGC controller (answers the stream request) or the wpimu board (the real
    firmware on the register model). ``gate(t_ns)`` holds the device until it is True
    (pace it to a session's frames); ``realtime`` paces it to the wall clock."""
    from firmware_bridge.pty_pair import Wt901StreamWriter
    from firmware_bridge.wt901 import Wt901Encoder

    R = parse_mount(mount, protocol)
    if protocol == "wt901":
        it = iter(samples)
        if gate is not None:
            it = _gated(it, gate)
        return Wt901StreamWriter(
            pty,
            it,
            rate_hz=rate_hz,
            encoder=Wt901Encoder(R_cam_dev=R, with_time=with_time),
            attitude=attitude,
            baudrate=baudrate,
            realtime=realtime,
            speed=speed,
        )
    clock = SimClock(realtime=realtime, speed=speed, gate=gate)
    if protocol == "simplebgc":
        euler = None
        if attitude is not None:
            from firmware_bridge.wt901 import euler_zyx_from_matrix

            def euler(t_ns: int) -> tuple[float, float, float]:
                return euler_zyx_from_matrix(np.asarray(attitude(t_ns)) @ R)

        return SimpleBgcEmulator(
            pty, samples, R, attitude=euler, clock=clock, command_timeout_s=3600.0
        )
    if protocol == "wpimu":
        return WpImuBoard(pty, samples, clock=clock, R_cam_dev=R, rate_hz=round(rate_hz))
    raise ValueError(
        f"no simulated device for protocol {protocol!r}; known: {', '.join(PROTOCOLS)}"
    )


def _gated(it: Iterator[ImuSample], gate: Callable[[int], bool]) -> Iterator[ImuSample]:
    for s in it:
        while not gate(s.t_ns):
            time.sleep(0.002)
        yield s
