"""``bench``: the bench controller's command line (docs/design.md section 9)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from bench import scenarios, send
from bench.export import DECODED_FORMATS, DEFAULT_FORMATS, FORMATS, check_formats, export
from bench.files import OutputError, new_run_folder, prepare_folder, write_atomic
from bench.progress import RunProgress
from bench.report import build_markdown, write_report
from bench.run import (
    RunError,
    RunSpec,
    TcuLaunch,
    Transport,
    bus_config,
    choose_endpoint,
    daq_bus_config,
    probe_bus,
    run_one,
)
from bench.sweep import cli as sweep_cli
from bench.tuning import eso, pid
from dbc import busload, database
from dbc.cli_common import Clock
from dbc.errors import BusLayerError
from dbc.runtime import StopFlag, parse_session, session_from_env
from tcu.imsr_params import ShuffleDampingCalibration
from tcu.predictor import parse_scheduled_points
from tcu.strategies.registry import STRATEGY_NAMES

SHUFFLE_DAMPING_DEFAULT = ShuffleDampingCalibration().damping_ratio

#: exit status when every run ran but a verdict is invalid (docs/design.md section 9)
EXIT_INVALID = 3
#: log formats python-can reads (can.LogReader)
LOG_SUFFIXES = (".blf", ".asc", ".log", ".csv", ".trc", ".mf4", ".db")


def _cmd_busload(args: argparse.Namespace) -> int:
    contract = database.load()
    if args.log is not None:
        if not args.log.exists():
            print(f"bench busload: no such log {args.log}", file=sys.stderr)
            return 2
        if args.log.suffix.lower() not in LOG_SUFFIXES:
            print(
                f"bench busload: {args.log} is not a bus log (one of "
                f"{', '.join(LOG_SUFFIXES)}; a run's are under its logs/)",
                file=sys.stderr,
            )
            return 2
    print(busload.format_table(busload.worst_case_load(contract.db)))
    worst = busload.worst_case_by_channel(contract.db)
    if args.log is None:
        print()
        print(busload.format_channels(worst))
        return 0
    loads = busload.measured_loads_from_log(args.log)
    sim_pgns = [contract.message(name).pgn for name in busload.SIM_MESSAGES]
    bare = busload.measured_loads_from_log(args.log, exclude_pgns=sim_pgns)
    for channel, measured in loads.items():
        print()
        if len(loads) > 1:
            print(f"channel {channel} ({'control' if channel == 0 else 'DAQ'})")
        print(busload.format_table(measured=measured, db=contract.db))
    print()
    print(busload.format_channels(worst, loads, bare))
    return 0


def _strategies(chosen: list[str] | None) -> list[str]:
    """The ``--strategy`` flags in the order given, each once; ``all`` is every one."""
    wanted = list(STRATEGY_NAMES) if not chosen or "all" in chosen else chosen
    return list(dict.fromkeys(wanted))


def _run_specs(args: argparse.Namespace, out: Path) -> list[RunSpec]:
    """Every run of ``bench run``, checked before anything starts or is written; all
    on one bus endpoint (chosen once, so outside tools can follow the whole job).

    :raises ValueError, RunError: one line naming what is wrong.
    """
    overrides = scenarios.parse_sets(args.set)  # typed, against the keys' ranges
    scheduled = parse_scheduled_points(args.gear_scheduled)
    if "imsr" not in _strategies(args.strategy):
        # the imsr-only options would be dropped without a word on these runs
        given = [flag for flag, value in (("--predictor", args.predictor),
                                          ("--gear-scheduled", args.gear_scheduled),
                                          ("--shuffle-damping", args.shuffle_damping))
                 if value is not None]
        if given:
            raise ValueError(f"{', '.join(given)} is for the imsr strategy, "
                             f"and no --strategy imsr (or all) is chosen")
    chosen = _scenarios(args.scenarios or [("name", "bench")])
    transport = Transport(args.transport)
    channel, port = choose_endpoint(transport, args.channel, args.port, args.attach)
    contract = database.load()
    if args.session is not None:
        session: int | None = parse_session(args.session, contract)
    else:
        session = session_from_env(contract)
    specs = [
        RunSpec(
            scenario_name=name,
            # a scenario is a state machine: one of its own for each run
            scenario=scenarios.build(spec, overrides),
            tcu=TcuLaunch(strategy, predictor=args.predictor if strategy == "imsr" else None,
                          gear_scheduled=scheduled if strategy == "imsr" else (),
                          shuffle_damping=args.shuffle_damping if strategy == "imsr" else None),
            out_dir=out,
            transport=transport,
            clock=Clock(args.clock),
            channel=channel,
            port=port,
            attach=args.attach,
            overrides=overrides,
            lockstep_timeout_s=args.lockstep_timeout,
            join_timeout_s=args.join_timeout,
            miss_budget=args.miss_budget,
            session=session,
            daq_channel=args.daq_channel,
            daq_port=args.daq_port,
        )
        for name, spec in chosen.items()
        for strategy in _strategies(args.strategy)
    ]
    daq_bus_config(specs[0])  # the same bus as the control bus, or its port: refused here
    return specs


def _scenarios(refs: list[tuple[str, str]]) -> dict[str, scenarios.ScenarioSpec]:
    """The ``--scenario NAME`` (composites expanded) and ``--scenario-file F`` of a
    ``bench run``, by the name their logs take, in the order given, each once.

    :raises ValueError: an unknown name, a broken file, two different scenarios of one
        name (their logs would overwrite each other).
    """
    out: dict[str, scenarios.ScenarioSpec] = {}
    for kind, ref in refs:
        if kind == "name":
            specs = [scenarios.SCENARIOS[name] for name in scenarios.expand([ref])]
        else:
            specs = [scenarios.load(Path(ref))]
        for spec in specs:
            same = out.get(spec.name)
            if same is not None and (same.sha256, same.values) != (spec.sha256, spec.values):
                raise ValueError(
                    f"two scenarios are named {spec.name} ({same.source} and {spec.source}); "
                    "give one file another name (its name key or its file name)"
                )
            out.setdefault(spec.name, spec)
    return out


def _output_folder(out: str | None) -> Path:
    """``--out``, or a new ``runs/<timestamp>`` (``runs/latest`` points at it).

    :raises OutputError: the folder cannot be made or written to.
    """
    if out is not None:
        return prepare_folder(Path(out))
    folder = new_run_folder(Path("runs"), time.strftime("%Y%m%d-%H%M%S"))
    latest = folder.parent / "latest"
    try:
        tmp = folder.parent / f".latest.{folder.name}"
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(folder.name)
        tmp.replace(latest)  # atomic: a reader sees the old or the new run, never none
    except OSError as exc:
        raise OutputError(f"cannot point {latest} at {folder.name}: {exc.strerror}") from None
    return folder


def _cmd_run(args: argparse.Namespace) -> int:
    """The main job: scenarios x strategies, logs, metrics.json, report."""
    try:
        specs = _run_specs(args, Path(args.out or "runs"))
    except (ValueError, RunError) as exc:  # ScenarioError is a ValueError
        print(f"bench run: {exc}", file=sys.stderr)
        return 2
    if specs[0].transport is not Transport.INPROC:
        try:
            probe_bus(specs[0])
        except BusLayerError as exc:
            print(f"bench run: {exc}", file=sys.stderr)
            return 1
        daq = daq_bus_config(specs[0])
        daq_text = f", DAQ channel {daq.describe()}" if daq is not None else ""
        print(f"bench run: bus {bus_config(specs[0]).describe()}{daq_text}", file=sys.stderr)
    try:
        out = _output_folder(args.out)
    except OutputError as exc:
        print(f"bench run: {exc}", file=sys.stderr)
        return 1
    specs = [dataclasses.replace(spec, out_dir=out) for spec in specs]
    stop = StopFlag().install()
    metrics: dict[str, object] = {"version": 1, "runs": []}
    runs: list[dict[str, object]] = metrics["runs"]  # type: ignore[assignment]
    status = 0
    show_progress = sys.stderr.isatty() or args.progress
    try:
        # one bar per run, in simulated seconds (bench.progress)
        for index, spec in enumerate(specs, 1):
            if stop:
                break
            label = f"{index}/{len(specs)} {spec.scenario_name} {spec.tcu.label}"
            expected = spec.scenario.expected_s()
            try:
                with RunProgress(label, expected, show_progress, sys.stderr) as bar:
                    result = run_one(spec, stop=stop, on_tick=bar.hook)
                    if not stop:
                        bar.finish(result.sim_time_s)
            except RunError as exc:
                print(f"bench run: {spec.label}: {exc}", file=sys.stderr)
                status = 1
                break
            runs.append(result.as_json())
            write_atomic(out / "metrics.json", json.dumps(metrics, indent=1))
            if result.error:
                print(f"bench run: {spec.label}: {result.error}", file=sys.stderr)
                # what else the nodes saw may name the cause (a forged abort is an
                # address conflict at the master)
                others = [r for r in result.invalid_reasons if not r.startswith("error: ")]
                if others:
                    print(f"bench run: {spec.label} also: {'; '.join(others)}", file=sys.stderr)
                status = 1
                break
            if not result.valid and not stop:
                reasons = "; ".join(result.invalid_reasons)
                print(f"bench run: {spec.label} invalid: {reasons}", file=sys.stderr)
                status = status or EXIT_INVALID
    except OutputError as exc:
        print(f"bench run: {exc}", file=sys.stderr)
        return 1
    finally:
        stop.restore()
    if not runs:  # nothing ran: what the folder held before stays as it was
        return 130 if stop else status
    try:
        write_atomic(out / "metrics.json", json.dumps(metrics, indent=1))
        report = write_report(out, plots=not args.no_plots)
    except OutputError as exc:
        print(f"bench run: {exc}", file=sys.stderr)
        return 1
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
        dest="scenarios",
        type=lambda name: ("name", name),
        metavar="NAME",
        help=f"scenario (repeatable): {', '.join([*scenarios.SCENARIOS, *scenarios.COMPOSITES])}"
        " (default: bench)",
    )
    run.add_argument(
        "--scenario-file",
        action="append",
        dest="scenarios",
        type=lambda path: ("file", path),
        metavar="FILE",
        help="a scenario as a TOML file (repeatable, mixed with --scenario in the order "
        "given; the shipped ones are in bench/scenario_data/, docs/design.md section 7)",
    )
    run.add_argument(
        "--strategy",
        action="append",
        choices=[*STRATEGY_NAMES, "all"],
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
        help="the bus: the udp multicast group (default: a private group per bench run, "
        "printed at start; with --attach python-can's 239.74.163.2) or the SocketCAN "
        "channel (default vcan0)",
    )
    run.add_argument(
        "--port",
        type=int,
        help="udp_multicast port (default: a free one per bench run; with --attach 43113)",
    )
    run.add_argument(
        "--daq-channel",
        metavar="CH",
        help="put the plant's DAQ stream on a second bus of the same transport (a udp "
        "multicast group, or e.g. vcan1 beside vcan0), recorded into the run's log as "
        "channel 1 (BLF channel 2); lockstep stays on the control bus (default: one bus)",
    )
    run.add_argument(
        "--daq-port",
        type=int,
        metavar="P",
        help="udp_multicast port of the DAQ channel (default: the control port + 1)",
    )
    run.add_argument(
        "--attach",
        action="store_true",
        help="spawn nothing: the TCU and the plant (or a real bench) already run "
        "on the bus; the bench takes part under --clock (lockstep: give --session)",
    )
    run.add_argument(
        "--session",
        metavar="N",
        help="lockstep session of the runs' SIM frames, 1..65535 (default $HEVAMT_SESSION, "
        "else a random one per run, given to the nodes the bench starts); with --attach, "
        "the one the nodes were started with (tcu/plant-node --session N or HEVAMT_SESSION)",
    )
    run.add_argument(
        "--clock",
        choices=[c.value for c in Clock],
        default=Clock.LOCKSTEP.value,
        help="lockstep: the plant is the time master, deterministic (default); realtime: "
        "every node on the wall clock (HIL), deadline misses counted",
    )
    run.add_argument("--out", help="output folder (default runs/<timestamp>, and runs/latest)")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario setting (repeatable), any key of a scenario file: "
        f"{', '.join(scenarios.scenario_file.namespace())} (each scenario's schedule has "
        "its own: a key one of them lacks is refused)",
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
    run.add_argument(
        "--predictor",
        metavar="FILE",
        help="imsr's subspace predictor file (default: the shipped "
        "tcu/data/spc_predictor.npz; make one with bench identify --out FILE)",
    )
    run.add_argument(
        "--gear-scheduled",
        nargs="?",
        const="slip,locked",
        default=None,
        metavar="POINTS",
        help="imsr: the torque MPC uses the predictors of the gear the driveline is in for "
        "these operating points (default slip,locked; tcu --gear-scheduled); without the "
        "option: 5th gear's in every gear (docs/imsr.md)",
    )
    run.add_argument(
        "--shuffle-damping",
        type=float,
        default=None,
        metavar="ZETA",
        help="imsr: the damping ratio the EM adds to the driveline shuffle in unload and "
        f"recovery (tcu --shuffle-damping; default {SHUFFLE_DAMPING_DEFAULT:g}; 0: off; "
        "docs/imsr.md)",
    )
    run.add_argument("--no-plots", action="store_true", help="skip the plots")
    run.add_argument(
        "--progress",
        action="store_true",
        help="show the progress bar even when stderr is not a terminal",
    )
    run.set_defaults(handler=_cmd_run)
    busload = sub.add_parser(
        "busload", help="worst-case bus load from the DBC, measured load from a log"
    )
    busload.add_argument("log", nargs="?", type=Path, help="a log readable by can.LogReader")
    busload.set_defaults(handler=_cmd_busload)
    export = sub.add_parser(
        "log-export",
        help="write a run log as candump .log and .asc; --mf4: ASAM MDF 4 bus logging; "
        "--decoded: decoded signals as CSV and MF4",
    )
    export.add_argument("log", type=Path, help="a log readable by can.LogReader (.blf)")
    export.add_argument("--out", type=Path, help="folder (default: beside the log)")
    export.add_argument(
        "--mf4", action="store_true", help="also <log>.mf4, ASAM MDF 4 bus logging (asammdf)"
    )
    export.add_argument(
        "--decoded",
        action="store_true",
        help="also the decoded signals: <log>_decoded/<MESSAGE>.csv (t_s and every "
        "signal in physical units) and <log>_decoded.mf4 (a channel group per message)",
    )
    export.add_argument(
        "--format",
        action="append",
        metavar="FMT",
        help=f"only these formats (repeatable; {', '.join(FORMATS)})",
    )
    export.set_defaults(handler=_cmd_log_export)
    report = sub.add_parser("report", help="rebuild report.md and plots from a run folder")
    report.add_argument("dir", type=Path)
    report.add_argument("--no-plots", action="store_true")
    report.set_defaults(handler=_cmd_report)
    # these two hand every option to their own parsers (their --help lists them)
    tune = sub.add_parser(
        "tune",
        add_help=False,
        help="[pid|eso|all] [--check ...]: evolutionary tuning (differential_evolution, "
        "one budget) of the pid gains and the imsr ESO gains",
    )
    tune.set_defaults(delegate=_cmd_tune)
    ident = sub.add_parser(
        "identify",
        add_help=False,
        help="excitation experiment over the bus -> subspace predictor file for imsr "
        "(bench identify --help)",
    )
    ident.set_defaults(delegate=_identify_main)
    send.add_parsers(sub)  # bench send, bench shift GEAR (bench/send.py)
    sweep_cli.add_parser(sub)  # bench sweep (bench/sweep/cli.py)
    return parser


def _identify_main(argv: Sequence[str] | None = None) -> int:
    # imported when asked for: identification's fitting (scipy.optimize) is not every
    # command's start-up
    from bench import identify

    return identify.main(argv)


def _cmd_log_export(args: argparse.Namespace) -> int:
    if not args.log.exists():
        print(f"bench log-export: no such log {args.log}", file=sys.stderr)
        return 2
    formats = list(args.format or DEFAULT_FORMATS)
    if args.mf4:
        formats.append("mf4")
    if args.decoded:
        formats += DECODED_FORMATS
    try:
        formats = list(check_formats(formats))
    except ValueError as exc:  # checked before anything is written
        print(f"bench log-export: {exc}", file=sys.stderr)
        return 2
    try:
        paths = export(args.log, args.out, formats)
    except (OSError, ImportError) as exc:
        print(f"bench log-export: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    if not (args.dir / "metrics.json").exists():
        print(f"bench report: no metrics.json in {args.dir}", file=sys.stderr)
        return 2
    print(write_report(args.dir, plots=not args.no_plots))
    return 0


def _cmd_tune(rest: list[str]) -> int:
    """``bench tune [pid|eso|all] ...``: the pid tuner, the ESO tuner, or both."""
    what = rest.pop(0) if rest and rest[0] in ("pid", "eso", "all") else "all"
    status = 0
    if what in ("pid", "all"):
        status |= pid.main(rest)
    if what in ("eso", "all"):
        status |= eso.main(rest)
    return status


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(list(sys.argv[1:] if argv is None else argv))
    delegate: Callable[[list[str]], int] | None = getattr(args, "delegate", None)
    handler: Callable[[argparse.Namespace], int] | None = getattr(args, "handler", None)
    if delegate is None and rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    if delegate is None and handler is None:
        parser.print_help()
        return 2
    try:
        if delegate is not None:
            return delegate(rest)
        assert handler is not None
        return handler(args)
    except BusLayerError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # bench run handles SIGINT itself; the others end here
        print(f"bench {args.command}: interrupted; what had finished is kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
