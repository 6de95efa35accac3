"""`slopemap serve` as a child process: how the demo, the benchmarks and the tests run the service.

The child is ``python -m slopemap serve FLAGS`` with stdout and stderr in one log file, so a
failure can be explained by the log's last lines. It is stopped as a container runtime would:
SIGTERM, then SIGKILL after a timeout.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path


def child_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (default: this process's environment) without ``SLOPEMAP_*`` variables (in any case,
    as the config reads them), so only the flags configure the child, and with Zenoh's own log kept
    to errors unless set."""
    env = {k: v for k, v in (os.environ if base is None else base).items() if not k.upper().startswith("SLOPEMAP_")}
    env.setdefault("RUST_LOG", "error")
    return env


def tail(path: Path, lines: int = 15) -> str:
    """The last ``lines`` lines of a text file ('' if unreadable)."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.rstrip().splitlines()[-lines:])


class ServiceProcess:
    """``python -m slopemap serve FLAGS`` with stdout and stderr going to ``log_path``.

    Args:
        flags: the flags of ``slopemap serve``.
        log_path: file that receives the child's output (created, truncated).
        env: the child's environment (default: :func:`child_env`).
        cwd: the child's working directory (default: this process's).

    Raises:
        OSError: the interpreter could not be started.
    """

    def __init__(self, flags: Sequence[str], log_path: Path, *, env: Mapping[str, str] | None = None,
                 cwd: str | Path | None = None) -> None:
        self.flags = list(flags)
        self.log_path = Path(log_path)
        self.command = [sys.executable, "-m", "slopemap", "serve", *self.flags]
        self._log = open(self.log_path, "wb")
        try:
            self.proc = subprocess.Popen(self.command, stdout=self._log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, env=dict(env) if env is not None else child_env(),
                                         cwd=None if cwd is None else str(cwd))
        except OSError:
            self._log.close()
            raise

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        """The exit code, or None while it runs."""
        return self.proc.poll()

    def log_text(self) -> str:
        """Everything the child has written so far."""
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def log_tail(self, lines: int = 15) -> str:
        self._log.flush()
        return tail(self.log_path, lines)

    def exit_report(self, what: str) -> str:
        """``what`` with the exit code and the log's last lines: the message for a child that exited
        while it should run."""
        code = self.proc.poll()
        text = self.log_tail()
        return (f"{what} (exit code {code}); its log {self.log_path}:\n{text}" if text
                else f"{what} (exit code {code}); its log {self.log_path} is empty")

    def stop(self, timeout: float = 15.0) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout`` s; the exit code (None if it had to be killed)."""
        code = self.proc.poll()
        if code is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                code = self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
                code = None
        self._log.close()
        return code

    def close(self) -> None:
        """Kill the child if it still runs (no grace period) and close the log."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self._log.close()

    def __enter__(self) -> ServiceProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
