"""The one configuration error."""


class ConfigError(ValueError):
    """A configuration problem; ``str()`` names the dotted key, e.g.
    ``core.lethal.lethal_slope_deg: must be in (0, 90) deg, got 120.0``. Exit code 2."""
