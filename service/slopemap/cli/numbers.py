"""Range checks of numeric flags, so every command refuses a bad number the same way.

argparse's ``type=float`` accepts ``-1``, ``nan`` and ``inf``; left to run, they surface later as a
traceback (Zenoh's ``ValueError: negative timeout``) or as nonsense ("within -1 s"). These checks
raise ``ValueError`` with the reason; a command turns it into its one line on stderr and exit 2
(:func:`slopemap.cli.errors.fail`). They run in ``run()`` rather than as argparse ``type=``
functions because argparse prints its usage block before the reason, and the house style is one
line, ``slopemap <cmd>: <reason>``.
"""

from __future__ import annotations

import math


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def positive(flag: str, value: float | None, unit: str = "") -> None:
    """``ValueError`` unless ``value`` is a finite number > 0 (None: the flag was not given)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{flag} must be a finite number > 0{_unit(unit)}, got {value:g}")


def at_least(flag: str, value: float | None, minimum: float, unit: str = "") -> None:
    """``ValueError`` unless ``value`` is a finite number >= ``minimum`` (None: the flag was not given)."""
    if value is not None and not (math.isfinite(value) and value >= minimum):
        raise ValueError(f"{flag} must be {'a finite number ' if isinstance(value, float) else ''}"
                         f">= {minimum:g}{_unit(unit)}, got {value:g}")


def at_most(flag: str, value: float | None, maximum: float, unit: str = "", why: str = "") -> None:
    """``ValueError`` unless ``value`` is <= ``maximum`` (None: the flag was not given); ``why`` says
    what a larger one would cost."""
    if value is not None and not value <= maximum:
        raise ValueError(f"{flag} must be <= {maximum:g}{_unit(unit)}{f' ({why})' if why else ''}, got {value:g}")


def output_file(flag: str, path: str | None, suffixes: tuple[str, ...] = ()) -> None:
    """``ValueError`` unless ``path`` can be a file this command writes: not a folder, in a folder
    that exists, and ending in one of ``suffixes`` when given (None: the flag was not given).
    Checked before any work, so a long run never ends on a name it could have refused at once."""
    if path is None or path == "-":
        return
    from pathlib import Path

    target = Path(path)
    if path.endswith(("/", "\\")) or target.is_dir():
        raise ValueError(f"{flag} {path}: is a folder; give a file name")
    if suffixes and target.suffix.lower() not in suffixes:
        raise ValueError(f"{flag} {path}: must end in {' or '.join(suffixes)}")
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"{flag} {path}: no folder {parent}")
