"""SIGTERM and SIGINT as an event a command's loop waits on."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class Stop(threading.Event):
    """Set by SIGTERM or SIGINT; ``signal_name`` says which came first (None: none yet)."""

    def __init__(self) -> None:
        super().__init__()
        self.signal_name: str | None = None


@contextlib.contextmanager
def stop_on_signals() -> Iterator[Stop]:
    """Within the block, SIGTERM and SIGINT set the :class:`Stop` it yields instead of raising
    (SIGINT) or ending the process (SIGTERM); the previous handlers come back after it.

    The handler only sets the event: a handler that takes locks or logs can deadlock the thread it
    interrupts.
    """
    event = Stop()

    def on_signal(signum: int, _frame: object) -> None:
        if event.signal_name is None:
            event.signal_name = signal.Signals(signum).name
        event.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield event
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
