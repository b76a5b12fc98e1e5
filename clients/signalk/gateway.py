"""The Signal K gateway: a server's deltas, through the mapping, to the service.

:class:`SignalKGateway` subscribes to the own vessel's paths and the other vessels' (``vessels.*``)
on a :class:`clients.signalk.connection.SignalKStream`, turns each delta into samples and targets
(:class:`clients.signalk.mapping.SignalKMapping`) and hands them to
:class:`clients.forwarder.Forwarder` (batches, the origin from the first fix, the targets with each
batch). Reconnects resume without duplicates: a position update at or before the last sample's t
(the server's initial values on a new subscription) is dropped, and the service is idempotent on t.
:func:`summary` is the report the command prints at the end.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

from clients.constants import NMEA_BATCH_INTERVAL_S, NMEA_BATCH_SIZE
from clients.forwarder import Forwarder, GatewayReport
from clients.signalk.connection import SignalKAuthError, SignalKStream
from clients.signalk.mapping import REFUSALS, SELF_PATHS, TARGET_PATHS, SignalKMapping
from clients.telemetry_mapping import ABSENT_INPUTS, MAPPING_APPROXIMATIONS, MAPPING_DROPS

if TYPE_CHECKING:
    from clients.service_client import ServiceClient


def subscriptions() -> list[dict[str, Any]]:
    """The subscribe message: every path read, of every vessel (the own one's and the targets'),
    each value as it changes (``policy: instant``). One subscription: the server delivers a value
    once per subscription it matches, and ``vessels.*`` matches the own vessel too."""
    paths = sorted(set(SELF_PATHS) | set(TARGET_PATHS))
    return [{"context": "vessels.*", "subscribe": [{"path": p, "policy": "instant"} for p in paths]}]


class SignalKGateway:
    """Deltas from a Signal K server (``stream``) through ``mapping`` to vessel ``vessel_id`` of
    the service behind ``client`` (batches as :class:`clients.forwarder.Forwarder` makes them)."""

    def __init__(
        self,
        client: ServiceClient,
        vessel_id: str,
        mapping: SignalKMapping,
        batch_size: int = NMEA_BATCH_SIZE,
        batch_interval_s: float = NMEA_BATCH_INTERVAL_S,
        log: Callable[[str], None] = print,
    ) -> None:
        self.mapping = mapping
        self.forwarder = Forwarder(client, vessel_id, mapping.targets, batch_size, batch_interval_s, log)
        self.report = self.forwarder.report

    def on_hello(self, hello: dict[str, Any]) -> None:
        """A server's hello: its ``self`` is the own vessel's context in the deltas."""
        own = hello.get("self")
        if isinstance(own, str) and own:
            self.mapping.self_context = own if own.startswith("vessels.") else f"vessels.{own}"

    def run(self, stream: SignalKStream, stop: threading.Event | None = None) -> GatewayReport:
        """Reads the stream until ``stop``, posting as it goes; returns the report. Never raises for
        the service or the server: ``report.error`` says what it was doing and why it stopped (the
        service's refusal or silence, as for ``gateway-nmea``, or the Signal K server's refusal of
        the credentials)."""
        stop = stop or threading.Event()
        try:
            self.forwarder.start()
            self._pump(stream.deltas(stop))
        except SignalKAuthError as exc:
            self.report.error = f"the Signal K server: {exc}"
            try:  # what is pending still goes to the service
                self.forwarder.flush()
            except Exception as post:  # noqa: BLE001 (as below)
                self.forwarder.record(post, after=self.report.error)
        except Exception as exc:  # noqa: BLE001 (record raises again what is not the service's)
            self.forwarder.record(exc)
        return self.report

    def _pump(self, deltas: Iterable[dict[str, Any] | None]) -> None:
        for delta in deltas:
            self.forwarder.add(self.mapping.feed(delta) if delta is not None else ())
        self.forwarder.add(self.mapping.finish())
        self.forwarder.flush()


def _counts(stats: Counter[str], keys: Iterable[str]) -> str:
    items = [f"{k} {stats[k]}" for k in keys if stats[k]]
    return ", ".join(items) if items else "none"


def summary(report: GatewayReport, mapping: SignalKMapping, stream: SignalKStream) -> str:
    """The end-of-run summary (lines of text): samples and targets posted, fixes and what the
    mapping dropped, approximated and refused, the inputs not reported, the connection's counters."""
    s = mapping.stats
    ack = report.accepted + report.duplicates
    return "\n".join(
        [
            f"samples posted: {report.samples_posted} in {report.batches} batches, acknowledged {ack} "
            f"({report.accepted} new, {report.duplicates} already stored)",
            f"target reports posted: {report.targets_posted} "
            f"(targets in the table now: {len(mapping.targets.targets)})",
            f"fixes: {s['fixes']}, samples {s['samples']}; dropped: {_counts(s, (*MAPPING_DROPS, 'non_increasing'))}",
            f"approximated: {_counts(s, (*MAPPING_APPROXIMATIONS, 'heading_from_magnetic'))}",
            f"inputs not reported: {_counts(s, ABSENT_INPUTS)}",
            f"refused: {_counts(s, REFUSALS)}",
            "targets: " + _counts(s, mapping.targets.SUMMARY_COUNTERS),
            "connection: " + _counts(stream.stats, sorted(stream.stats)),
        ]
    )
