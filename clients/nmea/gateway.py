"""The NMEA gateway: lines from a source, through the parser and the AIS tracker, to the service.

:class:`NmeaGateway` posts a batch every ``batch_size`` samples or every ``batch_interval_s`` of
wall time, through :class:`clients.gateway.GatewayClient`. If the vessel has no origin, it is set
from the first sample's position (before that sample is posted). The AIS targets updated since the
last post go with each batch (once the vessel has an origin), at most MAX_TARGETS_PER_POST in one
request. A batch not acknowledged in full (after the client's retries) stops the gateway with the
service's message, a stream too (the command exits 1: run a long-lived gateway under a supervisor
that restarts it; the service is idempotent on t, so a resent batch never doubles). At the end of
the input, or when ``stop`` is set (SIGINT/SIGTERM), the pending fix and samples are posted before
it returns. :func:`summary` is the report the command prints at the end.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from clients.constants import MAX_TARGETS_PER_POST, NMEA_BATCH_INTERVAL_S, NMEA_BATCH_SIZE
from clients.nmea.sentences import ABSENT_INPUTS, APPROXIMATIONS, DROP_REASONS, SKIP_REASONS, NmeaParser, Sample
from clients.nmea.sources import Line, Source

if TYPE_CHECKING:  # (types only: the asv-twin command line imports this module without pyais or httpx)
    from clients.ais import AisTracker
    from clients.gateway import GatewayClient


@dataclass
class GatewayReport:
    """What a gateway run did: ``batches`` posted, ``samples_posted``, of which the service
    acknowledged ``accepted`` as new and ``duplicates`` as already stored, ``targets_posted`` (AIS
    target reports). ``origin``: (lat, lon) [deg] if this run set the vessel's origin; ``error``:
    why it stopped early (None: the input ended or it was stopped)."""

    batches: int = 0
    samples_posted: int = 0
    accepted: int = 0
    duplicates: int = 0
    targets_posted: int = 0
    origin: tuple[float, float] | None = None
    error: str | None = None


class _Unacknowledged(Exception):
    """The service took a batch but did not acknowledge every sample of it."""


class NmeaGateway:
    """Lines from a :class:`Source` through ``parser`` (and AIS through ``tracker``) to vessel
    ``vessel_id`` of the service behind ``client``: a batch every ``batch_size`` samples (>= 1) or
    ``batch_interval_s`` [s] (> 0) of wall time; anything else is a ValueError. ``log`` receives a
    line when the gateway sets the vessel's origin."""

    def __init__(
        self,
        client: GatewayClient,
        vessel_id: str,
        parser: NmeaParser,
        tracker: AisTracker,
        batch_size: int = NMEA_BATCH_SIZE,
        batch_interval_s: float = NMEA_BATCH_INTERVAL_S,
        log: Callable[[str], None] = print,
    ) -> None:
        if batch_size < 1 or not batch_interval_s > 0:
            raise ValueError(f"batch_size must be >= 1 and batch_interval_s > 0, got {batch_size}, {batch_interval_s}")
        self.client, self.vessel_id, self.parser, self.tracker = client, vessel_id, parser, tracker
        self.batch_size, self.batch_interval_s, self.log = batch_size, batch_interval_s, log
        self.report = GatewayReport()
        self._has_origin = False
        self._doing = ""

    def run(self, source: Source, stop: threading.Event | None = None) -> GatewayReport:
        """Reads ``source`` to its end (or until ``stop``), posting as it goes; returns the report.

        Never raises for the service or the source: ``report.error`` names what it was doing and
        why it stopped, e.g. ``"posting 50 samples (t A .. B): 422: samples[0].t: ..."`` for a
        refusal (the HTTP status and the service's message, which names the field), "the service
        did not answer (after retries)", a short acknowledgement, or "the source: ..." for a TCP
        source that could not connect."""
        import httpx  # (here: the asv-twin command line does not pay for httpx unless it posts)

        from clients.gateway import ServiceError

        lines = source.lines(stop or threading.Event())
        try:
            self._doing = f"reading vessel {self.vessel_id}"
            self._has_origin = self.client.get_vessel(self.vessel_id).get("origin") is not None
            self._pump(lines)
        except ServiceError as exc:
            self.report.error = f"{self._doing}: {exc.status}: {exc.message}"
        except httpx.HTTPError as exc:
            self.report.error = f"{self._doing}: the service did not answer (after retries): {exc}"
        except _Unacknowledged as exc:
            self.report.error = str(exc)
        except ConnectionError as exc:
            self.report.error = f"the source: {exc}"
        finally:
            lines.close()
        return self.report

    def _pump(self, lines: Iterable[Line | None]) -> None:
        """Parse and post until the lines end, then post what is pending."""
        pending: list[Sample] = []
        last_post = time.monotonic()
        for item in lines:
            if item is not None:
                pending.extend(self.parser.feed(item.text, item.terminated))
            late = time.monotonic() - last_post >= self.batch_interval_s
            if len(pending) >= self.batch_size or (late and (pending or self.tracker.has_updates())):
                self._post(pending)
                pending, last_post = [], time.monotonic()
        pending.extend(self.parser.finish())
        self.tracker.finish()
        self._post(pending)

    def _post(self, samples: list[Sample]) -> None:
        """The origin (if the vessel has none yet), the samples, then the updated AIS targets."""
        if samples and not self._has_origin:
            self._set_origin(samples[0]["lat"], samples[0]["lon"])
        if samples:
            self._post_samples(samples)
        if self._has_origin and self.tracker.has_updates():
            targets = self.tracker.take_updated()
            for i in range(0, len(targets), MAX_TARGETS_PER_POST):
                chunk = targets[i : i + MAX_TARGETS_PER_POST]
                self._doing = f"posting {len(chunk)} AIS targets"
                self.client.post_targets(self.vessel_id, chunk)
                self.report.targets_posted += len(chunk)

    def _set_origin(self, lat: float, lon: float) -> None:
        self._doing = "setting the vessel's origin"
        self.client.set_origin(self.vessel_id, lat, lon)
        self._has_origin = True
        self.report.origin = (lat, lon)
        self.log(f"vessel {self.vessel_id} had no origin: set it to the first fix, lat {lat:.7f} lon {lon:.7f}")

    def _post_samples(self, samples: list[Sample]) -> None:
        self._doing = f"posting {len(samples)} samples (t {samples[0]['t']:.3f} .. {samples[-1]['t']:.3f})"
        ack = self.client.post_telemetry(self.vessel_id, samples)
        self.report.batches += 1
        self.report.samples_posted += len(samples)
        self.report.accepted += ack["accepted"]
        self.report.duplicates += ack["duplicates"]
        if ack["accepted"] + ack["duplicates"] != len(samples):
            raise _Unacknowledged(
                f"{self._doing}: the service acknowledged {ack['accepted'] + ack['duplicates']} of them"
            )


def _counts(stats: Counter[str], keys: Iterable[str]) -> str:
    """``"key n, key n"`` for the keys counted at least once, or ``"none"``."""
    items = [f"{k} {stats[k]}" for k in keys if stats[k]]
    return ", ".join(items) if items else "none"


def summary(report: GatewayReport, parser: NmeaParser, tracker: AisTracker, source: Source) -> str:
    """The end-of-run summary (lines of text): samples and targets posted, lines skipped, fixes
    dropped and samples approximated by reason, the samples without an input (the vessel did not
    report it), the AIS counters and the source's."""
    s = parser.stats
    ack = report.accepted + report.duplicates
    lines = [
        f"samples posted: {report.samples_posted} in {report.batches} batches, acknowledged {ack} "
        f"({report.accepted} new, {report.duplicates} already stored)",
        f"AIS target reports posted: {report.targets_posted} (targets in the table now: {len(tracker.targets)})",
        f"lines read: {s['lines']} ({s['sentences']} NMEA sentences used, {s['ais_lines']} AIS); "
        f"skipped: {_counts(s, SKIP_REASONS)}",
        f"fixes: {s['fixes']}, samples {s['samples']}; dropped: {_counts(s, DROP_REASONS)}",
        f"approximated: {_counts(s, APPROXIMATIONS)}",
        f"inputs not reported: {_counts(s, ABSENT_INPUTS)}",
        "AIS: " + _counts(tracker.stats, tracker.SUMMARY_COUNTERS),
    ]
    if source.stats:
        lines.append("source: " + _counts(source.stats, sorted(source.stats)))
    return "\n".join(lines)
