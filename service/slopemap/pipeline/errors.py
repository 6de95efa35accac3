"""The pipeline's one refusal type."""

from __future__ import annotations

from slopemap.wire.errors import WireError


class Rejected(WireError):
    """A cloud or pose that decodes but cannot be used (wrong frame, no pose at its stamp, ...).

    A :class:`WireError`, so one ``except`` counts both under ``{clouds,poses}_rejected_<reason>``.
    """
