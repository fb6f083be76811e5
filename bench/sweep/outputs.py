"""A sweep's files: ``shifts.csv``, ``summary.json``, ``report.md``, ``plan.json``.

``shifts.csv`` has one line per shift (a row whose run made no shift, or could not
run, has one line with its reason and no shift figures: nothing is dropped). While
the sweep runs, each finished row's lines are appended with one write and an fsync,
so a killed sweep leaves a file every CSV reader takes (at worst a last line cut
short, which :func:`read_lines` drops with the row it belongs to, and ``--resume``
runs again). When the sweep ends, the file is written whole again in plan order,
so it is the same whichever executor ran the rows and in whatever order they
finished. ``summary.json`` and ``report.md`` are written whole (:mod:`bench.files`).

Columns: ``run_id``, ``condition``, ``scenario``, ``strategy``, every varied setting
(its own column, named by its key), ``shift`` (1-based, 0 for a row without shifts)
and ``shifts`` (how many the run made), ``from``, ``to``, the phase times, ``total_ms``,
``max_jerk``, ``max_jerk_shift``, ``friction_work_j``, ``completed``, ``abort``,
``valid``, ``invalid_reasons`` (``; ``-joined) and ``command`` (the ``bench run`` that
reproduces the row).
"""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from bench.files import OutputError, write_atomic
from bench.sweep.plan import Plan, Row
from bench.sweep.runner import RowOutcome
from plant_node.config import format_setting

SHIFTS_CSV = "shifts.csv"
SUMMARY_JSON = "summary.json"
REPORT_MD = "report.md"
PLAN_JSON = "plan.json"
#: the paper's robustness bound on |max jerk|, m/s^3
JERK_LIMIT = 10.0
#: figures of each shift, from metrics.json
SHIFT_FIELDS = ("from", "to", "t0_t1_ms", "t1_t2_ms", "t2_t3_ms", "t3_t4_ms", "total_ms",
                "max_jerk", "max_jerk_shift", "friction_work_j", "completed", "abort")
PERCENTILES = (50, 95, 99)

Line = dict[str, str]


def columns(plan: Plan) -> list[str]:
    return ["run_id", "condition", "scenario", "strategy", *plan.varied, "shift", "shifts",
            *SHIFT_FIELDS, "valid", "invalid_reasons", "command"]


def _text(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):  # a float's shortest round-trip text (numpy's too)
        return format_setting(float(value))
    return " ".join(str(value).split())


def lines_of(outcome: RowOutcome, plan: Plan) -> list[Line]:
    """The ``shifts.csv`` lines of one row: one per shift, or one with no shift."""
    row = outcome.row
    settings = row.settings_dict
    base: Line = {
        "run_id": row.run_id,
        "condition": str(row.condition),
        "scenario": row.scenario,
        "strategy": row.strategy,
        **{key: _text(settings[key]) for key in plan.varied},
        "shifts": str(len(outcome.shifts)),
        "valid": _text(outcome.valid),
        "invalid_reasons": "; ".join(_text(r) for r in outcome.invalid_reasons),
        "command": row.command(),
    }
    if not outcome.shifts:
        return [{**base, "shift": "0", **dict.fromkeys(SHIFT_FIELDS, "")}]
    return [
        {**base, "shift": str(n), **{k: _text(shift.get(k)) for k in SHIFT_FIELDS}}
        for n, shift in enumerate(outcome.shifts, 1)
    ]


def _csv_text(lines: Iterable[Line], names: Sequence[str], header: bool) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(names), lineterminator="\n")
    if header:
        writer.writeheader()
    writer.writerows(lines)
    return buffer.getvalue()


class ShiftsFile:
    """``DIR/shifts.csv`` while a sweep runs: lines appended row by row, safely."""

    def __init__(self, path: Path, names: Sequence[str]) -> None:
        self.path, self.names = path, list(names)

    def start(self, kept: Sequence[Line]) -> None:
        """The file with its header and ``kept`` lines (a resumed sweep's), whole.

        :raises OutputError: it cannot be written.
        """
        write_atomic(self.path, _csv_text(kept, self.names, header=True))

    def append(self, lines: Sequence[Line]) -> None:
        """One row's lines, in one write, on disk before this returns.

        :raises OutputError: it cannot be written.
        """
        try:
            with open(self.path, "a", encoding="utf-8", newline="") as out:
                out.write(_csv_text(lines, self.names, header=False))
                out.flush()
                os.fsync(out.fileno())
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}") from None

    def finish(self, lines: Sequence[Line]) -> None:
        """The whole file again, in plan order."""
        write_atomic(self.path, _csv_text(lines, self.names, header=True))


def read_lines(path: Path, names: Sequence[str]) -> list[Line]:
    """The complete rows of a ``shifts.csv`` a sweep wrote (``--resume``): every line of
    each row that has all its lines; a row cut short (a kill in its write) is left out,
    to be run again.

    :raises ValueError: the file is not one of this plan (its header differs).
    """
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):  # a last write cut short
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        return []
    if list(reader.fieldnames) != list(names):
        raise ValueError(f"{path}: its columns are not this plan's")
    by_run: dict[str, list[Line]] = {}
    for line in reader:
        if None in line or any(v is None for v in line.values()):  # a short line
            continue
        by_run.setdefault(line["run_id"], []).append(line)
    complete: list[Line] = []
    for run_lines in by_run.values():
        made = int(run_lines[0]["shifts"] or 0)
        numbers = sorted(int(x["shift"]) for x in run_lines)
        if numbers == (list(range(1, made + 1)) if made else [0]):
            complete.extend(run_lines)
    return complete


def in_plan_order(lines: Iterable[Line], rows: Sequence[Row]) -> list[Line]:
    """``lines`` sorted by their row's place in the plan, then by shift."""
    order = {row.run_id: row.index for row in rows}
    return sorted(lines, key=lambda x: (order.get(x["run_id"], len(order)), int(x["shift"])))


# ---------------------------------------------------------------- summary


def _number(text: str) -> float | None:
    if text == "":
        return None
    value = float(text)
    return value if math.isfinite(value) else None


def _stats(values: Sequence[float]) -> dict[str, float | int | None]:
    """n, p50/p95/p99 (numpy's linear interpolation) and max."""
    if not values:
        return {"n": 0, **{f"p{p}": None for p in PERCENTILES}, "max": None}
    arr = np.asarray(values, dtype=float)
    out: dict[str, float | int | None] = {"n": len(values)}
    for p in PERCENTILES:
        out[f"p{p}"] = round(float(np.percentile(arr, p)), 3)
    out["max"] = round(float(arr.max()), 3)
    return out


def under_limit(line: Line) -> bool:
    """A shift that completed, in a valid run, with |max jerk| under :data:`JERK_LIMIT`."""
    jerk = _number(line["max_jerk"])
    return (line["completed"] == "true" and line["valid"] == "true" and jerk is not None
            and abs(jerk) < JERK_LIMIT)


def group_summary(lines: Sequence[Line]) -> dict[str, object]:
    """The figures of one strategy's shifts (``summary.json``).

    ``count`` is every line (a row without shifts counts as one shift not made);
    ``completed_share`` and ``jerk_under_10_share`` are over ``count``; a shift counts
    as under 10 m/s^3 only when it completed in a valid run. The percentiles of
    |max jerk| and friction work are over every shift measured, those of total time
    over the completed shifts (an aborted shift has none).
    """
    count = len(lines)
    runs = {x["run_id"] for x in lines}
    invalid_runs = {x["run_id"] for x in lines if x["valid"] != "true"}
    failed_runs = {x["run_id"] for x in lines if x["invalid_reasons"].startswith("failed:")}
    jerks = [abs(v) for x in lines if (v := _number(x["max_jerk"])) is not None]
    totals = [v for x in lines if x["completed"] == "true"
              and (v := _number(x["total_ms"])) is not None]
    work = [v for x in lines if (v := _number(x["friction_work_j"])) is not None]
    share = (lambda k: round(k / count, 4) if count else None)  # noqa: E731
    return {
        "count": count,
        "runs": len(runs),
        "invalid_runs": len(invalid_runs),
        "failed_runs": len(failed_runs),
        "completed_share": share(sum(x["completed"] == "true" for x in lines)),
        "jerk_under_10_share": share(sum(under_limit(x) for x in lines)),
        "abs_max_jerk": _stats(jerks),
        "total_ms": _stats(totals),
        "friction_work_j": _stats(work),
    }


def summary(plan: Plan, lines: Sequence[Line], extra: Mapping[str, object]) -> dict[str, object]:
    """``summary.json``: per strategy over every scenario, and per scenario and strategy."""
    by_strategy = {s: group_summary([x for x in lines if x["strategy"] == s])
                   for s in plan.strategies}
    by_scenario = {
        name: {s: group_summary([x for x in lines if x["strategy"] == s and x["scenario"] == name])
               for s in plan.strategies}
        for name in plan.scenarios
    }
    return {"version": 1, "plan": plan.as_json(), **extra, "rows": len(plan.rows),
            "rows_done": len({x["run_id"] for x in lines}), "strategies": by_strategy,
            "by_scenario": by_scenario}


def write_summary(out: Path, data: Mapping[str, object]) -> Path:
    path = out / SUMMARY_JSON
    write_atomic(path, json.dumps(data, indent=1) + "\n")
    return path


def write_plan(out: Path, plan: Plan) -> None:
    write_atomic(out / PLAN_JSON, json.dumps(plan.as_json(), indent=1) + "\n")


def read_plan(out: Path) -> dict[str, object] | None:
    path = out / PLAN_JSON
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    return data if isinstance(data, dict) else None
