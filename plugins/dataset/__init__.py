"""Built-in plugin ``dataset``: the sink that stores kept samples (images + 7-D poses).

The on-disk format is described in ``docs/dataset.md`` and read back by
:class:`edge.dataset.format.Dataset`.
"""

from __future__ import annotations

from typing import Literal

from edge import ConfigError, PluginContext, Registration, hookimpl
from plugins.dataset.writer import DatasetSink

__all__ = ["DatasetSink", "dataset"]


def dataset(
    ctx: PluginContext,
    *,
    image_format: Literal["png", "jpeg"] = "png",
    jpeg_quality: int = 95,
    png_compression: int = 1,
    png_fast: bool = True,
    pose_unit: Literal["mm", "m"] = "mm",
    fsync: bool = True,
    journal_fsync_every: int = 1,
    min_free_mb: float = 64.0,
    warn_free_mb: float = 512.0,
    object_calibration: str = "",
) -> DatasetSink:
    """The dataset writer. Options (``[sink.dataset]``), sizes in MiB:

    * ``image_format``: ``"png"`` (lossless, default) or ``"jpeg"``;
      ``jpeg_quality`` 1–100; ``png_compression`` 0–9 (zlib level);
    * ``png_fast`` (default on): PNG Sub filter + Huffman-only deflate, about twice as fast
      as zlib's default strategy with adaptive filters on camera frames and no bigger
      (still lossless); off: zlib's default strategy at ``png_compression``;
    * ``pose_unit`` of the stored positions: ``"mm"`` (default, as in the paper) or ``"m"``;
    * ``fsync`` images, folder and journal (off: safe against a killed process, not
      against a power cut); ``journal_fsync_every`` N lines per journal fsync (power-cut
      loss bound: N − 1 samples);
    * ``min_free_mb``: low-water mark; the session stops before writing a sample that
      would leave less free space (0: off, the session stops on the file system's own
      ``ENOSPC``); ``warn_free_mb``: a ``disk_low`` alert below this (0: never);
    * ``object_calibration``: a JSON file stored in the manifest (else
      ``[collect].object_calibration`` if the config has it).

    The folder is the session's ``--out`` (``info.out_dir``, else ``ctx.out_dir``).
    """
    if not 1 <= jpeg_quality <= 100:
        raise ConfigError(f"sink.dataset.jpeg_quality must be 1..100, got {jpeg_quality}")
    if not 0 <= png_compression <= 9:
        raise ConfigError(f"sink.dataset.png_compression must be 0..9, got {png_compression}")
    if journal_fsync_every < 1:
        raise ConfigError(
            f"sink.dataset.journal_fsync_every must be >= 1, got {journal_fsync_every}"
        )
    if min_free_mb < 0:
        raise ConfigError(f"sink.dataset.min_free_mb must be >= 0, got {min_free_mb}")
    return DatasetSink(
        ctx,
        image_format=image_format,
        jpeg_quality=jpeg_quality,
        png_compression=png_compression,
        png_fast=png_fast,
        pose_unit=pose_unit,
        fsync=fsync,
        journal_fsync_every=journal_fsync_every,
        min_free_mb=min_free_mb,
        warn_free_mb=warn_free_mb,
        object_calibration=object_calibration,
    )


@hookimpl
def watchpose_register_sinks() -> list[Registration]:
    return [
        Registration(
            "dataset",
            dataset,
            "writes kept samples (PNG/JPEG + 7-D pose, journal, manifest); kill -9 safe",
        )
    ]
