"""The fleet dashboard in a real browser: a service with ``ASV_TWIN_RERUN=serve``, a simulated
fleet sailing through it, Rerun's web viewer on loopback pointed at the service's gRPC server, and
headless Chromium (driven over the DevTools protocol) taking screenshots until our data shows.

    .venv/bin/python benchmarks/dashboard.py                     # 3 vessels, 300 s: docs/images/dashboard.png
    (vessel-1 also gets an AIS target: a ship at anchor beside its route)
    .venv/bin/python benchmarks/dashboard.py --vessels 2 --duration 60 --out /tmp/dash.png

Reported: the wall time to sail, until the viewer showed the data, and the pixel counts of the
check (clients.dashboard_browser.check_dashboard). The browser, the viewer and the check are
clients.dashboard_browser's; tests/e2e/test_dashboard.py uses them on a shorter run.

Chromium: ``/usr/bin/chromium`` (Debian: ``apt-get install -y chromium``), or ``ASV_TWIN_CHROMIUM``.
It runs headless with SwiftShader (software WebGL), no sandbox (CI runs as root), a fresh profile,
and host resolution mapped to nothing but loopback (the viewer's fonts and map tiles are not
fetched: the chart draws on a blank background).
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from clients.dashboard_browser import (
    HeadlessChromium,
    Palette,
    WebViewer,
    chromium_binary,
    demo_fleet,
    screenshot_when_rendered,
    serve_env,
)
from clients.local_service import LocalService, free_port
from service.views.rerun_layout import PREDICTION_COLOR, ROUTE_COLOR, vessel_color


def palette(n_vessels: int) -> Palette:
    """The dashboard's colours of a fleet of ``n_vessels`` (what the check counts)."""
    return Palette(ROUTE_COLOR, PREDICTION_COLOR, [vessel_color(i) for i in range(n_vessels)])


def anchored_ship(
    url: str, admin_token: str, vessel_id: str, route_ne: list, stop: threading.Event, every_s: float = 2.0
) -> None:
    """An AIS target for ``vessel_id``: a 40 m ship at anchor 30 m starboard of the middle of its
    route's second leg, reported (as an AIS class A ship at anchor would be, on the vessel's clock)
    until ``stop``; the twin's predictions plan around it and the maps show it."""
    import httpx
    import numpy as np

    (a, b) = np.array(route_ne[1], float), np.array(route_ne[2], float)
    along = (b - a) / np.linalg.norm(b - a)
    spot = (a + b) / 2.0 + 30.0 * np.array([-along[1], along[0]])  # starboard of the leg's direction
    headers = {"Authorization": f"Bearer {admin_token}"}
    with httpx.Client(base_url=url, headers=headers, timeout=10.0) as c:
        while not stop.wait(every_s):
            r = c.get(f"/v1/vessels/{vessel_id}")
            if r.status_code != 200 or r.json()["last_t"] is None:
                continue
            c.post(
                f"/v1/vessels/{vessel_id}/targets",
                json={
                    "targets": [
                        {
                            "target_id": "257000001",
                            "t": r.json()["last_t"],
                            "x": float(spot[0]),
                            "y": float(spot[1]),
                            "sog_mps": 0.0,
                            "cog_rad": 0.0,
                            "length_m": 40.0,
                            "name": "AT ANCHOR",
                        }
                    ]
                },
            )


def main() -> int:
    from clients.fleet import sail_fleet
    from clients.simulated_vessel import SimulatedVessel

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vessels", type=int, default=3)
    ap.add_argument("--with-origin", type=int, default=2, help="how many of them have an origin (lat/lon)")
    ap.add_argument("--duration", type=float, default=300.0, help="vessel time to sail [s]")
    ap.add_argument(
        "--disturbances",
        choices=["off", "light", "heavy"],
        default="off",
        help="the vessels' weather (under light disturbances their 30 s open-loop errors are tens of m)",
    )
    ap.add_argument(
        "--speedup",
        type=float,
        default=8.0,
        help="vessel time per wall time (0: as fast as it computes, "
        "when the twin's passes fall behind: fewer revisions)",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "dashboard.png")
    ap.add_argument("--timeout", type=float, default=240.0, help="how long to wait for the viewer [s]")
    ap.add_argument("--settle", type=float, default=20.0, help="wait this long after the data first shows [s]")
    args = ap.parse_args()
    binary = chromium_binary()
    if binary is None:
        print("no chromium: apt-get install -y chromium (or set ASV_TWIN_CHROMIUM)", file=sys.stderr)
        return 2
    grpc_port = free_port()
    with tempfile.TemporaryDirectory(prefix="asv-dashboard-") as tmp:
        t0 = time.monotonic()
        with LocalService(Path(tmp) / "svc", env=serve_env(grpc_port)) as svc:
            t_up = time.monotonic()
            vessels = demo_fleet(args.vessels, args.with_origin, fouling=True, disturbances=args.disturbances)
            stop = threading.Event()
            ship = threading.Thread(
                target=anchored_ship,
                daemon=True,
                args=(svc.url, svc.admin_token, vessels[0][0], SimulatedVessel(vessels[0][1]).route.waypoints, stop),
            )
            ship.start()
            fleet = sail_fleet(svc.url, svc.admin_token, vessels, args.duration, speedup=args.speedup, follow_twin=True)
            stop.set()
            failed = [f"{fv.vessel_id}: {fv.error}" for fv in fleet if fv.error]
            if failed:
                print("\n".join(failed), file=sys.stderr)
                return 1
            time.sleep(12.0)  # the last passes
            t_sailed = time.monotonic()
            with WebViewer(f"rerun+http://127.0.0.1:{grpc_port}/proxy") as viewer, HeadlessChromium(binary) as chromium:
                png, check, seen = screenshot_when_rendered(
                    chromium, viewer.url, palette(args.vessels), timeout_s=args.timeout, settle_s=args.settle
                )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(_compact_png(png))
    print(
        f"service up {t_up - t0:.1f} s; sailed {args.vessels} vessels x {args.duration:.0f} s in "
        f"{t_sailed - t_up:.1f} s (speedup {args.speedup:g}); the viewer showed them after {seen:.1f} s"
    )
    print(f"check: {check} -> {'ok' if check.ok() else 'FAILED'}")
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KiB)")
    return 0 if check.ok() else 1


def _compact_png(png: bytes, max_colors: int = 256) -> bytes:
    """A palette PNG (the screenshot's flat UI colours survive; well under 400 KB)."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=max_colors, method=Image.Quantize.MEDIANCUT)
    out = io.BytesIO()
    img.save(out, format="PNG", optimize=True)
    return out.getvalue()


if __name__ == "__main__":
    sys.exit(main())
