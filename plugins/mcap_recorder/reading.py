"""Reading a WatchPose MCAP recording back, in file order, also when it was cut short.

:class:`RecordingReader` streams the file (``mcap.stream_reader.StreamReader``, chunk
CRCs checked) and yields :class:`Message` records. A file that ends without its footer —
a power cut, a full disk, a killed process — is read up to its last complete record:
:attr:`RecordingReader.truncated` is then True and :attr:`RecordingReader.end_offset`
the byte offset where the readable part ends, so the caller can say where it stopped.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from edge import CameraError


@dataclass(frozen=True)
class RecordedMessage:
    """One message: its topic, schema name, encoding, log time (Unix ns) and bytes."""

    topic: str
    schema: str
    encoding: str
    log_time: int
    data: bytes

    def json(self) -> dict[str, Any]:
        obj = json.loads(self.data)
        return obj if isinstance(obj, dict) else {}


class RecordingReader:
    """Sequential reader of one recording (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.size = self.path.stat().st_size
        self.truncated = False
        self.complete = False
        self.end_offset = 0
        self.error = ""
        self.metadata: dict[str, dict[str, str]] = {}
        self._file = open(self.path, "rb")  # noqa: SIM115 (closed in close())

    def messages(self) -> Iterator[RecordedMessage]:
        channels: dict[int, Channel] = {}
        schemas: dict[int, Schema] = {}
        f = self._file
        try:
            reader = StreamReader(f, validate_crcs=True)
            for record in reader.records:
                self.end_offset = f.tell()
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        continue
                    sc = schemas.get(ch.schema_id)
                    yield RecordedMessage(
                        ch.topic,
                        sc.name if sc else "",
                        ch.message_encoding,
                        record.log_time,
                        record.data,
                    )
                elif isinstance(record, Footer):
                    self.complete = True
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
        except (McapError, CRCValidationError, struct.error, ValueError, EOFError) as exc:
            if self.end_offset == 0 and not channels:
                raise CameraError(f"replay: {self.path} is not an MCAP recording ({exc})") from None
            self.truncated = True
            self.error = type(exc).__name__
        except OSError as exc:
            raise CameraError(f"replay: cannot read {self.path}: {exc}") from None
        if not self.complete and not self.truncated:
            self.truncated = True  # ended without a footer at a record boundary

    def close(self) -> None:
        self._file.close()
