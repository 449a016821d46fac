"""A minimal WebSocket (RFC 6455) server side: the opening handshake and message framing.

Only what the live view needs, on a socket that :mod:`http.server` has already read the
upgrade request from: text and binary messages, ping/pong, close; no extensions (no
compression), no subprotocols. Frames from the client must be masked (the RFC requires
it; an unmasked frame closes the connection with 1002), messages larger than
``max_message`` bytes close it with 1009. Sending is thread-safe (one lock per socket),
so a reader thread and a sender thread may share a :class:`WebSocket`.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import socket
import struct
import threading
from typing import Protocol

GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455 §1.3

OP_CONTINUATION = 0x0
OP_TEXT = 0x1
OP_BINARY = 0x2
OP_CLOSE = 0x8
OP_PING = 0x9
OP_PONG = 0xA


class Readable(Protocol):
    """What frames are read from: the request handler's ``rfile`` (a buffered socket
    file), a test's ``BytesIO``."""

    def read(self, n: int, /) -> bytes | None: ...


class ProtocolError(Exception):
    """The peer broke the protocol; ``code`` is the close status to send (RFC 6455 §7.4)."""

    def __init__(self, message: str, code: int = 1002) -> None:
        super().__init__(message)
        self.code = code


def accept_key(key: str) -> str:
    """``Sec-WebSocket-Accept`` for a client's ``Sec-WebSocket-Key``."""
    digest = hashlib.sha1((key.strip() + GUID).encode("ascii")).digest()
    return base64.b64encode(digest).decode("ascii")


def valid_key(key: str | None) -> bool:
    """A ``Sec-WebSocket-Key`` is the base64 of 16 bytes."""
    if not key:
        return False
    try:
        return len(base64.b64decode(key.strip(), validate=True)) == 16
    except ValueError:
        return False


def encode_frame(opcode: int, payload: bytes, mask: bytes | None = None) -> bytes:
    """One final frame. Servers send unmasked frames; ``mask`` (4 bytes) makes a client
    frame (the tests' client uses it)."""
    n = len(payload)
    head = bytearray([0x80 | opcode])
    bit = 0x80 if mask else 0
    if n < 126:
        head.append(bit | n)
    elif n < 1 << 16:
        head.append(bit | 126)
        head += struct.pack("!H", n)
    else:
        head.append(bit | 127)
        head += struct.pack("!Q", n)
    if mask:
        head += mask
        payload = _apply_mask(payload, mask)
    return bytes(head) + payload


def _apply_mask(data: bytes, mask: bytes) -> bytes:
    if not data:
        return data
    n = len(data)
    key = (mask * (n // 4 + 1))[:n]
    return (int.from_bytes(data, "little") ^ int.from_bytes(key, "little")).to_bytes(n, "little")


def _read_exact(rfile: Readable, n: int) -> bytes:
    data = rfile.read(n)
    if data is None or len(data) < n:
        raise ConnectionError("connection closed")
    return data


def read_frame(
    rfile: Readable, max_payload: int, require_mask: bool = True
) -> tuple[bool, int, bytes]:
    """``(fin, opcode, payload)`` of the next frame (unmasked)."""
    b0, b1 = _read_exact(rfile, 2)
    if b0 & 0x70:
        raise ProtocolError("reserved bits set (no extension was negotiated)")
    fin, opcode = bool(b0 & 0x80), b0 & 0x0F
    masked, n = bool(b1 & 0x80), b1 & 0x7F
    if n == 126:
        (n,) = struct.unpack("!H", _read_exact(rfile, 2))
    elif n == 127:
        (n,) = struct.unpack("!Q", _read_exact(rfile, 8))
    if opcode >= 0x8 and (n > 125 or not fin):
        raise ProtocolError("control frame too long or fragmented")
    if n > max_payload:
        raise ProtocolError(f"message of {n} bytes is over the limit", code=1009)
    if require_mask and not masked:
        raise ProtocolError("client frames must be masked")
    mask = _read_exact(rfile, 4) if masked else b""
    payload = _read_exact(rfile, n) if n else b""
    return fin, opcode, _apply_mask(payload, mask) if masked else payload


class WebSocket:
    """An open WebSocket on ``sock`` (``rfile`` is the buffered reader the HTTP handler
    used, which may already hold the client's first frames)."""

    def __init__(self, sock: socket.socket, rfile: Readable, max_message: int = 1 << 20) -> None:
        self.sock = sock
        self.rfile = rfile
        self.max_message = max_message
        self._send_lock = threading.Lock()
        self.closed = False

    def _send(self, opcode: int, payload: bytes) -> None:
        data = encode_frame(opcode, payload)
        with self._send_lock:
            if self.closed and opcode != OP_CLOSE:
                raise ConnectionError("websocket closed")
            self.sock.sendall(data)

    def send_text(self, text: str) -> None:
        self._send(OP_TEXT, text.encode("utf-8"))

    def send_binary(self, data: bytes) -> None:
        self._send(OP_BINARY, data)

    def close(self, code: int = 1000, reason: str = "") -> None:
        """Send a close frame (once) and shut the socket's write side."""
        if self.closed:
            return
        with contextlib.suppress(OSError):
            self._send(OP_CLOSE, struct.pack("!H", code) + reason.encode("utf-8")[:120])
        self.closed = True
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)

    def recv(self) -> tuple[int, bytes] | None:
        """The next whole message ``(OP_TEXT or OP_BINARY, payload)``; answers pings;
        None when the peer closed or the connection broke (a protocol error is answered
        with its close code first)."""
        opcode = None
        parts: list[bytes] = []
        size = 0
        try:
            while True:
                fin, op, payload = read_frame(self.rfile, self.max_message)
                if op == OP_PING:
                    self._send(OP_PONG, payload)
                    continue
                if op == OP_PONG:
                    continue
                if op == OP_CLOSE:
                    self.close(1000)
                    return None
                if op == OP_CONTINUATION:
                    if opcode is None:
                        raise ProtocolError("continuation without a first frame")
                elif op in (OP_TEXT, OP_BINARY):
                    if opcode is not None:
                        raise ProtocolError("new message inside a fragmented one")
                    opcode = op
                else:
                    raise ProtocolError(f"unknown opcode {op}")
                size += len(payload)
                if size > self.max_message:
                    raise ProtocolError("message over the limit", code=1009)
                parts.append(payload)
                if fin:
                    return opcode, b"".join(parts)
        except ProtocolError as exc:
            self.close(exc.code, str(exc))
            return None
        except (ConnectionError, OSError, ValueError):
            self.closed = True
            return None
