"""``asv-twin serve``: the service under uvicorn."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``serve`` command to the CLI's subcommands."""
    p = sub.add_parser("serve", help="run the twin service (FastAPI under uvicorn)")
    p.add_argument("--host", default=None, help="bind address (default ASV_TWIN_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default ASV_TWIN_PORT or 8000)")
    p.add_argument("--log-level", default="info")
    p.set_defaults(func=serve)


def serve(args: argparse.Namespace) -> int:
    """Run the service under uvicorn until it is stopped (``--host``/``--port`` in place of the
    settings' ``host``/``port``); the exit code."""
    import uvicorn

    from service.api.log_redaction import uvicorn_log_config
    from service.app import create_app
    from service.settings import Settings
    from service.store.leases import StoreInUse, StoreLock

    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v}
    settings = Settings(**overrides)
    sqlite_path = settings.sqlite_path()
    if sqlite_path is not None:  # a clear refusal, before uvicorn starts (the app takes the lock itself)
        lock = StoreLock(sqlite_path)
        try:
            lock.acquire()
        except StoreInUse as exc:
            print(f"asv-twin serve: {exc}", file=sys.stderr)
            return 2
        lock.release()
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level=args.log_level,
        log_config=uvicorn_log_config(),  # (tokens redacted from every record: service.api.log_redaction)
        timeout_graceful_shutdown=10,
    )
    return 0
