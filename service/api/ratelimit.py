"""Per-key token buckets: ``rate_per_s`` requests a second on average, ``burst`` at once."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable


class RateLimiter:
    """A token bucket per key: it holds up to ``burst`` requests, refills at ``rate_per_s``, and
    each request takes one; ``rate_per_s`` 0 lets everything through. At most ``max_keys``
    buckets are kept (full ones are the same as none). ``clock`` (monotonic s) is what the
    buckets refill by."""

    def __init__(
        self, rate_per_s: float, burst: int, max_keys: int = 100_000, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.clock = clock
        self.rate = float(rate_per_s)
        self.burst = float(max(burst, 1))
        self.max_keys = max_keys
        self._buckets: dict[str, tuple[float, float]] = {}  # key -> (tokens, at monotonic s)
        self._lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        """Is there a limit (a rate above 0)?"""
        return self.rate > 0.0

    def acquire(self, key: str) -> float:
        """0.0 if the request may go; else the seconds until it may (for Retry-After)."""
        if not self.enabled:
            return 0.0
        now = self.clock()
        with self._lock:
            tokens, at = self._buckets.get(key, (self.burst, now))
            tokens = min(self.burst, tokens + (now - at) * self.rate)
            if tokens >= 1.0:
                self._buckets[key] = (tokens - 1.0, now)
                return 0.0
            self._buckets[key] = (tokens, now)
            if len(self._buckets) > self.max_keys:
                self._prune(now)
            return (1.0 - tokens) / self.rate

    def _prune(self, now: float) -> None:
        # a bucket that would be full again is the same as no bucket
        full_after = self.burst / self.rate
        for k in [k for k, (_t, at) in self._buckets.items() if now - at >= full_after]:
            del self._buckets[k]
        if len(self._buckets) > self.max_keys:  # still too many (a flood of keys): the oldest half goes
            for k in list(self._buckets)[: len(self._buckets) // 2]:
                del self._buckets[k]

    @staticmethod
    def retry_after(wait_s: float) -> str:
        """A Retry-After header value for a wait of ``wait_s``: whole seconds, at least 1."""
        return str(max(1, math.ceil(wait_s)))
