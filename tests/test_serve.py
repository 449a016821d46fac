"""``watchpose serve``: the page stays up between runs; a run starts from the page (or
``--start``), shows there, and stops from it."""

from __future__ import annotations

import json
import socket
import threading

from liveview_client import WsClient, http_get

from edge.cli import main

SMALL = [
    "--camera",
    "sim",
    "--tracker",
    "aruco",
    "--sink",
    "dataset",
    "--set",
    "camera.sim.width=320",
    "--set",
    "camera.sim.height=240",
    "--set",
    "sink.live-view.video=false",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_starts_and_stops_a_run_from_the_page(tmp_path):
    port = free_port()
    rc: list[int] = []
    t = threading.Thread(
        target=lambda: rc.append(
            main(
                [
                    "--log-level",
                    "warning",
                    "serve",
                    *SMALL,
                    "--port",
                    str(port),
                    "--runs",
                    str(tmp_path),
                    "--once",
                ]
            )
        )
    )
    t.start()
    try:
        for _ in range(100):  # the page is up before any run
            try:
                if http_get(port, "/")[0] == 200:
                    break
            except OSError:
                threading.Event().wait(0.05)
        ws = WsClient(port)
        assert ws.status == 101
        hello = ws.recv()[1]
        assert hello["type"] == "hello" and hello["launcher"]["modes"][0] == "collect"
        assert hello["launcher"]["running"] is None
        ws.send({"type": "start", "mode": "collect", "id": 1})
        seen = []
        while not any(m.get("type") == "frame" for m in seen):
            kind, m = ws.recv()
            seen.append({"type": "frame"} if kind == "frame" else m)
            if kind == "frame":
                ws.send({"type": "ack"})
        session = next(m for m in seen if m.get("type") == "session")
        assert session["running"] and session["camera"] == "sim" and session["controls"]
        ack = next(m for m in seen if m.get("type") == "ack")
        assert ack["ok"] and "collect started" in ack["message"]
        ws.send({"type": "start", "mode": "collect", "id": 2})  # one run at a time
        ws.send({"type": "stop_run", "id": 3})
        acks = {}
        while "ended" not in acks:
            kind, m = ws.recv()
            if kind == "frame":
                ws.send({"type": "ack"})
            elif m["type"] in ("ack", "ended"):
                acks[m.get("id", m["type"])] = m
        assert acks[2]["ok"] is False and "stop it first" in acks[2]["message"]
        assert acks[3]["ok"]
        assert acks["ended"]["summary"]["end_reason"] == "stopped by command from serve"
        ws.close()
    finally:
        t.join(timeout=60)
    assert rc == [0]
    runs = list(tmp_path.glob("collect-*"))
    assert len(runs) == 1 and json.loads((runs[0] / "manifest.json").read_text())
