"""The clients' commands of ``asv-twin``: ``gateway-sim`` (simulated vessels against a running
service), ``demo`` (a local service and two simulated vessels) and ``gateway-nmea`` (NMEA 0183 and
AIS to a running service). Each ``register_*`` adds its subcommand (the ``asv_twin.commands``
entry points); each command returns the process's exit code: 0 done, 1 failed, 2 bad arguments.

The parsers import only what they need for their help; the commands import the rest when they run,
so that ``asv-twin`` of another command does not load the simulator, pyais or httpx.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from clients.constants import (
    ADMIN_TOKEN_ENV,
    DEFAULT_SIMULATED_SENSORS,
    DEFAULT_URL,
    LAT_LIMIT_DEG,
    LON_LIMIT_DEG,
    NMEA_BATCH_INTERVAL_S,
    NMEA_BATCH_SIZE,
    NMEA_MAX_AGE_S,
    SIMULATED_SENSORS,
    TARGET_TTL_S,
    TOKEN_ENV,
    URL_ENV,
)
from clients.settings import ClientSettings

if TYPE_CHECKING:
    from clients.telemetry_mapping import ActuatorMap


def _step(text: str) -> tuple[float, float]:
    """``T_S:INCREMENT`` -> (vessel time [s], damping increment)."""
    try:
        t, inc = text.split(":")
        return float(t), float(inc)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"a fouling step is T_S:INCREMENT (e.g. 120:0.3), got {text!r}") from exc


def _latlon(text: str) -> tuple[float, float]:
    """``LAT,LON`` [deg] -> (lat, lon), each in range."""
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"an origin is LAT,LON in degrees (e.g. 63.44,10.40), got {text!r}") from exc
    if not (abs(lat) <= LAT_LIMIT_DEG and abs(lon) <= LON_LIMIT_DEG):
        raise argparse.ArgumentTypeError(f"an origin needs |lat| <= 90 and |lon| <= 180, got {text!r}")
    return lat, lon


def _sensors(text: str) -> tuple[str, ...]:
    """``log2,anemometer`` -> the simulated sensors (``none``: none)."""
    names = tuple(n.strip() for n in text.split(",") if n.strip() and n.strip() != "none")
    unknown = [n for n in names if n not in SIMULATED_SENSORS]
    if unknown or ("log" in names and "log2" in names):
        raise argparse.ArgumentTypeError(
            f"sensors are none or a comma-separated list of {', '.join(SIMULATED_SENSORS)} "
            f"(log or log2, not both), got {text!r}"
        )
    return names


def register_gateway_sim(sub: argparse._SubParsersAction) -> None:
    """Add ``asv-twin gateway-sim`` to the subcommands ``sub``."""
    p = sub.add_parser("gateway-sim", help="simulated fouling vessels that stream telemetry to a running service")
    env = ClientSettings.from_environment()
    p.add_argument("--url", default=env.url)
    p.add_argument(
        "--admin-token",
        default=env.admin_token,
        help=f"registers the vessels (default {ADMIN_TOKEN_ENV})",
    )
    p.add_argument("--vessels", type=int, default=3)
    p.add_argument("--prefix", default="sim", help="vessel ids PREFIX-1 .. PREFIX-N (existing ones are replaced)")
    p.add_argument(
        "--fouling", type=float, default=0.3, help="damping growth per hour of vessel time (0.3 = +30%% in an hour)"
    )
    p.add_argument(
        "--fouling-step",
        type=_step,
        action="append",
        default=[],
        metavar="T_S:INC",
        help="a step in damping at vessel time T_S (repeatable)",
    )
    p.add_argument("--speedup", type=float, default=20.0, help="vessel time per wall time (0 = as fast as possible)")
    p.add_argument("--duration", type=float, default=600.0, help="vessel time to sail [s]")
    p.add_argument("--rate-hz", type=float, default=10.0, help="telemetry rate (1-100 Hz)")
    p.add_argument("--disturbances", choices=["off", "light", "heavy"], default="light")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-follow", action="store_true", help="the vessels' NMPC keeps its own model and weights")
    p.add_argument(
        "--origin",
        type=_latlon,
        default=None,
        metavar="LAT,LON",
        help="register the vessels with NED origins (deg; each 0.02 deg north of the one before)",
    )
    p.add_argument("--latlon", action="store_true", help="post positions as lat/lon (needs --origin)")
    p.add_argument(
        "--sensors",
        type=_sensors,
        default=DEFAULT_SIMULATED_SENSORS,
        metavar="LIST",
        help="the optional sensors each vessel reports: none, or of log (u_w), log2 (u_w, v_w), anemometer "
        f"(the apparent wind), comma-separated (default {','.join(DEFAULT_SIMULATED_SENSORS)})",
    )
    p.set_defaults(func=gateway_sim)


def gateway_sim(args: argparse.Namespace) -> int:
    """Register ``--vessels`` simulated vessels, sail them against ``--url`` and print a row per
    vessel each minute and the final parameter table; 1 if any vessel failed, 2 for bad arguments."""
    from clients.fleet import ROW_HEADER, final_table, fleet_configs, print_each_minute, sail_fleet

    if not args.admin_token:
        print(f"gateway-sim: give --admin-token or set {ADMIN_TOKEN_ENV}", file=sys.stderr)
        return 2
    if args.latlon and args.origin is None:
        print("gateway-sim: --latlon needs --origin LAT,LON", file=sys.stderr)
        return 2
    cfgs = fleet_configs(
        args.vessels,
        args.fouling,
        args.rate_hz,
        args.disturbances,
        args.seed,
        tuple(args.fouling_step),
        origin=args.origin,
        send_latlon=args.latlon,
        sensors=args.sensors,
    )
    vessels = [(f"{args.prefix}-{i + 1}", c) for i, c in enumerate(cfgs)]
    print(ROW_HEADER, flush=True)
    fleet = sail_fleet(
        args.url,
        args.admin_token,
        vessels,
        args.duration,
        args.speedup,
        follow_twin=not args.no_follow,
        on_row=print_each_minute,
    )
    print(final_table(fleet))
    return 1 if any(fv.error for fv in fleet) else 0


def register_demo(sub: argparse._SubParsersAction) -> None:
    """Add ``asv-twin demo`` to the subcommands ``sub``."""
    p = sub.add_parser("demo", help="the service and two simulated fouling vessels for about two minutes")
    p.add_argument("--data-dir", default="data")
    p.add_argument("--wall-s", type=float, default=120.0, help="how long to sail (wall time)")
    p.add_argument("--speedup", type=float, default=8.0)
    p.add_argument("--disturbances", choices=["off", "light", "heavy"], default="off")
    p.add_argument("--port", type=int, default=0, help="0 = a free port")
    p.set_defaults(func=demo)


#: the demo vessels' NED origins (lat, lon deg): two spots of Trondheimsfjorden, 2 km apart
DEMO_ORIGINS = ((63.4460, 10.3700), (63.4460, 10.4100))


def demo(args: argparse.Namespace) -> int:
    """Start the service on loopback with its store in ``--data-dir``, sail two fouling vessels for
    ``--wall-s`` seconds of wall time, print their rows and tables and the Rerun recordings."""
    from clients.fleet import ROW_HEADER, final_table, print_each_minute, sail_fleet
    from clients.local_service import LocalService
    from clients.simulated_vessel import FoulingSchedule, SimulatedVesselConfig

    data = Path(args.data_dir).resolve()
    service = LocalService(data, env={"ASV_TWIN_RERUN": "save"}, port=args.port or None, log_path=data / "service.log")
    print(f"starting the service on {service.url} (store {data / 'asv-twin.db'}, log {service.log_path})", flush=True)
    if service.log_path.exists():
        service.log_path.unlink()
    with service:
        duration = args.wall_s * args.speedup
        vessels = [
            # in Trondheimsfjorden: demo-gradual's gateway sends lat/lon, demo-step's x/y in its frame
            (
                "demo-gradual",
                SimulatedVesselConfig(
                    seed=11,
                    disturbances=args.disturbances,
                    fouling=FoulingSchedule(rate_per_hour=0.6),
                    origin=DEMO_ORIGINS[0],
                    send_latlon=True,
                ),
            ),
            (
                "demo-step",
                SimulatedVesselConfig(
                    seed=12,
                    disturbances=args.disturbances,
                    fouling=FoulingSchedule(steps=((120.0, 0.3),)),
                    origin=DEMO_ORIGINS[1],
                ),
            ),
        ]
        print(
            "demo-gradual: damping +60% per hour, lat/lon telemetry; demo-step: +30% at t = 120 s, x/y telemetry. "
            f"{duration:.0f} s of vessel time at {args.speedup:g}x.\n",
            flush=True,
        )
        print(ROW_HEADER, flush=True)
        fleet = sail_fleet(
            service.url, service.admin_token, vessels, duration, args.speedup, poll_s=10.0, on_row=print_each_minute
        )
        print(final_table(fleet), flush=True)
    rrds = sorted((data / "rerun").glob("*.rrd"))
    print("\nRerun recording of the fleet:")
    for p in rrds:
        print(f"  {p}")
    if rrds:
        print(f"open them with: .venv/bin/rerun {' '.join(str(p) for p in rrds)}")
    return 0


def _utc_date(text: str) -> dt.date:
    """``--date``: YYYY-MM-DD, else an argparse error naming the format."""
    try:
        return dt.date.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a date YYYY-MM-DD") from None


def register_gateway_nmea(sub: argparse._SubParsersAction) -> None:
    """Add ``asv-twin gateway-nmea`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "gateway-nmea",
        help="NMEA 0183 (and AIS) from a file, stdin, TCP or UDP to a running service",
        description="Reads NMEA 0183 (RMC, GGA, HDT, ROT, VTG, RPM, RSA; VHW, VBW, MWV, MWD for the "
        "speed through the water and the apparent wind; AIVDM/AIVDO), posts the vessel's telemetry and its AIS "
        "targets. A file or stdin is read to its end; a "
        "stream runs until SIGINT/SIGTERM (what is pending is posted first). Rules: "
        "clients/nmea/sentences.py, clients/nmea/sensors.py and clients/ais.py.",
    )
    p.add_argument(
        "--source",
        required=True,
        metavar="FILE|-|tcp://HOST:PORT|udp://HOST:PORT",
        help="a file, - (stdin), tcp://HOST:PORT (connect to an NMEA server), udp://HOST:PORT (bind, listen)",
    )
    add_gateway_arguments(p, "--url")
    p.add_argument("--once", action="store_true", help="tcp://: stop when the server closes (default: reconnect)")
    p.add_argument(
        "--date",
        type=_utc_date,
        help="YYYY-MM-DD: the UTC date a log without RMC or dated ZDA starts on (its GGA/GLL fixes are "
        "otherwise dropped as no_date; each sample dated so is counted date_assumed)",
    )
    p.add_argument("--own-mmsi", type=int, help="the vessel's MMSI: not a target (default: learned from AIVDO)")
    p.set_defaults(func=gateway_nmea)


def add_gateway_arguments(p: argparse.ArgumentParser, service_flag: str) -> None:
    """What every gateway command takes: the vessel, its gateway token, the service (as
    ``service_flag``), the batching, the readings' max age, the targets' expiry and the
    thrust/rudder map."""
    env = ClientSettings.from_environment()
    p.add_argument(
        "--vessel", required=True, help="the vessel id (registered; without an origin, the first fix sets it)"
    )
    p.add_argument(
        "--token",
        default=env.token,
        help=f"the vessel's gateway token (default {TOKEN_ENV})",
    )
    p.add_argument(
        service_flag,
        default=env.url,
        help=f"the service (default {URL_ENV}, else {DEFAULT_URL})",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        default=NMEA_BATCH_SIZE,
        help=f"post every N samples (default {NMEA_BATCH_SIZE})",
    )
    p.add_argument(
        "--batch-interval-s",
        type=float,
        default=NMEA_BATCH_INTERVAL_S,
        help=f"... or every T s of wall time (default {NMEA_BATCH_INTERVAL_S:g})",
    )
    p.add_argument(
        "--max-age-s",
        type=float,
        default=NMEA_MAX_AGE_S,
        help="vessel time a heading, rate of turn, course, rpm, rudder angle, water speed or wind stays usable "
        f"(default {NMEA_MAX_AGE_S:g} s)",
    )
    p.add_argument(
        "--target-ttl-s",
        type=float,
        default=TARGET_TTL_S,
        help=f"a target not heard for this vessel time is dropped (default {TARGET_TTL_S:g} s)",
    )
    _add_actuator_arguments(p)


def _add_actuator_arguments(p: argparse.ArgumentParser) -> None:
    """The thrust/rudder map's fields (:class:`clients.nmea.ActuatorMap`), with its defaults."""
    from clients.nmea import ActuatorMap

    defaults = ActuatorMap()
    p.add_argument(
        "--rpm-max", type=float, default=defaults.rpm_max, help=f"rpm of full thrust (default {defaults.rpm_max:g})"
    )
    p.add_argument(
        "--tau-u-max",
        type=float,
        default=defaults.tau_u_max_n,
        help=f"surge force at full rpm ahead, N (default {defaults.tau_u_max_n:g})",
    )
    p.add_argument(
        "--tau-u-astern-max",
        type=float,
        default=defaults.tau_u_astern_max_n,
        help=f"surge force at full rpm astern, N (default {defaults.tau_u_astern_max_n:g})",
    )
    p.add_argument(
        "--rudder-max-deg",
        type=float,
        default=defaults.rudder_max_deg,
        help=f"rudder angle of the full yaw moment, deg (default {defaults.rudder_max_deg:g})",
    )
    p.add_argument(
        "--tau-r-max",
        type=float,
        default=defaults.tau_r_max_nm,
        help=f"full yaw moment, N m (default {defaults.tau_r_max_nm:g})",
    )


def actuator_map(args: argparse.Namespace) -> ActuatorMap:
    """The thrust/rudder map of the command's arguments (:func:`_add_actuator_arguments`);
    ValueError naming a field that is not finite and > 0."""
    from clients.telemetry_mapping import ActuatorMap

    return ActuatorMap(
        rpm_max=args.rpm_max,
        tau_u_max_n=args.tau_u_max,
        tau_u_astern_max_n=args.tau_u_astern_max,
        rudder_max_deg=args.rudder_max_deg,
        tau_r_max_nm=args.tau_r_max,
    )


def _say(text: str) -> None:
    print(text, flush=True)


def gateway_nmea(args: argparse.Namespace) -> int:
    """Read ``--source`` to its end (or until SIGINT/SIGTERM), post the vessel's telemetry and AIS
    targets, print the summary; 1 if a request or the source failed (the reason on stderr), 2 for
    bad arguments."""
    import signal
    import threading

    from clients.ais import AisTracker
    from clients.nmea import NmeaGateway, NmeaParser, open_source, summary
    from clients.service_client import ServiceClient

    if not args.token:
        print(f"gateway-nmea: give --token or set {TOKEN_ENV} (the vessel's gateway token)", file=sys.stderr)
        return 2
    try:
        actuators = actuator_map(args)
        source = open_source(args.source, once=args.once, log=_say)
        tracker = AisTracker(own_mmsi=args.own_mmsi, ttl_s=args.target_ttl_s)
        parser = NmeaParser(actuators, max_age_s=args.max_age_s, on_ais=tracker.feed, assume_date=args.date)
        client = ServiceClient(args.url, args.token)
        gateway = NmeaGateway(
            client,
            args.vessel,
            parser,
            tracker,
            batch_size=args.batch_size,
            batch_interval_s=args.batch_interval_s,
            log=_say,
        )
    except ValueError as exc:
        print(f"gateway-nmea: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda signum, frame: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with client:
            report = gateway.run(source, stop)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if stop.is_set():
        print("gateway-nmea: stopped; what was pending has been posted")
    print(summary(report, parser, tracker, source), flush=True)
    if report.error:
        print(f"gateway-nmea: {report.error}", file=sys.stderr)
        return 1
    return 0
