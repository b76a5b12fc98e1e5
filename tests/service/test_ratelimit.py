"""service.api.ratelimit.RateLimiter with an injected clock: token-bucket arithmetic by hand (a burst,
refill at the rate, the wait until the next request may go), keys apart, off at rate 0, the
Retry-After rounding, and pruning when there are too many keys."""

from __future__ import annotations

import pytest

from service.api.ratelimit import RateLimiter


class Clock:
    """A monotonic clock the test moves by hand (s)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_burst_then_the_rate():
    clock = Clock()
    limiter = RateLimiter(rate_per_s=2.0, burst=3, clock=clock)
    assert [limiter.acquire("k") for _ in range(3)] == [0.0, 0.0, 0.0]
    assert limiter.acquire("k") == pytest.approx(0.5)  # empty: 1 token at 2 per second
    clock.now = 0.25  # half a token back
    assert limiter.acquire("k") == pytest.approx(0.25)
    clock.now = 0.5  # a whole one: it goes, and the bucket is empty again
    assert limiter.acquire("k") == 0.0
    assert limiter.acquire("k") == pytest.approx(0.5)
    clock.now = 100.0  # long idle: full again, never more than the burst
    assert [limiter.acquire("k") for _ in range(4)][-1] == pytest.approx(0.5)


def test_keys_have_their_own_buckets():
    clock = Clock()
    limiter = RateLimiter(rate_per_s=1.0, burst=1, clock=clock)
    assert limiter.acquire("a") == 0.0
    assert limiter.acquire("a") == pytest.approx(1.0)
    assert limiter.acquire("b") == 0.0


def test_rate_zero_is_off():
    limiter = RateLimiter(rate_per_s=0.0, burst=1, clock=Clock())
    assert not limiter.enabled
    assert all(limiter.acquire("k") == 0.0 for _ in range(1000))


@pytest.mark.parametrize(("wait_s", "header"), [(0.01, "1"), (1.0, "1"), (1.01, "2"), (99.5, "100")])
def test_retry_after_is_whole_seconds_at_least_one(wait_s: float, header: str):
    assert RateLimiter.retry_after(wait_s) == header


def test_too_many_keys_drop_the_full_buckets_then_the_oldest_half():
    clock = Clock()
    limiter = RateLimiter(rate_per_s=1.0, burst=1, max_keys=2, clock=clock)
    for key in ("a", "b", "c"):
        assert limiter.acquire(key) == 0.0  # (each bucket now empty)
    clock.now = 0.5
    assert limiter.acquire("d") == 0.0
    # a refusal with 4 > 2 keys prunes: none is full again yet (1 s), so the oldest half (a, b) goes
    assert limiter.acquire("c") == pytest.approx(0.5)
    assert limiter.acquire("a") == 0.0 and limiter.acquire("b") == 0.0  # fresh, full buckets
    assert limiter.acquire("d") == pytest.approx(1.0)  # d was kept (empty)
