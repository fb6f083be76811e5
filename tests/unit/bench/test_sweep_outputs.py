"""bench.sweep.outputs: shifts.csv lines, a killed sweep's file, summary figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.sweep.outputs import (
    ShiftsFile,
    columns,
    group_summary,
    in_plan_order,
    lines_of,
    read_lines,
)
from bench.sweep.plan import Plan
from bench.sweep.runner import RowOutcome

PLAN = Plan(scenarios=("sim1",), strategies=("none", "pid"),
            grid=(("mass_kg", (9200.0, 25000.0, 40000.0)),))


def _shift(jerk: float, completed: bool = True) -> dict[str, object]:
    return {"from": 4, "to": 5, "t0_t1_ms": 50, "t1_t2_ms": 50, "t2_t3_ms": 40,
            "t3_t4_ms": 400, "total_ms": 540 if completed else None, "max_jerk": jerk,
            "max_jerk_shift": jerk, "friction_work_j": 1000.0, "completed": completed,
            "abort": None if completed else "timeout"}


def test_a_row_that_could_not_run_is_one_line_with_its_reason_and_command() -> None:
    row = PLAN.rows[3]
    (line,) = lines_of(RowOutcome.failed(row, "RunError: the plant\nwent silent"), PLAN)
    assert line["run_id"] == row.run_id and line["mass_kg"] == "25000.0"
    assert line["shift"] == "0" and line["shifts"] == "0" and line["max_jerk"] == ""
    assert line["valid"] == "false"
    assert line["invalid_reasons"] == "failed: RunError: the plant went silent"
    assert line["command"] == row.command()
    assert set(line) == set(columns(PLAN))


def test_a_run_cut_short_in_its_write_is_left_out_to_run_again(tmp_path: Path) -> None:
    path = tmp_path / "shifts.csv"
    file = ShiftsFile(path, columns(PLAN))
    file.start([])
    whole = RowOutcome(PLAN.rows[0], True, (), (_shift(5.0),))
    three = RowOutcome(PLAN.rows[1], False, ("shift 2 not completed",),
                       (_shift(6.0), _shift(7.0, completed=False), _shift(8.0)))
    file.append(lines_of(whole, PLAN))
    file.append(lines_of(three, PLAN))
    text = path.read_text()
    assert len(read_lines(path, columns(PLAN))) == 4
    path.write_text(text[: text.rindex("\n", 0, len(text) - 1) + 10])  # third line cut
    kept = read_lines(path, columns(PLAN))
    assert [x["run_id"] for x in kept] == [PLAN.rows[0].run_id]
    path.write_text(text[: text.rindex("\n", 0, len(text) - 1) + 1])  # third line lost
    assert [x["run_id"] for x in read_lines(path, columns(PLAN))] == [PLAN.rows[0].run_id]


def test_lines_go_back_in_plan_order() -> None:
    outcomes = [RowOutcome(row, True, (), (_shift(1.0), _shift(2.0))) for row in PLAN.rows]
    lines = [x for o in reversed(outcomes) for x in reversed(lines_of(o, PLAN))]
    ordered = in_plan_order(lines, PLAN.rows)
    assert [(x["run_id"], x["shift"]) for x in ordered] == [
        (row.run_id, n) for row in PLAN.rows for n in ("1", "2")
    ]


def test_summary_percentiles_and_the_share_under_10() -> None:
    row = PLAN.rows[0]
    jerks = np.arange(1.0, 101.0)  # |max jerk| 1..100, every sign
    lines = [x for j in jerks for x in lines_of(
        RowOutcome(row, True, (), (_shift(-j if j % 2 else j),)), PLAN)]
    # an invalid run's smooth shift and an aborted one: not under 10, still counted
    lines += lines_of(RowOutcome(row, False, ("timeout",), (_shift(1.0),)), PLAN)
    lines += lines_of(RowOutcome(row, True, (), (_shift(2.0, completed=False),)), PLAN)
    lines += lines_of(RowOutcome.failed(row, "worker died"), PLAN)
    fig = group_summary(lines)
    assert fig["count"] == 103
    assert fig["jerk_under_10_share"] == round(9 / 103, 4)  # 1..9 only
    assert fig["completed_share"] == round(101 / 103, 4)
    assert fig["failed_runs"] == 1
    jerk = fig["abs_max_jerk"]
    values = np.append(jerks, [1.0, 2.0])
    assert jerk == {"n": 102, "p50": round(float(np.percentile(values, 50)), 3),
                    "p95": round(float(np.percentile(values, 95)), 3),
                    "p99": round(float(np.percentile(values, 99)), 3), "max": 100.0}
    # 1, 1, 2, 2, 3 .. 100: the 51st and 52nd of 102 values are 49 and 50
    assert jerk["p50"] == 49.5
    assert fig["total_ms"]["n"] == 101  # the aborted shift has no total time
