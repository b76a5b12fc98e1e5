"""What the e2e tests say to a running service (clients.local_service.LocalService) over plain
httpx: the admin's or a token's header, registering a vessel, posting a telemetry body, reading
the twin, its history, the stored sample times and a /metrics series. (The waiting is
tests.support.wait_until; the services come from the ``service_factory`` fixture.)"""

from __future__ import annotations

from typing import Any

import httpx

from clients.local_service import LocalService


def head(token: str) -> dict[str, str]:
    """The Authorization header of ``token``."""
    return {"Authorization": f"Bearer {token}"}


def register(svc: LocalService, vessel_id: str, **extra: Any) -> str:
    """Register ``vessel_id`` (``extra``: more of the body); its gateway token."""
    r = httpx.post(f"{svc.url}/v1/vessels", json={"vessel_id": vessel_id, **extra}, headers=head(svc.admin_token))
    assert r.status_code == 201, r.text
    token: str = r.json()["gateway_token"]
    return token


def post(svc: LocalService, vessel_id: str, token: str, body: bytes, timeout: float = 30.0) -> httpx.Response:
    """POST a telemetry body (JSON bytes, e.g. clients.synthetic_track.Track.next_body)."""
    return httpx.post(
        f"{svc.url}/v1/vessels/{vessel_id}/telemetry",
        content=body,
        timeout=timeout,
        headers={**head(token), "Content-Type": "application/json"},
    )


def stored_t(svc: LocalService, vessel_id: str) -> list[float]:
    """Every stored sample's t, oldest first (paged through)."""
    out: list[float] = []
    since = None
    with httpx.Client(base_url=svc.url, headers=head(svc.admin_token), timeout=60.0) as c:
        while True:
            params = {"limit": 10_000, **({"since": since} if since is not None else {})}
            page = c.get(f"/v1/vessels/{vessel_id}/telemetry", params=params).json()
            out += [s["t"] for s in page["items"]]
            if page["next_since"] is None:
                return out
            since = page["next_since"]


def twin(svc: LocalService, vessel_id: str) -> dict[str, Any]:
    """GET .../twin (asserted 200)."""
    r = httpx.get(f"{svc.url}/v1/vessels/{vessel_id}/twin", headers=head(svc.admin_token), timeout=30.0)
    assert r.status_code == 200, r.text
    body: dict[str, Any] = r.json()
    return body


def history(svc: LocalService, vessel_id: str) -> list[dict[str, Any]]:
    """The first 1000 revisions."""
    r = httpx.get(
        f"{svc.url}/v1/vessels/{vessel_id}/twin/history",
        params={"limit": 1000},
        headers=head(svc.admin_token),
        timeout=30.0,
    )
    assert r.status_code == 200, r.text
    items: list[dict[str, Any]] = r.json()["items"]
    return items


def metric(svc: LocalService, line_start: str) -> float:
    """The sum of the /metrics series whose lines start with ``line_start``."""
    text = httpx.get(f"{svc.url}/metrics", headers=head(svc.admin_token), timeout=30.0).text
    return sum(float(x.rsplit(" ", 1)[1]) for x in text.splitlines() if x.startswith(line_start))
