"""``plant-node``: the plant emulator (engine, clutch, EM, AMT, load motor, battery)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence

from dbc import database
from dbc.cli_common import add_bus_arguments, add_daq_arguments
from dbc.node_main import EXIT_FAILED, run_node
from plant_node.config import PlantConfig, SettingError, allowed_values, parse_sets


def settings_help() -> str:
    """The ``--set`` keys with their allowed values and defaults, from
    :class:`PlantConfig`'s own table."""
    table = allowed_values(PlantConfig)
    return "; ".join(
        f"{f.name} ({table[f.name].describe()}, default {f.default})"
        for f in dataclasses.fields(PlantConfig)
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plant-node",
        description="Plant emulator: engine ECU, wet clutch, EM inverter, AMT with shift "
        "actuator, load motor and battery on one CAN bus; the lockstep time master.",
        epilog="settings (--set KEY=VALUE): " + settings_help(),
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="initial state / scenario setting, repeatable (see below)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="end the run after S simulated seconds (default: when the bench sends BENCH_CTRL End)",
    )
    parser.add_argument(
        "--participants",
        metavar="NODES",
        help="lockstep participants to wait for, comma-separated (default from the DBC: TCU,BENCH)",
    )
    add_bus_arguments(parser)
    add_daq_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:  # the check bench run makes: typed, each key once, within the plant's ranges
        config = PlantConfig.from_values(parse_sets(args.set, allowed_values(PlantConfig)))
    except SettingError as exc:
        print(f"plant-node: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if args.duration is not None and args.duration <= 0:
        parser.error("--duration must be positive")
    contract = database.load()
    from dbc.runtime import default_participants
    from plant_node.node import PlantNode

    participants = None
    if args.participants:
        known = default_participants(contract)
        names = [p.strip() for p in args.participants.split(",") if p.strip()]
        unknown = [n for n in names if n not in known]
        if unknown:
            parser.error(f"unknown participant(s) {', '.join(unknown)}; valid: {', '.join(known)}")
        participants = {n: known[n] for n in names}
    ticks = round(args.duration * 1000) if args.duration is not None else None
    node = PlantNode(contract, config=config, max_ticks=ticks)
    status, _ = run_node(
        "plant-node", contract, node, args, master=True, participants=participants, max_ticks=ticks
    )
    return status


if __name__ == "__main__":
    sys.exit(main())
