"""The live view's server options, declared once: the ``[sink.live-view]`` keys that the
sink hands to its station, the station to its web server and hub."""

from __future__ import annotations

from dataclasses import dataclass

from edge import ConfigError


@dataclass(frozen=True)
class ServerOptions:
    """Where the page is served and what it may do.

    ``host`` and ``port`` (0 = a free one) are where the server listens; ``token`` is
    required off loopback (generated and printed when empty); ``allowed_origins`` the
    ``Origin`` headers accepted besides the page's own; ``controls`` False makes the page
    view-only; ``jpeg_quality`` (1 … 100), ``max_width`` (px; wider frames are scaled
    down) and ``max_in_flight`` (frames sent but not yet drawn, per page) are the hub's.
    """

    host: str = "127.0.0.1"
    port: int = 8321
    token: str = ""
    allowed_origins: tuple[str, ...] = ()
    controls: bool = True
    jpeg_quality: int = 80
    max_width: int = 1280
    max_in_flight: int = 1

    def __post_init__(self) -> None:
        """One :class:`ConfigError` naming the first bad value (as a config key)."""
        if self.max_width < 64:
            raise ConfigError(f"sink.live-view.max_width must be ≥ 64 px, got {self.max_width}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(
                f"sink.live-view.jpeg_quality must be in 1 … 100, got {self.jpeg_quality}"
            )
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"sink.live-view.port must be in 0 … 65535, got {self.port}")
        if self.max_in_flight < 1:
            raise ConfigError(f"sink.live-view.max_in_flight must be ≥ 1, got {self.max_in_flight}")
        object.__setattr__(self, "allowed_origins", tuple(self.allowed_origins))
