"""Fuzzing every decoder of the bridge: random bytes, truncation, bit flips, valid frames
spliced into garbage. No exception, every intact frame recovered, every byte accounted for.

Two kinds of test per codec:

* a deterministic stream of 10⁶ bytes (garbage runs, intact frames, frames with one bit
  flipped, truncated frames; fed in random chunk sizes) — the issue's acceptance figure;
* hypothesis properties on small inputs. ``WATCHPOSE_FUZZ_EXAMPLES`` sets the number of
  examples (default 15 to keep the default run short; the thorough run documented in
  docs/hardware.md used 2000).

"Recovered" is exact: a valid frame may only be lost when a *false* frame (garbage that
happens to pass every check) overlaps it, and the test counts those false frames (a few
per 10⁶ random bytes with an 8-bit checksum, none with a CRC-16).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_bridge import dualshock as ds
from firmware_bridge import simplebgc as bgc
from firmware_bridge import wpimu as wp
from firmware_bridge import wt901

EXAMPLES = int(os.environ.get("WATCHPOSE_FUZZ_EXAMPLES", "15"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@dataclass
class Codec:
    """How to make and decode one protocol's frames."""

    name: str
    decoder: Callable[[], object]
    make_frame: Callable[[np.random.Generator], bytes]
    payload_of: Callable[[object], bytes]  # what identifies a decoded frame
    identity: Callable[[bytes], bytes]  # the same, from the encoded bytes


def _wt901_frame(rng: np.random.Generator) -> bytes:
    kind = int(rng.choice([0x50, 0x51, 0x52, 0x53, 0x54, 0x59]))
    return wt901.packet(kind, rng.bytes(8))


def _bgc_frame(rng: np.random.Generator) -> bytes:
    cmd = int(rng.integers(1, 256))
    size = int(rng.choice([0, 2, 21, 63, 124, int(rng.integers(0, 256))]))
    return bgc.frame(cmd, rng.bytes(size), version=int(rng.integers(1, 3)))


def _wp_frame(rng: np.random.Generator) -> bytes:
    size = int(rng.choice([19, 19, 19, int(rng.integers(0, wp.MAX_PAYLOAD + 1))]))
    return wp.frame(int(rng.integers(0, 256)), int(rng.integers(0, 256)), rng.bytes(size))


CODECS = {
    "wt901": Codec(
        "wt901",
        wt901.Wt901Decoder,
        _wt901_frame,
        lambda f: bytes((f.kind,)) + f.payload,
        lambda b: b[1:10],
    ),
    "simplebgc": Codec(
        "simplebgc",
        bgc.SbgcDecoder,
        _bgc_frame,
        lambda f: bytes((f.cmd, f.version)) + f.payload,
        lambda b: bytes((b[1], 1 if b[0] == bgc.START_V1 else 2)) + b[4 : 4 + b[2]],
    ),
    "wpimu": Codec(
        "wpimu",
        wp.WpImuDecoder,
        _wp_frame,
        lambda f: bytes((f.kind, f.seq)) + f.payload,
        lambda b: bytes((b[3], b[5])) + b[6 : 6 + b[4]],
    ),
}


def _identity(codec: Codec, frame: bytes) -> bytes:
    return codec.identity(frame)


def build_stream(
    codec: Codec, n_bytes: int, seed: int
) -> tuple[bytes, list[tuple[int, int, bytes]]]:
    """``(stream, intact)``: garbage, intact frames, one-bit-flipped frames and truncated
    frames; ``intact`` lists ``(offset, length, identity)`` of every intact frame. Frames
    come from a pool of 512 random ones and garbage from one random block (fast to build:
    the decoder, not the generator, is under test)."""
    rng = np.random.default_rng(seed)
    pool = [codec.make_frame(rng) for _ in range(512)]
    ids = [codec.identity(f) for f in pool]
    noise = rng.bytes(n_bytes)
    out = bytearray()
    intact: list[tuple[int, int, bytes]] = []
    steps = iter(rng.random(n_bytes // 4).tolist())
    picks = iter(rng.integers(0, 1 << 30, n_bytes // 2).tolist())
    while len(out) < n_bytes:
        r = next(steps)
        if r < 0.3:
            k = next(picks) % 200 + 1
            j = next(picks) % (n_bytes - k)
            out += noise[j : j + k]
        elif r < 0.8:
            for _ in range(1 if r < 0.55 else next(picks) % 10 + 2):
                k = next(picks) % 512
                intact.append((len(out), len(pool[k]), ids[k]))
                out += pool[k]
        elif r < 0.9:
            f = bytearray(pool[next(picks) % 512])
            bit = next(picks) % (8 * len(f))
            f[bit // 8] ^= 1 << (bit % 8)
            out += f
        else:
            f = pool[next(picks) % 512]
            out += f[: next(picks) % (len(f) - 1) + 1]
    return bytes(out), intact


def decode_chunked(codec: Codec, stream: bytes, rng: np.random.Generator, max_chunk: int):
    dec = codec.decoder()
    got = []
    i = 0
    while i < len(stream):
        n = int(rng.integers(1, max_chunk + 1))
        for f in dec.feed(stream[i : i + n]):
            got.append(f)
        i += n
    return dec, got


def check(codec: Codec, stream: bytes, intact: list[tuple[int, int, bytes]], dec, got) -> int:
    """Assert the recovery property; returns the number of false frames."""
    assert dec.bad_bytes + dec.frame_bytes + dec.pending == len(stream) == dec.bytes_in
    accepted = {f.offset: f for f in got}
    want = {off: ident for off, _, ident in intact}
    false = [f for off, f in accepted.items() if off not in want]
    # the byte ranges the false frames took
    taken = []
    for f in false:
        size = len(_reencode(codec, f))
        taken.append((f.offset, f.offset + size))
    for off, length, ident in intact:
        f = accepted.get(off)
        if f is not None:
            assert codec.payload_of(f) == ident
            continue
        overlapped = any(a < off + length and off < b for a, b in taken)
        at_end = off + length > len(stream) - dec.pending
        assert overlapped or at_end, f"{codec.name}: intact frame at byte {off} lost"
    return len(false)


def _reencode(codec: Codec, f) -> bytes:
    if codec.name == "wt901":
        return wt901.packet(f.kind, f.payload)
    if codec.name == "simplebgc":
        return bgc.frame(f.cmd, f.payload, f.version)
    return wp.frame(f.kind, f.seq, f.payload)


@pytest.mark.parametrize("name", sorted(CODECS))
def test_a_million_fuzzed_bytes(name: str) -> None:
    codec = CODECS[name]
    stream, intact = build_stream(codec, 1_000_000, seed=13)
    dec, got = decode_chunked(codec, stream, np.random.default_rng(1), max_chunk=4096)
    false = check(codec, stream, intact, dec, got)
    recovered = len(got) - false
    assert recovered >= len(intact) - 2 * false
    # false frames: garbage passing an 8-bit sum (WT901: known type too; SimpleBGC V1:
    # header and payload sums), or a frame cut one byte short whose CRC's last byte the
    # next frame's first byte happens to match (wpimu, SimpleBGC V2: 1 in 256)
    assert false <= {"wt901": 16, "simplebgc": 8, "wpimu": 4}[name]
    print(
        f"\n{name}: {len(stream)} bytes, {len(intact)} intact frames, {recovered} recovered, "
        f"{false} false, {dec.checksum_errors} checksum errors, {dec.bad_bytes} bad bytes"
    )


@pytest.mark.parametrize("name", sorted(CODECS))
@FUZZ
@given(data=st.binary(max_size=2000), cuts=st.lists(st.integers(1, 64), max_size=40))
def test_random_bytes_never_raise_and_are_accounted_for(name: str, data: bytes, cuts) -> None:
    dec = CODECS[name].decoder()
    i = 0
    for c in cuts:
        dec.feed(data[i : i + c])
        i += c
    dec.feed(data[i:])
    assert dec.bad_bytes + dec.frame_bytes + dec.pending == len(data)


@pytest.mark.parametrize("name", sorted(CODECS))
@FUZZ
@given(
    seed=st.integers(0, 2**32 - 1),
    garbage=st.lists(st.binary(max_size=64), min_size=1, max_size=12),
    max_chunk=st.integers(1, 300),
)
def test_frames_spliced_into_garbage_are_all_recovered(name: str, seed, garbage, max_chunk) -> None:
    codec = CODECS[name]
    rng = np.random.default_rng(seed)
    out = bytearray()
    intact = []
    for g in garbage:
        out += g
        f = codec.make_frame(rng)
        intact.append((len(out), len(f), _identity(codec, f)))
        out += f
    dec, got = decode_chunked(codec, bytes(out), rng, max_chunk)
    check(codec, bytes(out), intact, dec, got)


@pytest.mark.parametrize("name", sorted(CODECS))
@FUZZ
@given(seed=st.integers(0, 2**32 - 1), flips=st.integers(1, 3))
def test_bit_flips_do_not_cost_the_next_frame(name: str, seed, flips) -> None:
    """A frame with up to three flipped bits, then an intact frame: the intact one is
    recovered. With a CRC-16 (wpimu) the damaged one is never accepted when its length
    byte is intact (CRC-CCITT's Hamming distance is 4 at these lengths)."""
    codec = CODECS[name]
    rng = np.random.default_rng(seed)
    f = bytearray(codec.make_frame(rng))
    hit = set()
    for bit in rng.choice(8 * len(f), size=flips, replace=False).tolist():
        f[bit // 8] ^= 1 << (bit % 8)
        hit.add(bit // 8)
    nxt = codec.make_frame(rng)
    stream = bytes(f) + nxt
    dec = codec.decoder()
    got = dec.feed(stream)
    check(codec, stream, [(len(f), len(nxt), _identity(codec, nxt))], dec, got)
    if name == "wpimu" and 4 not in hit:
        assert [g.offset for g in got] == [len(f)]


# -- HID reports: one report per read ------------------------------------------------------


def _report(rng: np.random.Generator, layout: ds.Layout) -> bytes:
    g = tuple(int(x) for x in rng.integers(-32768, 32768, 3))
    a = tuple(int(x) for x in rng.integers(-32768, 32768, 3))
    return ds.encode_report(layout, int(rng.integers(0, 2**16)), g, a)


@pytest.mark.parametrize("model", ["ds4", "dualsense"])
def test_a_million_bytes_of_hid_reports(model: str) -> None:
    """Valid USB and Bluetooth reports mixed with reports of random length, id and bytes,
    truncated reports and Bluetooth reports with a flipped bit (caught by the CRC-32)."""
    rng = np.random.default_rng(5)
    layouts = [lay for (m, _), lay in ds.LAYOUTS.items() if m == model]
    bt = next(x for x in layouts if x.crc)
    pool = [_report(rng, layouts[k % len(layouts)]) for k in range(256)]
    noise = rng.bytes(1 << 16)
    dec = ds.ControllerDecoder(model)
    total = valid = 0
    for r, k, n in zip(
        rng.random(40_000).tolist(),
        rng.integers(0, 256, 40_000).tolist(),
        rng.integers(0, 1 << 16, 40_000).tolist(),
    ):
        if total >= 1_000_000:
            break
        if r < 0.5:
            rep = pool[k]
            (m,) = dec.feed(rep)
            lay = ds.LAYOUTS[(model, rep[0])]
            assert m.gyro == struct.unpack_from("<3h", rep, lay.gyro)
            valid += 1
        elif r < 0.7:
            rep = noise[n : n + k % 100]
            dec.feed(rep)
        elif r < 0.85:
            rep = pool[k][: n % (len(pool[k]) - 1) + 1]
            assert dec.feed(rep) == []
        else:
            rep = bytearray(pool[k] if pool[k][0] == bt.report_id else pool[k ^ 1])
            bit = 8 + n % (8 * 73)  # not the report id
            rep[bit // 8] ^= 1 << (bit % 8)
            assert dec.feed(bytes(rep)) == []
        total += len(rep)
    assert total >= 1_000_000
    assert dec.frames >= valid and dec.bad_bytes + dec.frame_bytes == dec.bytes_in == total
    assert dec.checksum_errors > 1000


@FUZZ
@given(st.lists(st.binary(max_size=100), max_size=50))
def test_random_hid_reports_never_raise(reports: list[bytes]) -> None:
    for model in ("ds4", "dualsense"):
        dec = ds.ControllerDecoder(model)
        for rep in reports:
            dec.feed(rep)
        assert dec.bad_bytes + dec.frame_bytes == sum(map(len, reports))
