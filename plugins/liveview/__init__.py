"""The ``live-view`` sink: the session on a web page the device serves.

* :mod:`plugins.liveview.sink` — the sink (frames, samples, alerts → the page);
* :mod:`plugins.liveview.station` — one server's hub, the session it shows, the launcher
  of ``watchpose serve``;
* :mod:`plugins.liveview.hub` — newest frame, JPEG on demand, pages and back-pressure;
* :mod:`plugins.liveview.server` — HTTP, assets, token, origin and host checks;
* :mod:`plugins.liveview.ws` — WebSocket framing (RFC 6455, standard library only);
* :mod:`plugins.liveview.video` — the view kept as ``live_view.avi`` + ``live_view.jpg``;
* ``page/`` — the page: ``index.html``, ``app.js``, ``style.css`` (no other asset, no CDN).
"""

from __future__ import annotations

from edge import Alert, Registration, hookimpl


@hookimpl
def watchpose_register_sinks() -> list[Registration]:
    from plugins.liveview.sink import LiveViewSink

    return [
        Registration(
            "live-view",
            LiveViewSink,
            "the session on the device's web page (AR view, balls, coverage, controls); "
            "also live_view.avi + .jpg",
        )
    ]


@hookimpl
def watchpose_warning_raised(alert: Alert) -> None:
    """Alerts reach every running live view's pages (never dropped with frames)."""
    from plugins.liveview.sink import forward_alert

    forward_alert(alert)
