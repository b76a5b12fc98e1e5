"""HTTP client for the asv-twin service (httpx), sync and async, with retries and batching.

Every endpoint is one method on :class:`ServiceClient` and :class:`AsyncServiceClient`; both
build their requests from the same :class:`_Endpoints` table, so they cannot drift apart.

Answers
    An endpoint's success status gives its JSON (``dict``/``list``), the text of a non-JSON answer
    (``/metrics``), or None (204, and 304 for a twin that has not changed). Any other status raises
    :class:`ServiceError` with the HTTP status, the service's ``message`` (``"<field>: <reason>"``)
    and the ``field`` it named, e.g. ``ServiceError(422, "samples[3].t: t must increase ...")``.
Retries (:class:`RetryPolicy`)
    exponential backoff with jitter (``backoff_s * 2**attempt``, at most ``max_backoff_s``, times a
    random factor in [0.5, 1.5)) after a connection error (httpx.TransportError), a 429 (honouring
    its Retry-After, capped at ``max_backoff_s``) and a 500/502/503/504, up to ``attempts`` tries
    in all; then the last answer counts (a ServiceError), or the connection error is raised.
    Telemetry posts are idempotent on (vessel, t), so a retried batch never doubles.
Batching
    ``post_telemetry`` splits the samples into requests of ``batch_size`` samples and sums their
    acknowledgements (``accepted``, ``duplicates``, and the ``last_t`` of the last request).
"""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import httpx

from clients.constants import MAX_TELEMETRY_PAGE, REQUEST_TIMEOUT_S, TELEMETRY_BATCH_SAMPLES

#: answers worth another try: too many requests, and the service or its proxy failing for now
RETRY_STATUSES = frozenset({429, 500, 502, 503, 504})


class ServiceError(Exception):
    """A refusal (an answer other than the endpoint's success status): ``status`` (HTTP), the
    service's ``message`` (``"<field>: <reason>"``), the ``field`` it named (None when the answer
    names none) and the decoded ``body`` (None when it was not JSON)."""

    def __init__(self, status: int, message: str, body: Any = None) -> None:
        super().__init__(f"{status}: {message}")
        self.status = status
        self.message = message
        self.body = body
        field = body.get("field") if isinstance(body, dict) else None
        self.field: str | None = field if isinstance(field, str) else None


@dataclass(frozen=True)
class RetryPolicy:
    """When to try a request again (module docstring): ``attempts`` tries in all (>= 1), the
    backoff starting at ``backoff_s`` [s] and capped at ``max_backoff_s`` [s] (both >= 0);
    anything else is a ValueError."""

    attempts: int = 5
    backoff_s: float = 0.2
    max_backoff_s: float = 5.0

    def __post_init__(self) -> None:
        if self.attempts < 1 or not (self.backoff_s >= 0 and self.max_backoff_s >= 0):
            raise ValueError(
                f"attempts must be >= 1 and the backoffs >= 0 s, got {self.attempts}, "
                f"{self.backoff_s}, {self.max_backoff_s}"
            )

    def should_retry(self, attempt: int, response: httpx.Response | None) -> bool:
        """Whether try ``attempt`` (0 = the first) is followed by another: tries are left, and it
        failed to connect (``response`` None) or got a status of RETRY_STATUSES."""
        return attempt + 1 < self.attempts and (response is None or response.status_code in RETRY_STATUSES)

    def delay(self, attempt: int, response: httpx.Response | None) -> float:
        """Seconds to wait after try ``attempt`` (0 = the first): the answer's Retry-After [s] if it
        has a number there (at most ``max_backoff_s``), else min(``backoff_s`` 2^attempt,
        ``max_backoff_s``) times a random factor in [0.5, 1.5) (jitter: clients that failed together
        do not come back together)."""
        if response is not None and "retry-after" in response.headers:
            try:
                return min(float(response.headers["retry-after"]), self.max_backoff_s)
            except ValueError:
                pass
        return min(self.backoff_s * 2**attempt, self.max_backoff_s) * (0.5 + random.random())


@dataclass(frozen=True)
class _Request:
    """One request as the service takes it, and the statuses that mean success."""

    method: str
    path: str
    json: Any = None
    params: dict[str, Any] | None = None
    headers: dict[str, str] | None = None
    ok: tuple[int, ...] = (200,)


class _Endpoints:
    """Request specs, one per endpoint (shared by the sync and the async client)."""

    @staticmethod
    def register(
        vessel_id: str,
        name: str | None = None,
        params: dict[str, float] | None = None,
        origin: tuple[float, float] | None = None,
    ) -> _Request:
        body: dict[str, Any] = {"vessel_id": vessel_id, "model": "telemetron"}
        if name is not None:
            body["name"] = name
        if params is not None:
            body["params"] = params
        if origin is not None:
            body["origin"] = {"lat": float(origin[0]), "lon": float(origin[1])}
        return _Request("POST", "/v1/vessels", json=body, ok=(201,))

    @staticmethod
    def set_origin(vessel_id: str, lat_deg: float, lon_deg: float) -> _Request:
        return _Request("PUT", f"/v1/vessels/{vessel_id}/origin", json={"lat": float(lat_deg), "lon": float(lon_deg)})

    @staticmethod
    def post_targets(vessel_id: str, targets: Sequence[dict[str, Any]]) -> _Request:
        return _Request("POST", f"/v1/vessels/{vessel_id}/targets", json={"targets": list(targets)}, ok=(202,))

    @staticmethod
    def get_targets(vessel_id: str) -> _Request:
        return _Request("GET", f"/v1/vessels/{vessel_id}/targets")

    @staticmethod
    def list_vessels() -> _Request:
        return _Request("GET", "/v1/vessels")

    @staticmethod
    def get_vessel(vessel_id: str) -> _Request:
        return _Request("GET", f"/v1/vessels/{vessel_id}")

    @staticmethod
    def delete_vessel(vessel_id: str) -> _Request:
        return _Request("DELETE", f"/v1/vessels/{vessel_id}", ok=(204,))

    @staticmethod
    def put_route(vessel_id: str, waypoints: Sequence[Sequence[float]], speeds: Sequence[float]) -> _Request:
        return _Request(
            "PUT",
            f"/v1/vessels/{vessel_id}/route",
            json={"waypoints": [list(map(float, p)) for p in waypoints], "speeds": [float(s) for s in speeds]},
        )

    @staticmethod
    def post_telemetry(vessel_id: str, samples: Sequence[dict[str, float]]) -> _Request:
        return _Request("POST", f"/v1/vessels/{vessel_id}/telemetry", json={"samples": list(samples)}, ok=(202,))

    @staticmethod
    def get_telemetry(
        vessel_id: str, since: float | None = None, until: float | None = None, limit: int = 1000
    ) -> _Request:
        params = {k: v for k, v in (("since", since), ("until", until), ("limit", limit)) if v is not None}
        return _Request("GET", f"/v1/vessels/{vessel_id}/telemetry", params=params)

    @staticmethod
    def get_twin(vessel_id: str, etag: str | None = None) -> _Request:
        headers = {"If-None-Match": f'"{etag}"'} if etag is not None else None
        return _Request("GET", f"/v1/vessels/{vessel_id}/twin", headers=headers, ok=(200, 304))

    @staticmethod
    def twin_history(vessel_id: str, since: int | None = None, limit: int = 100) -> _Request:
        params = {k: v for k, v in (("since", since), ("limit", limit)) if v is not None}
        return _Request("GET", f"/v1/vessels/{vessel_id}/twin/history", params=params)

    @staticmethod
    def get_weights(vessel_id: str) -> _Request:
        return _Request("GET", f"/v1/vessels/{vessel_id}/weights")

    @staticmethod
    def get_prediction(vessel_id: str, horizon: int = 10) -> _Request:
        return _Request("GET", f"/v1/vessels/{vessel_id}/prediction", params={"horizon": horizon})

    @staticmethod
    def rotate_token(vessel_id: str) -> _Request:
        return _Request("POST", f"/v1/vessels/{vessel_id}/token")

    @staticmethod
    def create_read_token(vessel_id: str | None = None, label: str | None = None) -> _Request:
        return _Request("POST", "/v1/tokens", json={"vessel_id": vessel_id, "label": label}, ok=(201,))

    @staticmethod
    def list_read_tokens() -> _Request:
        return _Request("GET", "/v1/tokens")

    @staticmethod
    def revoke_read_token(token_id: str) -> _Request:
        return _Request("DELETE", f"/v1/tokens/{token_id}", ok=(204,))

    @staticmethod
    def healthz() -> _Request:
        return _Request("GET", "/healthz")

    @staticmethod
    def metrics() -> _Request:
        return _Request("GET", "/metrics")


def _result(req: _Request, response: httpx.Response) -> Any:
    """The answer's JSON (or text, or None for 204/304); ServiceError for a status not in ``req.ok``."""
    if response.status_code not in req.ok:
        try:
            body = response.json()
            message = body.get("message") or body.get("detail") or response.text
        except ValueError:
            body, message = None, response.text
        raise ServiceError(response.status_code, str(message), body)
    if response.status_code in (204, 304):
        return None
    if response.headers.get("content-type", "").startswith("application/json"):
        return response.json()
    return response.text


def batches(samples: Sequence[dict[str, float]], size: int) -> Iterable[Sequence[dict[str, float]]]:
    """``samples`` in consecutive slices of ``size`` (the last one shorter); none for no samples."""
    for i in range(0, len(samples), size):
        yield samples[i : i + size]


def _add_ack(total: dict[str, Any], ack: dict[str, Any]) -> None:
    """Sum one batch's acknowledgement into ``total`` (``last_t``: the latest batch's)."""
    total["accepted"] += ack["accepted"]
    total["duplicates"] += ack["duplicates"]
    total["last_t"] = ack["last_t"]


class _ClientBase:
    """What the sync and the async client share: the token header, the timeout, retries, batches."""

    def __init__(self, token: str | None, timeout_s: float, retry: RetryPolicy | None, batch_size: int) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.timeout_s = timeout_s
        self.retry = retry or RetryPolicy()
        self.batch_size = batch_size


class ServiceClient(_ClientBase):
    """Synchronous client of the service at ``base_url`` (e.g. ``http://127.0.0.1:8000``).

    ``token``: the admin token or a vessel's gateway (or read-only) token, sent as a bearer token;
    ``timeout_s`` [s] per request; ``retry``: the retry rules (None: the defaults); ``batch_size``:
    samples per telemetry request (>= 1, else ValueError); ``transport``: an httpx transport (None:
    the network). Every endpoint method raises :class:`ServiceError` for a refusal, and
    httpx.TransportError when the service cannot be reached after the retries. Close it (or use
    it as a context manager) to release its connections."""

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        *,
        timeout_s: float = REQUEST_TIMEOUT_S,
        retry: RetryPolicy | None = None,
        batch_size: int = TELEMETRY_BATCH_SAMPLES,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        super().__init__(token, timeout_s, retry, batch_size)
        self._http = httpx.Client(base_url=base_url, headers=self.headers, timeout=timeout_s, transport=transport)

    def close(self) -> None:
        """Close the connections (the client cannot be used after)."""
        self._http.close()

    def __enter__(self) -> ServiceClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def with_token(self, token: str) -> ServiceClient:
        """A client for the same service with another token (e.g. a vessel's, after registering it),
        the same timeout, retries and batch size, and connections of its own (close it too)."""
        return ServiceClient(
            str(self._http.base_url), token, timeout_s=self.timeout_s, retry=self.retry, batch_size=self.batch_size
        )

    def _call(self, req: _Request) -> Any:
        attempt = 0
        while True:
            try:
                response = self._http.request(
                    req.method, req.path, json=req.json, params=req.params, headers=req.headers
                )
            except httpx.TransportError:
                if not self.retry.should_retry(attempt, None):
                    raise
                time.sleep(self.retry.delay(attempt, None))
            else:
                if not self.retry.should_retry(attempt, response):
                    return _result(req, response)
                time.sleep(self.retry.delay(attempt, response))
            attempt += 1

    # --- endpoints ----------------------------------------------------------------------------------
    def register(
        self,
        vessel_id: str,
        name: str | None = None,
        params: dict[str, float] | None = None,
        origin: tuple[float, float] | None = None,
    ) -> dict[str, Any]:
        """Register a Telemetron-model vessel (admin): ``params`` by name (None: the defaults),
        ``origin`` (lat, lon) [deg] of its NED frame. Returns the vessel with its ``gateway_token``
        (shown once). 409 if the id is taken, 422 naming the field at fault."""
        return self._call(_Endpoints.register(vessel_id, name, params, origin))

    def set_origin(self, vessel_id: str, lat_deg: float, lon_deg: float) -> dict[str, Any]:
        """Set (or move) the vessel's NED origin [deg]; returns the vessel. 403 for a read-only token."""
        return self._call(_Endpoints.set_origin(vessel_id, lat_deg, lon_deg))

    def post_targets(self, vessel_id: str, targets: Sequence[dict[str, Any]]) -> dict[str, Any]:
        """Post AIS target reports (1 to MAX_TARGETS_PER_POST, :meth:`clients.ais.Target.to_json`);
        returns ``{"accepted", "stale", "active"}`` counts. 422 naming the field at fault."""
        return self._call(_Endpoints.post_targets(vessel_id, targets))

    def get_targets(self, vessel_id: str) -> dict[str, Any]:
        """The vessel's active targets: ``{"vessel_id", "t_s", "ttl_s", "targets": [...]}``."""
        return self._call(_Endpoints.get_targets(vessel_id))

    def list_vessels(self) -> list[dict[str, Any]]:
        """Every vessel the token may read."""
        return self._call(_Endpoints.list_vessels())

    def get_vessel(self, vessel_id: str) -> dict[str, Any]:
        """The vessel: params, route, ``origin`` ({lat, lon} or None), ``telemetry_count``. 404 if unknown."""
        return self._call(_Endpoints.get_vessel(vessel_id))

    def delete_vessel(self, vessel_id: str) -> None:
        """Delete the vessel and everything stored of it (admin). 404 if unknown."""
        return self._call(_Endpoints.delete_vessel(vessel_id))

    def put_route(
        self, vessel_id: str, waypoints: Sequence[Sequence[float]], speeds: Sequence[float]
    ) -> dict[str, Any]:
        """Set the route: NED ``waypoints`` [m] (x, y pairs) and one speed [m/s] per leg; returns the
        vessel. 422 naming the field at fault (e.g. ``speeds``)."""
        return self._call(_Endpoints.put_route(vessel_id, waypoints, speeds))

    def post_telemetry(self, vessel_id: str, samples: Sequence[dict[str, float]]) -> dict[str, Any]:
        """Post samples (t increasing strictly) in requests of ``batch_size``; returns the summed
        acknowledgement ``{"accepted", "duplicates", "last_t"}`` (``last_t`` None for no samples).
        A refused batch raises ServiceError (e.g. 422 ``samples[i].<field>``, 413, 503); the
        batches before it stay stored."""
        total: dict[str, Any] = {"accepted": 0, "duplicates": 0, "last_t": None}
        for batch in batches(samples, self.batch_size):
            _add_ack(total, self._call(_Endpoints.post_telemetry(vessel_id, batch)))
        return total

    def get_telemetry(
        self, vessel_id: str, since: float | None = None, until: float | None = None, limit: int = 1000
    ) -> dict[str, Any]:
        """One page of stored samples with ``since`` < t <= ``until`` [s] (None: unbounded), at most
        ``limit`` (1 to MAX_TELEMETRY_PAGE): ``{"items", "next_since"}``."""
        return self._call(_Endpoints.get_telemetry(vessel_id, since, until, limit))

    def all_telemetry(self, vessel_id: str, page: int = MAX_TELEMETRY_PAGE) -> list[dict[str, float]]:
        """Every stored sample of the vessel, in t order, fetched ``page`` samples at a time."""
        out: list[dict[str, float]] = []
        since = None
        while True:
            p = self.get_telemetry(vessel_id, since=since, limit=page)
            out.extend(p["items"])
            if p["next_since"] is None:
                return out
            since = p["next_since"]

    def get_twin(self, vessel_id: str, etag: str | None = None) -> dict[str, Any] | None:
        """The twin, or None when ``etag`` (a revision) is still the latest (304). 404 before the
        vessel's first revision."""
        return self._call(_Endpoints.get_twin(vessel_id, etag))

    def twin_history(self, vessel_id: str, since: int | None = None, limit: int = 100) -> dict[str, Any]:
        """One page of the twin's revisions after revision ``since``: ``{"items", "next_since"}``."""
        return self._call(_Endpoints.twin_history(vessel_id, since, limit))

    def get_weights(self, vessel_id: str) -> dict[str, Any]:
        """The recommended NMPC weights of the latest revision: ``{"revision", "Q", "R", "W"}``."""
        return self._call(_Endpoints.get_weights(vessel_id))

    def get_prediction(self, vessel_id: str, horizon: int = 10) -> dict[str, Any]:
        """The twin's predicted trajectory over ``horizon`` steps of 1 s (1 to 600): ``t`` [s],
        ``states`` (horizon + 1, 6), ``inputs`` (horizon, 2). 409 naming ``telemetry`` before the
        first sample, or ``twin`` when the twin cannot predict."""
        return self._call(_Endpoints.get_prediction(vessel_id, horizon))

    def rotate_token(self, vessel_id: str) -> dict[str, Any]:
        """A new gateway token for the vessel; the old one stops working (the admin or the gateway)."""
        return self._call(_Endpoints.rotate_token(vessel_id))

    def create_read_token(self, vessel_id: str | None = None, label: str | None = None) -> dict[str, Any]:
        """A read-only token for one vessel, or for the fleet (admin); its ``token`` is shown once."""
        return self._call(_Endpoints.create_read_token(vessel_id, label))

    def list_read_tokens(self) -> list[dict[str, Any]]:
        """The read-only tokens (admin), without their secrets."""
        return self._call(_Endpoints.list_read_tokens())

    def revoke_read_token(self, token_id: str) -> None:
        """Revoke a read-only token (admin). 404 if there is none of that id."""
        return self._call(_Endpoints.revoke_read_token(token_id))

    def healthz(self) -> dict[str, Any]:
        """The service's health (no token needed)."""
        return self._call(_Endpoints.healthz())

    def metrics(self) -> str:
        """The Prometheus metrics as text (admin or a fleet-wide read-only token)."""
        return self._call(_Endpoints.metrics())


class AsyncServiceClient(_ClientBase):
    """The same endpoints, async (``await client.post_telemetry(...)``): the arguments, answers and
    errors of :class:`ServiceClient`'s methods of the same name."""

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        *,
        timeout_s: float = REQUEST_TIMEOUT_S,
        retry: RetryPolicy | None = None,
        batch_size: int = TELEMETRY_BATCH_SAMPLES,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        super().__init__(token, timeout_s, retry, batch_size)
        self._http = httpx.AsyncClient(base_url=base_url, headers=self.headers, timeout=timeout_s, transport=transport)

    async def aclose(self) -> None:
        """Close the connections (the client cannot be used after)."""
        await self._http.aclose()

    async def __aenter__(self) -> AsyncServiceClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def _call(self, req: _Request) -> Any:
        attempt = 0
        while True:
            try:
                response = await self._http.request(
                    req.method, req.path, json=req.json, params=req.params, headers=req.headers
                )
            except httpx.TransportError:
                if not self.retry.should_retry(attempt, None):
                    raise
                await asyncio.sleep(self.retry.delay(attempt, None))
            else:
                if not self.retry.should_retry(attempt, response):
                    return _result(req, response)
                await asyncio.sleep(self.retry.delay(attempt, response))
            attempt += 1

    # --- endpoints (documented on ServiceClient) ------------------------------------------------
    async def register(
        self,
        vessel_id: str,
        name: str | None = None,
        params: dict[str, float] | None = None,
        origin: tuple[float, float] | None = None,
    ) -> dict[str, Any]:
        """:meth:`ServiceClient.register`, awaited."""
        return await self._call(_Endpoints.register(vessel_id, name, params, origin))

    async def set_origin(self, vessel_id: str, lat_deg: float, lon_deg: float) -> dict[str, Any]:
        """:meth:`ServiceClient.set_origin`, awaited."""
        return await self._call(_Endpoints.set_origin(vessel_id, lat_deg, lon_deg))

    async def post_targets(self, vessel_id: str, targets: Sequence[dict[str, Any]]) -> dict[str, Any]:
        """:meth:`ServiceClient.post_targets`, awaited."""
        return await self._call(_Endpoints.post_targets(vessel_id, targets))

    async def get_targets(self, vessel_id: str) -> dict[str, Any]:
        """:meth:`ServiceClient.get_targets`, awaited."""
        return await self._call(_Endpoints.get_targets(vessel_id))

    async def list_vessels(self) -> list[dict[str, Any]]:
        """:meth:`ServiceClient.list_vessels`, awaited."""
        return await self._call(_Endpoints.list_vessels())

    async def get_vessel(self, vessel_id: str) -> dict[str, Any]:
        """:meth:`ServiceClient.get_vessel`, awaited."""
        return await self._call(_Endpoints.get_vessel(vessel_id))

    async def delete_vessel(self, vessel_id: str) -> None:
        """:meth:`ServiceClient.delete_vessel`, awaited."""
        return await self._call(_Endpoints.delete_vessel(vessel_id))

    async def put_route(
        self, vessel_id: str, waypoints: Sequence[Sequence[float]], speeds: Sequence[float]
    ) -> dict[str, Any]:
        """:meth:`ServiceClient.put_route`, awaited."""
        return await self._call(_Endpoints.put_route(vessel_id, waypoints, speeds))

    async def post_telemetry(self, vessel_id: str, samples: Sequence[dict[str, float]]) -> dict[str, Any]:
        """:meth:`ServiceClient.post_telemetry`, awaited (the batches one after the other)."""
        total: dict[str, Any] = {"accepted": 0, "duplicates": 0, "last_t": None}
        for batch in batches(samples, self.batch_size):
            _add_ack(total, await self._call(_Endpoints.post_telemetry(vessel_id, batch)))
        return total

    async def get_telemetry(
        self, vessel_id: str, since: float | None = None, until: float | None = None, limit: int = 1000
    ) -> dict[str, Any]:
        """:meth:`ServiceClient.get_telemetry`, awaited."""
        return await self._call(_Endpoints.get_telemetry(vessel_id, since, until, limit))

    async def get_twin(self, vessel_id: str, etag: str | None = None) -> dict[str, Any] | None:
        """:meth:`ServiceClient.get_twin`, awaited."""
        return await self._call(_Endpoints.get_twin(vessel_id, etag))

    async def twin_history(self, vessel_id: str, since: int | None = None, limit: int = 100) -> dict[str, Any]:
        """:meth:`ServiceClient.twin_history`, awaited."""
        return await self._call(_Endpoints.twin_history(vessel_id, since, limit))

    async def get_weights(self, vessel_id: str) -> dict[str, Any]:
        """:meth:`ServiceClient.get_weights`, awaited."""
        return await self._call(_Endpoints.get_weights(vessel_id))

    async def get_prediction(self, vessel_id: str, horizon: int = 10) -> dict[str, Any]:
        """:meth:`ServiceClient.get_prediction`, awaited."""
        return await self._call(_Endpoints.get_prediction(vessel_id, horizon))

    async def rotate_token(self, vessel_id: str) -> dict[str, Any]:
        """:meth:`ServiceClient.rotate_token`, awaited."""
        return await self._call(_Endpoints.rotate_token(vessel_id))

    async def create_read_token(self, vessel_id: str | None = None, label: str | None = None) -> dict[str, Any]:
        """:meth:`ServiceClient.create_read_token`, awaited."""
        return await self._call(_Endpoints.create_read_token(vessel_id, label))

    async def list_read_tokens(self) -> list[dict[str, Any]]:
        """:meth:`ServiceClient.list_read_tokens`, awaited."""
        return await self._call(_Endpoints.list_read_tokens())

    async def revoke_read_token(self, token_id: str) -> None:
        """:meth:`ServiceClient.revoke_read_token`, awaited."""
        return await self._call(_Endpoints.revoke_read_token(token_id))

    async def healthz(self) -> dict[str, Any]:
        """:meth:`ServiceClient.healthz`, awaited."""
        return await self._call(_Endpoints.healthz())

    async def metrics(self) -> str:
        """:meth:`ServiceClient.metrics`, awaited."""
        return await self._call(_Endpoints.metrics())
