"""The end-to-end tier: the service as a real uvicorn process on loopback (clients.local_service)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from clients import local_ray
from clients.local_ray import RayCluster
from clients.local_service import LocalService
from clients.service_client import ServiceClient

ServiceFactory = Callable[..., LocalService]


def _factory(base: Callable[[str], Path]) -> tuple[ServiceFactory, list[LocalService]]:
    made: list[LocalService] = []

    def make(env: dict[str, str] | None = None, name: str = "svc", **kwargs: object) -> LocalService:
        svc = LocalService(base(name), env=env, **kwargs)  # type: ignore[arg-type]
        made.append(svc)
        return svc.start()

    return make, made


@pytest.fixture()
def service_factory(tmp_path: Path) -> Iterator[ServiceFactory]:
    """``make(env=None, name="svc", **kwargs)``: a started LocalService with its store under the
    test's tmp_path (``env`` adds ASV_TWIN_* settings); every one it made is stopped at teardown,
    by its own process id."""
    make, made = _factory(lambda name: tmp_path / name)
    yield make
    for svc in made:
        svc.stop()


@pytest.fixture(scope="module")
def module_service_factory(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceFactory]:
    """:func:`service_factory` for a service that a whole test module shares (its ``service``
    fixture); stopped after the module's last test."""
    make, made = _factory(lambda name: tmp_path_factory.mktemp(name))
    yield make
    for svc in made:
        svc.stop()


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def store_env(request: pytest.FixtureRequest) -> dict[str, str]:
    """The settings of a service's store, for the tests that run on both stores: none (SQLite
    under the service's data dir), or a fresh database on the session's PostgreSQL cluster."""
    if request.param == "sqlite":
        return {}
    return {"ASV_TWIN_DATABASE_URL": request.getfixturevalue("postgres").database()}


@pytest.fixture(scope="module")
def admin(service: LocalService) -> Iterator[ServiceClient]:
    """A client with the admin token of the module's ``service`` (no retries: a refusal shows)."""
    with ServiceClient(service.url, service.admin_token, retry=None) as client:
        yield client


@pytest.fixture(scope="session")
def ray_head() -> Iterator[RayCluster]:
    """A ``ray start --head`` cluster on this host (clients.local_ray) that services connect to by
    address (``ASV_TWIN_EXECUTOR=ray``): six CPUs, for up to three services of a pass actor and a
    prediction actor each; stopped, by its process group, at the end of the session."""
    with local_ray.cluster(num_cpus=6) as head:
        yield head
