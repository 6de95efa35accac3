"""Loading the configuration, remembering where every value came from.

Values are merged in this order, later wins: defaults, a TOML file, ``SLOPEMAP_*`` environment
variables (``SLOPEMAP_CORE__LETHAL__LETHAL_SLOPE_DEG=20``: double underscore = one level of
nesting, values read as TOML scalars, else as plain strings), then command-line flags. Every
value remembers where it came from, so ``slopemap config`` can say so.

An unknown key or a bad value raises :class:`ConfigError`, whose message names the full dotted
key (``core.lethal.lethal_slope_deg: must be in (0, 90) deg, got 120.0``).
"""

from __future__ import annotations

import json
import os
import re
import tomllib
from collections.abc import Iterable, Mapping
from typing import Any, Literal

import pydantic

from slopemap.config.errors import ConfigError
from slopemap.config.schema import KEY_NAMES, ServiceConfig

ENV_PREFIX = "SLOPEMAP_"
#: Environment variable naming the TOML file (read when ``--config`` is not given).
ENV_CONFIG_FILE = "SLOPEMAP_CONFIG"

Source = Literal["default", "file", "env", "flag"]


class Loaded:
    """A validated config and, per dotted key of a leaf value, where it came from."""

    def __init__(self, config: ServiceConfig, sources: dict[str, Source]) -> None:
        self.config = config
        self.sources = sources

    def source_of(self, dotted: str) -> Source:
        """Source of ``dotted`` or of its nearest explicitly set parent; else ``default``."""
        key = dotted
        while key:
            if key in self.sources:
                return self.sources[key]
            key = key.rpartition(".")[0]
        return "default"


def parse_scalar(text: str) -> Any:
    """A value from an environment variable or ``--set``: TOML, then JSON, else the string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_set(item: str) -> tuple[str, Any]:
    """``(dotted key, value)`` of one ``KEY=VALUE`` (``--set``); the value read by :func:`parse_scalar`."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set expects KEY=VALUE, got {item!r}")
    return key.strip(), parse_scalar(value.strip())


def _set_dotted(tree: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = tree
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(parts[:i + 1])}: is a value, cannot set {dotted}")
        node = child
    node[parts[-1]] = value


def _leaves(tree: Mapping[str, Any], prefix: str = "") -> Iterable[str]:
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            yield from _leaves(value, dotted + ".")
        else:
            yield dotted


def _merge(base: dict[str, Any], top: Mapping[str, Any]) -> None:
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = dict(value) if isinstance(value, Mapping) else value


def env_overrides(environ: Mapping[str, str]) -> dict[str, Any]:
    """The ``SLOPEMAP_A__B=v`` variables as a nested dict ``{a: {b: v}}``."""
    tree: dict[str, Any] = {}
    for name in sorted(environ):
        if not name.startswith(ENV_PREFIX) or name == ENV_CONFIG_FILE:
            continue
        dotted = ".".join(part.lower() for part in name[len(ENV_PREFIX):].split("__"))
        if not dotted or any(not part for part in dotted.split(".")):
            raise ConfigError(f"environment variable {name}: empty key part")
        _set_dotted(tree, dotted, parse_scalar(environ[name]))
    return tree


def _format_error(err: Mapping[str, Any]) -> str:
    loc = [str(part) for part in err["loc"]]
    msg = str(err["msg"])
    kind = err["type"]
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        return f"unknown key: {'.'.join(loc)}"
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
        # core.params raise "name must be ...": move the name into the key.
        match = re.match(r"^([a-z_][a-z0-9_]*) (must .*)$", msg, re.S)
        if match:
            if not loc or loc[-1] != match.group(1):
                loc.append(match.group(1))
            msg = match.group(2)
        else:
            match = re.match(r"^([a-z_][a-z0-9_]*): (.*)$", msg, re.S)
            dotted = re.match(r"^([a-z_][a-z0-9_]*(?:\.[a-z_][a-z0-9_]*)+): (.*)$", msg, re.S)
            if match and match.group(1) in (*KEY_NAMES, "extrinsics"):
                loc.append(match.group(1))
                msg = match.group(2)
            elif dotted and not loc:  # a check across sections names its key in full
                loc = [dotted.group(1)]
                msg = dotted.group(2)
    elif "input" in err and kind not in ("missing",):
        msg = f"{msg}, got {err['input']!r}"
    return f"{'.'.join(loc) or '(top level)'}: {msg}"


def validate(tree: Mapping[str, Any]) -> ServiceConfig:
    """A :class:`ServiceConfig` from a nested dict, or :class:`ConfigError` naming the key."""
    try:
        return ServiceConfig.model_validate(tree)
    except pydantic.ValidationError as exc:
        raise ConfigError("; ".join(_format_error(e) for e in exc.errors())) from None


def read_toml(path: str) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"config file {path}: {exc.strerror}") from None


def load(
    *,
    file: str | None = None,
    environ: Mapping[str, str] | None = None,
    flags: Mapping[str, Any] | None = None,
) -> Loaded:
    """Merge defaults, ``file`` (else ``$SLOPEMAP_CONFIG``), the environment and ``flags``.

    Args:
        file: TOML file path, or None.
        environ: environment to read ``SLOPEMAP_*`` from (default: ``os.environ``).
        flags: dotted key -> value from the command line.

    Raises:
        ConfigError: naming the dotted key of the first problems found.
    """
    environ = os.environ if environ is None else environ
    file = file or environ.get(ENV_CONFIG_FILE) or None
    sources: dict[str, Source] = {}
    tree: dict[str, Any] = {}
    layers: list[tuple[Source, Mapping[str, Any]]] = []
    if file:
        layers.append(("file", read_toml(file)))
    layers.append(("env", env_overrides(environ)))
    flag_tree: dict[str, Any] = {}
    for dotted, value in (flags or {}).items():
        _set_dotted(flag_tree, dotted, value)
    layers.append(("flag", flag_tree))
    for source, layer in layers:
        _merge(tree, layer)
        for dotted in _leaves(layer):
            # a later layer replacing a table replaces the sources below it
            for key in [k for k in sources if k.startswith(dotted + ".")]:
                del sources[key]
            sources[dotted] = source
    return Loaded(validate(tree), sources)
