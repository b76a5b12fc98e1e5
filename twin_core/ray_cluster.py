"""Joining a Ray cluster: the one place that calls ``ray.init``.

The twin's passes (``ASV_TWIN_EXECUTOR=ray``), training (``asv-twin train --ray``) and evaluation
(``asv-twin evaluate --ray``) run their work on Ray. :func:`connect` joins the cluster at an
address (``ray start --head`` printed it: ``HOST:PORT``), or with ``"local"`` (or None) starts a
Ray of this process's own on loopback. Either way Ray's workers get one BLAS/OpenMP/torch thread
each (the work is many small numpy and CasADi loops: one core per worker), and the process joins
once: a second call with the same address is a no-op, one with another address an error. An
address where nothing listens is a ValueError at once (``ray.init`` would retry it for minutes).

Ray authenticates with a token (``RAY_AUTH_TOKEN``, or the file ``RAY_AUTH_TOKEN_PATH`` names, else
``~/.ray/auth_token``): a cluster's members must all have the one its head was started with. A
missing or wrong token is a :class:`RayTokenError` naming ``RAY_AUTH_TOKEN`` (a ConnectionError).
A local Ray of this process's own gets a token of its own (in this process's environment, which
its workers inherit) unless one is set, so that nothing is written to ``~/.ray``.
"""

from __future__ import annotations

import os
import secrets
import socket
from typing import Any

#: the namespace every asv-twin actor lives in (replicas on one cluster see each other's by name)
NAMESPACE = "asv-twin"

#: what Ray's worker processes run with: one thread per worker (the work is spread over workers)
WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}

#: what this process's calls send inline with the call, not through the object store (bytes): a
#: twin pass's telemetry window is about 300 kB, which Ray's default (100 kB) puts in the store,
#: the slower round trip (docs/design-notes.md, twin_core.ray_cluster)
INLINE_ARGS_BYTES = 1 << 20

_JOINED: dict[str, str] = {}

#: where Ray looks for its token, in its order (the file's content is the token)
TOKEN_VARIABLES = ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")


class RayTokenError(ConnectionError):
    """The cluster refused this process's Ray token (none, or another one than its head's)."""


def _token_refused(address: str, exc: BaseException) -> RayTokenError:
    have = next((v for v in TOKEN_VARIABLES if os.environ.get(v)), None)
    which = f"the token from {have}" if have else "no RAY_AUTH_TOKEN (nor RAY_AUTH_TOKEN_PATH)"
    return RayTokenError(
        f"the Ray cluster at {address!r} refused this process's token: it has {which}. Set RAY_AUTH_TOKEN "
        f"to the token the cluster's head was started with (or RAY_AUTH_TOKEN_PATH to a file holding it). "
        f"Ray said: {str(exc)[:200]}"
    )


def check_address(address: str, timeout_s: float = 3.0) -> None:
    """ValueError unless something listens at ``address`` (``HOST:PORT``, or ``ray://HOST:PORT``
    of a Ray client server); ``"local"`` and ``"auto"`` pass. ``ray.init`` retries an address
    where nothing listens for many minutes before it gives up."""
    if address in ("local", "auto"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"Ray address {address!r} is not HOST:PORT (what `ray start --head` printed), nor local")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ValueError(f"nothing answers at Ray address {address!r} ({exc}); is the cluster up?") from exc


def connect(address: str | None = None, num_cpus: int | None = None) -> str:
    """Join the Ray cluster at ``address`` (``HOST:PORT``), or start a local one on loopback for
    ``None``/``"local"`` (``num_cpus``: its size; default every core). Returns the address joined
    (``"local"`` for a Ray of this process's own)."""
    import ray

    wanted = "local" if address in (None, "", "local") else str(address)
    if ray.is_initialized():
        joined = _JOINED.get("address", "local")
        if joined != wanted:
            raise RuntimeError(f"this process already joined Ray at {joined!r}, not {wanted!r}")
        return joined
    kwargs: dict[str, Any] = {
        "namespace": NAMESPACE,
        "runtime_env": {"env_vars": dict(WORKER_ENV)},
        "log_to_driver": False,
        "configure_logging": False,
    }
    if wanted == "local":
        kwargs.update(num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1")
        if not any(os.environ.get(v) for v in TOKEN_VARIABLES):  # (else ray.init writes ~/.ray/auth_token)
            os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    else:
        check_address(wanted)
        kwargs["address"] = wanted
    for var, value in WORKER_ENV.items():  # (a local Ray's workers are this process's children)
        os.environ.setdefault(var, value)
    # (read by this process's Ray core worker when it starts; the caller decides what to inline)
    os.environ.setdefault("RAY_max_direct_call_object_size", str(INLINE_ARGS_BYTES))
    try:
        ray.init(**kwargs)
    except ray.exceptions.AuthenticationError as exc:
        raise _token_refused(wanted, exc) from exc
    _JOINED["address"] = wanted
    return wanted


def disconnect() -> None:
    """Leave the cluster (a local Ray of this process's own stops)."""
    import ray

    if ray.is_initialized():
        ray.shutdown()
    _JOINED.pop("address", None)
