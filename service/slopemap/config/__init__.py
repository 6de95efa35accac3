"""The service's configuration: the model tree, loading with provenance, and the TOML writer.

- :mod:`~slopemap.config.schema`: the frozen pydantic sections (``zenoh``, ``keys``, ``input``,
  ``publish``, ``reset``, ``compute``, ``log``) around the core's :class:`CoreParams`;
- :mod:`~slopemap.config.loading`: defaults, file, ``SLOPEMAP_*`` environment and flags merged, with
  the source of every value;
- :mod:`~slopemap.config.writer`: the effective configuration as annotated TOML.
"""

from slopemap.config.errors import ConfigError
from slopemap.config.loading import (
    ENV_CONFIG_FILE,
    ENV_PREFIX,
    Loaded,
    Source,
    env_overrides,
    load,
    parse_scalar,
    parse_set,
    read_toml,
    validate,
)
from slopemap.config.schema import (
    KEY_NAMES,
    ComputeSection,
    Extrinsic,
    InputSection,
    KeysSection,
    LogSection,
    PublishSection,
    ResetSection,
    ServiceConfig,
    ZenohSection,
)
from slopemap.config.writer import to_toml

__all__ = [
    "ENV_CONFIG_FILE",
    "ENV_PREFIX",
    "KEY_NAMES",
    "ComputeSection",
    "ConfigError",
    "Extrinsic",
    "InputSection",
    "KeysSection",
    "Loaded",
    "LogSection",
    "PublishSection",
    "ResetSection",
    "ServiceConfig",
    "Source",
    "ZenohSection",
    "env_overrides",
    "load",
    "parse_scalar",
    "parse_set",
    "read_toml",
    "to_toml",
    "validate",
]
