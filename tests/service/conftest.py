"""The in-process tier of the service: the real app (store on a SQLite file under tmp_path, the
real repository, directory, writer and twin) behind FastAPI's TestClient, its online twin on a
thread of the test process instead of worker processes (``create_app(worker_processes=False)``)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from service.store.repositories import Store
from service.store.tables import make_engine

ADMIN = "adm_test-admin-token"


@pytest.fixture(params=["sqlite", "postgresql"])
def repo(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Store]:
    """The repository on a fresh store: a SQLite file under the test's tmp_path, and a fresh
    database on the session's PostgreSQL cluster (every repository test runs on both)."""
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'store.db'}"
    else:
        url = request.getfixturevalue("postgres").database()
    engine = make_engine(url)
    yield Store(engine)
    engine.dispose()


def sample(t: float, **over: float) -> dict[str, float]:
    """A sample at 5 m/s north along x = 5 t (m), heading 0, a surge force of 3 kN."""
    s = {"t": t, "x": 5.0 * t, "y": 0.0, "psi": 0.0, "u": 5.0, "v": 0.0, "r": 0.0, "tau_u": 3000.0, "tau_r": 0.0}
    s.update(over)
    return s


def samples(n: int, t0: float = 0.0, dt: float = 0.1) -> list[dict[str, float]]:
    """``n`` samples from ``t0`` every ``dt`` s."""
    return [sample(round(t0 + k * dt, 6)) for k in range(n)]


class Api:
    """The app under test: ``client`` (TestClient, no token set), ``services`` (its container),
    and helpers that speak the API with the admin token or a given one."""

    def __init__(self, client: TestClient) -> None:
        self.client = client
        self.services = client.app.state.services  # type: ignore[attr-defined]

    @staticmethod
    def auth(token: str | None = ADMIN) -> dict[str, str]:
        """The Authorization header of ``token`` (none for None)."""
        return {} if token is None else {"Authorization": f"Bearer {token}"}

    def get(self, path: str, token: str | None = ADMIN, **kw: Any) -> Any:
        return self.client.get(path, headers={**self.auth(token), **kw.pop("headers", {})}, **kw)

    def post(self, path: str, body: Any = None, token: str | None = ADMIN, **kw: Any) -> Any:
        return self.client.post(path, json=body, headers={**self.auth(token), **kw.pop("headers", {})}, **kw)

    def put(self, path: str, body: Any, token: str | None = ADMIN) -> Any:
        return self.client.put(path, json=body, headers=self.auth(token))

    def delete(self, path: str, token: str | None = ADMIN) -> Any:
        return self.client.delete(path, headers=self.auth(token))

    def register(self, vessel_id: str, **extra: Any) -> str:
        """Register a vessel (admin); its gateway token."""
        r = self.post("/v1/vessels", {"vessel_id": vessel_id, **extra})
        assert r.status_code == 201, r.text
        token: str = r.json()["gateway_token"]
        return token

    def telemetry(self, vessel_id: str, batch: list[dict[str, float]], token: str | None = ADMIN) -> Any:
        """POST a batch of samples (as the gateways do: a JSON body)."""
        return self.client.post(
            f"/v1/vessels/{vessel_id}/telemetry",
            content=json.dumps({"samples": batch}),
            headers={**self.auth(token), "Content-Type": "application/json"},
        )

    def read_token(self, vessel_id: str | None = None) -> str:
        """A new read-only token (for ``vessel_id``, or the fleet)."""
        r = self.post("/v1/tokens", {"vessel_id": vessel_id})
        assert r.status_code == 201, r.text
        token: str = r.json()["token"]
        return token


def refused(r: Any, status: int, field: str | None) -> dict[str, Any]:
    """Assert the ErrorOut of a refusal: the status, ``field`` and ``message`` as ``<field>: ...``."""
    assert r.status_code == status, r.text
    body: dict[str, Any] = r.json()
    assert set(body) == {"detail", "message", "field"}, body
    assert body["field"] == field, body
    if field is not None:
        assert body["message"].startswith(f"{field}: "), body
    return body


def quiet_settings(data_dir: Path, **over: Any) -> Settings:
    """Settings for an in-process app: the store in ``data_dir``, no rate limits, Rerun off."""
    base: dict[str, Any] = {
        "data_dir": data_dir,
        "admin_token": ADMIN,
        "rerun": "off",
        "rate_limit_per_s": 0.0,
        "auth_failures_per_s": 0.0,
        "min_pass_gap_s": 0.0,
    }
    return Settings(**{**base, **over})


@pytest.fixture()
def store(request: pytest.FixtureRequest) -> str:
    """The in-process app's store: "sqlite" (a file under tmp_path), or "postgresql" (a fresh
    database on the session's cluster) in a module marked
    ``pytest.mark.parametrize("store", STORES, indirect=True)``."""
    return str(getattr(request, "param", "sqlite"))


#: the stores a module's in-process tests run on, each (``indirect`` parametrization of ``store``);
#: on PostgreSQL they are in ``make test``, not in ``make test-fast`` (the fast tier stays under 2 min)
STORES = ("sqlite", pytest.param("postgresql", marks=pytest.mark.slow))


@pytest.fixture()
def make_api(tmp_path: Path, store: str, request: pytest.FixtureRequest) -> Iterator[Callable[..., Api]]:
    """``make(**settings)``: a started in-process app (its store under tmp_path, or a fresh
    PostgreSQL database: ``store``), stopped at teardown (its lifespan closes the worker's
    thread, the writer and the store)."""
    stack: list[TestClient] = []

    def make(**over: Any) -> Api:
        if store == "postgresql" and "database_url" not in over:
            over = {**over, "database_url": request.getfixturevalue("postgres").database()}
        client = TestClient(create_app(quiet_settings(tmp_path / f"svc{len(stack)}", **over), worker_processes=False))
        client.__enter__()
        stack.append(client)
        return Api(client)

    yield make
    for client in reversed(stack):
        client.__exit__(None, None, None)


@pytest.fixture()
def api(make_api: Callable[..., Api]) -> Api:
    """An in-process app with the default test settings."""
    return make_api()
