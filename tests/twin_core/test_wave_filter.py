"""The wave filter's integral operator against filtering and integrating column by column."""

from __future__ import annotations

import numpy as np
import pytest

from twin_core.identification.wave_filter import lowpass, lowpass_integrals


def _intervals(n: int, h: int, first: int = 3) -> tuple[np.ndarray, np.ndarray]:
    starts = np.arange(first, n - h, h)
    idx = starts[:, None] + np.arange(h + 1)[None, :]
    rng = np.random.default_rng(1)
    return idx, rng.uniform(0.05, 0.15, idx.shape)


@pytest.mark.parametrize(
    ("n", "rate_hz", "cutoff_hz"), [(1500, 5.0, 0.1), (400, 10.0, 0.3), (12, 5.0, 0.1), (300, 5.0, 0.0)]
)
def test_the_operator_is_lowpass_then_integrate(n, rate_hz, cutoff_hz):
    """Exactly (to round-off) what filtering every column and summing each interval gives: the
    filter's odd extension and initial conditions included; short windows and no cutoff, as
    lowpass leaves them."""
    idx, w = _intervals(n, 10 if n > 20 else 3)
    columns = np.random.default_rng(2).normal(size=(n, 7)) * np.linspace(1.0, 50.0, 7)
    expected = np.einsum("kj,kj...->k...", w, lowpass(columns, rate_hz, cutoff_hz)[idx])
    got = lowpass_integrals(w, idx, n, rate_hz, cutoff_hz) @ columns
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
