"""The ``mcap`` sink: the session as an MCAP recording (Foxglove schemas), replayable.

* :mod:`plugins.mcap_recorder.recorder` — the sink;
* :mod:`plugins.mcap_recorder.topics` — topics, schemas, time stamps of a recording;
* :mod:`plugins.mcap_recorder.reading` — reading a recording back, also a cut one (the
  ``replay`` camera and its ``replay-imu`` motion source use it).
"""

from __future__ import annotations

from edge import Alert, Registration, hookimpl


@hookimpl
def watchpose_register_sinks() -> list[Registration]:
    from plugins.mcap_recorder.recorder import McapRecorder

    return [
        Registration(
            "mcap",
            McapRecorder,
            "records the session to MCAP (frames JPEG or lossless PNG, poses, IMU, decisions)",
        )
    ]


@hookimpl
def watchpose_warning_raised(alert: Alert) -> None:
    from plugins.mcap_recorder.recorder import forward_alert

    forward_alert(alert)
