"""The pixel formats of a V4L2 node, asked with ``VIDIOC_ENUM_FMT`` (linux/videodev2.h).

``struct v4l2_fmtdesc`` is 64 bytes: ``index`` (u32), ``type`` (u32, 1 =
V4L2_BUF_TYPE_VIDEO_CAPTURE), ``flags`` (u32), ``description`` (char[32]),
``pixelformat`` (u32, a FOURCC), ``mbus_code`` (u32), 3 reserved u32. The ioctl number is
``_IOWR('V', 2, struct v4l2_fmtdesc)`` = 0xC0405602. The driver answers EINVAL past the
last format. Needs a real device: not exercised on the development machines.
"""

from __future__ import annotations

import fcntl
import os
import struct

VIDIOC_ENUM_FMT = 0xC0405602
V4L2_BUF_TYPE_VIDEO_CAPTURE = 1
FMTDESC = struct.Struct("<III32sII3I")


def fourcc_str(code: int) -> str:
    return "".join(chr((code >> (8 * k)) & 0xFF) for k in range(4))


def unpack_fmtdesc(buf: bytes) -> tuple[str, str]:
    """``(FOURCC, description)`` of one ``v4l2_fmtdesc``."""
    _i, _t, _f, desc, pixfmt, _m, *_ = FMTDESC.unpack(buf)
    return fourcc_str(pixfmt), desc.split(b"\0", 1)[0].decode("ascii", "replace")


def list_formats(path: str, max_formats: int = 64) -> list[tuple[str, str]]:
    """``[(FOURCC, description)]`` of the capture formats of ``path``; [] when the node
    cannot be opened or queried (busy, no permission, not a capture node)."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    except OSError:
        return []
    out = []
    try:
        for i in range(max_formats):
            buf = bytearray(FMTDESC.pack(i, V4L2_BUF_TYPE_VIDEO_CAPTURE, 0, b"", 0, 0, 0, 0, 0))
            try:
                fcntl.ioctl(fd, VIDIOC_ENUM_FMT, buf)
            except OSError:
                break
            out.append(unpack_fmtdesc(bytes(buf)))
    finally:
        os.close(fd)
    return out
