"""``bench sweep``: a campaign of runs over grids and Monte Carlo samples, in parallel.

Checked before anything starts (one line, exit 2): the plan (:mod:`bench.sweep.plan`),
the campaign file, ``--workers``, ``--scheduler``, and the output folder (a folder that
holds a sweep is continued only with ``--resume``, and only by the same plan). Exit
status: 0 every row ran and is valid; 3 a row is invalid or failed (each is in
``shifts.csv`` and ``report.md`` with its reason and command); 1 an executor that
cannot start or an output that cannot be written; 130 on SIGINT or SIGTERM (what
finished is written: ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import re
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

from tqdm import tqdm

from bench import provenance, scenarios
from bench.files import OutputError, new_run_folder, prepare_folder
from bench.sweep import campaign as campaign_file
from bench.sweep import outputs
from bench.sweep.executors import ExecutorError, make_executor
from bench.sweep.outputs import Line, ShiftsFile
from bench.sweep.plan import (
    Plan,
    PlanError,
    expected_shift_counts,
    is_file_ref,
    parse_grid,
    parse_vary,
)
from bench.sweep.runner import RowOutcome
from tcu.strategies.registry import STRATEGY_NAMES

EXIT_INVALID = 3
BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n}/{total} shifts [{elapsed}<{remaining}, " \
    "{rate_fmt}{postfix}]"
_ADDRESS = re.compile(r"^([a-z][a-z0-9+]*://)?[^\s/:]+:\d{1,5}$")


def add_parser(sub: Any) -> None:
    """The ``sweep`` subcommand of ``bench``."""
    p = sub.add_parser(
        "sweep",
        help="runs over grids and Monte Carlo samples of settings, every strategy, in "
        "parallel (local pool or Dask): shifts.csv, summary.json, report.md",
        description="Run every scenario and strategy over every condition of a grid "
        "(--grid) and/or N seeded Monte Carlo samples (--samples N --vary KEY=LO:HI), in "
        "process, on a local process pool or a Dask cluster.",
    )
    p.add_argument("--campaign", metavar="FILE",
                   help="a campaign file (TOML), or a shipped one by name (robustness); "
                   "flags given as well override its keys")
    p.add_argument("--scenario", action="append", metavar="NAME",
                   help="scenario (repeatable): "
                   f"{', '.join([*scenarios.SCENARIOS, *scenarios.COMPOSITES])}")
    p.add_argument("--scenario-file", action="append", metavar="FILE",
                   help="a scenario file (TOML, as bench run --scenario-file; repeatable)")
    p.add_argument("--strategy", action="append", choices=[*STRATEGY_NAMES, "all"],
                   help="strategy (repeatable; default: all)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting every row has (repeatable)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="run every value (repeatable: every combination)")
    p.add_argument("--samples", metavar="N",
                   help="N Monte Carlo samples of the --vary ranges")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=LO:HI",
                   help="uniform over [LO, HI] per sample (repeatable)")
    p.add_argument("--seed", metavar="N",
                   help="seed of the samples (default 0; the plant's noise seed is the "
                   "setting seed: --vary seed=0:99999)")
    p.add_argument("--workers", metavar="N",
                   help="local processes (default: the CPU count; 1: in this process); "
                   "with --scheduler local, the LocalCluster's")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a Dask scheduler (tcp://HOST:8786), or 'local' for a LocalCluster "
                   "of --workers processes (needs the [cluster] extra)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/sweep-<timestamp>)")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out: skip the rows its shifts.csv has")
    p.add_argument("--no-plots", action="store_true", help="report.md without plots")
    p.add_argument("--progress", action="store_true",
                   help="show the progress bar even when stderr is not a terminal")
    p.set_defaults(handler=main)


def _whole(flag: str, text: str | None) -> int | None:
    """A whole-number flag (parsed here, so a bad one is one line like the rest)."""
    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        raise PlanError(f"{flag} {text}: not a whole number") from None


def build_plan(args: argparse.Namespace) -> Plan:
    """The plan of the flags and the campaign file (flags override the file's keys).

    :raises PlanError: one line.
    """
    args.samples = _whole("--samples", args.samples)
    args.seed = _whole("--seed", args.seed)
    args.workers = _whole("--workers", args.workers)
    camp = campaign_file.load(args.campaign) if args.campaign else None
    try:
        # every key of a scenario file (one namespace, bench.scenario_file); whether a
        # row's scenario has the key is checked when the plan builds each row
        fixed_flags = scenarios.parse_sets(args.set)
    except ValueError as exc:
        raise PlanError(str(exc)) from None
    given = [*(args.scenario or []), *(args.scenario_file or [])]
    names = given or (list(camp.scenarios) if camp else [])
    try:  # built-in names with composites expanded; files as given
        expanded: list[str] = []
        for name in names:
            parts = [name] if is_file_ref(name) else scenarios.expand([name])
            expanded += [part for part in parts if part not in expanded]
    except ValueError as exc:
        raise PlanError(str(exc)) from None
    chosen = args.strategy or (list(camp.strategies) if camp and camp.strategies else ["all"])
    strategies = list(STRATEGY_NAMES) if "all" in chosen else list(dict.fromkeys(chosen))
    fixed = {**(camp.fixed if camp else {}), **fixed_flags}
    grid = {**(camp.grid if camp else {}), **dict(parse_grid(args.grid))}
    vary = {**(camp.vary if camp else {}), **dict(parse_vary(args.vary))}
    samples = args.samples if args.samples is not None else (camp.samples if camp else None)
    seed = args.seed if args.seed is not None else (camp.seed if camp else None)
    if samples is not None and samples < 1:
        raise PlanError(f"--samples {samples}: must be >= 1")
    if seed is not None and not 0 <= seed < 2**63:
        raise PlanError(f"--seed {seed}: must be 0 or more")
    return Plan(
        scenarios=tuple(expanded),
        strategies=tuple(strategies),
        fixed=tuple(fixed.items()),
        grid=tuple(grid.items()),
        vary=tuple(vary.items()),
        samples=samples or 0,
        seed=seed or 0,
    )


def _check_executor(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:
        raise PlanError(f"--workers {args.workers}: must be >= 1")
    if args.scheduler is None:
        return
    if args.scheduler != "local" and not _ADDRESS.match(args.scheduler):
        raise PlanError(f"--scheduler {args.scheduler}: not an address (tcp://HOST:8786) "
                        "or 'local'")
    if args.scheduler != "local" and args.workers is not None:
        raise PlanError("--workers is the cluster's with --scheduler ADDRESS (start "
                        "`dask worker` processes there); it sizes --scheduler local only")
    if importlib.util.find_spec("distributed") is None:
        raise PlanError("--scheduler needs Dask: pip install 'hev-amt-bench[cluster]'")


def _folder(args: argparse.Namespace, plan: Plan) -> tuple[Path, list[Line]]:
    """The output folder and the lines a resumed sweep keeps.

    :raises PlanError: a bad --out/--resume (exit 2); OutputError: not writable.
    """
    if args.resume and args.out is None:
        raise PlanError("--resume needs --out DIR (the sweep to continue)")
    if args.out is None:
        return new_run_folder(Path("runs"), time.strftime("sweep-%Y%m%d-%H%M%S")), []
    out = Path(args.out)
    csv_path = out / outputs.SHIFTS_CSV
    if not args.resume:
        if csv_path.exists():
            raise PlanError(f"--out {out} holds a sweep: --resume to continue it, or "
                            "another --out")
        return prepare_folder(out), []
    recorded = outputs.read_plan(out) if out.is_dir() else None
    if recorded is None or not csv_path.exists():
        return prepare_folder(out), []  # nothing to continue: a new sweep there
    if recorded != json.loads(json.dumps(plan.as_json())):
        changed = [k for k in plan.as_json() if recorded.get(k) != json.loads(
            json.dumps(plan.as_json()[k]))]
        raise PlanError(f"--resume: {out} holds another plan ({', '.join(changed)} "
                        "differ); give the same flags or another --out")
    try:
        kept = outputs.read_lines(csv_path, outputs.columns(plan))
    except (OSError, ValueError) as exc:
        raise PlanError(f"--resume: {exc}") from None
    return prepare_folder(out), kept


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _checked_version(outcome: RowOutcome, version: str) -> RowOutcome:
    """A row a worker ran on other code than this sweep's is invalid, with the reason."""
    if not outcome.code_version or outcome.code_version == version:
        return outcome
    reason = f"ran on code {outcome.code_version}, the sweep's is {version}"
    return dataclasses.replace(
        outcome, valid=False, invalid_reasons=(*outcome.invalid_reasons, reason)
    )


def main(args: argparse.Namespace) -> int:
    """``bench sweep`` (see the module docstring for the exit status)."""
    try:
        plan = build_plan(args)
        _check_executor(args)
        out, kept = _folder(args, plan)
    except PlanError as exc:
        print(f"bench sweep: {exc}", file=sys.stderr)
        return 2
    except OutputError as exc:
        print(f"bench sweep: {exc}", file=sys.stderr)
        return 1
    command = plan.command()
    names = outputs.columns(plan)
    done = {x["run_id"] for x in kept}
    todo = [row for row in plan.rows if row.run_id not in done]
    expected = expected_shift_counts(plan)
    kept = outputs.in_plan_order(kept, plan.rows)
    shifts_file = ShiftsFile(out / outputs.SHIFTS_CSV, names)
    try:
        outputs.write_plan(out, plan)
        shifts_file.start(kept)
    except OutputError as exc:
        print(f"bench sweep: {exc}", file=sys.stderr)
        return 1
    try:
        executor = make_executor(args.workers, args.scheduler)
    except ExecutorError as exc:
        print(f"bench sweep: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("bench sweep: interrupted before the first row", file=sys.stderr)
        return 130
    where = f"{executor.name}, {executor.workers} worker{'s' if executor.workers != 1 else ''}"
    print(f"bench sweep: {len(plan.rows)} rows ({len(todo)} to run, {len(done)} kept), "
          f"{where}, out {out}", file=sys.stderr)
    lines: list[Line] = list(kept)
    version = provenance.code_version()
    interrupted = False
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    show = sys.stderr.isatty() or args.progress
    bar = tqdm(total=len(kept) + sum(expected[r.scenario] for r in todo), initial=len(kept),
               desc="sweep", unit="shift", file=sys.stderr, disable=not show,
               bar_format=BAR_FORMAT)
    invalid = sum(1 for x in {x["run_id"]: x for x in kept}.values() if x["valid"] != "true")
    try:
        with executor:
            for result in executor.results(todo):
                outcome = _checked_version(result, version)
                new = outputs.lines_of(outcome, plan)
                shifts_file.append(new)
                lines.extend(new)
                invalid += not outcome.valid
                made = len(outcome.shifts) or 1  # a row without shifts is one line
                bar.total += made - expected[outcome.row.scenario]
                bar.set_postfix_str(f"{invalid} invalid rows", refresh=False)
                bar.update(made)
    except KeyboardInterrupt:
        interrupted = True
    except OutputError as exc:
        bar.close()
        print(f"bench sweep: {exc}", file=sys.stderr)
        return 1
    finally:
        bar.close()
        signal.signal(signal.SIGTERM, previous)
    lines = outputs.in_plan_order(lines, plan.rows)
    extra: dict[str, object] = {
        "executor": where,
        "code_version": version,
        "interrupted": interrupted,
        "command": command,
    }
    data = outputs.summary(plan, lines, extra)
    try:
        shifts_file.finish(lines)
        outputs.write_summary(out, data)
        # matplotlib (the report's plots) only once there are rows to plot
        from bench.sweep.report import write_report

        report = write_report(out, plan, data, lines, command, plots=not args.no_plots)
    except OutputError as exc:
        print(f"bench sweep: {exc}", file=sys.stderr)
        return 1
    for strategy, fig in data["strategies"].items():  # type: ignore[attr-defined]
        jerk = fig["abs_max_jerk"]
        print(f"{strategy}: {fig['count']} shifts, completed {fig['completed_share']}, "
              f"under 10 m/s^3 {fig['jerk_under_10_share']}, |max jerk| p50 {jerk['p50']} "
              f"p95 {jerk['p95']} max {jerk['max']}, invalid runs {fig['invalid_runs']}")
    print(f"results: {out / outputs.SHIFTS_CSV}, {out / outputs.SUMMARY_JSON}, {report}")
    if interrupted:
        print(f"bench sweep: interrupted; {len({x['run_id'] for x in lines})} of "
              f"{len(plan.rows)} rows written (--resume continues)", file=sys.stderr)
        return 130
    if invalid:
        print(f"bench sweep: {invalid} rows invalid or failed (shifts.csv, report.md)",
              file=sys.stderr)
        return EXIT_INVALID
    return 0
