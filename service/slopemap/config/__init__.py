"""The service's configuration: the model tree, loading with provenance, and the TOML writer.

- :mod:`~slopemap.config.schema`: the frozen pydantic sections (``zenoh``, ``keys``, ``input``,
  ``publish``, ``reset``, ``compute``, ``log``) around the core's :class:`CoreParams`;
- :mod:`~slopemap.config.view`: ``slopemap view``'s ``[view]`` table of the same file, a model of its
  own (:class:`ViewConfig`) that the service never reads;
- :mod:`~slopemap.config.loading`: defaults, file, ``SLOPEMAP_*`` environment and flags merged, with
  the origin of every value; the file's keys (:func:`key_patterns`), for "did you mean";
- :mod:`~slopemap.config.writer`: the effective configuration as TOML, annotated with each key's
  description (:func:`describe`, from field metadata) and origin.
"""

from slopemap.config.errors import ConfigError
from slopemap.config.loading import (
    ENV_CONFIG_FILE,
    ENV_PREFIX,
    KeyPattern,
    Loaded,
    Origin,
    env_overrides,
    find_key,
    key_patterns,
    load,
    parse_scalar,
    parse_set,
    read_toml,
    suggest_key,
    validate,
    validate_view,
)
from slopemap.config.schema import (
    KEY_NAMES,
    ComputeSection,
    Extrinsic,
    InputSection,
    KeysSection,
    LogSection,
    Ros2Section,
    PublishSection,
    ResetSection,
    ServiceConfig,
    ZenohSection,
)
from slopemap.config.view import ViewConfig, ViewSection
from slopemap.config.writer import describe, to_toml

__all__ = [
    "ENV_CONFIG_FILE",
    "ENV_PREFIX",
    "KEY_NAMES",
    "ComputeSection",
    "ConfigError",
    "Extrinsic",
    "InputSection",
    "KeyPattern",
    "KeysSection",
    "Loaded",
    "LogSection",
    "Ros2Section",
    "Origin",
    "PublishSection",
    "ResetSection",
    "ServiceConfig",
    "ViewConfig",
    "ViewSection",
    "ZenohSection",
    "describe",
    "env_overrides",
    "find_key",
    "key_patterns",
    "load",
    "parse_scalar",
    "parse_set",
    "read_toml",
    "suggest_key",
    "to_toml",
    "validate",
    "validate_view",
]
