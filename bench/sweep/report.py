"""A sweep's ``report.md`` and its distribution plots.

* ``plots/sweep-overview.png``: per strategy, box plots of |max jerk| (the 10 m/s^3
  line drawn), total time and friction work over every shift, and the share of
  shifts under 10 m/s^3 (completed, in a valid run);
* ``plots/sweep-<key>.png`` for each varied key: the same three figures against the
  key (a box per grid value, or per fifth of a sampled range), the strategies side
  by side in each;
* the tables of ``summary.json``, the worst shifts by |max jerk| and every row that
  failed or is invalid, each with the ``bench run`` command that reproduces it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt

from bench.files import OutputError, write_atomic
from bench.scenario_file import namespace
from bench.sweep.outputs import JERK_LIMIT, REPORT_MD, Line, _number, under_limit
from bench.sweep.plan import Plan

#: the metrics plotted, with their axis labels
METRICS = (
    ("max_jerk", "|max jerk| (m/s³)"),
    ("total_ms", "total time (ms)"),
    ("friction_work_j", "friction work (J)"),
)
#: a sampled range is shown in this many equal bins
BINS = 5
COLORS = {"none": "tab:gray", "pid": "tab:blue", "imsr": "tab:red"}
#: worst shifts listed per strategy
WORST = 5
LISTED_INVALID = 30


def _values(lines: Sequence[Line], metric: str) -> list[float]:
    out = []
    for x in lines:
        if metric == "total_ms" and x["completed"] != "true":
            continue
        value = _number(x[metric])
        if value is not None:
            out.append(abs(value) if metric == "max_jerk" else value)
    return out


def _boxes(ax: Any, groups: Sequence[Sequence[float]], positions: Sequence[float],
           width: float, color: str) -> None:
    data = [g if g else [float("nan")] for g in groups]
    parts = ax.boxplot(data, positions=positions, widths=width, patch_artist=True,
                       showfliers=True, manage_ticks=False,
                       flierprops={"markersize": 2, "markeredgecolor": color})
    for box in parts["boxes"]:
        box.set(facecolor=color, alpha=0.45, edgecolor=color)
    for key in ("medians", "whiskers", "caps"):
        for item in parts[key]:
            item.set(color=color)


def overview_plot(plan: Plan, lines: Sequence[Line], path: Path) -> None:
    strategies = list(plan.strategies)
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.8), layout="constrained")
    for ax, (metric, label) in zip(axes, METRICS, strict=False):
        for i, s in enumerate(strategies):
            _boxes(ax, [_values([x for x in lines if x["strategy"] == s], metric)], [i], 0.6,
                   COLORS.get(s, "tab:green"))
        ax.set_xticks(range(len(strategies)), strategies)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        if metric == "max_jerk":
            ax.axhline(JERK_LIMIT, color="k", ls="--", lw=1, label="10 m/s³")
            ax.legend(loc="upper right", fontsize=8)
    ax = axes[3]
    shares = []
    for s in strategies:
        own = [x for x in lines if x["strategy"] == s]
        shares.append(100.0 * sum(under_limit(x) for x in own) / len(own) if own else 0.0)
    bars = ax.bar(strategies, shares, color=[COLORS.get(s, "tab:green") for s in strategies],
                  alpha=0.7)
    ax.bar_label(bars, fmt="%.1f %%", fontsize=8)
    ax.set_ylim(0, 105)
    ax.set_ylabel("shifts under 10 m/s³ (%)")
    ax.grid(axis="y", alpha=0.3)
    n = len({x["run_id"] for x in lines})
    fig.suptitle(f"{', '.join(plan.scenarios)}: {len(lines)} shifts of {n} runs")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _bins(plan: Plan, key: str, lines: Sequence[Line]) -> tuple[list[str], list[list[Line]]]:
    """Groups of ``lines`` by ``key``: one per grid value, or :data:`BINS` equal bins
    of a sampled range (labels with the setting's unit)."""
    grid = dict(plan.grid)
    if key in grid:
        values = grid[key]
        labels = [f"{v:g}" if isinstance(v, float) else str(v) for v in values]
        return labels, [[x for x in lines if _number(x[key]) == float(v)] for v in values]
    lo, hi = (float(v) for v in dict(plan.vary)[key])
    groups: list[list[Line]]
    edges = [lo + (hi - lo) * i / BINS for i in range(BINS + 1)]
    labels = [f"{_short(edges[i])}..{_short(edges[i + 1])}" for i in range(BINS)]
    groups = [[] for _ in range(BINS)]
    for x in lines:
        value = _number(x[key])
        if value is None:
            continue
        i = min(int((value - lo) / (hi - lo) * BINS), BINS - 1) if hi > lo else 0
        groups[i].append(x)
    return labels, groups


def _short(value: float) -> str:
    """A bin edge as an axis shows it: whole numbers from 100 up, else 3 digits."""
    return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"


def key_plot(plan: Plan, key: str, lines: Sequence[Line], path: Path) -> None:
    labels, groups = _bins(plan, key, lines)
    strategies = list(plan.strategies)
    width = 0.8 / len(strategies)
    fig, axes = plt.subplots(len(METRICS), 1, figsize=(max(7.0, 1.4 * len(labels) + 3), 9),
                             layout="constrained", sharex=True)
    for ax, (metric, label) in zip(axes, METRICS, strict=True):
        for j, s in enumerate(strategies):
            offset = (j - (len(strategies) - 1) / 2) * width
            data = [_values([x for x in g if x["strategy"] == s], metric) for g in groups]
            _boxes(ax, data, [i + offset for i in range(len(groups))], width * 0.9,
                   COLORS.get(s, "tab:green"))
            ax.plot([], [], color=COLORS.get(s, "tab:green"), lw=6, alpha=0.45, label=s)
        if metric == "max_jerk":
            ax.axhline(JERK_LIMIT, color="k", ls="--", lw=1, label="10 m/s³")
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    counts = [len({x["run_id"] for x in g}) // max(len(strategies), 1) for g in groups]
    axes[-1].set_xticks(range(len(labels)),
                        [f"{lab}\n({n} cond.)" for lab, n in zip(labels, counts, strict=True)])
    unit = getattr(namespace()[key], "unit", "")
    axes[-1].set_xlabel(f"{key}" + (f" ({unit})" if unit else ""))
    fig.suptitle(f"{', '.join(plan.scenarios)}: shifts against {key}")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_plots(out: Path, plan: Plan, lines: Sequence[Line]) -> list[Path]:
    """Every plot of the sweep under ``out/plots``."""
    folder = out / "plots"
    try:
        folder.mkdir(exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {folder}: {exc.strerror or exc}") from None
    paths = [folder / "sweep-overview.png"]
    overview_plot(plan, lines, paths[0])
    for key in plan.varied:
        paths.append(folder / f"sweep-{key}.png")
        key_plot(plan, key, lines, paths[-1])
    return paths


def _cell(value: object) -> str:
    return "" if value is None else f"{value:g}" if isinstance(value, float) else str(value)


def _pct(value: object) -> str:
    return "" if not isinstance(value, float | int) else f"{100 * value:.1f} %"


def build_markdown(plan: Plan, summary: Mapping[str, Any], lines: Sequence[Line],
                   plots: Sequence[Path], command: str) -> str:
    out = [f"# Sweep: {', '.join(plan.scenarios)}", ""]
    out.append(f"Produced by `{command}`: {summary['rows_done']} of {summary['rows']} rows, "
               f"{len(lines)} shifts, executor {summary.get('executor', '?')}, "
               f"code {summary.get('code_version', '?')}.")
    if plan.fixed:
        out.append("Fixed settings: " + ", ".join(f"`{k}={v}`" for k, v in plan.fixed) + ".")
    if plan.grid:
        out.append("Grid: " + "; ".join(f"`{k}` = {', '.join(map(str, v))}" for k, v in plan.grid)
                   + ".")
    if plan.vary:
        out.append(f"{plan.samples} samples (seed {plan.seed}), uniform over: "
                   + ", ".join(f"`{k}` {lo}..{hi}" for k, (lo, hi) in plan.vary) + ".")
    out += ["", "Per strategy, over every scenario (a shift is under 10 m/s³ only when it "
            "completed in a valid run; shares are of every shift, a row that could not run "
            "counting as one shift not made):", ""]
    out.append("| strategy | shifts | completed | invalid runs | under 10 m/s³ | "
               "\\|max jerk\\| p50 / p95 / p99 / max (m/s³) | total p50 / p95 / p99 / max (ms) | "
               "friction work p50 / p95 / p99 / max (J) |")
    out.append("|---|---|---|---|---|---|---|---|")
    for s, fig in summary["strategies"].items():
        def q(name: str, fig: Mapping[str, Any] = fig) -> str:
            st = fig[name]
            return " / ".join(_cell(st[k]) for k in ("p50", "p95", "p99", "max"))
        out.append(f"| {s} | {fig['count']} | {_pct(fig['completed_share'])} | "
                   f"{fig['invalid_runs']} of {fig['runs']} | {_pct(fig['jerk_under_10_share'])} "
                   f"| {q('abs_max_jerk')} | {q('total_ms')} | {q('friction_work_j')} |")
    out.append("")
    for path in plots:
        out += [f"![{path.stem}](plots/{path.name})", ""]
    measured = [x for x in lines if _number(x["max_jerk"]) is not None]
    if measured:
        out += [f"Worst {WORST} shifts by |max jerk| of each strategy:", "",
                "| run | shift | max jerk (m/s³) | total (ms) | completed | valid | command |",
                "|---|---|---|---|---|---|---|"]
        for strategy in plan.strategies:
            own = [x for x in measured if x["strategy"] == strategy]
            for x in sorted(own, key=lambda x: -abs(_number(x["max_jerk"]) or 0.0))[:WORST]:
                out.append(f"| {x['run_id']} | {x['from']}->{x['to']} | {x['max_jerk']} | "
                           f"{x['total_ms']} | {x['completed']} | {x['valid']} | "
                           f"`{x['command']}` |")
        out.append("")
    bad = [x for x in lines if x["valid"] != "true"]
    bad_runs = {x["run_id"]: x for x in bad}
    if bad_runs:
        out += [f"{len(bad_runs)} rows invalid or failed"
                + (f" (the first {LISTED_INVALID})" if len(bad_runs) > LISTED_INVALID else "")
                + ":", "", "| run | reasons | command |", "|---|---|---|"]
        for x in list(bad_runs.values())[:LISTED_INVALID]:
            reasons = x["invalid_reasons"].replace("|", "\\|")
            out.append(f"| {x['run_id']} | {reasons} | `{x['command']}` |")
        out.append("")
    else:
        out += ["Every row ran and is valid.", ""]
    return "\n".join(out)


def write_report(out: Path, plan: Plan, summary: Mapping[str, Any], lines: Sequence[Line],
                 command: str, plots: bool = True) -> Path:
    paths = make_plots(out, plan, lines) if plots and lines else []
    path = out / REPORT_MD
    write_atomic(path, build_markdown(plan, summary, lines, paths, command))
    return path
