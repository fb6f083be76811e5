"""``bench``: the bench controller's command line (DESIGN.md section 9)."""

from __future__ import annotations

import argparse
import json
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
    """The main job: scenarios x strategies, logs, metrics.json, report."""
    from tqdm import tqdm

    from bench import scenarios
    from bench.report import build_markdown, write_report
    from bench.run import RunError, run_one
    from dbc.runtime import StopFlag
    from tcu.node import AVAILABLE_STRATEGIES

    try:
        overrides = scenarios.parse_sets(args.set)  # typed, against the settings' ranges
        names = scenarios.expand(args.scenario or ["bench"])
        for name in names:  # every setting checked before the first run starts
            scenarios.build(name, overrides)
    except (ValueError, scenarios.ScenarioError) as exc:
        print(f"bench run: {exc}", file=sys.stderr)
        return 2
    chosen = args.strategy or ["all"]
    wanted = list(AVAILABLE_STRATEGIES) if "all" in chosen else chosen
    strategies = list(dict.fromkeys(wanted))  # in the order given, each once
    missing = [s for s in strategies if s not in AVAILABLE_STRATEGIES]
    if missing:
        print(
            f"bench run: strategy {missing[0]} is not built yet; available: "
            f"{', '.join(AVAILABLE_STRATEGIES)}",
            file=sys.stderr,
        )
        return 2
    out = Path(args.out) if args.out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    if not args.out:
        latest = out.parent / "latest"
        if latest.is_symlink() or latest.exists():
            latest.unlink()
        latest.symlink_to(out.name)
    stop = StopFlag().install()
    metrics: dict[str, object] = {"version": 1, "runs": []}
    runs: list[dict[str, object]] = metrics["runs"]  # type: ignore[assignment]
    status = 0
    jobs = [(name, strategy) for name in names for strategy in strategies]
    try:
        with tqdm(
            jobs,
            desc="bench run",
            unit="run",
            file=sys.stderr,
            disable=not sys.stderr.isatty() and not args.progress,
        ) as bar:
            for name, strategy in bar:
                if stop:
                    break
                bar.set_postfix_str(f"{name} {strategy}")
                scenario = scenarios.build(name, overrides)
                try:
                    result = run_one(
                        name,
                        scenario,
                        strategy,
                        args.transport,
                        args.clock,
                        out,
                        overrides,
                        channel=args.channel,
                        stop=stop,
                        attach=args.attach,
                        port=args.port,
                        lockstep_timeout_s=args.lockstep_timeout,
                        join_timeout_s=args.join_timeout,
                        miss_budget=args.miss_budget,
                    )
                except RunError as exc:
                    print(f"bench run: {name} {strategy}: {exc}", file=sys.stderr)
                    status = 1
                    break
                runs.append(result.as_json())
                (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
                if result.error:
                    print(f"bench run: {name} {strategy}: {result.error}", file=sys.stderr)
                    status = 1
                    break
    finally:
        stop.restore()
        (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    try:
        report = write_report(out, plots=not args.no_plots)
    except (OSError, ValueError, KeyError) as exc:  # the metrics are written already
        print(f"bench run: the report failed: {exc!r}", file=sys.stderr)
        report = out / "report.md"
        status = status or 1
    print(build_markdown(metrics))
    print(f"results: {out}/metrics.json, {report}, logs under {out}/logs")
    if stop:
        print("bench run: interrupted; metrics written for what ran", file=sys.stderr)
        return 130
    return status


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bench",
        description="Bench controller of the HEV AMT shift bench: scenarios, recording, "
        "metrics, reports.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run = sub.add_parser("run", help="run scenarios (the main job)")
    run.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help="scenario (repeatable): sim1, sim2-heavy, sim2-light, bench-accel, "
        "bench-decel, bench (default: bench)",
    )
    run.add_argument(
        "--strategy",
        action="append",
        choices=["none", "pid", "imsr", "all"],
        help="strategy (repeatable, run in the order given; default: all)",
    )
    run.add_argument(
        "--transport",
        choices=["inproc", "udp", "socketcan"],
        default="udp",
        help="inproc: one process; udp: three processes on udp_multicast "
        "(default); socketcan: three processes on --channel (default vcan0)",
    )
    run.add_argument(
        "--channel",
        help="socketcan channel (default vcan0), or the udp multicast group with --attach",
    )
    run.add_argument("--port", type=int, help="udp_multicast port with --attach (default 43113)")
    run.add_argument(
        "--attach",
        action="store_true",
        help="spawn nothing: the TCU and the plant (or a real bench) already run "
        "on the bus; the bench takes part under --clock",
    )
    run.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep")
    run.add_argument("--out", help="output folder (default runs/<timestamp>, and runs/latest)")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario setting (repeatable): mass_kg, grade_deg, actuator_scale, "
        "shift_noise_std_n, seed, torque_demand_nm, timeout_s",
    )
    run.add_argument(
        "--lockstep-timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="seconds of wall time a node may stay silent in lockstep (default 2)",
    )
    run.add_argument(
        "--join-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="seconds for the nodes to start and join the lockstep (default 30)",
    )
    run.add_argument(
        "--miss-budget",
        type=int,
        default=0,
        metavar="N",
        help="realtime: deadline misses (ticks > 0.5 ms late, all nodes) a run "
        "may have and stay valid (default 0)",
    )
    run.add_argument("--no-plots", action="store_true", help="skip the plots")
    run.add_argument(
        "--progress",
        action="store_true",
        help="show the progress bar even when stderr is not a terminal",
    )
    busload = sub.add_parser(
        "busload", help="worst-case bus load from the DBC, measured load from a log"
    )
    busload.add_argument("log", nargs="?", type=Path, help="a log readable by can.LogReader")
    export = sub.add_parser("log-export", help="write a run log as candump .log and .asc")
    export.add_argument("log", type=Path, help="a log readable by can.LogReader (.blf)")
    export.add_argument("--out", type=Path, help="folder (default: beside the log)")
    report = sub.add_parser("report", help="rebuild report.md and plots from a run folder")
    report.add_argument("dir", type=Path)
    report.add_argument("--no-plots", action="store_true")
    # listed here for `bench --help`; main() hands their options to their own parsers
    sub.add_parser(
        "tune",
        help="[pid|eso|all] [--check ...]: evolutionary tuning (differential_evolution, "
        "one budget) of the pid gains and the imsr ESO gains",
    )
    sub.add_parser(
        "identify",
        help="excitation experiment over the bus -> subspace predictor file for imsr "
        "(bench identify --help)",
    )
    return parser


def _delegated(argv: Sequence[str]) -> int | None:
    """``bench identify ...`` and ``bench tune [pid|eso|all] ...`` hand their options to
    their own parsers (argparse's REMAINDER does not take options that start the rest)."""
    if not argv or argv[0] not in ("identify", "tune"):
        return None
    rest = list(argv[1:])
    if argv[0] == "identify":
        from bench import identify

        return identify.main(rest)
    from tcu import tune_imsr, tune_pid

    what = rest.pop(0) if rest and rest[0] in ("pid", "eso", "all") else "all"
    status = 0
    if what in ("pid", "all"):
        status |= tune_pid.main(rest)
    if what in ("eso", "all"):
        status |= tune_imsr.main(rest)
    return status


def main(argv: Sequence[str] | None = None) -> int:
    given = list(sys.argv[1:] if argv is None else argv)
    delegated = _delegated(given)
    if delegated is not None:
        return delegated
    parser = build_parser()
    args = parser.parse_args(given)
    try:
        if args.command == "busload":
            return _cmd_busload(args)
        if args.command is None:
            parser.print_help()
            return 2
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "log-export":
            from bench.export import export_log

            if not args.log.exists():
                print(f"bench log-export: no such log {args.log}", file=sys.stderr)
                return 2
            for path in export_log(args.log, args.out):
                print(path)
            return 0
        if args.command == "report":
            from bench.report import write_report

            if not (args.dir / "metrics.json").exists():
                print(f"bench report: no metrics.json in {args.dir}", file=sys.stderr)
                return 2
            print(write_report(args.dir, plots=not args.no_plots))
            return 0
    except BusLayerError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    print(f"bench {args.command}: not built yet (see the open issues)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
