"""Commands that start other processes leave none behind, whichever signal ends them: SIGTERM (a
runtime or ``kill``), SIGINT (Ctrl-C) or SIGHUP (the terminal closed)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import psutil
import pytest
import svc

COMMANDS = {
    "demo": ["demo", "--scenes", "ridge", "--seconds", "60", "--rings", "12", "--azimuth-step", "3"],
    "bench": ["bench", "service", "--quick"],
}
SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)


def _serve_children(parent: psutil.Process) -> list[psutil.Process]:
    try:
        return [p for p in parent.children(recursive=True) if "serve" in p.cmdline()]
    except psutil.Error:
        return []


def _gone(proc: psutil.Process) -> bool:
    try:
        return proc.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_the_command_stops_its_services_when_it_is_signalled(tmp_path, command, sig):
    argv = [sys.executable, "-m", "slopemap", *COMMANDS[command]]
    if command == "demo":
        argv += ["--out", str(tmp_path / "out")]
    log = open(tmp_path / "command.log", "wb")
    proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env=svc.service_env(), cwd=tmp_path)
    children: list[psutil.Process] = []
    try:
        parent = psutil.Process(proc.pid)
        children = svc.wait_for(lambda: _serve_children(parent), timeout=60, interval=0.1)
        assert children, f"{command} started no service:\n{(tmp_path / 'command.log').read_text()}"
        time.sleep(0.5)  # the service under way, as when a user gives up on a run
        proc.send_signal(sig)
        proc.wait(30)
        assert svc.wait_for(lambda: all(_gone(c) for c in children), timeout=10), (
            f"{command} left {[c.pid for c in children if not _gone(c)]} running after {sig.name}")
        assert proc.returncode != 0  # it did not finish its work
    finally:
        if proc.poll() is None:
            proc.kill()
        for child in children:  # a failed run's orphans, reparented away from this process
            if not _gone(child):
                child.kill()
        log.close()
