"""Where numba keeps the compiled kernels, chosen so that a cache that cannot be written never stops
the service.

numba's ``cache=True`` raises at import when it finds no directory it can write (a root-owned
install run by another user with no home, a read-only root file system), and a full disk makes the
first compile fail. This module picks, once, before the kernel modules are compiled:

1. ``NUMBA_CACHE_DIR`` when set and writable;
2. ``NUMBA_CACHE_DIR`` when set, readable but not writable (a cache shipped in an image on a
   read-only file system): copied to a private directory under the temporary directory, so its
   kernels load instead of compiling;
3. numba's own place, beside these modules, when writable (a developer's checkout or venv);
4. a private directory under the temporary directory (``/tmp``, a tmpfs in the container);
5. none: the kernels compile in memory at every start.

:func:`disable_disk_cache` turns the disk cache off for kernels already built, for a disk that
fills up after the choice was made. Standard library and numba only; the caller logs
:data:`CHOICE`.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
from pathlib import Path

import numba
from numba.core import config as numba_config
from numba.core.caching import NullCache

#: modes of :class:`CacheChoice`
DIRECTORY, COPIED, IN_TREE, PRIVATE, MEMORY = "directory", "copied", "in-tree", "private", "memory"


@dataclasses.dataclass(frozen=True)
class CacheChoice:
    """Where the kernels' machine code is cached.

    Attributes:
        mode: one of ``directory``, ``copied``, ``in-tree``, ``private``, ``memory``.
        path: the directory numba writes to; None for ``in-tree`` (beside the modules) and ``memory``.
        reason: why this choice, one sentence for the service's log.
    """

    mode: str
    path: str | None
    reason: str

    @property
    def on_disk(self) -> bool:
        return self.mode != MEMORY


def writable(path: Path) -> bool:
    """True when a file can be created in ``path`` (created if missing), as numba checks it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def private_dir(temp_root: Path | None = None) -> Path | None:
    """This user's cache directory under the temporary directory (one per uid: ``/tmp`` is shared);
    None when no temporary directory can be written at all."""
    if temp_root is None:
        try:
            temp_root = Path(tempfile.gettempdir())
        except OSError:  # "no usable temporary directory": every candidate is read-only
            return None
    return temp_root / f"slopemap-numba-{os.getuid()}"


def choose(env_dir: str | None, package_dir: Path, temp_root: Path | None = None) -> CacheChoice:
    """The cache to use, given ``NUMBA_CACHE_DIR`` (None or '' when unset), the directory of the
    kernel modules, and the temporary directory (default: the system's)."""
    private = private_dir(temp_root)
    if env_dir:
        given = Path(env_dir)
        if writable(given):
            return CacheChoice(DIRECTORY, str(given), f"NUMBA_CACHE_DIR {given}")
        if private is None:
            shipped_error = "; no temporary directory can be written either"
        elif given.is_dir() and os.access(given, os.R_OK | os.X_OK):
            try:
                shutil.copytree(given, private, dirs_exist_ok=True)
            except OSError as exc:
                shipped_error = f"; copying it failed: {exc.strerror or exc}"
            else:
                if writable(private):
                    return CacheChoice(COPIED, str(private),
                                       f"NUMBA_CACHE_DIR {given} is read-only: its kernels copied to {private}")
                shipped_error = f"; {private} is not writable"
        else:
            shipped_error = ""
        return _fallback(private, f"NUMBA_CACHE_DIR {given} cannot be written{shipped_error}")
    if writable(package_dir / "__pycache__"):
        return CacheChoice(IN_TREE, None, f"beside the modules in {package_dir}")
    return _fallback(private, f"the install at {package_dir} is read-only")


def _fallback(private: Path | None, why: str) -> CacheChoice:
    if private is not None and writable(private):
        return CacheChoice(PRIVATE, str(private), f"{why}: cached in {private}")
    where = "any temporary directory" if private is None else str(private)
    return CacheChoice(MEMORY, None, f"{why}, nor can {where}: compiled in memory at every start")


def apply(choice: CacheChoice) -> None:
    """Point numba at ``choice.path`` (kernels compiled after this call)."""
    if choice.path is not None:
        numba_config.CACHE_DIR = choice.path


def disable_disk_cache(dispatchers: list[numba.core.dispatcher.Dispatcher]) -> None:
    """Compile these kernels in memory from now on: their disk cache failed (a full disk)."""
    for dispatcher in dispatchers:
        dispatcher._cache = NullCache()  # what numba's own dispatchers hold when cache=False


CHOICE = choose(os.environ.get("NUMBA_CACHE_DIR"), Path(__file__).resolve().parent)
apply(CHOICE)
#: ``cache=`` for the kernels' ``numba.njit``
ON_DISK = CHOICE.on_disk
