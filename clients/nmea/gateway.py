"""The NMEA gateway: lines from a source, through the parser and the AIS tracker, to the service.

:class:`NmeaGateway` hands the samples and the AIS targets to :class:`clients.forwarder.Forwarder`
(batches, the origin from the first fix, the targets with each batch; a batch not acknowledged in
full stops it with the service's message). At the end of the input, or when ``stop`` is set
(SIGINT/SIGTERM), the pending fix and samples are posted before it returns. :func:`summary` is the
report the command prints at the end.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

from clients.constants import NMEA_BATCH_INTERVAL_S, NMEA_BATCH_SIZE
from clients.forwarder import Forwarder, GatewayReport
from clients.nmea.sentences import ABSENT_INPUTS, APPROXIMATIONS, DROP_REASONS, SKIP_REASONS, NmeaParser
from clients.nmea.sources import Line, Source

if TYPE_CHECKING:  # (types only: the asv-twin command line imports this module without pyais or httpx)
    from clients.ais import AisTracker
    from clients.service_client import ServiceClient

__all__ = ["GatewayReport", "NmeaGateway", "summary"]


class NmeaGateway:
    """Lines from a :class:`Source` through ``parser`` (and AIS through ``tracker``) to vessel
    ``vessel_id`` of the service behind ``client`` (:class:`clients.forwarder.Forwarder`: a batch
    every ``batch_size`` samples (>= 1) or ``batch_interval_s`` [s] (> 0) of wall time; anything
    else is a ValueError). ``log`` receives a line when the gateway sets the vessel's origin."""

    def __init__(
        self,
        client: ServiceClient,
        vessel_id: str,
        parser: NmeaParser,
        tracker: AisTracker,
        batch_size: int = NMEA_BATCH_SIZE,
        batch_interval_s: float = NMEA_BATCH_INTERVAL_S,
        log: Callable[[str], None] = print,
    ) -> None:
        self.forwarder = Forwarder(client, vessel_id, tracker, batch_size, batch_interval_s, log)
        self.client, self.vessel_id, self.parser, self.tracker = client, vessel_id, parser, tracker
        self.report = self.forwarder.report

    def run(self, source: Source, stop: threading.Event | None = None) -> GatewayReport:
        """Reads ``source`` to its end (or until ``stop``), posting as it goes; returns the report.

        Never raises for the service or the source: ``report.error`` names what it was doing and
        why it stopped, e.g. ``"posting 50 samples (t A .. B): 422: samples[0].t: ..."`` for a
        refusal (the HTTP status and the service's message, which names the field), "the service
        did not answer (after retries)", a short acknowledgement, or "the source: ..." for a TCP
        source that could not connect."""
        lines = source.lines(stop or threading.Event())
        try:
            self.forwarder.start()
            self._pump(lines)
        except ConnectionError as exc:
            self.report.error = f"the source: {exc}"
        except Exception as exc:  # noqa: BLE001 (record raises again what is not the service's)
            self.forwarder.record(exc)
        finally:
            lines.close()
        return self.report

    def _pump(self, lines: Iterable[Line | None]) -> None:
        """Parse and post until the lines end, then post what is pending."""
        for item in lines:
            self.forwarder.add(self.parser.feed(item.text, item.terminated) if item is not None else ())
        self.forwarder.add(self.parser.finish())
        self.tracker.finish()
        self.forwarder.flush()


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
