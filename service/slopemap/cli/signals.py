"""The signals that end a command: SIGTERM (a container runtime, systemd, ``kill``), SIGINT (Ctrl-C)
and SIGHUP (its terminal closed). A command's loop waits on them as an event
(:func:`stop_on_signals`), or a command that runs other processes takes each as Ctrl-C
(:func:`interrupt_on_signals`), so that its ``finally`` blocks stop those processes: none is left
behind, whichever signal came."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


#: the signals that end a command
ENDING = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)


class Stop(threading.Event):
    """Set by SIGTERM, SIGINT or SIGHUP; ``signal_name`` says which came first (None: none yet)."""

    def __init__(self) -> None:
        super().__init__()
        self.signal_name: str | None = None


@contextlib.contextmanager
def stop_on_signals() -> Iterator[Stop]:
    """Within the block, SIGTERM, SIGINT and SIGHUP set the :class:`Stop` it yields instead of
    raising (SIGINT) or ending the process (SIGTERM, SIGHUP); the previous handlers come back after it.

    The handler only sets the event: a handler that takes locks or logs can deadlock the thread it
    interrupts.
    """
    event = Stop()

    def on_signal(signum: int, _frame: object) -> None:
        if event.signal_name is None:
            event.signal_name = signal.Signals(signum).name
        event.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in ENDING}
    try:
        yield event
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def interrupt_on_signals() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP raise :class:`KeyboardInterrupt` in the main thread, as
    SIGINT does, instead of ending the process at once: the ``finally`` blocks that stop child
    processes run. The previous handlers come back after it."""

    def on_signal(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
