"""Where the compiled kernels are cached: a cache that cannot be written never stops the service.

The read-only cases use a real read-only bind mount in a private mount namespace (``unshare -m``,
as root: CI's case), since root writes through file modes.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from slopemap.compiled import cache

REPO = Path(__file__).resolve().parents[2]
#: a path under which nothing can be created, not even by root
NOWHERE = Path("/proc/slopemap-no-such-dir")


def test_a_writable_numba_cache_dir_is_used_as_it_is(tmp_path):
    choice = cache.choose(str(tmp_path / "given"), tmp_path / "pkg", tmp_path / "tmp")
    assert (choice.mode, choice.path) == (cache.DIRECTORY, str(tmp_path / "given"))


def test_without_numba_cache_dir_a_writable_install_caches_beside_the_modules(tmp_path):
    choice = cache.choose(None, tmp_path / "pkg", tmp_path / "tmp")
    assert (choice.mode, choice.path) == (cache.IN_TREE, None)


def test_a_read_only_install_caches_in_a_private_temporary_directory(tmp_path):
    choice = cache.choose("", NOWHERE, tmp_path)
    assert choice.mode == cache.PRIVATE and choice.path == str(cache.private_dir(tmp_path))
    assert "read-only" in choice.reason


def test_an_unwritable_numba_cache_dir_falls_back_to_the_private_directory(tmp_path):
    choice = cache.choose(str(NOWHERE), tmp_path / "pkg", tmp_path)
    assert choice.mode == cache.PRIVATE and str(NOWHERE) in choice.reason


def test_with_nothing_writable_the_kernels_compile_in_memory():
    choice = cache.choose(str(NOWHERE), NOWHERE, NOWHERE)
    assert choice.mode == cache.MEMORY and not choice.on_disk and choice.path is None
    assert "in memory" in choice.reason


def _in_private_mounts(script: str, tmp_path: Path, env: dict[str, str] | None = None,
                       timeout_s: float = 180.0) -> subprocess.CompletedProcess:
    """``script`` (sh) in a private mount namespace; skipped where this user may not make one."""
    if shutil.which("unshare") is None or os.geteuid() != 0:
        pytest.skip("needs root and unshare for a private read-only mount")
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"no private mount namespace here: {probe.stderr.decode().strip()}")
    full_env = {**os.environ, "PYTHONPATH": str(REPO / "service"), **(env or {})}
    return subprocess.run(["unshare", "-m", "sh", "-ec", script], capture_output=True, text=True, env=full_env,
                          timeout=timeout_s, cwd=tmp_path)


def test_a_read_only_shipped_cache_is_copied_where_it_can_be_written(tmp_path):
    shipped = tmp_path / "shipped"
    (shipped / "sub").mkdir(parents=True)
    (shipped / "sub" / "kernel.nbi").write_bytes(b"index")
    temp = tmp_path / "tmp"
    temp.mkdir()
    code = ("from pathlib import Path; from slopemap.compiled import cache; "
            f"c = cache.choose({str(shipped)!r}, Path('/proc/x'), Path({str(temp)!r})); print(c.mode, c.path)")
    run = _in_private_mounts(f"mount --bind {shipped} {shipped}; mount -o remount,bind,ro {shipped}; "
                             f"{sys.executable} -c \"{code}\"", tmp_path)
    assert run.returncode == 0, run.stderr
    mode, path = run.stdout.split()
    assert mode == cache.COPIED
    assert (Path(path) / "sub" / "kernel.nbi").read_bytes() == b"index"


def _serve_script(tmp_path: Path, before: str, log_dir: Path) -> str:
    """Start ``slopemap serve`` after ``before`` (sh), wait for its token, stop it; print whether it
    came alive, its exit code, and its log (written in ``log_dir``)."""
    code = f"""
import os, signal, subprocess, sys, time
from slopemap.service.session import endpoints_config, free_loopback_port, loopback_endpoint
import zenoh
ep = loopback_endpoint(free_loopback_port())
log = open({str(log_dir / 'serve.log')!r}, 'wb')
proc = subprocess.Popen([sys.executable, '-m', 'slopemap', 'serve', '--mode', 'peer', '--listen', ep, '--set',
                         'zenoh.overrides={{"scouting/multicast/enabled"=false}}'], stdout=log, stderr=subprocess.STDOUT)
alive = False
with zenoh.open(endpoints_config(mode='peer', connect=[ep], listen=[])) as s:
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and proc.poll() is None and not alive:
        alive = any(r.ok is not None for r in s.liveliness().get('robot/slope_map/alive', timeout=1.0))
proc.send_signal(signal.SIGTERM)
rc = proc.wait(30)
print('ALIVE' if alive else 'DEAD', rc)
print(open({str(log_dir / 'serve.log')!r}).read())
"""
    (tmp_path / "probe.py").write_text(code)
    return f"{before}\n{sys.executable} {tmp_path / 'probe.py'}"


def _outcome(run: subprocess.CompletedProcess) -> tuple[list[str], str]:
    first, _, log = run.stdout.partition("\n")
    return first.split(), log


def test_serve_from_a_read_only_install_with_no_writable_cache_starts_and_says_so(tmp_path):
    # The image's failure, reproduced: the install (here the checkout's package) read-only, no
    # NUMBA_CACHE_DIR, no home, and every temporary directory read-only too (the log on a tmpfs of its own).
    package = REPO / "service" / "slopemap" / "compiled"
    logs = tmp_path / "logs"
    logs.mkdir()
    before = (f"mount --bind {package} {package}; mount -o remount,bind,ro {package}; "
              "mount --bind /tmp /tmp; mount -o remount,bind,ro /tmp; "
              "mount --bind /var/tmp /var/tmp; mount -o remount,bind,ro /var/tmp; "
              f"mount -t tmpfs -o size=1m tmpfs {logs}")
    run = _in_private_mounts(_serve_script(tmp_path, before, logs), tmp_path,
                             env={"HOME": "/nonexistent", "NUMBA_CACHE_DIR": ""})
    (alive, log) = _outcome(run)
    assert run.returncode == 0 and alive == ["ALIVE", "0"], run.stdout + run.stderr
    assert "kernels compiled, compiled in memory (the install at" in log, log


def test_serve_with_a_cache_on_a_full_disk_compiles_in_memory(tmp_path):
    # A 64 KiB file system: the cache directory can be made, the machine code cannot be written.
    full = tmp_path / "full"
    full.mkdir()
    run = _in_private_mounts(_serve_script(tmp_path, f"mount -t tmpfs -o size=64k tmpfs {full}", tmp_path), tmp_path,
                             env={"NUMBA_CACHE_DIR": str(full)})
    (alive, log) = _outcome(run)
    assert run.returncode == 0 and alive == ["ALIVE", "0"], run.stdout + run.stderr
    assert "compiled in memory: writing the cache failed" in log, log
