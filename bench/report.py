"""``DIR/report.md`` and ``DIR/plots/*.png`` from a run folder's metrics and logs.

Tables are shaped like the paper's: Table 3 (sim1, three strategies), the
condition-2 figures (sim2-*), Tables 4-6 (bench-accel, per shift) and the
deceleration table, each with the paper's values beside ours, and the
improvement ratios next to the paper's. ``bench report DIR`` rebuilds all of
it from ``DIR/metrics.json`` and ``DIR/logs``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from bench import paper
from bench.metrics import JERK_PHASES, SETTLE, SETTLE_WINDOW_MS

Run = Mapping[str, Any]

#: the windows the figures come from (bench.metrics): the shift and its settling, or the
#: shift only
WHOLE_WINDOW = f"t0..t4+{SETTLE_WINDOW_MS} ms"
SHIFT_WINDOW = "t0..t4"
#: row labels: the paper's, with the window of each jerk and friction figure
ROW_LABELS = {
    **paper.ROW_LABELS,
    "max_jerk": f"Maximum jerk, {WHOLE_WINDOW} (m/s^3)",
    "max_jerk_shift": f"Maximum jerk, {SHIFT_WINDOW} only (m/s^3)",
    "friction_work_j": f"Friction work, {WHOLE_WINDOW} (J)",
    "friction_work_shift_j": f"Friction work, {SHIFT_WINDOW} only (J)",
}
#: the paper's rows with ours of the shift window after each jerk figure
JERK_ROWS = (*paper.ROWS, "max_jerk_shift")
FRICTION_ROWS = ("friction_work_j", "friction_work_shift_j")
WINDOWS_NOTE = (
    f"Windows: maximum jerk and friction work are taken over {WHOLE_WINDOW} (the shift and "
    f"its settling, cut at the next shift's t0 or the end of the log), the 'only' rows "
    f"over {SHIFT_WINDOW}. A shift that did not complete has no t4: its shift window ends, "
    "and its settle window starts, where the TCU was back to idle (or the log ended). The "
    f"paper's figures stand beside the {WHOLE_WINDOW} rows."
)


def _fmt(value: object, digits: int = 0) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        if isinstance(value, float) and math.isnan(value):
            return "-"
        return f"{value:.{digits}f}" if digits or isinstance(value, float) else str(value)
    return str(value)


def _digits(row: str) -> int:
    return 2 if row in ("max_jerk", "max_jerk_shift", *FRICTION_ROWS) else 0


def _find(runs: Iterable[Run], scenario: str, strategy: str) -> Run | None:
    for run in runs:
        if run["scenario"] == scenario and run["strategy"] == strategy:
            return run
    return None


def _single_shift(run: Run | None) -> Mapping[str, Any] | None:
    if run is None or not run["shifts"]:
        return None
    shifts = run["shifts"]
    return shifts[0] if len(shifts) == 1 else max(shifts, key=lambda s: s["total_ms"] or 0)


def _markdown(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def table3(runs: Sequence[Run]) -> list[str]:
    """sim1, the three strategies, ours beside Table 3."""
    rows = []
    strategies = [s for s in paper.STRATEGIES if _find(runs, "sim1", s) is not None]
    for row in (*JERK_ROWS, "engage_ms", *FRICTION_ROWS):
        cells = [ROW_LABELS[row]]
        for strategy in strategies:
            shift = _single_shift(_find(runs, "sim1", strategy))
            ours = shift.get(row) if shift else None
            theirs = paper.TABLE3[strategy].get(row)
            cells.append(f"{_fmt(ours, _digits(row))} ({_fmt(theirs, _digits(row))})")
        rows.append(cells)
    header = ["sim1: 4->5, engine start (ours (paper))", *strategies]
    return _markdown(header, rows)


def jerk_phase_table(runs: Sequence[Run], scenario: str = "sim1") -> list[str]:
    """Where the maximum jerk comes from: the largest |jerk| of each phase per strategy
    (the paper gives only the shift's maximum)."""
    strategies = [s for s in paper.STRATEGIES if _find(runs, scenario, s) is not None]
    shifts = {s: _single_shift(_find(runs, scenario, s)) for s in strategies}
    by_phase = {s: (sh or {}).get("max_jerk_by_phase") or {} for s, sh in shifts.items()}
    if not any(by_phase.values()):
        return []
    windows = [(name, f"{start}..{stop}") for name, start, stop in JERK_PHASES]
    windows.append((SETTLE, f"t4..t4+{SETTLE_WINDOW_MS} ms"))
    rows = [
        [f"{name} ({span})", *(_fmt(by_phase[s].get(name), 2) for s in strategies)]
        for name, span in windows
    ]
    return _markdown([f"{scenario}: max jerk by phase (m/s^3)", *strategies], rows)


def sim2_table(runs: Sequence[Run]) -> list[str]:
    rows = []
    for scenario in ("sim2-heavy", "sim2-light"):
        for strategy in paper.STRATEGIES:
            shift = _single_shift(_find(runs, scenario, strategy))
            if shift is None:
                continue
            ref = paper.SIM2[scenario] if strategy == "imsr" else {}
            rows.append(
                [
                    scenario,
                    strategy,
                    f"{_fmt(shift.get('total_ms'))} ({_fmt(ref.get('total_ms'))})",
                    f"{_fmt(shift.get('t2_t3_ms'))} ({_fmt(ref.get('t2_t3_ms'))})",
                    f"{_fmt(shift.get('max_jerk'), 2)} ({_fmt(ref.get('max_jerk'), 2)})",
                    _fmt(shift.get("max_jerk_shift"), 2),
                    _fmt(shift.get("friction_work_j"), 1),
                ]
            )
    header = [
        "scenario",
        "strategy",
        "total ms (paper)",
        "sync t2~t3 ms (paper)",
        f"max jerk {WHOLE_WINDOW} m/s^3 (paper)",
        f"max jerk {SHIFT_WINDOW} m/s^3",
        f"friction work {WHOLE_WINDOW} J",
    ]
    return _markdown(header, rows) if rows else []


def sim3_table(runs: Sequence[Run]) -> list[str]:
    """Condition 3: angle tracking of the pickup per strategy (Fig. 16/17 figures)."""
    rows = []
    for scenario in ("sim3-param", "sim3-noise"):
        for strategy in paper.STRATEGIES:
            run = _find(runs, scenario, strategy)
            if run is None or not run.get("actuator"):
                continue
            a = run["actuator"]
            shift = _single_shift(run)
            rows.append(
                [
                    scenario,
                    strategy,
                    _fmt(a["rmse_rad"], 3),
                    _fmt(a["max_abs_error_rad"], 3),
                    _fmt(a["overshoot_rad"], 3),
                    _fmt(shift.get("t1_t2_ms") if shift else None),
                ]
            )
    header = [
        "scenario",
        "strategy",
        "angle RMSE rad",
        "max abs error rad",
        "overshoot rad",
        "pickup t1~t2 ms",
    ]
    return _markdown(header, rows) if rows else []


def sweep_table(
    runs: Sequence[Run],
    scenario: str,
    strategy: str,
    reference: Mapping[str, Mapping[str, float]] | None,
) -> list[str]:
    """Per-shift table of a gear sweep (Tables 4-6 shape)."""
    run = _find(runs, scenario, strategy)
    if run is None:
        return []
    shifts = list(run["shifts"])
    header = ["item", *[f"{s['from']}->{s['to']}" for s in shifts]]
    rows = []
    for row in (*JERK_ROWS, *FRICTION_ROWS):
        cells = [ROW_LABELS[row]]
        for s in shifts:
            key = f"{min(s['from'], s['to'])}-{max(s['from'], s['to'])}"
            theirs = reference.get(key, {}).get(row) if reference else None
            ours = _fmt(s.get(row), _digits(row))
            cells.append(f"{ours} ({_fmt(theirs, _digits(row))})" if reference else ours)
        rows.append(cells)
    rows.append(
        [
            "completed",
            *[_fmt(s["completed"]) if s["completed"] else f"no: {s['abort']}" for s in shifts],
        ]
    )
    return _markdown(header, rows)


def _improvement(ours_new: float | None, ours_old: float | None) -> float | None:
    if ours_new is None or ours_old is None or ours_old == 0:
        return None
    return 100.0 * (abs(ours_old) - abs(ours_new)) / abs(ours_old)


def ratios(runs: Sequence[Run]) -> list[str]:
    """Improvement ratios beside the paper's."""
    s = {k: _single_shift(_find(runs, "sim1", k)) for k in paper.STRATEGIES}

    def get(strategy: str, row: str) -> float | None:
        shift = s[strategy]
        return None if shift is None else shift.get(row)

    def mean_work(strategy: str) -> float | None:
        run = _find(runs, "bench-accel", strategy)
        if run is None or not run["shifts"]:
            return None
        works = [x["friction_work_j"] for x in run["shifts"]]
        return sum(works) / len(works)

    rows = [
        (
            f"sim1 max jerk ({WHOLE_WINDOW}), imsr vs none",
            _improvement(get("imsr", "max_jerk"), get("none", "max_jerk")),
            paper.RATIOS["jerk_imsr_vs_none_pct"],
        ),
        (
            f"sim1 max jerk ({WHOLE_WINDOW}), pid vs none",
            _improvement(get("pid", "max_jerk"), get("none", "max_jerk")),
            paper.RATIOS["jerk_pid_vs_none_pct"],
        ),
        (
            "sim1 total time, imsr vs none",
            _improvement(get("imsr", "total_ms"), get("none", "total_ms")),
            paper.RATIOS["total_imsr_vs_none_pct"],
        ),
        (
            "sim1 total time, imsr vs pid",
            _improvement(get("imsr", "total_ms"), get("pid", "total_ms")),
            paper.RATIOS["total_imsr_vs_pid_pct"],
        ),
        (
            f"bench-accel mean friction work ({WHOLE_WINDOW}), imsr vs none",
            _improvement(mean_work("imsr"), mean_work("none")),
            paper.RATIOS["friction_work_imsr_reduction_pct"],
        ),
        (
            f"bench-accel mean friction work ({WHOLE_WINDOW}), imsr vs pid",
            _improvement(mean_work("imsr"), mean_work("pid")),
            paper.RATIOS["friction_work_imsr_reduction_pct"],
        ),
    ]
    return _markdown(
        ["reduction", "ours %", "paper %"],
        [(label, _fmt(ours, 1), _fmt(theirs, 1)) for label, ours, theirs in rows],
    )


def runs_table(runs: Sequence[Run]) -> list[str]:
    rows = [
        [
            r["scenario"],
            r["strategy"],
            r["transport"],
            r["clock"],
            _fmt(r["sim_time_s"], 2),
            _fmt(r["wall_time_s"], 2),
            _fmt(r["rtf"], 2),
            str(r["frames"]),
            str(r["e2e_errors"]),
            str(r["timeouts"]),
            _fmt(r["valid"]),
            str(sum(1 for s in r["shifts"] if s["completed"])) + "/" + str(len(r["shifts"])),
        ]
        for r in runs
    ]
    header = [
        "scenario",
        "strategy",
        "transport",
        "clock",
        "sim s",
        "wall s",
        "rtf",
        "frames",
        "e2e errors",
        "timeouts",
        "valid",
        "shifts done",
    ]
    return _markdown(header, rows)


def invalid_runs(runs: Sequence[Run]) -> list[str]:
    """One line per invalid run with the verdict's reasons (metrics.json
    ``invalid_reasons``), so that a "no" in the runs table is never left unexplained;
    empty when every run is valid."""
    lines = []
    for r in runs:
        if not r["valid"]:
            reasons = "; ".join(r.get("invalid_reasons") or ()) or "no reason recorded"
            lines.append(f"- {r['scenario']} / {r['strategy']}: {reasons}")
    return lines


def build_markdown(metrics: Mapping[str, Any], plots: Sequence[str] = ()) -> str:
    """The whole report.md text."""
    runs: list[Run] = list(metrics["runs"])
    lines = [
        "# Shift bench report",
        "",
        "Our figures first, the paper's in parentheses (its Tables 3-6 and section 4).",
        "Every figure of ours is computed from the recorded bus log of the run.",
        "",
        WINDOWS_NOTE,
        "",
        "## Runs",
        "",
        *runs_table(runs),
        "",
    ]
    invalid = invalid_runs(runs)
    if invalid:
        lines += ["### Invalid runs (the verdict's reasons)", "", *invalid, ""]
    if any(r["scenario"] == "sim1" for r in runs):
        lines += ["## Simulation condition 1 (Table 3)", "", *table3(runs), ""]
        phases = jerk_phase_table(runs)
        if phases:
            lines += [*phases, ""]
    sim2 = sim2_table(runs)
    if sim2:
        lines += ["## Simulation condition 2 (heavy and light climbing)", "", *sim2, ""]
    sim3 = sim3_table(runs)
    if sim3:
        lines += [
            "## Simulation condition 3 (pickup with disturbances, Fig. 16/17)",
            "",
            "The paper gives these as figures only: SMC-ADRC keeps its tracking, PID "
            "overshoots (parameters -10 %) and oscillates (noise). Error against the "
            "expected curve: from the angle at t1 towards neutral at 200 rad/s.",
            "",
            *sim3,
            "",
        ]
    for scenario, title, reference in (
        ("bench-accel", "Bench test, accelerating upshifts (Tables 4-6)", paper.TABLES_4_6),
        ("bench-decel", "Bench test, decelerating downshifts (no table in the paper)", None),
    ):
        blocks = []
        for strategy in paper.STRATEGIES:
            ref = reference.get(strategy) if reference else None
            table = sweep_table(runs, scenario, strategy, ref)
            if table:
                blocks += [f"### {strategy}", "", *table, ""]
        if blocks:
            lines += [f"## {title}", "", *blocks]
    if any(r["scenario"] in ("sim1", "bench-accel") for r in runs):
        lines += ["## Improvement ratios", "", *ratios(runs), ""]
    if plots:
        lines += ["## Plots", ""] + [f"![{Path(p).stem}]({p})" for p in plots] + [""]
    return "\n".join(lines)


def write_report(out_dir: Path, plots: bool = True) -> Path:
    """Write ``report.md`` (and the plots) for the run folder ``out_dir``.

    :raises FileNotFoundError: if ``out_dir/metrics.json`` is missing.
    """
    metrics = json.loads((out_dir / "metrics.json").read_text())
    plot_files: list[str] = []
    if plots:
        from bench.plots import make_plots

        plot_files = [str(p.relative_to(out_dir)) for p in make_plots(out_dir, metrics)]
    path = out_dir / "report.md"
    path.write_text(build_markdown(metrics, plot_files))
    return path
