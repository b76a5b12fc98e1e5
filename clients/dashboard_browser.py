"""The fleet dashboard in a real browser, from the client side: headless Chromium driven over the
DevTools protocol (:class:`HeadlessChromium`), Rerun's web viewer served on loopback for a
service's gRPC server (:class:`WebViewer`), a pixel check of a screenshot for our data
(:func:`check_dashboard`, :func:`screenshot_when_rendered`), the service settings that serve the
recording (:func:`serve_env`) and a demo fleet to sail through it (:func:`demo_fleet`).
benchmarks/dashboard.py makes docs/dashboard.md's screenshot with them, tests/e2e/test_dashboard.py
checks the viewer with them.

The colours the check looks for are the dashboard's (service.views.rerun_layout: clients import
no service code), handed in as a :class:`Palette`.

Chromium: ``/usr/bin/chromium`` (Debian: ``apt-get install -y chromium``), or ``ASV_TWIN_CHROMIUM``.
It runs headless with SwiftShader (software WebGL), no sandbox (CI runs as root), a fresh profile,
and host resolution mapped to nothing but loopback (the viewer's fonts and map tiles are not
fetched: the chart draws on a blank background).
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from clients.local_service import free_port
from clients.settings import ClientSettings

RGB = tuple[int, int, int]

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
    """The Chromium to run: ``ASV_TWIN_CHROMIUM`` (None where that file is missing), else the first
    of chromium, chromium-browser, google-chrome on the PATH; None without one."""
    path = ClientSettings.from_environment().chromium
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
        lines: queue.Queue[str] = queue.Queue()
        stderr = self.proc.stderr
        assert stderr is not None

        def drain() -> None:  # chromium logs a lot to stderr (no D-Bus here): read it, or it blocks on a full pipe
            for line in stderr:
                lines.put(line)

        threading.Thread(target=drain, daemon=True).start()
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
        """The result of the DevTools command ``method`` with ``params`` (RuntimeError with its error)."""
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
        """Open ``url`` in the page."""
        self.call("Page.navigate", url=url)

    def screenshot(self) -> bytes:
        """The page as it is drawn now (PNG)."""
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        """Close the DevTools connection, end Chromium (terminated, killed after 10 s) and remove its profile."""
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
        """The viewer's page, connected to the gRPC server, without its welcome screen."""
        # no welcome screen (its examples' manifest is fetched from the internet: a toast when offline)
        return (
            f"http://127.0.0.1:{self.port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"
            "&hide_welcome_screen&persist=0"
        )

    def close(self) -> None:
        """End the viewer's process."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self) -> WebViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- the check --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Palette:
    """The dashboard's colours (RGB) that :func:`check_dashboard` counts: the routes', the
    predictions' and each vessel's, in the vessels' order (service.views.rerun_layout's
    ROUTE_COLOR, PREDICTION_COLOR and vessel_color(i))."""

    route: RGB
    prediction: RGB
    vessels: Sequence[RGB]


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


def check_dashboard(png: bytes, palette: Palette, tolerance: int = 40) -> DashboardCheck:
    """The pixels of each of ``palette``'s colours (within ``tolerance`` per channel) in the map and
    the plots of a screenshot, and its distinct colours."""
    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)
    h, w, _ = img.shape
    top = int(0.04 * h)  # the viewer's top bar (its "software rasterizer" warning is orange)
    split = int(0.6 * w)
    map_px, plot_px = img[top:, :split], img[top:, split:]

    def count(region: np.ndarray, color: RGB) -> int:
        return int((np.abs(region - np.array(color, np.int16)).max(axis=2) <= tolerance).sum())

    flat = img.reshape(-1, 3)
    distinct = len(np.unique(flat[:, 0].astype(np.int32) << 16 | flat[:, 1].astype(np.int32) << 8 | flat[:, 2]))
    return DashboardCheck(
        distinct,
        count(map_px, palette.route),
        count(map_px, palette.prediction),
        [count(map_px, color) for color in palette.vessels],
        [count(plot_px, color) for color in palette.vessels],
    )


def screenshot_when_rendered(
    chromium: HeadlessChromium,
    url: str,
    palette: Palette,
    timeout_s: float = 120.0,
    settle_s: float = 0.0,
    every_s: float = 3.0,
    accept: Callable[[DashboardCheck], bool] | None = None,
) -> tuple[bytes, DashboardCheck, float]:
    """Open ``url`` and take screenshots until the check of ``palette`` passes (then, after ``settle_s`` more for
    late data, a last one); returns the last screenshot, its check and the seconds until it passed.
    Raises TimeoutError (with the last counts) when it never does; the last screenshot is on it."""
    accept = accept or (lambda c: c.ok())
    started = time.monotonic()
    chromium.navigate(url)
    png, check = b"", None
    while time.monotonic() - started < timeout_s:
        time.sleep(every_s)
        png = chromium.screenshot()
        check = check_dashboard(png, palette)
        if accept(check):
            seen = time.monotonic() - started
            if settle_s > 0:
                time.sleep(settle_s)
                png = chromium.screenshot()
                check = check_dashboard(png, palette)
            return png, check, seen
    err = TimeoutError(f"the dashboard did not show the fleet within {timeout_s:.0f} s: {check}")
    err.png = png  # type: ignore[attr-defined]
    raise err


def serve_env(grpc_port: int) -> dict[str, str]:
    """A service's settings that serve its Rerun recording on ``grpc_port``, with a quick twin."""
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
