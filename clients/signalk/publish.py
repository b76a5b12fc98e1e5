"""The twin's estimate back to the Signal K server (``gateway-signalk --publish``).

:class:`TwinPublisher` follows the vessel's twin on the service's stream (``/v1/vessels/{id}/stream``,
the gateway token; the latest revision from GET .../twin at each connect) and writes to the Signal K
server, with ``$source`` ``asv-twin``:

* ``environment.current`` ``{setTrue [rad, the direction it flows to], drift [m/s]}``, when the
  twin knows the current (its ``knowledge``: measured by a speed log, or estimated with the hull);
* ``environment.wind.directionTrue`` [rad, the direction it comes from] and
  ``environment.wind.speedOverGround`` [m/s]: the true wind the twin derives;
* the predicted track of each pass as a route resource (``PUT /signalk/v2/api/resources/routes/<id>``,
  one id per vessel, kept and updated: a chart plotter that shows the server's routes shows it),
  a GeoJSON LineString of the prediction's [lon, lat] points, its description naming the revision.

The values go as deltas on the server's WebSocket (timestamped with the revision's vessel time), the
route over REST. A write the server does not take is an error that stops the gateway
(:class:`WriteRefused`): a route it refuses (401/403: no write permission; 404: the server has no
resources provider), or values it drops (Signal K drops a read-only user's deltas without a word:
the first write of each path is read back over REST, and not finding it within 2 s is the error).
After a reconnect (the server keeps nothing a client wrote) the latest values are written again.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import ssl
import threading
import time
import urllib.parse
import uuid
from collections import Counter
from collections.abc import Callable
from typing import Any

from clients.constants import REQUEST_TIMEOUT_S
from clients.signalk.connection import BACKOFF_S, SignalKAuth, SignalKAuthError, SignalKStream

#: the ``$source`` of everything the twin writes
SOURCE = "asv-twin"
#: how long [s] a first write may take to show in the server's REST API before it counts as refused
READ_BACK_S = 2.0


class WriteRefused(Exception):
    """The Signal K server did not take a write: the message says what and why."""


def iso(t_s: float) -> str:
    """Unix time [s] as Signal K's timestamp (UTC, milliseconds, Z)."""
    return dt.datetime.fromtimestamp(t_s, dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def twin_values(twin: dict[str, Any]) -> list[dict[str, Any]]:
    """The Signal K values of a twin revision (GET .../twin or a stream message): the current when
    the twin knows it, the true wind when it has one."""
    env = twin.get("environment") or {}
    knowledge = twin.get("knowledge") or {}
    out: list[dict[str, Any]] = []
    current = env.get("current") or {}
    north, east = float(current.get("north_mps", 0.0)), float(current.get("east_mps", 0.0))
    if (knowledge.get("current") or {}).get("known"):
        value = {"setTrue": math.atan2(east, north) % (2.0 * math.pi), "drift": math.hypot(north, east)}
        out.append({"path": "environment.current", "value": value})
    wind = env.get("wind")
    if wind:
        out.append({"path": "environment.wind.directionTrue", "value": float(wind["from_rad"]) % (2.0 * math.pi)})
        out.append({"path": "environment.wind.speedOverGround", "value": float(wind["speed_mps"])})
    return out


def route_of(prediction: dict[str, Any], vessel_id: str) -> dict[str, Any] | None:
    """The route resource of a prediction stream message (None without its lat/lon: no origin)."""
    points = prediction.get("geodetic")
    if not points:
        return None
    t = prediction.get("t") or [0.0]
    return {
        "name": f"asv-twin predicted track {vessel_id}",
        "description": f"revision {prediction.get('revision')}: {len(points)} points from t {t[0]:.1f} s to "
        f"{t[-1]:.1f} s ({prediction.get('input_model', 'the NMPC')})",
        "feature": {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": [[float(lon), float(lat)] for lat, lon in points]},
            "properties": {"source": SOURCE, "revision": prediction.get("revision")},
        },
    }


class TwinPublisher:
    """A thread that writes the twin of ``vessel_id`` (the service at ``twin_url``, ``twin_token``)
    to the Signal K server at ``signalk_url`` (module docstring). ``error``: why it stopped (it
    sets the gateway's ``stop``); ``stats``: ``revisions``, ``values_written``, ``routes_written``,
    ``reconnects``."""

    def __init__(
        self,
        twin_url: str,
        twin_token: str,
        vessel_id: str,
        signalk_url: str,
        auth: SignalKAuth,
        ssl_context: ssl.SSLContext | None = None,
        log: Callable[[str], None] = print,
    ) -> None:
        self.twin_url, self.twin_token, self.vessel_id = twin_url.rstrip("/"), twin_token, vessel_id
        self.signalk = SignalKStream(signalk_url, auth, (), ssl_context=ssl_context, log=log)
        self.auth, self.ssl_context, self.log = auth, ssl_context, log
        # one id per vessel, in the form the server takes (a version-4 UUID)
        self.route_id = str(uuid.UUID(bytes=uuid.uuid5(uuid.NAMESPACE_URL, f"asv-twin:{vessel_id}").bytes, version=4))
        self.error: str | None = None
        self.stats: Counter[str] = Counter()
        self._thread: threading.Thread | None = None
        self._verified: set[str] = set()
        self._latest: dict[str, dict[str, Any]] = {}  # the latest twin and prediction messages

    def start(self, stop: threading.Event) -> None:
        """Start the thread; it runs until ``stop`` (which it sets itself when a write is refused)."""
        self._thread = threading.Thread(target=self._run, args=(stop,), name="signalk-publish", daemon=True)
        self._thread.start()

    def join(self, timeout_s: float = 10.0) -> None:
        """Wait for the thread to end (after ``stop``)."""
        if self._thread is not None:
            self._thread.join(timeout_s)

    def summary(self) -> str:
        """A line of what it wrote."""
        s = self.stats
        return (
            f"published: {s['values_written']} values of {s['revisions']} revisions, {s['routes_written']} "
            f"predicted tracks (route {self.route_id}); reconnects {s['reconnects']}"
        )

    # --- the loop --------------------------------------------------------------------------------
    def _run(self, stop: threading.Event) -> None:
        import httpx
        from websockets.exceptions import ConnectionClosed, InvalidHandshake

        delay = BACKOFF_S[0]
        while not stop.is_set():
            try:
                self._session(stop)
                delay = BACKOFF_S[0]
            except (WriteRefused, SignalKAuthError) as exc:
                self.error = f"publishing to the Signal K server: {exc}"
                self.log(f"signalk: {self.error}")
                stop.set()
                return
            except (ConnectionClosed, InvalidHandshake, httpx.HTTPError, OSError, TimeoutError, ValueError) as exc:
                self.stats["reconnects"] += 1
                self.log(f"signalk publish: {type(exc).__name__}: {exc}; again in {delay:g} s")
                stop.wait(delay)
                delay = min(2.0 * delay, BACKOFF_S[1])

    def _session(self, stop: threading.Event) -> None:
        """One connection to each side: the latest values written again, then every new message."""
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        parts = urllib.parse.urlsplit(self.twin_url)
        scheme = "wss" if parts.scheme == "https" else "ws"
        stream_url = urllib.parse.urlunsplit((scheme, parts.netloc, f"/v1/vessels/{self.vessel_id}/stream", "", ""))
        with (
            self.signalk.connect() as sk,
            connect(
                stream_url, subprotocols=[Subprotocol("asv-twin"), Subprotocol(f"bearer.{self.twin_token}")], proxy=None
            ) as twin,
        ):
            for message in [*self._latest.values(), self._current_twin()]:
                if message is not None:
                    self._publish(sk, message)
            while not stop.is_set():
                try:
                    raw = twin.recv(timeout=0.5)
                except TimeoutError:
                    continue
                message = json.loads(raw)
                if isinstance(message, dict):
                    self._publish(sk, message)

    def _current_twin(self) -> dict[str, Any] | None:
        """The vessel's latest revision (GET .../twin), as a stream message; None before one."""
        import httpx

        r = httpx.get(
            f"{self.twin_url}/v1/vessels/{self.vessel_id}/twin",
            headers={"Authorization": f"Bearer {self.twin_token}"},
            timeout=REQUEST_TIMEOUT_S,
            trust_env=False,
        )
        return {"type": "twin", **r.json()} if r.status_code == 200 else None

    def _publish(self, sk: Any, message: dict[str, Any]) -> None:
        kind = message.get("type")
        if kind == "twin":
            self._latest["twin"] = message
            self.stats["revisions"] += 1
            values = twin_values(message)
            if values:
                t = message.get("t_s")
                update: dict[str, Any] = {"$source": SOURCE, "values": values}
                if isinstance(t, int | float):
                    update["timestamp"] = iso(float(t))
                sk.send(json.dumps({"context": "vessels.self", "updates": [update]}))
                self.stats["values_written"] += len(values)
                for value in values:
                    self._read_back(value["path"])
        elif kind == "prediction":
            self._latest["prediction"] = message
            route = route_of(message, self.vessel_id)
            if route is not None:
                self._put_route(route)

    # --- REST ------------------------------------------------------------------------------------
    def _rest(self, method: str, path: str, body: Any = None) -> Any:
        import httpx

        token = self.auth.current(self.signalk.http_base, self.ssl_context)
        return httpx.request(
            method,
            f"{self.signalk.http_base}{path}",
            json=body,
            headers={"Authorization": f"Bearer {token}"} if token else {},
            timeout=REQUEST_TIMEOUT_S,
            verify=self.ssl_context if self.ssl_context is not None else True,
            trust_env=False,
        )

    def _put_route(self, route: dict[str, Any]) -> None:
        r = self._rest("PUT", f"/signalk/v2/api/resources/routes/{self.route_id}", route)
        if r.status_code in (401, 403):
            raise WriteRefused(f"the predicted track (route {self.route_id}): {r.status_code}: no write permission")
        if r.status_code == 404:
            raise WriteRefused("the predicted track: the server has no resources provider (404 on the routes API)")
        if r.status_code >= 400:
            raise OSError(f"the predicted track: {r.status_code} {r.text[:200]}")
        self.stats["routes_written"] += 1

    def _read_back(self, path: str) -> None:
        """The first write of ``path``: wait until the server shows it with our source, else refused."""
        if path in self._verified:
            return
        deadline = time.monotonic() + READ_BACK_S
        while time.monotonic() < deadline:
            r = self._rest("GET", f"/signalk/v1/api/vessels/self/{path.replace('.', '/')}")
            body = (
                r.json()
                if r.status_code == 200 and r.headers.get("content-type", "").startswith("application/json")
                else {}
            )
            if body.get("$source") == SOURCE or SOURCE in (body.get("values") or {}):
                self._verified.add(path)
                return
            time.sleep(0.1)
        raise WriteRefused(
            f"{path} was sent but the server did not store it within {READ_BACK_S:g} s: the Signal K user "
            "needs write permission (readwrite)"
        )
