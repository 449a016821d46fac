"""A small WebSocket client for the live view tests (masked frames, as a browser sends)."""

from __future__ import annotations

import base64
import json
import os
import socket
import struct

from plugins.liveview.ws import OP_BINARY, OP_TEXT, encode_frame, read_frame


def http_get(
    port: int, path: str, headers: dict[str, str] | None = None
) -> tuple[int, dict, bytes]:
    """One raw GET (the path is sent as is: no client-side normalisation of ``..``)."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        hdrs = {"Host": f"127.0.0.1:{port}", "Connection": "close", **(headers or {})}
        req = f"GET {path} HTTP/1.1\r\n" + "".join(f"{k}: {v}\r\n" for k, v in hdrs.items())
        s.sendall((req + "\r\n").encode())
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    code = int(lines[0].split()[1])
    out = {}
    for line in lines[1:]:
        k, _, v = line.partition(":")
        out[k.strip().lower()] = v.strip()
    return code, out, body


class WsClient:
    def __init__(self, port: int, path: str = "/ws", headers: dict[str, str] | None = None):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        hdrs = {
            "Host": f"127.0.0.1:{port}",
            "Upgrade": "websocket",
            "Connection": "Upgrade",
            "Sec-WebSocket-Key": key,
            "Sec-WebSocket-Version": "13",
            "Origin": f"http://127.0.0.1:{port}",
            **(headers or {}),
        }
        hdrs = {k: v for k, v in hdrs.items() if v is not None}
        req = f"GET {path} HTTP/1.1\r\n" + "".join(f"{k}: {v}\r\n" for k, v in hdrs.items())
        self.sock.sendall((req + "\r\n").encode())
        self.rfile = self.sock.makefile("rb")
        status = self.rfile.readline().decode()
        self.status = int(status.split()[1])
        while self.rfile.readline() not in (b"\r\n", b""):
            pass

    def send(self, obj: dict) -> None:
        self.sock.sendall(encode_frame(OP_TEXT, json.dumps(obj).encode(), mask=os.urandom(4)))

    def recv(self) -> tuple[str, object]:
        """``("text", obj)`` or ``("frame", (header, jpeg))``."""
        while True:
            _, op, payload = read_frame(self.rfile, 1 << 26, require_mask=False)
            if op == OP_TEXT:
                return "text", json.loads(payload)
            if op == OP_BINARY:
                (n,) = struct.unpack("!I", payload[4:8])
                return "frame", (json.loads(payload[8 : 8 + n]), payload[8 + n :])

    def close(self) -> None:
        self.sock.close()
