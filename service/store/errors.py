"""What the store refuses, as exceptions the layers above it catch by type."""

from __future__ import annotations


class UnknownVessel(LookupError):
    """A write for a vessel that is not registered (or was deleted meanwhile)."""


class OriginMoved(RuntimeError):
    """A batch converted from lat/lon about an origin that another replica has replaced since
    (nothing of it was stored: convert it again about the new one)."""


def store_error_reason(exc: BaseException) -> str:
    """A short label for why the store refused a write: locked, full, io or the exception type."""
    text = str(exc).lower()
    if "locked" in text or "busy" in text:
        return "locked"
    if "full" in text or "no space" in text or "quota" in text:
        return "full"
    if "i/o" in text or "disk" in text or "readonly" in text or "read-only" in text:
        return "io"
    return type(exc).__name__
