"""The end-to-end tier: the service as a real uvicorn process on loopback (clients.local_service)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from clients.local_service import LocalService


@pytest.fixture()
def service_factory(tmp_path: Path) -> Iterator[Callable[..., LocalService]]:
    """``make(env=None, name="svc", **kwargs)``: a started LocalService with its store under the
    test's tmp_path (``env`` adds ASV_TWIN_* settings); every one it made is stopped at teardown,
    by its own process id."""
    made: list[LocalService] = []

    def make(env: dict[str, str] | None = None, name: str = "svc", **kwargs: object) -> LocalService:
        svc = LocalService(tmp_path / name, env=env, **kwargs)  # type: ignore[arg-type]
        made.append(svc)
        return svc.start()

    yield make
    for svc in made:
        svc.stop()
