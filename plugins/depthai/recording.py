"""DepthAI's own recordings, for the ``replay`` camera: the timestamps in the ``.mcap`` of
``ImgFrame`` metadata that ``RecordVideo`` (and holistic recording) writes beside the
video, and the holistic recording's ``.tar`` unpacked to its video + metadata pairs.

The metadata is read with DepthAI itself (``ReplayMetadataOnly`` on a host-only pipeline),
so it needs the ``depthai`` extra; the pixels come from the video through OpenCV.
"""

from __future__ import annotations

import datetime as _dt
import tarfile
from pathlib import Path

from edge import ConfigError, InputError
from plugins.depthai.convert import dai_module, ns_of

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mjpeg", ".h264", ".h265")


def recording_timestamps(mcap: str | Path) -> list[int]:
    """The ``t_ns`` of every frame in a DepthAI metadata recording (host-synced clock)."""
    dai = dai_module()
    p = dai.Pipeline(False)
    node = p.create(dai.node.ReplayMetadataOnly)
    node.setReplayFile(Path(mcap))
    node.setLoop(False)
    q = node.out.createOutputQueue(maxSize=64, blocking=True)  # lose no message
    p.start()
    out: list[int] = []
    try:
        while True:
            try:
                msg = q.get(_dt.timedelta(seconds=1))
            except dai.MessageQueue.QueueException:
                break
            if msg is None:
                break
            out.append(ns_of(msg.getTimestamp()))
    finally:
        p.stop()
    if not out:
        raise InputError(f"{mcap}: no frame metadata in this DepthAI recording")
    return out


def unpack_holistic(tar_path: str | Path, dest: str | Path, stream: str = "") -> Path:
    """Unpack a holistic recording (``.tar``) into ``dest``; return the video of ``stream``
    (a file stem such as ``CAM_A``; "" = the first video that has its ``.mcap``)."""
    dest = Path(dest)
    try:
        with tarfile.open(tar_path) as tar:
            tar.extractall(dest, filter="data")
    except (tarfile.TarError, OSError) as exc:
        raise ConfigError(
            f"replay: {tar_path} is not a readable recording archive: {exc}"
        ) from None
    videos = sorted(p for p in dest.rglob("*") if p.suffix.lower() in VIDEO_SUFFIXES)
    paired = [v for v in videos if v.with_suffix(".mcap").exists()]
    pick = [v for v in paired if not stream or v.stem == stream]
    if not pick:
        names = ", ".join(v.stem for v in paired) or "none"
        raise ConfigError(f"replay: no video stream {stream!r} in {tar_path}; streams: {names}")
    return pick[0]
