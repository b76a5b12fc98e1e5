"""``asv-twin gateway-signalk``: a Signal K server's own vessel and AIS targets to a running service,
and with ``--publish`` the twin's estimate back to the server. Returns the process's exit code: 0
stopped, 1 failed (the reason on stderr), 2 bad arguments."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from clients.cli import _say, actuator_map, add_gateway_arguments
from clients.constants import (
    TOKEN_ENV,
)
from clients.settings import SIGNALK_PASSWORD_ENV, ClientSettings


def register_gateway_signalk(sub: argparse._SubParsersAction) -> None:
    """Add ``asv-twin gateway-signalk`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "gateway-signalk",
        help="a Signal K server's vessel and AIS targets to a running service (and the twin back)",
        description="Subscribes to a Signal K server's own vessel (position, heading, rate of turn, SOG/COG, "
        "speed through the water, apparent wind, rudder, propulsion revolutions) and other vessels, posts the "
        "vessel's telemetry and its targets; reconnects with backoff until SIGINT/SIGTERM. Rules: "
        "clients/signalk/mapping.py and clients/telemetry_mapping.py.",
    )
    p.add_argument("--url", required=True, metavar="ws[s]://HOST:PORT", help="the Signal K server")
    p.add_argument("--ca-file", help="wss://: the CA certificate(s) to verify the server with (PEM)")
    p.add_argument("--insecure", action="store_true", help="wss://: do not verify the server's certificate")
    p.add_argument("--user", help=f"log in as this Signal K user (its password in {SIGNALK_PASSWORD_ENV})")
    p.add_argument(
        "--password-file", type=Path, help=f"the user's password, first line of this file (else {SIGNALK_PASSWORD_ENV})"
    )
    add_gateway_arguments(p, "--twin-url")
    p.add_argument(
        "--publish",
        action="store_true",
        help="write the twin's current, true wind and predicted track back to the server (source asv-twin; "
        "needs a user or token with write permission)",
    )
    p.set_defaults(func=gateway_signalk)


def _password(args: argparse.Namespace) -> str | None:
    """The user's password: the first line of ``--password-file`` ("" for an empty file), else
    the environment's."""
    if args.password_file is not None:
        lines = args.password_file.read_text().splitlines()
        return lines[0] if lines else ""
    return ClientSettings.from_environment().signalk_password


def gateway_signalk(args: argparse.Namespace) -> int:
    """Run the gateway (and the publisher) until SIGINT/SIGTERM or a failure; print the summary."""
    import signal
    import threading

    from clients.service_client import ServiceClient
    from clients.signalk import (
        SignalKAuth,
        SignalKGateway,
        SignalKMapping,
        SignalKStream,
        ssl_context_for,
        subscriptions,
        summary,
    )
    from clients.signalk.publish import TwinPublisher

    if not args.token:
        print(f"gateway-signalk: give --token or set {TOKEN_ENV} (the vessel's gateway token)", file=sys.stderr)
        return 2
    try:
        password = _password(args) if args.user else None
        if args.user and password is None:
            raise ValueError(f"--user {args.user!r} needs its password in {SIGNALK_PASSWORD_ENV} or --password-file")
        auth = SignalKAuth(
            token=None if args.user else ClientSettings.from_environment().signalk_token,
            user=args.user,
            password=password,
        )
        actuators = actuator_map(args)
        ssl_context = ssl_context_for(args.url, args.ca_file, args.insecure)
        mapping = SignalKMapping(actuators, args.max_age_s, args.target_ttl_s)
        client = ServiceClient(args.twin_url, args.token)
        gateway = SignalKGateway(
            client, args.vessel, mapping, batch_size=args.batch_size, batch_interval_s=args.batch_interval_s, log=_say
        )
        stream = SignalKStream(args.url, auth, subscriptions(), gateway.on_hello, ssl_context, log=_say)
        publisher = (
            TwinPublisher(args.twin_url, args.token, args.vessel, args.url, auth, ssl_context, log=_say)
            if args.publish
            else None
        )
    except (ValueError, OSError) as exc:
        print(f"gateway-signalk: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda signum, frame: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if publisher is not None:
            publisher.start(stop)
        with client:
            report = gateway.run(stream, stop)
    finally:
        stop.set()
        if publisher is not None:
            publisher.join()
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(summary(report, mapping, stream), flush=True)
    if publisher is not None:
        print(publisher.summary(), flush=True)
    error = report.error or (publisher.error if publisher is not None else None)
    if error:
        print(f"gateway-signalk: {error}", file=sys.stderr)
        return 1
    return 0
