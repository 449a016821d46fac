"""The command channel: controls that reach a running session from other threads.

A live view, a robot or a test submits a :class:`Command` from any thread; the frame loop
applies it on the processing thread *between* frames (so a command never sees a frame
half-processed), logs it and acknowledges it with an :class:`Ack` through the
:class:`concurrent.futures.Future` that :meth:`ControlChannel.submit` returned.

Commands every session knows (the host applies ``stop`` itself; the others go to the
session's processor, which may refuse what it does not support):

===============  ==========================================  ==============================
name             args                                         effect
===============  ==========================================  ==============================
``pause``        —                                            frames go on, nothing is kept
``resume``       —                                            keeping frames again
``stop``         —                                            end the session (queued frames
                                                              are still processed)
``reset_shell``  ``shell_m`` (float, m)                       forget the kept viewpoints of
                                                              that ball (the dataset keeps
                                                              its samples)
``skip_shell``   ``shell_m`` (float, m)                       the hint gives up that ball's
                                                              remaining targets and sends
                                                              the operator to the nearest
                                                              shell still below the goal
``set_lambda``   ``value`` (chord); ``shell_m`` (optional)   λ of one shell, or all
``set_rho``      ``value`` (Crete blur, (0, 1])               the blur gate's threshold
===============  ==========================================  ==============================
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from edge.errors import WatchPoseError

log = logging.getLogger("watchpose.control")

COMMANDS = ("pause", "resume", "stop", "reset_shell", "skip_shell", "set_lambda", "set_rho")


class CommandRefused(WatchPoseError):
    """A command that cannot be carried out (unknown, bad argument, not supported by the
    session's processor); its message says why and is sent back in the :class:`Ack`."""


@dataclass(frozen=True)
class Command:
    """One control: ``name`` (one of :data:`COMMANDS`) and its ``args``."""

    name: str
    args: dict[str, Any] = field(default_factory=dict)
    source: str = ""  # who sent it (for the log): "web", "test" …

    def number(self, key: str, *, required: bool = True) -> float | None:
        """``args[key]`` as a float; :class:`CommandRefused` if missing or not a number."""
        if key not in self.args or self.args[key] is None:
            if required:
                raise CommandRefused(f"{self.name}: needs '{key}'")
            return None
        value = self.args[key]
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise CommandRefused(f"{self.name}: '{key}' must be a number, got {value!r}")
        try:
            return float(value)
        except ValueError:
            raise CommandRefused(f"{self.name}: '{key}' must be a number, got {value!r}") from None


@dataclass(frozen=True)
class Ack:
    """The answer to one command: ``ok`` and, in words, what was done or why not;
    ``frame`` is the number of frames processed when it was applied."""

    command: Command
    ok: bool
    message: str
    frame: int
    t_unix_s: float


class ControlChannel:
    """Thread-safe queue of commands, drained by the frame loop between frames."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[tuple[Command, Future[Ack]]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self.acks: list[Ack] = []  # every acknowledgement of the session, in order

    def submit(self, command: Command) -> Future[Ack]:
        """Queue ``command`` (any thread); the future resolves once the loop applied it.

        An unknown command name is refused at once (the future is already done)."""
        future: Future[Ack] = Future()
        if command.name not in COMMANDS:
            self._finish(
                future,
                Ack(command, False, f"unknown command '{command.name}'; valid: "
                    + ", ".join(COMMANDS), -1, time.time()),
            )  # fmt: skip
            return future
        self._queue.put((command, future))
        return future

    def drain(self, apply: Callable[[Command], str], frame: int) -> list[Ack]:
        """Apply every queued command in order (processing thread only)."""
        done: list[Ack] = []
        while True:
            try:
                command, future = self._queue.get_nowait()
            except queue.Empty:
                return done
            try:
                ack = Ack(command, True, apply(command), frame, time.time())
            except CommandRefused as exc:
                ack = Ack(command, False, str(exc), frame, time.time())
            except Exception as exc:  # a processor bug must not end the session
                log.exception("command %s raised", command.name)
                ack = Ack(command, False, f"{type(exc).__name__}: {exc}", frame, time.time())
            self._finish(future, ack)
            done.append(ack)

    def _finish(self, future: Future[Ack], ack: Ack) -> None:
        with self._lock:
            self.acks.append(ack)
        who = f" from {ack.command.source}" if ack.command.source else ""
        args = f" {ack.command.args}" if ack.command.args else ""
        if ack.ok:
            log.info("command %s%s%s: %s", ack.command.name, args, who, ack.message)
        else:
            log.warning("command %s%s%s refused: %s", ack.command.name, args, who, ack.message)
        future.set_result(ack)
