"""bench.sweep.report: report.md lists the worst and every invalid row with its command;
a plot per varied key."""

from __future__ import annotations

from pathlib import Path

from bench.sweep.outputs import lines_of, summary
from bench.sweep.plan import Plan
from bench.sweep.report import write_report
from bench.sweep.runner import RowOutcome


def _shift(jerk: float, total: int) -> dict[str, object]:
    return {"from": 4, "to": 5, "t0_t1_ms": 50, "t1_t2_ms": 50, "t2_t3_ms": 40,
            "t3_t4_ms": total - 140, "total_ms": total, "max_jerk": jerk,
            "max_jerk_shift": jerk, "friction_work_j": 10.0 * total, "completed": True,
            "abort": None}


def test_report_names_the_worst_and_every_failed_row_with_plots(tmp_path: Path) -> None:
    plan = Plan(scenarios=("sim1",), strategies=("pid", "imsr"),
                grid=(("actuator_scale", (0.8, 1.0, 1.2)),), samples=4,
                vary=(("mass_kg", (9000.0, 40000.0)),), seed=5)
    lines = []
    for row in plan.rows:
        scale = row.settings_dict["actuator_scale"]
        mass = float(row.settings_dict["mass_kg"])
        jerk = 4.0 + 2e5 / mass * (1.5 if row.strategy == "pid" else 1.0) * float(scale)
        if row.index == 5:
            lines += lines_of(RowOutcome.failed(row, "RunError: the plant went silent"), plan)
        else:
            lines += lines_of(RowOutcome(row, True, (), (_shift(-jerk, 500 + int(jerk)),)), plan)
    data = summary(plan, lines, {"executor": "test"})
    path = write_report(tmp_path, plan, data, lines, plan.command())
    text = path.read_text()
    worst = max((x for x in lines if x["strategy"] == "pid" and x["max_jerk"]),
                key=lambda x: abs(float(x["max_jerk"])))
    assert f"| {worst['run_id']} | 4->5 | {worst['max_jerk']} |" in text
    assert worst["command"] in text
    failed = plan.rows[5]
    assert f"| {failed.run_id} | failed: RunError: the plant went silent | `{failed.command()}` |" \
        in text
    assert "1 rows invalid or failed" in text
    for name in ("sweep-overview", "sweep-actuator_scale", "sweep-mass_kg"):
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 10_000
        assert f"(plots/{name}.png)" in text
