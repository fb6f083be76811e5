"""``bench``: the bench controller's command line (DESIGN.md section 9)."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from dbc import database
from dbc.errors import BusLayerError


def _cmd_busload(args: argparse.Namespace) -> int:
    from dbc import busload

    contract = database.load()
    print(busload.format_table(busload.worst_case_load(contract.db)))
    if args.log is not None:
        if not args.log.exists():
            print(f"bench busload: no such log {args.log}", file=sys.stderr)
            return 2
        print()
        measured = busload.measured_load_from_log(args.log)
        print(busload.format_table(measured=measured, db=contract.db))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    """Until the bench controller exists (issue 6) ``bench run`` runs the runtime
    demo: the full DBC schedule between three stand-in processes in lockstep."""
    from bench.processes import ChildSet
    from dbc.transport import private_udp_endpoint

    ticks = int(args.seconds * 1000)
    print(
        f"bench run: the shift bench is not built yet; running the runtime demo instead "
        f"({ticks} ticks of the full DBC schedule, plant + TCU + bench stand-ins)"
    )
    if args.transport == "inproc":
        from dbc.demo import main as demo_main

        return demo_main(["--role", "all", "--ticks", str(ticks)])
    group, port = private_udp_endpoint()
    out = Path(args.out or f"runs/{time.strftime('%Y%m%d-%H%M%S')}")
    common = [
        "--ticks",
        str(ticks),
        "--interface",
        "udp_multicast",
        "--channel",
        group,
        "--port",
        str(port),
    ]
    with ChildSet(out / "logs") as children:
        for role in ("tcu", "bench", "plant"):
            children.spawn(role, [sys.executable, "-m", "dbc.demo", "--role", role, *common])
        finished = children.wait(timeout_s=max(60.0, args.seconds * 20))
        dead = children.first_dead()
        if not finished or dead is not None:
            culprit = dead or next(c for c in children.children if c.returncode() is None)
            print(f"bench run: {culprit.name} failed: {culprit.last_error_line()}", file=sys.stderr)
            return 1
    for role in ("plant", "tcu", "bench"):
        print((out / "logs" / f"{role}.log").read_text().strip())
    print(f"logs under {out}/logs")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bench",
        description="Bench controller of the HEV AMT shift bench: scenarios, recording, "
        "metrics, reports.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run = sub.add_parser("run", help="run scenarios (the main job)")
    run.add_argument(
        "--transport",
        choices=["inproc", "udp"],
        default="udp",
        help="inproc: one process; udp: three processes on udp_multicast",
    )
    run.add_argument("--seconds", type=float, default=2.0, help="simulated seconds (demo)")
    run.add_argument("--out", help="output folder (default runs/<timestamp>)")
    busload = sub.add_parser(
        "busload", help="worst-case bus load from the DBC, measured load from a log"
    )
    busload.add_argument("log", nargs="?", type=Path, help="a log readable by can.LogReader")
    for name, text in (
        ("identify", "excitation run over the bus -> subspace predictor file"),
        ("tune", "evolutionary tuning of the ESO and PID gains"),
        ("report", "rebuild report.md and plots from a run folder"),
    ):
        sub.add_parser(name, help=f"{text} (not built yet)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "busload":
            return _cmd_busload(args)
        if args.command is None:
            parser.print_help()
            return 2
        if args.command == "run":
            return _cmd_run(args)
    except BusLayerError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    print(f"bench {args.command}: not built yet (see the open issues)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
