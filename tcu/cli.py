"""``tcu``: the transmission control unit as a CAN node."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from dbc.cli_common import add_bus_arguments

STRATEGIES = ("none", "pid", "imsr")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tcu",
        description="Transmission control unit: five-phase shift sequencer, torque supervision "
        "and the shift control strategies none, pid and imsr, on any python-can bus.",
    )
    parser.add_argument(
        "--strategy",
        choices=STRATEGIES,
        default="imsr",
        help="shift control strategy (default imsr)",
    )
    parser.add_argument("--predictor", help="subspace predictor file for imsr (default: shipped)")
    add_bus_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    build_parser().parse_args(argv)
    print("tcu: the TCU node is not built yet (issue 4); only --help works", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
