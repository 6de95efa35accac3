"""Progress of a long command on stderr: a bar redrawn in place on a TTY, a few plain lines in a log."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """One task at a time: :meth:`start`, then :meth:`update` as it goes, then :meth:`finish`.

    On a TTY a bar is redrawn in place, at most every ``redraw_s``; elsewhere (a CI log, a file) one
    plain line is written at 0, 25, 50 and 75 %, and one closing line.

    Args:
        stream: where to write (default: stderr).
        enabled: False writes nothing (``--quiet``).
        width: characters of the bar.
        redraw_s: least time between two redraws on a TTY, s.
    """

    def __init__(self, stream: TextIO | None = None, *, enabled: bool = True, width: int = 24,
                 redraw_s: float = 0.1) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and bool(getattr(self.stream, "isatty", lambda: False)())
        self.width = width
        self.redraw_s = redraw_s
        self._label, self._unit = "", ""
        self._total: float = 1
        self._t0 = time.monotonic()
        self._last_draw = -float("inf")
        self._quarter = -1

    def start(self, label: str, total: float, unit: str = "clouds") -> None:
        """A new task of ``total`` ``unit`` (an int count, or a float such as seconds of bag time)."""
        self._label, self._unit = label, unit
        self._total = total if total > 0 else 1
        self._t0, self._last_draw, self._quarter = time.monotonic(), -float("inf"), -1
        self.update(0)

    def note(self, text: str) -> None:
        """A line of its own above the bar (a hint, such as how to watch the task live)."""
        if not self.enabled:
            return
        self.stream.write(("\r\033[K" if self.tty else "") + text + "\n")
        self._last_draw = -float("inf")  # the bar was wiped: draw it again at the next update
        self.stream.flush()

    def _amount(self, value: float) -> str:
        return f"{value:.1f}" if isinstance(self._total, float) else f"{int(value)}"

    def update(self, done: float, note: str = "") -> None:
        """``done`` of the total so far; ``note`` is appended (e.g. ``"x4.0, 120 clouds"``)."""
        if not self.enabled:
            return
        now = time.monotonic()
        elapsed = now - self._t0
        frac = min(1.0, max(0.0, done / self._total))
        tail = f"  {note}" if note else ""
        if self.tty:
            if now - self._last_draw < self.redraw_s:
                return
            self._last_draw = now
            filled = int(self.width * frac)
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(f"\r{self._label} [{bar}] {self._amount(done)}/{self._amount(self._total)} "
                              f"{self._unit} {elapsed:5.1f} s{tail}")
            self.stream.flush()
            return
        quarter = int(4 * frac)
        if quarter > self._quarter and frac < 1.0:
            self._quarter = quarter
            self.stream.write(f"{self._label}: {self._amount(done)}/{self._amount(self._total)} {self._unit}, "
                              f"{elapsed:.1f} s{tail}\n")
            self.stream.flush()

    def finish(self, note: str = "", done: float | None = None) -> None:
        """The closing line: ``done`` (default: the whole total) of the total, the time it took and
        ``note``; a task that ended early (a vehicle at its goal) says where it ended."""
        if not self.enabled:
            return
        elapsed = time.monotonic() - self._t0
        if self.tty:
            self.stream.write("\r\033[K")
        total = self._amount(self._total)
        head = total if done is None else self._amount(done)
        self.stream.write(f"{self._label}: {head}/{total} {self._unit} in {elapsed:.1f} s"
                          + (f"; {note}" if note else "") + "\n")
        self.stream.flush()

    def abort(self) -> None:
        """End the bar's line, so an error message starts on a line of its own."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
