"""The live view's hub: the newest frame, the session state and the connected pages.

The sink hands every frame it gets to :meth:`Hub.offer` (cheap: the newest frame replaces
the one before). An encoder thread turns the newest frame into a JPEG only when a page is
ready for one, so frames no page can show are never encoded: under back-pressure frames
are dropped, not queued. A page is *ready* while fewer than ``max_in_flight`` of the
frames sent to it are unacknowledged (the page acks each frame once it has drawn it), so
a slow phone gets fewer frames instead of a growing delay.

A frame goes to the page as one binary WebSocket message::

    b"WPF1" | uint32 big-endian n | n bytes of JSON header | JPEG bytes

The header has ``seq``, the frame's ``index`` and ``t_ns`` (the camera's clock),
``received_unix_ns`` (when the sink got it), ``encoded_unix_ns``, ``rejected``, ``kept``,
``metrics`` (incl. the localizer's pose and error when a localization session runs),
``state`` (the processor's view state without the balls' picture) and ``overlay`` (False
when the loop sent the raw frame). Everything else (session start and end, alerts, kept
samples, command acks, the balls' picture) is a JSON text message with a ``type``.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from plugins.liveview.ws import WebSocket

log = logging.getLogger("watchpose.liveview")

MAGIC = b"WPF1"
# the balls' picture is sent at most this often (it changes when a frame is kept)
BALLS_INTERVAL_S = 0.5
# text messages waiting for a slow page beyond this many are dropped, oldest first
OUTBOX_LIMIT = 200


def jsonable(value: Any) -> Any:
    """Plain JSON types for numpy scalars, arrays and non-finite floats (→ None)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def balls_message(state: dict[str, Any]) -> str | None:
    """The balls' picture of a view state as one JSON text message: per shell the target
    directions, a covered flag per target and the kept viewpoints, unit vectors quantised
    to 1/1000 (plenty for a picture a few hundred pixels wide)."""
    balls = state.get("balls")
    if not balls:
        return None
    shells = []
    for b in balls:
        targets = np.rint(np.asarray(b["targets"], dtype=np.float64) * 1000).astype(int)
        kept = np.rint(np.asarray(b["kept"], dtype=np.float64).reshape(-1, 3) * 1000).astype(int)
        shells.append(
            {
                "radius_m": b["radius_m"],
                "targets": targets.reshape(-1).tolist(),
                "covered": "".join("1" if c else "0" for c in np.asarray(b["covered"], bool)),
                "kept": kept.reshape(-1).tolist(),
            }
        )
    return json.dumps(
        {
            "type": "balls",
            "rev": state.get("balls_rev"),
            "axis": state.get("region_axis"),
            "shells": shells,
        }
    )


class Client:
    """One connected page: its socket, the frames in flight and its text outbox."""

    def __init__(self, ws: WebSocket, peer: str) -> None:
        self.ws = ws
        self.peer = peer
        self.in_flight = 0
        self.last_seq = 0
        self.balls_rev: object = None
        self.outbox: collections.deque[str] = collections.deque()
        self.alive = True
        self.frames_sent = 0


class Hub:
    """See the module docstring. ``on_message(client, obj)`` handles what pages send
    (commands, launcher requests); ``hello()`` is the first message a page gets."""

    def __init__(
        self,
        jpeg_quality: int = 80,
        max_width: int = 1280,
        max_in_flight: int = 1,
    ) -> None:
        self.jpeg_quality = int(jpeg_quality)
        self.max_width = int(max_width)
        self.max_in_flight = max(1, int(max_in_flight))
        self._cond = threading.Condition()
        self._clients: set[Client] = set()
        self._raw: tuple[int, np.ndarray, dict[str, Any]] | None = None
        self._raw_seq = 0
        self._encoded: tuple[int, bytes] | None = None
        self._encoded_seq = 0
        self._balls: tuple[object, str] | None = None
        self._balls_sent_at = 0.0
        self._pending_balls: dict[str, Any] | None = None
        self._last_overlay_t = -math.inf
        self.session: dict[str, Any] | None = None  # the "session" message of the run
        self.status: dict[str, Any] = {"type": "idle"}  # last session end / launcher state
        self.frames_offered = 0
        self.frames_encoded = 0
        self.encode_s = 0.0
        self._closed = False
        self._encoder = threading.Thread(
            target=self._encode_loop, name="liveview-encode", daemon=True
        )
        self._encoder.start()

    # -- frames ------------------------------------------------------------------------

    def offer(self, image: np.ndarray, header: dict[str, Any], state: dict[str, Any]) -> None:
        """The newest frame (BGR or grey image, the header fields of the module docstring);
        replaces an older one not yet encoded. A frame without overlay is skipped while the
        loop draws overlays (it drew none for this one because every sink was busy), so
        the page does not flicker between the AR view and the raw image."""
        now = time.monotonic()
        if header.get("overlay"):
            self._last_overlay_t = now
        elif now - self._last_overlay_t < 1.0:
            return
        with self._cond:
            self._raw_seq += 1
            header["seq"] = self._raw_seq
            self._raw = (self._raw_seq, image, header)
            self.frames_offered += 1
            if state.get("balls") is not None:
                self._pending_balls = state
            self._cond.notify_all()

    def _ready(self) -> bool:
        return any(c.alive and c.in_flight < self.max_in_flight for c in self._clients)

    def _encode_loop(self) -> None:
        while True:
            with self._cond:
                while not self._closed and not (
                    self._raw is not None and self._raw[0] > self._encoded_seq and self._ready()
                ):
                    self._cond.wait()
                if self._closed:
                    return
                assert self._raw is not None
                seq, image, header = self._raw
                pending = self._pending_balls
            t0 = time.perf_counter()
            payload = self._encode(image, header)
            balls = None
            if (
                pending is not None
                and (self._balls is None or self._balls[0] != pending.get("balls_rev"))
                and time.monotonic() - self._balls_sent_at >= BALLS_INTERVAL_S
            ):
                balls = balls_message(pending)
            dt = time.perf_counter() - t0
            with self._cond:
                self.encode_s += dt
                self.frames_encoded += 1
                self._encoded_seq = seq
                if payload is not None:
                    self._encoded = (seq, payload)
                if balls is not None:
                    assert pending is not None
                    self._balls = (pending.get("balls_rev"), balls)
                    self._balls_sent_at = time.monotonic()
                self._cond.notify_all()

    def _encode(self, image: np.ndarray, header: dict[str, Any]) -> bytes | None:
        img = image
        if img.shape[1] > self.max_width:
            h = round(img.shape[0] * self.max_width / img.shape[1])
            img = cv2.resize(img, (self.max_width, h), interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            log.warning("live view: JPEG encoding failed for frame %s", header.get("index"))
            return None
        header["w"], header["h"] = int(img.shape[1]), int(img.shape[0])
        header["encoded_unix_ns"] = time.time_ns()
        head = json.dumps(jsonable(header), separators=(",", ":")).encode("utf-8")
        return MAGIC + struct.pack("!I", len(head)) + head + buf.tobytes()

    def latest_jpeg(self) -> bytes | None:
        """The JPEG of the newest encoded frame (for ``/snapshot.jpg``)."""
        with self._cond:
            enc = self._encoded
        if enc is None:
            return None
        data = enc[1]
        (n,) = struct.unpack("!I", data[4:8])
        return data[8 + n :]

    # -- text messages -----------------------------------------------------------------

    def broadcast(self, message: dict[str, Any]) -> None:
        """Send a JSON message to every page (thread-safe, never blocks)."""
        text = json.dumps(jsonable(message))
        with self._cond:
            for c in self._clients:
                c.outbox.append(text)
                while len(c.outbox) > OUTBOX_LIMIT:
                    c.outbox.popleft()
            self._cond.notify_all()

    def send_to(self, client: Client, message: dict[str, Any]) -> None:
        with self._cond:
            client.outbox.append(json.dumps(jsonable(message)))
            self._cond.notify_all()

    def set_session(self, message: dict[str, Any] | None) -> None:
        """The running session's description (None when it ended); pages get it at once
        and every page that connects later gets it first."""
        with self._cond:
            self.session = message
            self._balls = None
            self._pending_balls = None
            self._raw = None
            for c in self._clients:
                c.balls_rev = None
        self.broadcast(message if message is not None else {"type": "session", "running": False})

    # -- pages -------------------------------------------------------------------------

    def serve_client(
        self,
        ws: WebSocket,
        peer: str,
        hello: dict[str, Any],
        on_message: Callable[[Client, dict[str, Any]], None],
    ) -> None:
        """Run one page's connection on the calling (HTTP handler) thread until it closes:
        a sender thread pushes frames and messages, this thread reads acks and commands."""
        client = Client(ws, peer)
        with self._cond:
            client.outbox.append(json.dumps(jsonable(hello)))
            if self.session is not None:
                client.outbox.append(json.dumps(jsonable(self.session)))
            self._clients.add(client)
            self._cond.notify_all()
        sender = threading.Thread(
            target=self._send_loop, args=(client,), name="liveview-send", daemon=True
        )
        sender.start()
        log.info("live view: page connected from %s", peer)
        try:
            while True:
                got = ws.recv()
                if got is None:
                    break
                _, payload = got
                try:
                    obj = json.loads(payload.decode("utf-8"))
                except (UnicodeDecodeError, ValueError, RecursionError):
                    # RecursionError: JSON nested deeper than the parser's stack (a 1 MiB
                    # message of "[" is one); refused like any other bad message
                    self.send_to(client, {"type": "error", "message": "messages are JSON objects"})
                    continue
                if not isinstance(obj, dict):
                    continue
                if obj.get("type") == "ack":
                    with self._cond:
                        client.in_flight = max(0, client.in_flight - 1)
                        self._cond.notify_all()
                else:
                    on_message(client, obj)
        finally:
            with self._cond:
                client.alive = False
                self._clients.discard(client)
                self._cond.notify_all()
            ws.close()
            sender.join(timeout=2.0)
            log.info("live view: page from %s left (%d frames sent)", peer, client.frames_sent)

    def _send_loop(self, client: Client) -> None:
        try:
            while True:
                with self._cond:
                    while client.alive and not self._closed and not self._has_work(client):
                        self._cond.wait()
                    if not client.alive or self._closed:
                        return
                    texts = list(client.outbox)
                    client.outbox.clear()
                    balls = None
                    if self._balls is not None and client.balls_rev != self._balls[0]:
                        balls = self._balls
                        client.balls_rev = balls[0]
                    frame = None
                    enc = self._encoded
                    if (
                        enc is not None
                        and enc[0] > client.last_seq
                        and client.in_flight < self.max_in_flight
                    ):
                        frame = enc
                        client.last_seq = enc[0]
                        client.in_flight += 1
                for text in texts:
                    client.ws.send_text(text)
                if balls is not None:
                    client.ws.send_text(balls[1])
                if frame is not None:
                    client.ws.send_binary(frame[1])
                    client.frames_sent += 1
        except OSError:
            pass
        finally:
            with self._cond:
                client.alive = False
                self._cond.notify_all()
            client.ws.close()

    def _has_work(self, client: Client) -> bool:
        if client.outbox:
            return True
        if self._balls is not None and client.balls_rev != self._balls[0]:
            return True
        enc = self._encoded
        return (
            enc is not None and enc[0] > client.last_seq and client.in_flight < self.max_in_flight
        )

    @property
    def clients(self) -> int:
        with self._cond:
            return len(self._clients)

    def close(self) -> None:
        """Stop the encoder and every page's sender (their sockets are closed)."""
        with self._cond:
            self._closed = True
            clients = list(self._clients)
            self._cond.notify_all()
        for c in clients:
            c.ws.close(1001, "server shutting down")
        self._encoder.join(timeout=2.0)
