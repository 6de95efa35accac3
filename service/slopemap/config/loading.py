"""Loading the configuration, remembering where every value came from.

Values are merged in this order, later wins: defaults, a TOML file, ``SLOPEMAP_*`` environment
variables (``SLOPEMAP_CORE__LETHAL__LETHAL_SLOPE_DEG=20``: double underscore = one level of
nesting, values read as TOML scalars, else as plain strings), then command-line flags. Every
value remembers where it came from (its :data:`Origin`), so ``slopemap config`` can say so.

The file is shared by the service and its view: its ``[view]`` table is ``slopemap view``'s
(:class:`~slopemap.config.view.ViewConfig`), validated only when :func:`load` is asked for it; the
service skips that table unread (:func:`validate`) and refuses every other key it does not know.

Environment variable names are read case-insensitively, prefix included: ``slopemap_keys__ns``
sets ``keys.ns`` as ``SLOPEMAP_KEYS__NS`` does (and ``slopemap_config`` names the file), so a
lower-case variable is never ignored without a word. Every variable with the prefix must name a
key: ``SLOPEMAP_FOO=1`` is an error naming the variable, and two variables for the same key (in
different cases) are an error naming both.

An unknown key or a bad value raises :class:`ConfigError`, whose message names the full dotted
key (``core.lethal.lethal_slope_deg: must be in (0, 90) deg, got 120.0``); a misspelt key gets the
closest known one (``unknown key: core.lethal.letal_slope_deg (did you mean
core.lethal.lethal_slope_deg?)``), found in :func:`key_patterns`. The key comes from where pydantic
found the error and, for a check that names its field (:class:`~slopemap.core.fields.ParamError`:
the core's parameters, a section's check across its fields), from that field; no message is parsed.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import os
import tomllib
import typing
from collections.abc import Iterable, Mapping
from typing import Any, Literal, NamedTuple

import pydantic

from slopemap.config.errors import ConfigError
from slopemap.config.schema import ServiceConfig
from slopemap.config.view import ViewConfig, ViewSection
from slopemap.core.fields import ParamError

ENV_PREFIX = "SLOPEMAP_"
#: Environment variable naming the TOML file (read when ``--config`` is not given).
ENV_CONFIG_FILE = "SLOPEMAP_CONFIG"

#: Where a value came from.
Origin = Literal["default", "file", "env", "flag"]
_ORIGINS: tuple[Origin, ...] = typing.get_args(Origin)  # in the order they are merged, later wins
#: The top-level tables of the file that are not the service's but ``slopemap view``'s.
VIEW_TABLES = tuple(ViewConfig.model_fields)


class Loaded:
    """A validated config and, per dotted key of a value that was set, where it came from.

    ``view_config`` is the view's :class:`ViewConfig` when :func:`load` was asked for it (``view=True``),
    else None: the service never reads it.
    """

    def __init__(self, config: ServiceConfig, origins: dict[str, Origin], view_config: ViewConfig | None = None
                 ) -> None:
        self.config = config
        self.origins = origins
        self.view_config = view_config

    @property
    def view(self) -> ViewSection:
        """The ``[view]`` table; only from ``load(..., view=True)``."""
        if self.view_config is None:
            raise RuntimeError("the configuration was loaded without its view table: load(..., view=True)")
        return self.view_config.view

    def origin_of(self, dotted: str) -> Origin:
        """Origin of ``dotted``; for a dict of free keys (``zenoh.overrides``) set key by key, the latest
        layer's of those below it; else of its nearest explicitly set parent; else ``default``."""
        if dotted in self.origins:
            return self.origins[dotted]
        below = [origin for key, origin in self.origins.items() if key.startswith(dotted + ".")]
        if below:
            return max(below, key=_ORIGINS.index)
        key = dotted.rpartition(".")[0]
        while key:
            if key in self.origins:
                return self.origins[key]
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


class KeyPattern(NamedTuple):
    """One key of the model tree.

    Attributes:
        parts: the dotted key's parts; ``"*"`` stands for a name the user chooses (a frame of
            ``input.extrinsics``).
        kind: ``"table"`` (a section, or a dict of models), ``"leaf"`` (a value) or ``"free"`` (a
            dict of anything: every key below it is the user's, e.g. ``zenoh.overrides``).
        owner: the pydantic model or dataclass that declares the field.
        name: the field's name in ``owner``.
        model: a table's model (the section, dataclass or dict value type); None for other kinds.
    """

    parts: tuple[str, ...]
    kind: Literal["table", "leaf", "free"]
    owner: type
    name: str
    model: type | None = None


def _model_fields(cls: type) -> list[tuple[str, Any]]:
    if isinstance(cls, type) and issubclass(cls, pydantic.BaseModel):
        return [(name, info.annotation) for name, info in cls.model_fields.items()]
    hints = typing.get_type_hints(cls)  # the core's modules use string annotations
    return [(field.name, hints[field.name]) for field in dataclasses.fields(cls)]


def _is_model(ann: Any) -> bool:
    return isinstance(ann, type) and (issubclass(ann, pydantic.BaseModel) or dataclasses.is_dataclass(ann))


def _walk(cls: type, prefix: tuple[str, ...]) -> Iterable[KeyPattern]:
    for name, ann in _model_fields(cls):
        parts = prefix + (name,)
        args = typing.get_args(ann)
        if _is_model(ann):
            yield KeyPattern(parts, "table", cls, name, ann)
            yield from _walk(ann, parts)
        elif typing.get_origin(ann) is dict and len(args) == 2 and _is_model(args[1]):
            yield KeyPattern(parts, "table", cls, name)
            yield KeyPattern(parts + ("*",), "table", cls, name, args[1])
            yield from _walk(args[1], parts + ("*",))
        elif typing.get_origin(ann) is dict:
            yield KeyPattern(parts, "free", cls, name)
        else:
            yield KeyPattern(parts, "leaf", cls, name)


@functools.cache
def key_patterns() -> tuple[KeyPattern, ...]:
    """Every key of the file: :class:`ServiceConfig`'s, walked from its fields and the core's dataclass
    fields, then the view's (:class:`ViewConfig`)."""
    return tuple(_walk(ServiceConfig, ())) + tuple(_walk(ViewConfig, ()))


def find_key(dotted: str) -> KeyPattern | None:
    """The pattern ``dotted`` is an instance of, or None for an unknown key. A key below a
    ``"free"`` key is that key's."""
    parts = tuple(dotted.split("."))
    for pattern in key_patterns():
        n = len(pattern.parts)
        if len(parts) < n or (len(parts) > n and pattern.kind != "free"):
            continue
        if all(p == "*" or p == q for p, q in zip(pattern.parts, parts)):
            return pattern
    return None


def suggest_key(dotted: str) -> str | None:
    """The known key closest to the unknown ``dotted``: one of the same last name elsewhere in the
    tree (``lethal_slope_deg`` under ``core.lethal``), else the closest by spelling; None if none is close."""
    parts = dotted.split(".")
    candidates = []
    for pattern in key_patterns():
        if "*" in pattern.parts:
            # The user's own name (a frame) stands for "*" only in a key that reaches it through the
            # same tables; a pattern ending in "*" is that name alone, never a suggestion.
            star = pattern.parts.index("*")
            if pattern.parts[-1] == "*" or len(parts) <= star or tuple(parts[:star]) != pattern.parts[:star]:
                continue
        concrete = [parts[i] if p == "*" else p for i, p in enumerate(pattern.parts)]
        candidates.append(".".join(concrete))
    candidates = [c for c in candidates if c != dotted]
    parent, _, name = dotted.rpartition(".")
    same_name = [c for c in candidates if c.rpartition(".")[2] == name]
    if same_name:
        return difflib.get_close_matches(dotted, same_name, n=1, cutoff=0.0)[0]
    # A name is matched among its siblings first: over whole dotted keys the shared parent would
    # make any sibling look close ("input.extrinsics.lidar.x" is not "...lidar.rotation").
    siblings = {c.rpartition(".")[2]: c for c in candidates if c.rpartition(".")[0] == parent}
    close = difflib.get_close_matches(name, list(siblings), n=1)
    if close:
        return siblings[close[0]]
    # A misspelt table: the whole key close, and its last name close on its own too.
    named_alike = [c for c in candidates
                   if difflib.SequenceMatcher(None, name, c.rpartition(".")[2]).ratio() >= 0.6]
    close = difflib.get_close_matches(dotted, named_alike, n=1, cutoff=0.8)
    return close[0] if close else None


def _did_you_mean(dotted: str, env_prefix: str | None = None, env_upper: bool = True) -> str:
    """`` (did you mean KEY?)`` or ''; with ``env_prefix``, the variable for KEY too, spelt in the
    user's case, since a user of the environment types that rather than the dotted key."""
    suggestion = suggest_key(dotted)
    if suggestion is None:
        return ""
    if env_prefix is None:
        return f" (did you mean {suggestion}?)"
    name = suggestion.replace(".", "__")
    return f" (did you mean {suggestion}, {env_prefix}{name.upper() if env_upper else name}?)"


def env_overrides(environ: Mapping[str, str]) -> dict[str, Any]:
    """The ``SLOPEMAP_A__B=v`` variables (any case) as a nested dict ``{a: {b: v}}``; a variable
    that names no key, or a key another variable names too, is a :class:`ConfigError` naming it."""
    tree: dict[str, Any] = {}
    by_key: dict[str, str] = {}
    for name in sorted(environ):
        if not name.upper().startswith(ENV_PREFIX) or name.upper() == ENV_CONFIG_FILE:
            continue
        prefix, rest = name[:len(ENV_PREFIX)], name[len(ENV_PREFIX):]
        dotted = ".".join(part.lower() for part in rest.split("__"))
        if not dotted or any(not part for part in dotted.split(".")):
            raise ConfigError(f"environment variable {name}: empty key part")
        if find_key(dotted) is None:
            hint = _did_you_mean(dotted, prefix, rest == rest.upper())
            if not hint and difflib.get_close_matches(name.upper(), [ENV_CONFIG_FILE], n=1, cutoff=0.8):
                # SLOPEMAP_CONFG: the file's variable misspelt, not a key
                file_var = f"{prefix}{ENV_CONFIG_FILE[len(ENV_PREFIX):] if rest == rest.upper() else 'config'}"
                hint = f" (did you mean {file_var}, the configuration file?)"
            raise ConfigError(f"environment variable {name}: unknown key {dotted}{hint}")
        if dotted in by_key:
            raise ConfigError(f"environment variables {by_key[dotted]} and {name} both set {dotted}: keep one")
        by_key[dotted] = name
        _set_dotted(tree, dotted, parse_scalar(environ[name]))
    return tree


def _env_config_file(environ: Mapping[str, str]) -> tuple[str, str] | None:
    """``(variable, path)`` of the variable naming the config file (``SLOPEMAP_CONFIG``, any case)."""
    names = sorted(n for n in environ if n.upper() == ENV_CONFIG_FILE and environ[n])
    if len(names) > 1:
        raise ConfigError(f"environment variables {' and '.join(names)} both name the config file: keep one")
    return (names[0], environ[names[0]]) if names else None


def _format_error(err: Mapping[str, Any]) -> str:
    loc = [str(part) for part in err["loc"]]
    kind = err["type"]
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        return f"unknown key: {'.'.join(loc)}{_did_you_mean('.'.join(loc))}"
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, ParamError):  # a check that names its field, dotted from where pydantic found it
        loc += cause.field.split(".")
        msg = cause.message
    elif isinstance(cause, Exception):  # a field validator's sentence about its own field
        msg = str(cause)
    elif "input" in err and kind != "missing":
        msg = f"{err['msg']}, got {err['input']!r}"
    else:
        msg = str(err["msg"])
    return f"{'.'.join(loc) or '(top level)'}: {msg}"


def _validated(model: type[pydantic.BaseModel], tree: Mapping[str, Any]) -> Any:
    try:
        return model.model_validate(tree)
    except pydantic.ValidationError as exc:
        raise ConfigError("; ".join(_format_error(e) for e in exc.errors())) from None


def validate(tree: Mapping[str, Any]) -> ServiceConfig:
    """A :class:`ServiceConfig` from a nested dict, or :class:`ConfigError` naming the key.

    The ``[view]`` table is the view's (:func:`validate_view`), skipped here unread: the service starts
    from the file it shares with its view, whatever that table holds. Every other unknown key is an error.
    """
    return _validated(ServiceConfig, {key: value for key, value in tree.items() if key not in VIEW_TABLES})


def validate_view(tree: Mapping[str, Any]) -> ViewConfig:
    """The view's :class:`ViewConfig` from the ``[view]`` table of a nested dict (the service's tables
    are :func:`validate`'s), or :class:`ConfigError` naming the key."""
    return _validated(ViewConfig, {key: value for key, value in tree.items() if key in VIEW_TABLES})


def read_toml(path: str) -> dict[str, Any]:
    """The TOML file ``path`` as a dict, or :class:`ConfigError` naming the file on one line."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except OSError as exc:  # a directory, no permission, an I/O error
        raise ConfigError(f"config file {path}: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        # TOML is UTF-8 by definition; say where the first bad byte is, since an editor may hide it.
        line = data.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"config file {path}: not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
                          "TOML files are UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path}: not valid TOML: {exc}") from None


def load(
    *,
    file: str | None = None,
    environ: Mapping[str, str] | None = None,
    flags: Mapping[str, Any] | None = None,
    view: bool = False,
) -> Loaded:
    """Merge defaults, ``file`` (else ``$SLOPEMAP_CONFIG``), the environment and ``flags``.

    Args:
        file: TOML file path, or None.
        environ: environment to read ``SLOPEMAP_*`` (any case) from (default: ``os.environ``).
        flags: dotted key -> value from the command line.
        view: validate the ``[view]`` table too, into :attr:`Loaded.view` (``slopemap view`` and
            ``slopemap config``); without it the table is skipped, as the service skips it.

    Raises:
        ConfigError: naming the dotted key of the first problems found.
    """
    environ = os.environ if environ is None else environ
    from_env = None if file else _env_config_file(environ)
    origins: dict[str, Origin] = {}
    tree: dict[str, Any] = {}
    layers: list[tuple[Origin, Mapping[str, Any]]] = []
    if file:
        layers.append(("file", read_toml(file)))
    elif from_env:
        try:
            layers.append(("file", read_toml(from_env[1])))
        except ConfigError as exc:  # a file the user did not name on the command line: say who did
            raise ConfigError(f"{exc} (from environment variable {from_env[0]})") from None
    layers.append(("env", env_overrides(environ)))
    flag_tree: dict[str, Any] = {}
    for dotted, value in (flags or {}).items():
        _set_dotted(flag_tree, dotted, value)
    layers.append(("flag", flag_tree))
    for origin, layer in layers:
        _merge(tree, layer)
        for dotted in _leaves(layer):
            # a later layer replacing a table replaces the origins below it
            for key in [k for k in origins if k.startswith(dotted + ".")]:
                del origins[key]
            origins[dotted] = origin
    return Loaded(validate(tree), origins, validate_view(tree) if view else None)
