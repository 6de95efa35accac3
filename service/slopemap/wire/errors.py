"""Decoding errors and limits shared by every codec."""

from __future__ import annotations

import dataclasses


class WireError(ValueError):
    """A payload that cannot be decoded, or a message that breaks the contract.

    Attributes:
        reason: short snake_case code, usable as a counter name (``rejected_<reason>``),
            e.g. ``truncated``, ``bad_field``, ``too_many_points``.
        field: dotted path of the offending field when known, else None.
    """

    def __init__(self, reason: str, message: str, *, field: str | None = None) -> None:
        super().__init__(f"{reason}: {message}")
        self.reason = reason
        self.field = field
        self.detail = message


@dataclasses.dataclass(frozen=True)
class DecodeLimits:
    """Bounds checked before any large allocation: payload length first, then ``height * width``.

    Attributes:
        max_points: most points a cloud may carry.
        max_payload_bytes: longest payload accepted, bytes.
    """

    max_points: int = 2_000_000
    max_payload_bytes: int = 256 * 1024 * 1024

    def check_payload(self, payload: bytes | memoryview) -> None:
        size = len(payload)
        if size > self.max_payload_bytes:
            raise WireError("too_large", f"payload is {size} bytes, limit {self.max_payload_bytes}")
        if size == 0:
            raise WireError("empty", "payload is empty")

    def check_points(self, height: int, width: int) -> int:
        n = int(height) * int(width)
        if n > self.max_points:
            raise WireError("too_many_points", f"height*width = {height}*{width} = {n} points, limit {self.max_points}",
                            field="width")
        return n


DEFAULT_LIMITS = DecodeLimits()
