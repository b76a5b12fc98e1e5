"""The ``asv-twin`` command line: the parser and the entry point. The commands live by group in
:mod:`.simulate` (simulate, scenario), :mod:`.bench` (bench nmpc, bench train), :mod:`.training`
(train, train-identifier) and :mod:`.evaluation` (evaluate, report), their shared flags in
:mod:`.flags`; the service's and the clients' commands plug in through the ``asv_twin.commands``
entry points."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence

from twin_core.cli.bench import add_bench
from twin_core.cli.evaluation import add_evaluate, add_report
from twin_core.cli.simulate import add_scenario, add_simulate
from twin_core.cli.training import add_train, add_train_identifier

#: the entry-point group through which the service and the clients add their commands
COMMAND_GROUP = "asv_twin.commands"


def build_parser() -> argparse.ArgumentParser:
    """The ``asv-twin`` parser: the library's commands, then those the service and the clients
    register through the ``asv_twin.commands`` entry points (so that twin_core never imports them)."""
    from importlib.metadata import entry_points

    parser = argparse.ArgumentParser(prog="asv-twin", description="Digital twin of an autonomous surface vessel.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what happens (solver builds, cache)")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (add_simulate, add_bench, add_train, add_train_identifier, add_evaluate, add_report, add_scenario):
        add(sub)
    for ep in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
