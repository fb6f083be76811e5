"""``plant-node``: the plant emulator (engine, clutch, EM, AMT, load motor, battery)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from dbc.cli_common import add_bus_arguments


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plant-node",
        description="Plant emulator: engine ECU, wet clutch, EM inverter, AMT with shift "
        "actuator, load motor and battery; the lockstep time master.",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="initial state / scenario setting (repeatable)",
    )
    add_bus_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    print(
        "plant-node: the plant node is not built yet (issue 3); only --help works", file=sys.stderr
    )
    return 2


if __name__ == "__main__":
    sys.exit(main())
