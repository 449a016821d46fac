"""Issue 27: the device page against a crowd on the network — idle unauthenticated
sockets closed, at most 64 of them at once, short tokens refused off loopback, 10 wrong
tokens a minute → 429 for a minute (an injected clock, no sleeps), the token never in
the log, deeply nested JSON refused with the server up. Every socket talks to 127.0.0.1;
every wait is bounded and none asserts a duration."""

from __future__ import annotations

import logging
import socket
import time

import pytest
from liveview_client import WsClient, http_get

from edge import ConfigError
from plugins.liveview.hub import Hub
from plugins.liveview.options import ServerOptions
from plugins.liveview.ratelimit import FailureLimiter
from plugins.liveview.server import (
    IDLE_TIMEOUT_S,
    MAX_PENDING,
    LiveServer,
    redact,
    resolve_token,
)
from plugins.liveview.station import Station
from plugins.liveview.ws import OP_TEXT, encode_frame

TOKEN = "a-token-of-24-characters"


class Clock:
    """A clock the test steps by hand."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def serve():
    made: list[LiveServer] = []

    def make(**kw) -> LiveServer:
        srv = LiveServer(Hub(), ServerOptions(port=0, token=kw.pop("token", "")), **kw)
        srv.start()
        made.append(srv)
        return srv

    yield make
    for srv in made:
        srv.close()


def wait_until(cond, what: str, limit_s: float = 20.0) -> None:
    """Poll ``cond`` (bounded); fails naming ``what`` — never a timing assertion."""
    deadline = time.monotonic() + limit_s
    while not cond():
        assert time.monotonic() < deadline, f"gave up waiting for {what}"
        time.sleep(0.02)


def closed_by_server(sock: socket.socket) -> bool:
    """True once the server has closed ``sock`` (EOF or reset)."""
    try:
        return sock.recv(1) == b""
    except ConnectionResetError:
        return True


def test_the_defaults_are_the_issue_s_figures() -> None:
    assert IDLE_TIMEOUT_S <= 10 and MAX_PENDING == 64


def test_an_idle_unauthenticated_socket_is_closed(serve) -> None:
    srv = serve(idle_timeout_s=0.3)
    with socket.create_connection(("127.0.0.1", srv.port), timeout=20) as s:
        assert closed_by_server(s)  # recv returns once the server gives up on it
    wait_until(lambda: srv.httpd.pending == 0, "the idle connection to be released")


def test_at_most_max_pending_idle_sockets_are_held(serve) -> None:
    srv = serve(token=TOKEN, max_pending=8)
    idle = [socket.create_connection(("127.0.0.1", srv.port), timeout=20) for _ in range(8)]
    try:
        wait_until(lambda: srv.httpd.pending == 8, "8 pending connections")
        with socket.create_connection(("127.0.0.1", srv.port), timeout=20) as extra:
            assert closed_by_server(extra)  # turned away at once
        assert srv.httpd.turned_away >= 1
        idle.pop().close()
        wait_until(lambda: srv.httpd.pending == 7, "a slot to free up")
        assert http_get(srv.port, f"/?token={TOKEN}")[0] == 200  # served again
    finally:
        for s in idle:
            s.close()


def test_a_short_token_is_refused_off_loopback() -> None:
    with pytest.raises(ConfigError, match="at least 16 characters, got 1"):
        Station(ServerOptions(host="0.0.0.0", port=0, token="x"))
    st = Station(ServerOptions(host="0.0.0.0", port=0))
    try:  # generated: 16 random bytes = 128 bits, URL-safe base64 without padding
        assert st.server.generated_token and len(st.server.token) == 22
    finally:
        st.close()
    st = Station(ServerOptions(host="0.0.0.0", port=0, token="sixteen-chars-ok"))
    st.close()


def test_ten_wrong_tokens_a_minute_get_429_for_a_minute(serve) -> None:
    clock = Clock()
    srv = serve(token=TOKEN, clock=clock)
    for _ in range(9):
        assert http_get(srv.port, "/?token=wrong")[0] == 401
    assert http_get(srv.port, f"/?token={TOKEN}")[0] == 200  # 9 do not block
    assert http_get(srv.port, "/", {"Cookie": "watchpose_token=nope"})[0] == 401  # the 10th
    code, headers, _ = http_get(srv.port, f"/?token={TOKEN}")
    assert code == 429 and headers["retry-after"] == "60"  # even with the right token
    clock.now += 59.0
    assert http_get(srv.port, f"/?token={TOKEN}")[0] == 429
    clock.now += 1.5
    assert http_get(srv.port, f"/?token={TOKEN}")[0] == 200


def test_failures_older_than_a_minute_do_not_count() -> None:
    clock = Clock()
    lim = FailureLimiter(clock=clock)
    for _ in range(9):
        assert not lim.failed("10.0.0.1")
    clock.now += 61.0
    assert not lim.failed("10.0.0.1") and lim.retry_after("10.0.0.1") == 0
    assert not lim.failed("10.0.0.2")  # addresses are counted apart
    small = FailureLimiter(clock=clock, max_addresses=3)
    for i in range(100):  # memory stays bounded
        small.failed(f"10.1.0.{i}")
    assert len(small._failures) == 3


def test_the_token_is_never_logged(caplog, capsys, monkeypatch) -> None:
    monkeypatch.setattr("sys.stdout.isatty", lambda: False)
    caplog.set_level(logging.DEBUG, logger="watchpose")
    st = Station(ServerOptions(host="0.0.0.0", port=0, token=TOKEN))
    st.start()
    try:
        assert http_get(st.server.port, f"/?token={TOKEN}")[0] == 200
        assert http_get(st.server.port, "/?token=guess&x=1")[0] == 401
    finally:
        st.close()
    text = "\n".join(r.getMessage() for r in caplog.records)
    assert "live view http:" in text and "token=…" in text  # request lines are logged …
    assert TOKEN not in text and "guess" not in text  # … without the token
    assert TOKEN not in capsys.readouterr().out  # a given token is not printed into a pipe
    assert redact("GET /?a=1&token=abc HTTP/1.1") == "GET /?a=1&token=… HTTP/1.1"


def test_a_generated_token_is_printed_once_and_not_logged(caplog, capsys) -> None:
    caplog.set_level(logging.DEBUG, logger="watchpose")
    st = Station(ServerOptions(host="0.0.0.0", port=0))
    st.start()
    st.close()
    assert capsys.readouterr().out.count(st.server.token) == 1
    assert st.server.token not in "\n".join(r.getMessage() for r in caplog.records)


def test_the_token_from_a_file_or_the_environment(tmp_path) -> None:
    f = tmp_path / "token"
    f.write_text(TOKEN + "\n")
    assert resolve_token("", str(f), env={}) == TOKEN
    assert resolve_token("", "", env={"WATCHPOSE_TOKEN": TOKEN}) == TOKEN
    assert resolve_token("given-in-config!", str(f), env={}) == "given-in-config!"
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ConfigError, match="holds no token"):
        resolve_token("", str(tmp_path / "empty"))
    with pytest.raises(ConfigError, match="cannot read"):
        resolve_token("", str(tmp_path / "missing"))


def test_deeply_nested_json_is_refused_and_the_server_stays_up(serve) -> None:
    srv = serve()
    ws = WsClient(srv.port)
    assert ws.status == 101 and ws.recv()[1]["type"] == "hello"
    ws.sock.sendall(encode_frame(OP_TEXT, b"[" * 200_000, mask=b"\x01\x02\x03\x04"))
    for _ in range(10):  # the hello may be followed by the session; bounded
        kind, msg = ws.recv()
        if kind == "text" and msg.get("type") == "error":
            break
    else:
        pytest.fail("no error message for the nested JSON")
    assert "JSON" in msg["message"]
    ws.send({"type": "ack"})  # the same socket still works
    ws.close()
    assert http_get(srv.port, "/")[0] == 200
