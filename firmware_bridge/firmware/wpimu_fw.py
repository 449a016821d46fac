# WatchPose IMU link ("wpimu"), firmware side: MPU-6050 over I2C -> framed samples on a
# byte stream. MicroPython (tested with mpy-cross 1.29 output) and CPython both run it:
# nothing here imports `machine`; main.py wires the board's I2C and serial port in.
#
# Frame (all little-endian), version 1:
#   A5 5A  VER  TYPE  LEN  SEQ  PAYLOAD[LEN]  CRC16
#   CRC16 = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor)
#           over VER .. the last payload byte, low byte first.
#   TYPE 0x01 sample (19 bytes): t_us u32 (device clock, microseconds, wraps at 2^32),
#             gyro x,y,z i16, accel x,y,z i16 (raw MPU-6050 counts, chip axes),
#             temp i16 (raw), ranges u8 (high nibble FS_SEL 0-3, low nibble AFS_SEL 0-3)
#   TYPE 0x02 hello (sent at start and every HELLO_EVERY samples): fw version u16,
#             WHO_AM_I u8, rate_hz u16, board name (ASCII, rest of the payload)
#   SEQ counts frames modulo 256 (the host counts gaps as lost frames).
#
# MPU-6050 registers used (InvenSense RM-MPU-6000A-00 rev 4.2): SMPLRT_DIV 0x19,
# CONFIG 0x1A (DLPF_CFG), GYRO_CONFIG 0x1B (FS_SEL bits 4:3), ACCEL_CONFIG 0x1C
# (AFS_SEL bits 4:3), INT_ENABLE 0x38 (DATA_RDY_EN bit 0), INT_STATUS 0x3A (DATA_RDY_INT
# bit 0, cleared by reading it), ACCEL_XOUT_H 0x3B .. GYRO_ZOUT_L 0x48 (14 bytes,
# big-endian: accel x y z, temp, gyro x y z), PWR_MGMT_1 0x6B (SLEEP bit 6, CLKSEL 2:0),
# WHO_AM_I 0x75 (0x68).

import struct

try:
    from micropython import const
except ImportError:  # CPython

    def const(x: int) -> int:
        return x


# MicroPython has no typing module and never evaluates annotations; mypy takes any name
# TYPE_CHECKING as true, so the protocols below exist for it alone.
TYPE_CHECKING = False

if TYPE_CHECKING:
    from typing import Protocol

    class I2C(Protocol):
        """``machine.I2C`` (memory reads and writes of one device)."""

        def writeto_mem(self, addr: int, reg: int, data: bytes) -> None: ...

        def readfrom_mem(self, addr: int, reg: int, n: int) -> bytes: ...

    class Writer(Protocol):
        """The UART or USB serial the frames go to."""

        def write(self, data: bytes) -> object: ...

    class Clock(Protocol):
        """MicroPython's ``time`` module (its microsecond ticks)."""

        def ticks_us(self) -> int: ...

        def ticks_diff(self, a: int, b: int) -> int: ...

        def sleep_us(self, us: int) -> None: ...


FW_VERSION = const(0x0100)
SYNC0 = const(0xA5)
SYNC1 = const(0x5A)
PROTOCOL_VERSION = const(1)
T_SAMPLE = const(0x01)
T_HELLO = const(0x02)
HELLO_EVERY = const(1000)

MPU_ADDR = const(0x68)
R_SMPLRT_DIV = const(0x19)
R_CONFIG = const(0x1A)
R_GYRO_CONFIG = const(0x1B)
R_ACCEL_CONFIG = const(0x1C)
R_INT_ENABLE = const(0x38)
R_INT_STATUS = const(0x3A)
R_ACCEL_XOUT_H = const(0x3B)
R_PWR_MGMT_1 = const(0x6B)
R_WHO_AM_I = const(0x75)
WHO_AM_I_MPU6050 = const(0x68)


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


def frame(kind: int, seq: int, payload: bytes) -> bytes:
    body = bytes((PROTOCOL_VERSION, kind, len(payload), seq & 0xFF)) + payload
    c = crc16(body)
    return bytes((SYNC0, SYNC1)) + body + bytes((c & 0xFF, c >> 8))


class Mpu6050:
    """The chip: wake it, set the rate and ranges, read one raw sample."""

    def __init__(self, i2c: "I2C", addr: int = MPU_ADDR) -> None:
        self.i2c = i2c
        self.addr = addr
        self.fs_sel = 3  # +-2000 deg/s
        self.afs_sel = 2  # +-8 g
        self.rate_hz = 0

    def _w(self, reg: int, value: int) -> None:
        self.i2c.writeto_mem(self.addr, reg, bytes((value,)))

    def _r(self, reg: int, n: int) -> bytes:
        return self.i2c.readfrom_mem(self.addr, reg, n)

    def who_am_i(self) -> int:
        return self._r(R_WHO_AM_I, 1)[0]

    def setup(
        self, rate_hz: int = 200, fs_sel: int = 3, afs_sel: int = 2, dlpf_cfg: int = 2
    ) -> int:
        who = self.who_am_i()
        if who != WHO_AM_I_MPU6050:
            raise OSError(f"no MPU-6050 at 0x{self.addr:02x} (WHO_AM_I 0x{who:02x})")
        self._w(R_PWR_MGMT_1, 0x01)  # wake, clock from the X gyro PLL
        self._w(R_CONFIG, dlpf_cfg)  # DLPF on: gyro output rate 1 kHz
        div = max(0, min(255, 1000 // rate_hz - 1))
        self._w(R_SMPLRT_DIV, div)
        self._w(R_GYRO_CONFIG, (fs_sel & 3) << 3)
        self._w(R_ACCEL_CONFIG, (afs_sel & 3) << 3)
        self._w(R_INT_ENABLE, 0x01)  # DATA_RDY
        self.fs_sel = fs_sel & 3
        self.afs_sel = afs_sel & 3
        self.rate_hz = 1000 // (div + 1)
        return who

    def data_ready(self) -> bool:
        return bool(self._r(R_INT_STATUS, 1)[0] & 0x01)

    def read_raw(self) -> tuple[int, ...]:
        """(ax, ay, az, temp, gx, gy, gz) raw counts."""
        return struct.unpack(">7h", self._r(R_ACCEL_XOUT_H, 14))


class Firmware:
    """Polls the chip for data-ready, stamps each sample with the microsecond clock and
    writes its frame to ``out`` (anything with ``write(bytes)``).

    ``clock`` is MicroPython's ``time`` module on the board (``ticks_us``, ``ticks_diff``,
    ``sleep_us``); the tests hand in a simulated one."""

    def __init__(
        self, i2c: "I2C", out: "Writer", clock: "Clock", board: str = "pico", rate_hz: int = 200
    ) -> None:
        self.imu = Mpu6050(i2c)
        self.out = out
        self.clock = clock
        self.board = board
        self.rate_hz = rate_hz
        self.seq = 0
        self.samples = 0
        self.t_us = 0
        self._last = 0
        self.who = 0

    def _send(self, kind: int, payload: bytes) -> None:
        self.out.write(frame(kind, self.seq, payload))
        self.seq = (self.seq + 1) & 0xFF

    def hello(self) -> None:
        name = self.board.encode()[:16]
        self._send(T_HELLO, struct.pack("<HBH", FW_VERSION, self.who, self.imu.rate_hz) + name)

    def start(self) -> None:
        self.who = self.imu.setup(self.rate_hz)
        self._last = self.clock.ticks_us()
        self.hello()

    def now_us(self) -> int:
        """The device clock: microseconds since start, modulo 2^32 (ticks_us itself wraps
        at a port-dependent period, so differences are accumulated)."""
        now = self.clock.ticks_us()
        self.t_us = (self.t_us + self.clock.ticks_diff(now, self._last)) & 0xFFFFFFFF
        self._last = now
        return self.t_us

    def step(self) -> bool:
        """One poll: send a sample if the chip has one; True if it did."""
        if not self.imu.data_ready():
            return False
        t = self.now_us()
        ax, ay, az, temp, gx, gy, gz = self.imu.read_raw()
        ranges = (self.imu.fs_sel << 4) | self.imu.afs_sel
        self._send(T_SAMPLE, struct.pack("<I7hB", t, gx, gy, gz, ax, ay, az, temp, ranges))
        self.samples += 1
        if self.samples % HELLO_EVERY == 0:
            self.hello()
        return True

    def run(self, max_samples: int = 0) -> None:
        """Poll forever (or until ``max_samples`` were sent), sleeping 200 us between polls."""
        self.start()
        while not max_samples or self.samples < max_samples:
            if not self.step():
                self.clock.sleep_us(200)
