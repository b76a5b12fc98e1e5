"""The fleet dashboard in a real browser: a service with ``ASV_TWIN_RERUN=serve``, a simulated
fleet sailing through it, Rerun's web viewer on loopback pointed at the service's gRPC server, and
headless Chromium (driven over the DevTools protocol) taking screenshots until our data shows.

    .venv/bin/python benchmarks/dashboard.py                     # 3 vessels, 300 s: docs/images/dashboard.png
    (vessel-1 also gets an AIS target: a ship at anchor beside its route)
    .venv/bin/python benchmarks/dashboard.py --vessels 2 --duration 60 --out /tmp/dash.png

Reported: the wall time to sail, until the viewer showed the data, and the pixel counts of the
check (:func:`check_dashboard`). tests/test_dashboard.py uses the same pieces on a shorter run.

Chromium: ``/usr/bin/chromium`` (Debian: ``apt-get install -y chromium``), or ``ASV_TWIN_CHROMIUM``.
It runs headless with SwiftShader (software WebGL), no sandbox (CI runs as root), a fresh profile,
and host resolution mapped to nothing but loopback (the viewer's fonts and map tiles are not
fetched: the chart draws on a blank background).
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import io
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from clients.local_service import LocalService, free_port
from service.views.rerun_layout import PREDICTION_COLOR, ROUTE_COLOR, vessel_color

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
)
WINDOW = (1600, 1000)
#: the service's settings for a quick twin (a revision every 10 s of vessel time)
FAST_TWIN = {"ASV_TWIN_UPDATE_INTERVAL_S": "10", "ASV_TWIN_ESTIMATION_INTERVAL_S": "30", "ASV_TWIN_WINDOW_S": "300"}


def chromium_binary() -> str | None:
    path = os.environ.get("ASV_TWIN_CHROMIUM")
    if path:
        return path if Path(path).exists() else None
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


class HeadlessChromium:
    """One headless Chromium with one page, driven over the DevTools protocol (websockets)."""

    def __init__(self, binary: str, window: tuple[int, int] = WINDOW, start_timeout_s: float = 60.0) -> None:
        from websockets.sync.client import connect

        self.profile = tempfile.mkdtemp(prefix="asv-chromium-")
        self.window = window
        self.proc = subprocess.Popen(
            [
                binary,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={self.profile}",
                f"--window-size={window[0]},{window[1]}",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            errors="replace",
        )
        lines: queue.Queue = queue.Queue()
        # chromium logs a lot to stderr (no D-Bus here): keep reading it, or it blocks on a full pipe
        threading.Thread(target=lambda: [lines.put(x) for x in self.proc.stderr], daemon=True).start()
        deadline = time.monotonic() + start_timeout_s
        ws_url = None
        seen: list[str] = []
        while ws_url is None:
            try:
                line = lines.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                self.close()
                raise RuntimeError(
                    f"chromium printed no DevTools address within {start_timeout_s:.0f} s:\n" + "".join(seen[-20:])
                ) from None
            seen.append(line)
            m = re.search(r"DevTools listening on (ws://\S+)", line)
            if m:
                ws_url = m.group(1)
        port = urllib.parse.urlparse(ws_url).port
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
        page = next(t for t in targets if t.get("type") == "page")
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=30))
        self._id = 0
        self.call(
            "Emulation.setDeviceMetricsOverride", width=window[0], height=window[1], deviceScaleFactor=1, mobile=False
        )

    def call(self, method: str, timeout_s: float = 60.0, **params: Any) -> dict[str, Any]:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while True:
            msg = json.loads(self.ws.recv(timeout=max(deadline - time.monotonic(), 0.01)))
            if msg.get("id") == self._id:  # (events are not subscribed to; any that come are skipped)
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def navigate(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        try:
            if getattr(self, "_stack", None) is not None:
                self._stack.close()
        finally:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> HeadlessChromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class WebViewer:
    """Rerun's web viewer (rr.serve_web_viewer, rerun-sdk 0.41) served on 127.0.0.1, in a process
    of its own, for a viewer that connects to ``grpc_url``."""

    def __init__(self, grpc_url: str, port: int | None = None) -> None:
        self.port = port or free_port()
        self.grpc_url = grpc_url
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-c",
                (
                    "import time, rerun as rr\n"
                    f"rr.serve_web_viewer(web_port={self.port}, open_browser=False, connect_to={grpc_url!r})\n"
                    "time.sleep(86400)\n"
                ),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 60
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{self.port}/", timeout=2).read(100)
                break
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self.close()
                    raise RuntimeError(f"no Rerun web viewer on port {self.port}") from None
                time.sleep(0.2)

    @property
    def url(self) -> str:
        # no welcome screen (its examples' manifest is fetched from the internet: a toast when offline)
        return (
            f"http://127.0.0.1:{self.port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"
            "&hide_welcome_screen&persist=0"
        )

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self) -> WebViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- the check --------------------------------------------------------------------------------
@dataclass
class DashboardCheck:
    """Pixel counts of a screenshot of the dashboard: the map is the left 60% of the window below
    the viewer's top bar, the plots the right 40%."""

    distinct_colors: int
    route_px_map: int
    prediction_px_map: int
    vessel_px_map: list[int]
    vessel_px_plots: list[int]

    def ok(self, min_route_px: int = 300, min_vessel_map_px: int = 100, min_vessel_plot_px: int = 300) -> bool:
        """Our data is drawn: the routes' amber on the map, and each vessel's colour on the map
        (its marker, label and path) and in the plots (its lines: more than the legends' dots);
        and the image is not blank."""
        return (
            self.distinct_colors >= 200
            and self.route_px_map >= min_route_px
            and all(n >= min_vessel_map_px for n in self.vessel_px_map)
            and all(n >= min_vessel_plot_px for n in self.vessel_px_plots)
        )


def check_dashboard(png: bytes, n_vessels: int, tolerance: int = 40) -> DashboardCheck:
    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)
    h, w, _ = img.shape
    top = int(0.04 * h)  # the viewer's top bar (its "software rasterizer" warning is orange)
    split = int(0.6 * w)
    map_px, plot_px = img[top:, :split], img[top:, split:]

    def count(region: np.ndarray, color: tuple[int, int, int]) -> int:
        return int((np.abs(region - np.array(color, np.int16)).max(axis=2) <= tolerance).sum())

    flat = img.reshape(-1, 3)
    distinct = len(np.unique(flat[:, 0].astype(np.int32) << 16 | flat[:, 1].astype(np.int32) << 8 | flat[:, 2]))
    return DashboardCheck(
        distinct,
        count(map_px, ROUTE_COLOR),
        count(map_px, PREDICTION_COLOR),
        [count(map_px, vessel_color(i)) for i in range(n_vessels)],
        [count(plot_px, vessel_color(i)) for i in range(n_vessels)],
    )


def screenshot_when_rendered(
    chromium: HeadlessChromium,
    url: str,
    n_vessels: int,
    timeout_s: float = 120.0,
    settle_s: float = 0.0,
    every_s: float = 3.0,
    accept: Callable[[DashboardCheck], bool] | None = None,
) -> tuple[bytes, DashboardCheck, float]:
    """Open ``url`` and take screenshots until the check passes (then, after ``settle_s`` more for
    late data, a last one); returns the last screenshot, its check and the seconds until it passed.
    Raises TimeoutError (with the last counts) when it never does; the last screenshot is on it."""
    accept = accept or (lambda c: c.ok())
    started = time.monotonic()
    chromium.navigate(url)
    png, check = b"", None
    while time.monotonic() - started < timeout_s:
        time.sleep(every_s)
        png = chromium.screenshot()
        check = check_dashboard(png, n_vessels)
        if accept(check):
            seen = time.monotonic() - started
            if settle_s > 0:
                time.sleep(settle_s)
                png = chromium.screenshot()
                check = check_dashboard(png, n_vessels)
            return png, check, seen
    err = TimeoutError(f"the dashboard did not show the fleet within {timeout_s:.0f} s: {check}")
    err.png = png  # type: ignore[attr-defined]
    raise err


def serve_env(grpc_port: int) -> dict[str, str]:
    return {**FAST_TWIN, "ASV_TWIN_RERUN": "serve", "ASV_TWIN_RERUN_GRPC_PORT": str(grpc_port)}


def demo_fleet(n: int, with_origin: int, fouling: bool = False, disturbances: str = "light") -> list[tuple[str, Any]]:
    """``n`` vessels; the first ``with_origin`` registered with an origin, about 1.2 km apart
    (east-west) off Trondheim, the others without (their NED frames on the map's origin). With
    ``fouling``, the second one's damping steps up by 30% at t = 100 s and the others' grows by 60%
    per hour; else all keep a clean hull."""
    from clients.simulated_vessel import FoulingSchedule, SimulatedVesselConfig

    def hull(i: int) -> FoulingSchedule:
        if not fouling:
            return FoulingSchedule()
        return FoulingSchedule(steps=((100.0, 0.3),)) if i == 1 else FoulingSchedule(rate_per_hour=0.6)

    return [
        (
            f"vessel-{i + 1}",
            SimulatedVesselConfig(
                seed=21 + i,
                disturbances=disturbances,
                fouling=hull(i),
                origin=(63.44, 10.38 + 0.024 * i) if i < with_origin else None,
            ),
        )
        for i in range(n)
    ]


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
                    chromium, viewer.url, args.vessels, timeout_s=args.timeout, settle_s=args.settle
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
