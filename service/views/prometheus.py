"""Counters and gauges, rendered as Prometheus text (exposition format 0.0.4)."""

from __future__ import annotations

import threading
from collections import defaultdict

_HELP = {
    "asv_twin_http_requests_total": ("counter", "HTTP requests by method, route and status"),
    "asv_twin_http_request_seconds_sum": ("counter", "total time spent answering HTTP requests"),
    "asv_twin_http_request_seconds_count": ("counter", "HTTP requests timed"),
    "asv_twin_samples_ingested_total": ("counter", "telemetry samples stored"),
    "asv_twin_samples_duplicate_total": ("counter", "telemetry samples already stored (idempotent resend)"),
    "asv_twin_batches_rejected_total": ("counter", "telemetry batches rejected whole (422, 413)"),
    "asv_twin_worker_passes_total": ("counter", "online-twin passes completed, by executor: local or ray"),
    "asv_twin_worker_pass_retries_total": (
        "counter",
        "passes and predictions run again after their Ray actor died, by executor",
    ),
    "asv_twin_worker_faults_total": ("counter", "online-twin passes that failed, by vessel"),
    "asv_twin_worker_pass_seconds_sum": ("counter", "compute time of online-twin passes, by executor"),
    "asv_twin_worker_lag_seconds": ("gauge", "vessel time between the newest stored sample and the newest revision"),
    "asv_twin_worker_queue": ("gauge", "vessels waiting for or in a worker pass"),
    "asv_twin_worker_actors": (
        "gauge",
        "compute processes or Ray actors by pool (passes, predictions) and state: up, or pending "
        "(a Ray actor waiting for CPUs or being restarted; it takes no pass)",
    ),
    "asv_twin_worker_delay_seconds": (
        "histogram",
        "wall time from a vessel's pass falling due to its revision, by "
        "kind: track (drift check, disturbance, weights) or estimate "
        "(also a new model fit)",
    ),
    "asv_twin_worker_estimations_deferred_total": (
        "counter",
        "due estimations put off to a later pass (the estimation slots were busy)",
    ),
    "asv_twin_revisions_total": ("counter", "twin revisions published"),
    "asv_twin_prediction_faults_total": ("counter", "predictions (on demand or in a pass) that failed, by vessel"),
    "asv_twin_estimator_errors_total": ("counter", "estimations in which an estimator failed (the others competed)"),
    "asv_twin_store_errors_total": ("counter", "telemetry writes the store refused (503), by reason: locked, full, io"),
    "asv_twin_auth_failures_total": ("counter", "requests with a missing or wrong token (401)"),
    "asv_twin_rate_limited_total": ("counter", "requests refused with 429, by kind: token, auth_failures"),
    "asv_twin_nmpc_solves_total": ("counter", "NMPC solves (predictions)"),
    "asv_twin_nmpc_solve_failures_total": ("counter", "NMPC solves that failed (after their retry)"),
    "asv_twin_nmpc_solve_retries_total": (
        "counter",
        "NMPC solves the exact-Hessian SQP failed and the Gauss-Newton SQP solved again",
    ),
    "asv_twin_stream_messages_dropped_total": ("counter", "WebSocket messages dropped for slow clients"),
    "asv_twin_stream_clients": ("gauge", "connected WebSocket clients"),
    "asv_twin_rerun_dropped_total": ("counter", "Rerun log events dropped (sink busy)"),
    "asv_twin_vessels": ("gauge", "registered vessels"),
    "asv_twin_request_slots_in_use": ("gauge", "what-if and prediction requests running now (ASV_TWIN_REQUEST_SLOTS)"),
    "asv_twin_requests_refused_busy_total": (
        "counter",
        "what-if and prediction requests refused with 503 (every slot busy), by kind",
    ),
}


def _labels(labels: dict[str, str]) -> str:
    if not labels:
        return ""
    esc = {k: str(v).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") for k, v in labels.items()}
    return "{" + ",".join(f'{k}="{v}"' for k, v in sorted(esc.items())) + "}"


class Metrics:
    """Thread-safe counters, gauges and histograms by name and labels (names in ``_HELP``)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._values: dict[str, dict[tuple, float]] = defaultdict(dict)

    def inc(self, name: str, value: float = 1.0, **labels: str) -> None:
        """Add ``value`` to a counter."""
        key = tuple(sorted(labels.items()))
        with self._lock:
            series = self._values[name]
            series[key] = series.get(key, 0.0) + value

    def set(self, name: str, value: float, **labels: str) -> None:
        """Set a gauge."""
        key = tuple(sorted(labels.items()))
        with self._lock:
            self._values[name][key] = float(value)

    def observe(self, name: str, value: float, buckets: tuple[float, ...], **labels: str) -> None:
        """A histogram (``name_bucket{le=...}``, ``name_sum``, ``name_count``)."""
        base = tuple(sorted(labels.items()))
        with self._lock:
            series = self._values[name + "_bucket"]
            for le in (*buckets, float("inf")):  # cumulative, every bucket present
                key = tuple(sorted((*base, ("le", "+Inf" if le == float("inf") else f"{le:g}"))))
                series[key] = series.get(key, 0.0) + (1.0 if value <= le else 0.0)
            for suffix, v in (("_sum", value), ("_count", 1.0)):
                s = self._values[name + suffix]
                s[base] = s.get(base, 0.0) + v

    def remove(self, name: str, **labels: str) -> None:
        """Drop one series (e.g. a deleted vessel's gauge)."""
        key = tuple(sorted(labels.items()))
        with self._lock:
            self._values.get(name, {}).pop(key, None)

    def get(self, name: str, **labels: str) -> float:
        """A series' value (0.0 if it has none)."""
        with self._lock:
            return self._values.get(name, {}).get(tuple(sorted(labels.items())), 0.0)

    def render(self) -> str:
        """Every series as Prometheus text (each name with HELP and TYPE, even before a value)."""
        lines: list[str] = []
        with self._lock:
            histograms = {n for n, (kind, _t) in _HELP.items() if kind == "histogram"}
            parts = {f"{h}{suffix}" for h in histograms for suffix in ("_bucket", "_sum", "_count")}
            names = sorted((set(_HELP) | set(self._values)) - parts)
            for name in names:
                kind, text = _HELP.get(name, ("untyped", name))
                lines.append(f"# HELP {name} {text}")
                lines.append(f"# TYPE {name} {kind}")
                if kind == "histogram":
                    buckets = self._values.get(f"{name}_bucket") or {(("le", "+Inf"),): 0.0}

                    def order(kv):
                        labels = dict(kv[0])
                        return sorted((k, v) for k, v in labels.items() if k != "le"), float(labels["le"])

                    for key, value in sorted(buckets.items(), key=order):
                        lines.append(f"{name}_bucket{_labels(dict(key))} {value:.17g}")
                    for suffix in ("_sum", "_count"):
                        for key, value in sorted((self._values.get(name + suffix) or {(): 0.0}).items()):
                            lines.append(f"{name}{suffix}{_labels(dict(key))} {value:.17g}")
                    continue
                series = self._values.get(name) or {(): 0.0}
                for key, value in sorted(series.items()):
                    lines.append(f"{name}{_labels(dict(key))} {value:.17g}")
        return "\n".join(lines) + "\n"
