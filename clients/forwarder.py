"""What every gateway does with the samples and targets it makes: post them to the service.

:class:`Forwarder` takes the samples a gateway's mapping completed, a few at a time, and posts a
batch every ``batch_size`` samples or every ``batch_interval_s`` of wall time, through
:class:`clients.service_client.ServiceClient`. If the vessel has no origin, it is set from the first
sample's position (before that sample is posted). The targets updated since the last post go with
each batch (once the vessel has an origin), at most MAX_TARGETS_PER_POST in one request. A batch
not acknowledged in full (after the client's retries) stops the gateway with the service's message
(the command exits 1: run a long-lived gateway under a supervisor that restarts it; the service is
idempotent on t, so a resent batch never doubles). At the end of the input, or when stopped, what
is pending is posted before it returns.

``asv-twin gateway-nmea`` (:class:`clients.nmea.NmeaGateway`) and ``asv-twin gateway-signalk``
(:class:`clients.signalk.SignalKGateway`) are a source and a mapping in front of it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from clients.constants import MAX_TARGETS_PER_POST, NMEA_BATCH_INTERVAL_S, NMEA_BATCH_SIZE
from clients.telemetry_mapping import Sample

if TYPE_CHECKING:  # (types only: the asv-twin command line imports this module without httpx)
    from clients.service_client import ServiceClient


@dataclass
class GatewayReport:
    """What a gateway run did: ``batches`` posted, ``samples_posted``, of which the service
    acknowledged ``accepted`` as new and ``duplicates`` as already stored, ``targets_posted``
    (target reports). ``origin``: (lat, lon) [deg] if this run set the vessel's origin; ``error``:
    why it stopped early (None: the input ended or it was stopped)."""

    batches: int = 0
    samples_posted: int = 0
    accepted: int = 0
    duplicates: int = 0
    targets_posted: int = 0
    origin: tuple[float, float] | None = None
    error: str | None = None


class TargetTable(Protocol):
    """The other vessels a gateway hears (AIS, or a Signal K server's): what the forwarder asks."""

    def has_updates(self) -> bool:
        """Whether a target with a position was reported since the last :meth:`take_updated`."""
        ...

    def take_updated(self) -> list[dict[str, Any]]:
        """The service's JSON of the targets updated since the last call, and forget them."""
        ...


class Unacknowledged(Exception):
    """The service took a batch but did not acknowledge every sample of it."""


class Forwarder:
    """Samples and targets to vessel ``vessel_id`` of the service behind ``client``: a batch every
    ``batch_size`` samples (>= 1) or ``batch_interval_s`` [s] (> 0) of wall time; anything else is
    a ValueError. ``log`` receives a line when it sets the vessel's origin. ``report`` counts what
    it posted; ``doing`` says what it was doing (for the message of an error)."""

    def __init__(
        self,
        client: ServiceClient,
        vessel_id: str,
        targets: TargetTable,
        batch_size: int = NMEA_BATCH_SIZE,
        batch_interval_s: float = NMEA_BATCH_INTERVAL_S,
        log: Callable[[str], None] = print,
    ) -> None:
        if batch_size < 1 or not batch_interval_s > 0:
            raise ValueError(f"batch_size must be >= 1 and batch_interval_s > 0, got {batch_size}, {batch_interval_s}")
        self.client, self.vessel_id, self.targets = client, vessel_id, targets
        self.batch_size, self.batch_interval_s, self.log = batch_size, batch_interval_s, log
        self.report = GatewayReport()
        self.doing = ""
        self._has_origin = False
        self._pending: list[Sample] = []
        self._last_post = time.monotonic()

    def start(self) -> None:
        """Ask the service whether the vessel has an origin (a request: may raise the client's errors)."""
        self.doing = f"reading vessel {self.vessel_id}"
        self._has_origin = self.client.get_vessel(self.vessel_id).get("origin") is not None
        self._last_post = time.monotonic()

    def add(self, samples: Iterable[Sample]) -> None:
        """Samples completed (oldest first); posts when a batch is full or due (also with none, for
        the targets: call it on every tick of the gateway's clock)."""
        self._pending.extend(samples)
        late = time.monotonic() - self._last_post >= self.batch_interval_s
        if len(self._pending) >= self.batch_size or (late and (self._pending or self.targets.has_updates())):
            self.flush()

    def flush(self) -> None:
        """Post what is pending: the origin (if the vessel has none yet), the samples, then the
        updated targets."""
        samples, self._pending, self._last_post = self._pending, [], time.monotonic()
        if samples and not self._has_origin:
            self._set_origin(samples[0]["lat"], samples[0]["lon"])
        if samples:
            self._post_samples(samples)
        if self._has_origin and self.targets.has_updates():
            targets = self.targets.take_updated()
            for i in range(0, len(targets), MAX_TARGETS_PER_POST):
                chunk = targets[i : i + MAX_TARGETS_PER_POST]
                self.doing = f"posting {len(chunk)} targets"
                self.client.post_targets(self.vessel_id, chunk)
                self.report.targets_posted += len(chunk)

    def _set_origin(self, lat: float, lon: float) -> None:
        self.doing = "setting the vessel's origin"
        self.client.set_origin(self.vessel_id, lat, lon)
        self._has_origin = True
        self.report.origin = (lat, lon)
        self.log(f"vessel {self.vessel_id} had no origin: set it to the first fix, lat {lat:.7f} lon {lon:.7f}")

    def _post_samples(self, samples: list[Sample]) -> None:
        self.doing = f"posting {len(samples)} samples (t {samples[0]['t']:.3f} .. {samples[-1]['t']:.3f})"
        ack = self.client.post_telemetry(self.vessel_id, samples)
        self.report.batches += 1
        self.report.samples_posted += len(samples)
        self.report.accepted += ack["accepted"]
        self.report.duplicates += ack["duplicates"]
        if ack["accepted"] + ack["duplicates"] != len(samples):
            raise Unacknowledged(
                f"{self.doing}: the service acknowledged {ack['accepted'] + ack['duplicates']} of them"
            )

    def record(self, exc: BaseException, after: str | None = None) -> None:
        """Stop on ``exc``: the report's error says what it was doing and the service's answer
        (following ``after``, the error it came on top of); an exception that is not the service's
        is raised again."""
        error = self.failure(exc)
        if error is None:
            raise exc
        self.report.error = error if after is None else f"{after}; then {error}"

    def failure(self, exc: BaseException) -> str | None:
        """The report's error for an exception a run stopped on (None: not one of the service's)."""
        import httpx

        from clients.service_client import ServiceError

        if isinstance(exc, ServiceError):
            return f"{self.doing}: {exc.status}: {exc.message}"
        if isinstance(exc, httpx.HTTPError):
            return f"{self.doing}: the service did not answer (after retries): {exc}"
        if isinstance(exc, Unacknowledged):
            return str(exc)
        return None
