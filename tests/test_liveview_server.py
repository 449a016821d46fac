"""The live view's server without a browser: assets only (traversal → 404), the access
token on every request and socket, Host and Origin checks, WebSocket framing, commands
reaching a real command channel."""

from __future__ import annotations

import os
import threading

import pytest
from liveview_client import WsClient, http_get

from edge.host.control import Command, ControlChannel
from plugins.liveview.options import ServerOptions
from plugins.liveview.station import Station
from plugins.liveview.ws import OP_TEXT, ProtocolError, WebSocket, encode_frame, read_frame

TRAVERSALS = [
    "/../pyproject.toml",
    "/..%2fpyproject.toml",
    "/%2e%2e/%2e%2e/etc/passwd",
    "/page/../sink.py",
    "//etc/passwd",
    "/app.js/../../sink.py",
    "/./app.js/..",
    "/sink.py",
    "/page/index.html",
    "/style.css%00.py",
    "/%5c..%5csink.py",
]


@pytest.fixture
def station():
    made = []

    def make(**kw):
        st = Station(ServerOptions(port=0, **kw))
        st.start()
        made.append(st)
        return st

    yield make
    for st in made:
        st.close()


def test_the_page_and_its_assets_only(station):
    st = station()
    port = st.server.port
    code, h, body = http_get(port, "/")
    assert code == 200 and b'<canvas id="frame"' in body
    assert "default-src 'self'" in h["content-security-policy"]
    for path, ctype in (("/app.js", "text/javascript"), ("/style.css", "text/css")):
        code, h, body = http_get(port, path)
        assert code == 200 and h["content-type"].startswith(ctype) and len(body) > 100
    for path in TRAVERSALS:
        code, _, body = http_get(port, path)
        assert code == 404, (path, code, body[:80])
        assert b"[project]" not in body and b"root:" not in body
    assert http_get(port, "/snapshot.jpg")[0] == 404  # no frame yet
    assert http_get(port, "/", {"Host": "evil.example:80"})[0] == 403  # DNS rebinding


def test_a_token_is_needed_on_every_request_and_socket(station):
    st = station(token="s3cret-token")
    port = st.server.port
    assert http_get(port, "/")[0] == 401
    assert http_get(port, "/app.js")[0] == 401
    assert http_get(port, "/state.json")[0] == 401
    assert http_get(port, "/?token=wrong")[0] == 401
    code, h, _ = http_get(port, "/?token=s3cret-token")
    assert code == 200
    cookie = h["set-cookie"].split(";")[0]
    assert "HttpOnly" in h["set-cookie"] and "SameSite=Strict" in h["set-cookie"]
    assert http_get(port, "/app.js", {"Cookie": cookie})[0] == 200
    assert http_get(port, "/app.js", {"Cookie": "watchpose_token=nope"})[0] == 401
    # traversal with the token is still 404
    for path in TRAVERSALS:
        assert http_get(port, path, {"Cookie": cookie})[0] == 404, path
    # sockets: no token → 401, wrong origin → 403, right → 101
    assert WsClient(port).status == 401
    assert WsClient(port, headers={"Cookie": cookie, "Origin": "http://evil.example"}).status == 403
    assert WsClient(port, headers={"Cookie": cookie, "Origin": None}).status == 403
    ws = WsClient(port, "/ws?token=s3cret-token")
    assert ws.status == 101
    kind, hello = ws.recv()
    assert kind == "text" and hello["type"] == "hello"
    ws.close()


def test_off_loopback_a_token_is_generated(station, capsys):
    st = station(host="0.0.0.0")  # listens everywhere; the test talks to it on loopback only
    assert len(st.server.token) >= 20 and st.server.generated_token
    assert st.server.token in capsys.readouterr().out  # printed for the operator
    port = st.server.port
    assert http_get(port, "/")[0] == 401
    assert http_get(port, f"/?token={st.server.token}")[0] == 200


def test_origin_is_checked_on_upgrade(station):
    st = station()
    port = st.server.port
    assert WsClient(port, headers={"Origin": "http://evil.example"}).status == 403
    assert WsClient(port, headers={"Origin": "http://localhost.evil.example:1"}).status == 403
    assert http_get(port, "/ws")[0] == 426  # not an upgrade


def test_commands_go_through_the_command_channel(station):
    st = station()
    channel = ControlChannel()
    st.attach({"session_id": "t", "camera": "test"}, channel)
    ws = WsClient(st.server.port)
    assert ws.status == 101
    seen = [ws.recv()[1]["type"], ws.recv()[1]["type"]]
    assert seen == ["hello", "session"]
    ws.send({"type": "command", "name": "set_rho", "args": {"value": 0.3}, "id": 5})
    applied = []

    def apply(cmd: Command) -> str:
        applied.append(cmd)
        return "ρ = 0.3"

    for _ in range(100):  # the session's loop drains the channel between frames
        if channel.drain(apply, frame=7):
            break
        threading.Event().wait(0.02)
    assert applied and applied[0].name == "set_rho" and applied[0].args == {"value": 0.3}
    assert applied[0].source.startswith("web ")
    kind, ack = ws.recv()
    assert ack == {
        "type": "ack",
        "id": 5,
        "name": "set_rho",
        "ok": True,
        "message": "ρ = 0.3",
        "frame": 7,
    }
    ws.send({"type": "command", "name": "format_disk", "id": 6})
    assert ws.recv()[1]["ok"] is False  # unknown commands are refused by the channel
    st.detach({"end_reason": "test"})
    ws.send({"type": "command", "name": "pause", "id": 8})
    msgs = [ws.recv()[1] for _ in range(3)]
    assert [m["type"] for m in msgs] == ["session", "ended", "ack"]
    assert msgs[0]["running"] is False
    assert msgs[2]["id"] == 8 and msgs[2]["ok"] is False and "no session" in msgs[2]["message"]
    ws.close()


def test_view_only_refuses_commands(station):
    st = station(controls=False)
    st.attach({"session_id": "t"}, ControlChannel())
    ws = WsClient(st.server.port)
    ws.recv(), ws.recv()
    ws.send({"type": "command", "name": "stop", "id": 1})
    ack = ws.recv()[1]
    assert ack["ok"] is False and "view-only" in ack["message"]
    ws.close()


class _Pipe:
    """A byte stream for the framing tests (what a socket's reader would return)."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def read(self, n: int) -> bytes:
        out, self.data = self.data[:n], self.data[n:]
        return out


@pytest.mark.parametrize("n", [0, 5, 125, 126, 65535, 65536, 200_000])
def test_frames_round_trip_at_every_length_class(n):
    payload = os.urandom(n)
    fin, op, got = read_frame(
        _Pipe(encode_frame(OP_TEXT, payload, mask=b"\x01\x02\x03\x04")), 1 << 20
    )
    assert fin and op == OP_TEXT and got == payload


def test_unmasked_or_oversized_client_frames_are_refused():
    with pytest.raises(ProtocolError):
        read_frame(_Pipe(encode_frame(OP_TEXT, b"hi")), 1 << 20)
    with pytest.raises(ProtocolError) as e:
        read_frame(_Pipe(encode_frame(OP_TEXT, b"x" * 2000, mask=b"abcd")), 1000)
    assert e.value.code == 1009


def test_fragmented_message_and_ping_are_handled():
    import socket

    a, b = socket.socketpair()
    ws = WebSocket(a, a.makefile("rb"))
    m = b"abcd"
    first = bytearray(encode_frame(OP_TEXT, b"hel", mask=m))
    first[0] &= 0x7F  # not final
    b.sendall(bytes(first) + encode_frame(0x9, b"p", mask=m) + encode_frame(0x0, b"lo", mask=m))
    assert ws.recv() == (OP_TEXT, b"hello")
    fin, op, payload = read_frame(b.makefile("rb"), 1000, require_mask=False)
    assert (op, payload) == (0xA, b"p")  # the pong
    a.close()
    b.close()
