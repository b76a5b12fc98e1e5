"""Shared fixtures. The NMPC solver is built (or loaded from the disk cache) once per process."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from clients.local_postgres import PostgresCluster, cluster
from twin_core.nmpc import NMPC, NMPCConfig, NMPCWeights
from twin_core.vessel import VesselParams


@pytest.fixture(scope="session")
def telemetron() -> VesselParams:
    return VesselParams.telemetron()


@pytest.fixture()
def mpc(telemetron: VesselParams) -> NMPC:
    """A fresh controller around the shared default solver (no warm start carried over)."""
    controller = NMPC(NMPCConfig(), telemetron, NMPCWeights.baseline())
    controller.reset()
    return controller


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresCluster]:
    """One throwaway PostgreSQL cluster for the session (clients.local_postgres; never skipped)."""
    with cluster() as pg:
        yield pg


@pytest.fixture(scope="session")
def ray_local() -> Iterator[None]:
    """A real Ray of the test process's own on loopback, two CPUs (twin_core.ray_cluster), for the
    library paths (training's and evaluation's actors and tasks); never skipped."""
    from twin_core.ray_cluster import connect, disconnect

    connect(None, num_cpus=2)
    yield
    disconnect()
