"""``slopemap view``'s settings: the ``[view]`` table of the shared configuration file.

The service and its view read one file (and one ``SLOPEMAP_*`` environment), so the view's table sits
beside the service's, but it is not part of :class:`~slopemap.config.schema.ServiceConfig`: the
service never reads it. :class:`ViewConfig` is the view's top-level model, holding that one table;
:func:`slopemap.config.load` validates it only when asked (``view=True``: ``slopemap view`` and
``slopemap config``), and ``slopemap serve`` skips it.
"""

from __future__ import annotations

from pydantic import Field, field_validator

from slopemap.config.schema import Section


class ViewSection(Section):
    """The live page (and optional Foxglove server) of ``slopemap view``."""

    host: str = Field("127.0.0.1", description="address the page is served on; 0.0.0.0 opens it to the "
                      "vehicle network")
    port: int = Field(8090, ge=1, le=65535, description="TCP port of the page and its WebSocket")
    foxglove: bool = Field(False, description="also run a Foxglove WebSocket server with the map, the vehicle "
                           "and the Status")
    foxglove_port: int = Field(8765, ge=1, le=65535, description="TCP port of the Foxglove WebSocket server "
                               "(on view.host)")
    track_s: float = Field(60.0, gt=0.0, le=3600.0, description="how much of the vehicle's track is drawn, s")
    max_rate_hz: float = Field(10.0, gt=0.0, le=60.0, description="most map updates a second sent to each "
                               "page (and to Foxglove); newer tiles replace unsent ones")
    refresh_s: float = Field(1.0, ge=0.0, le=3600.0, description="how often layers the service does not "
                             "publish as tiles are fetched with one latest query, s; 0 = only on connect")
    max_clients: int = Field(64, ge=1, le=10_000, description="most pages connected at once; more are refused")

    @field_validator("host")
    @classmethod
    def _host(cls, value: str) -> str:
        if not value or any(c.isspace() for c in value) or "/" in value:
            raise ValueError(f"must be a host name or address like 127.0.0.1, got {value!r}")
        return value


class ViewConfig(Section):
    """The tables of the configuration file that ``slopemap view`` reads besides the service's: ``[view]``."""

    view: ViewSection = Field(default_factory=ViewSection, description="slopemap view: the live page (and "
                              "optional Foxglove server); never read by the service.")
