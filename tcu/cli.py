"""``tcu``: the transmission control unit as a CAN node."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from dbc import database
from dbc.cli_common import add_bus_arguments
from dbc.node_main import EXIT_FAILED, run_node
from tcu.excitation import EXPERIMENTS, ExcitationCore
from tcu.imsr_params import ShuffleDampingCalibration
from tcu.node import TcuNode
from tcu.params import TcuParams
from tcu.predictor import (
    OPERATING_POINTS,
    PredictorError,
    load_predictors,
    parse_scheduled_points,
)
from tcu.strategies.registry import STRATEGY_NAMES

SHUFFLE_DAMPING_DEFAULT = ShuffleDampingCalibration().damping_ratio

#: operating points of the identification mode
EXCITE_POINTS = tuple(EXPERIMENTS)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tcu",
        description="Transmission control unit: five-phase shift sequencer, torque supervision "
        f"and the shift control strategies {', '.join(STRATEGY_NAMES)}, on any python-can bus. "
        "Under --clock lockstep it follows the plant's SIM_SYNC; under --clock realtime it runs on "
        "the wall clock (HIL, real CAN cards).",
    )
    parser.add_argument(
        "--strategy",
        choices=STRATEGY_NAMES,
        default="imsr",
        help="shift control strategy (default imsr, the paper's)",
    )
    parser.add_argument(
        "--predictor",
        metavar="FILE",
        help="subspace predictor file of imsr's torque MPC (default: the shipped "
        "tcu/data/spc_predictor.npz; make another with bench identify --out FILE)",
    )
    parser.add_argument(
        "--gear-scheduled",
        nargs="?",
        const=",".join(OPERATING_POINTS),
        default=None,
        metavar="POINTS",
        help="imsr: the torque MPC uses the predictors of the gear the driveline is in "
        "(source gear in unload, target gear in recovery) from a gear-scheduled file, for "
        f"these operating points (default {','.join(OPERATING_POINTS)}); without the "
        "option: the reference gear's (5th) in every gear (docs/imsr.md)",
    )
    parser.add_argument(
        "--shuffle-damping",
        type=float,
        default=None,
        metavar="ZETA",
        help="imsr: the damping ratio the EM adds to the driveline shuffle in unload and "
        f"recovery (tcu/imsr/shuffle_damper.py; default {SHUFFLE_DAMPING_DEFAULT:g}; 0: "
        "off; docs/imsr.md, \"Shuffle damping\")",
    )
    parser.add_argument(
        "--command-source",
        action="append",
        metavar="NODE",
        help="DBC node allowed to send TC1 and BENCH_CTRL (repeatable; "
        "default: the DBC's sender, BENCH)",
    )
    ident = parser.add_argument_group(
        "identification mode (bench identify)",
        "instead of shift control, hold the gear and excite engine, clutch and EM torque "
        "around an operating point of torque unload/recovery (tcu/excitation.py)",
    )
    ident.add_argument("--excite", choices=EXCITE_POINTS, metavar="POINT",
                       help=f"operating point: {', '.join(EXCITE_POINTS)}")
    ident.add_argument("--excite-seed", type=int, default=0, metavar="N",
                       help="seed of the excitation (default 0)")
    ident.add_argument("--excite-duration", type=float, default=4.0, metavar="S",
                       help="length of the excitation, s (default 4)")
    ident.add_argument("--excite-gear", type=int, default=None, metavar="N",
                       help="gear of the experiment, at the speed that keeps the point's "
                       "input shaft speed (default: the point's own, 5th)")
    add_bus_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    contract = database.load()
    if args.command_source:
        unknown = [n for n in args.command_source if n not in contract.node_address]
        if unknown:
            parser.error(f"unknown node {unknown[0]!r}; valid: {', '.join(contract.node_address)}")
    if args.predictor is not None and args.strategy != "imsr":
        parser.error("--predictor is for --strategy imsr")
    try:
        scheduled = parse_scheduled_points(args.gear_scheduled)
    except ValueError as exc:
        parser.error(str(exc))
    if scheduled and args.strategy != "imsr":
        parser.error("--gear-scheduled is for --strategy imsr")
    if args.shuffle_damping is not None:
        if args.strategy != "imsr":
            parser.error("--shuffle-damping is for --strategy imsr")
        if not (math.isfinite(args.shuffle_damping) and args.shuffle_damping >= 0.0):
            parser.error(f"--shuffle-damping must be a ratio >= 0, not {args.shuffle_damping:g}")
    if args.strategy == "imsr" and args.excite is None:
        try:  # checked before the bus opens; imsr without its MPC would not be imsr
            load_predictors(args.predictor)
        except (OSError, PredictorError) as exc:
            print(f"tcu: cannot use the predictor: {exc}", file=sys.stderr)
            return EXIT_FAILED
    core = None
    if args.excite is not None:
        if not (math.isfinite(args.excite_duration) and args.excite_duration > 0.0):
            parser.error(f"--excite-duration must be > 0 s, not {args.excite_duration:g}")
        top = TcuParams().plant.gearbox.top_gear
        if args.excite_gear is not None and not 1 <= args.excite_gear <= top:
            parser.error(f"--excite-gear must be 1..{top}, not {args.excite_gear}")
        core = ExcitationCore.at(args.excite, args.excite_duration, args.excite_seed,
                                 gear=args.excite_gear)
    elif args.excite_gear is not None:
        parser.error("--excite-gear is for --excite")
    node = TcuNode(
        contract,
        args.strategy,
        command_sources=args.command_source,
        predictor=args.predictor,
        core=core,
        gear_scheduled=scheduled,
        shuffle_damping=args.shuffle_damping,
    )
    status, _ = run_node("tcu", contract, node, args, master=False)
    return status


if __name__ == "__main__":
    sys.exit(main())
