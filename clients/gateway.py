"""HTTP client for the asv-twin service (httpx), sync and async, with retries and batching.

Every endpoint is one method on :class:`GatewayClient` and :class:`AsyncGatewayClient`; both
build their requests from the same :class:`_Endpoints` table, so they cannot drift apart.
Retries (exponential backoff with jitter) cover connection errors, 429 (honouring Retry-After)
and 5xx; telemetry posts are idempotent on (vessel, t), so a retried batch never doubles.
"""

from __future__ import annotations

import asyncio
import random
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import httpx

RETRY_STATUSES = {429, 500, 502, 503, 504}


class ServiceError(Exception):
    """A 4xx/5xx answer: ``status``, and the service's ``message`` (which names the field)."""

    def __init__(self, status: int, message: str, body: Any = None) -> None:
        super().__init__(f"{status}: {message}")
        self.status = status
        self.message = message
        self.body = body


@dataclass(frozen=True)
class RetryPolicy:
    attempts: int = 5
    backoff_s: float = 0.2
    max_backoff_s: float = 5.0

    def delay(self, attempt: int, response: httpx.Response | None) -> float:
        if response is not None and "retry-after" in response.headers:
            try:
                return min(float(response.headers["retry-after"]), self.max_backoff_s)
            except ValueError:
                pass
        return min(self.backoff_s * 2**attempt, self.max_backoff_s) * (0.5 + random.random())


@dataclass(frozen=True)
class _Request:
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
    for i in range(0, len(samples), size):
        yield samples[i : i + size]


class GatewayClient:
    """Synchronous client. ``token``: the admin token or a vessel's gateway token."""

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        *,
        timeout_s: float = 30.0,
        retry: RetryPolicy | None = None,
        batch_size: int = 1000,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=base_url, headers=headers, timeout=timeout_s, transport=transport)
        self.retry = retry or RetryPolicy()
        self.batch_size = batch_size

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> GatewayClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def with_token(self, token: str) -> GatewayClient:
        """A client for the same service with another token (e.g. a vessel's, after registering it)."""
        return GatewayClient(
            str(self._http.base_url),
            token,
            timeout_s=self._http.timeout.read or 30.0,
            retry=self.retry,
            batch_size=self.batch_size,
        )

    def _call(self, req: _Request) -> Any:
        response: httpx.Response | None = None
        for attempt in range(self.retry.attempts):
            try:
                response = self._http.request(
                    req.method, req.path, json=req.json, params=req.params, headers=req.headers
                )
            except httpx.TransportError:
                if attempt + 1 == self.retry.attempts:
                    raise
                time.sleep(self.retry.delay(attempt, None))
                continue
            if response.status_code in RETRY_STATUSES and attempt + 1 < self.retry.attempts:
                time.sleep(self.retry.delay(attempt, response))
                continue
            break
        return _result(req, response)

    # endpoints
    def register(
        self,
        vessel_id: str,
        name: str | None = None,
        params: dict[str, float] | None = None,
        origin: tuple[float, float] | None = None,
    ) -> dict[str, Any]:
        return self._call(_Endpoints.register(vessel_id, name, params, origin))

    def set_origin(self, vessel_id: str, lat_deg: float, lon_deg: float) -> dict[str, Any]:
        return self._call(_Endpoints.set_origin(vessel_id, lat_deg, lon_deg))

    def post_targets(self, vessel_id: str, targets: Sequence[dict[str, Any]]) -> dict[str, Any]:
        return self._call(_Endpoints.post_targets(vessel_id, targets))

    def get_targets(self, vessel_id: str) -> dict[str, Any]:
        return self._call(_Endpoints.get_targets(vessel_id))

    def list_vessels(self) -> list[dict[str, Any]]:
        return self._call(_Endpoints.list_vessels())

    def get_vessel(self, vessel_id: str) -> dict[str, Any]:
        return self._call(_Endpoints.get_vessel(vessel_id))

    def delete_vessel(self, vessel_id: str) -> None:
        return self._call(_Endpoints.delete_vessel(vessel_id))

    def put_route(
        self, vessel_id: str, waypoints: Sequence[Sequence[float]], speeds: Sequence[float]
    ) -> dict[str, Any]:
        return self._call(_Endpoints.put_route(vessel_id, waypoints, speeds))

    def post_telemetry(self, vessel_id: str, samples: Sequence[dict[str, float]]) -> dict[str, Any]:
        """Posts in batches of ``batch_size``; returns the summed acknowledgement."""
        total = {"accepted": 0, "duplicates": 0, "last_t": None}
        for batch in batches(samples, self.batch_size):
            ack = self._call(_Endpoints.post_telemetry(vessel_id, batch))
            total["accepted"] += ack["accepted"]
            total["duplicates"] += ack["duplicates"]
            total["last_t"] = ack["last_t"]
        return total

    def get_telemetry(
        self, vessel_id: str, since: float | None = None, until: float | None = None, limit: int = 1000
    ) -> dict[str, Any]:
        return self._call(_Endpoints.get_telemetry(vessel_id, since, until, limit))

    def all_telemetry(self, vessel_id: str, page: int = 10_000) -> list[dict[str, float]]:
        out, since = [], None
        while True:
            p = self.get_telemetry(vessel_id, since=since, limit=page)
            out.extend(p["items"])
            if p["next_since"] is None:
                return out
            since = p["next_since"]

    def get_twin(self, vessel_id: str, etag: str | None = None) -> dict[str, Any] | None:
        """The twin, or None when ``etag`` (a revision) is still the latest (304)."""
        return self._call(_Endpoints.get_twin(vessel_id, etag))

    def twin_history(self, vessel_id: str, since: int | None = None, limit: int = 100) -> dict[str, Any]:
        return self._call(_Endpoints.twin_history(vessel_id, since, limit))

    def get_weights(self, vessel_id: str) -> dict[str, Any]:
        return self._call(_Endpoints.get_weights(vessel_id))

    def get_prediction(self, vessel_id: str, horizon: int = 10) -> dict[str, Any]:
        return self._call(_Endpoints.get_prediction(vessel_id, horizon))

    def rotate_token(self, vessel_id: str) -> dict[str, Any]:
        """A new gateway token for the vessel; the old one stops working (the admin or the gateway)."""
        return self._call(_Endpoints.rotate_token(vessel_id))

    def create_read_token(self, vessel_id: str | None = None, label: str | None = None) -> dict[str, Any]:
        """A read-only token for one vessel, or for the fleet (admin)."""
        return self._call(_Endpoints.create_read_token(vessel_id, label))

    def list_read_tokens(self) -> list[dict[str, Any]]:
        return self._call(_Endpoints.list_read_tokens())

    def revoke_read_token(self, token_id: str) -> None:
        return self._call(_Endpoints.revoke_read_token(token_id))

    def healthz(self) -> dict[str, Any]:
        return self._call(_Endpoints.healthz())

    def metrics(self) -> str:
        return self._call(_Endpoints.metrics())


class AsyncGatewayClient:
    """The same endpoints, async (``await client.post_telemetry(...)``)."""

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        *,
        timeout_s: float = 30.0,
        retry: RetryPolicy | None = None,
        batch_size: int = 1000,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.AsyncClient(base_url=base_url, headers=headers, timeout=timeout_s, transport=transport)
        self.retry = retry or RetryPolicy()
        self.batch_size = batch_size

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncGatewayClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def _call(self, req: _Request) -> Any:
        response: httpx.Response | None = None
        for attempt in range(self.retry.attempts):
            try:
                response = await self._http.request(
                    req.method, req.path, json=req.json, params=req.params, headers=req.headers
                )
            except httpx.TransportError:
                if attempt + 1 == self.retry.attempts:
                    raise
                await asyncio.sleep(self.retry.delay(attempt, None))
                continue
            if response.status_code in RETRY_STATUSES and attempt + 1 < self.retry.attempts:
                await asyncio.sleep(self.retry.delay(attempt, response))
                continue
            break
        return _result(req, response)

    async def register(
        self,
        vessel_id: str,
        name: str | None = None,
        params: dict[str, float] | None = None,
        origin: tuple[float, float] | None = None,
    ) -> dict[str, Any]:
        return await self._call(_Endpoints.register(vessel_id, name, params, origin))

    async def set_origin(self, vessel_id: str, lat_deg: float, lon_deg: float) -> dict[str, Any]:
        return await self._call(_Endpoints.set_origin(vessel_id, lat_deg, lon_deg))

    async def post_targets(self, vessel_id: str, targets: Sequence[dict[str, Any]]) -> dict[str, Any]:
        return await self._call(_Endpoints.post_targets(vessel_id, targets))

    async def get_targets(self, vessel_id: str) -> dict[str, Any]:
        return await self._call(_Endpoints.get_targets(vessel_id))

    async def list_vessels(self) -> list[dict[str, Any]]:
        return await self._call(_Endpoints.list_vessels())

    async def get_vessel(self, vessel_id: str) -> dict[str, Any]:
        return await self._call(_Endpoints.get_vessel(vessel_id))

    async def delete_vessel(self, vessel_id: str) -> None:
        return await self._call(_Endpoints.delete_vessel(vessel_id))

    async def put_route(
        self, vessel_id: str, waypoints: Sequence[Sequence[float]], speeds: Sequence[float]
    ) -> dict[str, Any]:
        return await self._call(_Endpoints.put_route(vessel_id, waypoints, speeds))

    async def post_telemetry(self, vessel_id: str, samples: Sequence[dict[str, float]]) -> dict[str, Any]:
        total = {"accepted": 0, "duplicates": 0, "last_t": None}
        for batch in batches(samples, self.batch_size):
            ack = await self._call(_Endpoints.post_telemetry(vessel_id, batch))
            total["accepted"] += ack["accepted"]
            total["duplicates"] += ack["duplicates"]
            total["last_t"] = ack["last_t"]
        return total

    async def get_telemetry(
        self, vessel_id: str, since: float | None = None, until: float | None = None, limit: int = 1000
    ) -> dict[str, Any]:
        return await self._call(_Endpoints.get_telemetry(vessel_id, since, until, limit))

    async def get_twin(self, vessel_id: str, etag: str | None = None) -> dict[str, Any] | None:
        return await self._call(_Endpoints.get_twin(vessel_id, etag))

    async def twin_history(self, vessel_id: str, since: int | None = None, limit: int = 100) -> dict[str, Any]:
        return await self._call(_Endpoints.twin_history(vessel_id, since, limit))

    async def get_weights(self, vessel_id: str) -> dict[str, Any]:
        return await self._call(_Endpoints.get_weights(vessel_id))

    async def get_prediction(self, vessel_id: str, horizon: int = 10) -> dict[str, Any]:
        return await self._call(_Endpoints.get_prediction(vessel_id, horizon))

    async def rotate_token(self, vessel_id: str) -> dict[str, Any]:
        return await self._call(_Endpoints.rotate_token(vessel_id))

    async def create_read_token(self, vessel_id: str | None = None, label: str | None = None) -> dict[str, Any]:
        return await self._call(_Endpoints.create_read_token(vessel_id, label))

    async def list_read_tokens(self) -> list[dict[str, Any]]:
        return await self._call(_Endpoints.list_read_tokens())

    async def revoke_read_token(self, token_id: str) -> None:
        return await self._call(_Endpoints.revoke_read_token(token_id))

    async def healthz(self) -> dict[str, Any]:
        return await self._call(_Endpoints.healthz())

    async def metrics(self) -> str:
        return await self._call(_Endpoints.metrics())
