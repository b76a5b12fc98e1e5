"""Synthetic but plausible telemetry of one Telemetron (for load generation: the benchmarks and
the service tests), cheap enough that a client can stream many vessels from one process."""

from __future__ import annotations

import json
import math


class Track:
    """One vessel's telemetry: surge 5 m/s, a gentle weave (yaw rate 0.03 rad/s amplitude, 60 s
    period), inputs roughly those that hold Telemetron on it, ``rate_hz`` samples, ``t`` strictly
    increasing over the whole track. :meth:`next_body` gives the next batch as JSON bytes.

    The motion is periodic in heading, so one period is tabulated (the heading, velocity and input
    fields as ready JSON fragments, the position offsets as floats) and a sample costs one string
    format of t, x and y, far below the HTTP client's cost (docs/design-notes.md)."""

    U = 5.0
    R_AMP = 0.03
    PERIOD_S = 60.0

    def __init__(
        self, seed: int = 0, rate_hz: float = 10.0, t0: float = 0.0, origin: tuple[float, float] | None = None
    ) -> None:
        """``origin`` (lat, lon deg): the positions go out as lat/lon about it instead of x/y."""
        if not 0.0 < rate_hz <= 100.0:
            raise ValueError("rate_hz must be in (0, 100]")
        self.dt = 1.0 / rate_hz
        self.origin = origin
        self.k = 0  # next sample index
        self.t0 = t0
        self.x0 = 100.0 * seed
        self.y0 = -50.0 * seed
        phase = 2.0 * math.pi * ((seed * 0.37) % 1.0)
        psi0 = ((seed * 1.1) % (2.0 * math.pi)) - math.pi
        tau_u = (50.0 + 135.0 * self.U) * self.U  # Telemetron surge damping at 5 m/s: (d_l + d_q |u|) u
        w = 2.0 * math.pi / self.PERIOD_S
        self.n_period = max(round(self.PERIOD_S * rate_hz), 1)
        self._tails: list[str] = []
        self._xoff: list[float] = []
        self._yoff: list[float] = []
        x = y = 0.0
        for j in range(self.n_period):
            a = w * (j * self.dt) + phase
            r = self.R_AMP * math.sin(a)
            psi = psi0 + self.R_AMP / w * (1.0 - math.cos(a))
            psi = (psi + math.pi) % (2.0 * math.pi) - math.pi
            v = -0.02 * r / self.R_AMP  # a little sway in the turns
            r_dot = self.R_AMP * w * math.cos(a)
            tau_r = 19703.0 * r_dot + (1281.0 + 3224.0 * r * r) * r  # m33 r_dot + D_r(r) r
            self._tails.append(
                f'"psi":{psi:.6f},"u":{self.U:.1f},"v":{v:.5f},"r":{r:.6f},"tau_u":{tau_u:.2f},"tau_r":{tau_r:.3f}}}'
            )
            self._xoff.append(x)
            self._yoff.append(y)
            x += self.U * math.cos(psi) * self.dt
            y += self.U * math.sin(psi) * self.dt
        self._dx, self._dy = x, y  # displacement per period

    @property
    def t(self) -> float:
        """t of the next sample."""
        return self.t0 + self.k * self.dt

    def next_body(self, n: int) -> bytes:
        """The next ``n`` samples as the body of ``POST .../telemetry`` (``{"samples": [...]}``, UTF-8
        JSON): t [s] to the millisecond, x/y [m] to the millimetre, or lat/lon [deg] to 1e-9."""
        parts = []
        dt, t0, n_per = self.dt, self.t0, self.n_period
        ks = range(self.k, self.k + n)
        xs = [self.x0 + (k // n_per) * self._dx + self._xoff[k % n_per] for k in ks]
        ys = [self.y0 + (k // n_per) * self._dy + self._yoff[k % n_per] for k in ks]
        if self.origin is None:
            for k, x, y in zip(ks, xs, ys, strict=True):
                parts.append(f'{{"t":{t0 + k * dt:.3f},"x":{x:.3f},"y":{y:.3f},{self._tails[k % n_per]}')
        else:
            import numpy as np
            import pymap3d

            lat, lon, _h = pymap3d.ned2geodetic(np.array(xs), np.array(ys), 0.0, self.origin[0], self.origin[1], 0.0)
            for k, a, b in zip(ks, lat, lon, strict=True):
                parts.append(f'{{"t":{t0 + k * dt:.3f},"lat":{a:.9f},"lon":{b:.9f},{self._tails[k % n_per]}')
        self.k += n
        return ('{"samples":[' + ",".join(parts) + "]}").encode()

    def next_samples(self, n: int) -> list[dict[str, float]]:
        """The next ``n`` samples as dicts (what :meth:`next_body` would have sent)."""
        return json.loads(self.next_body(n))["samples"]
