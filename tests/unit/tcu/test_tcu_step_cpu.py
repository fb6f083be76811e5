"""The TCU's step CPU time per tick: measured by the node, summarised in its stats file
(mean, p99, max) under every clock; in process the bench writes that file too."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from bench import scenarios
from bench.run import RunSpec, TcuLaunch, run_one
from dbc import database
from dbc.node_main import stats_json
from dbc.runtime import RuntimeStats, StepTimes
from tcu import node as tcu_node
from tcu.node import TcuNode


def test_summary_is_mean_nearest_rank_p99_and_max() -> None:
    times = StepTimes()
    assert times.summary() == {}
    for ms in range(1, 201):  # 1..200 ms: p99 by nearest rank is the 198th value
        times.add(ms * 1e-3)
    s = times.summary()
    assert s == {"steps": 200, "mean_ms": 100.5, "p99_ms": 198.0, "max_ms": 200.0,
                 "clock": "thread_time"}


def test_the_node_times_each_step_on_the_thread_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    readings: Iterator[float] = iter([10.0, 10.0002, 11.0, 11.0009])  # 0.2 ms, 0.9 ms
    monkeypatch.setattr(tcu_node.time, "thread_time", lambda: next(readings))
    tcu = TcuNode(database.load(), "none")
    tcu.step(0)
    tcu.step(1)
    assert list(tcu.step_cpu.cpu_s) == pytest.approx([2e-4, 9e-4])
    out = stats_json(RuntimeStats("TCU", "lockstep", ticks=2, steps=2), tcu)
    assert out["step_cpu_ms"] == {"steps": 2, "mean_ms": 0.55, "p99_ms": 0.9,
                                  "max_ms": 0.9, "clock": "thread_time"}


def test_a_node_that_does_not_time_its_steps_has_no_figure() -> None:
    assert "step_cpu_ms" not in stats_json(RuntimeStats("PLANT", "inproc"))


def test_inproc_run_writes_the_tcu_stats_file(tmp_path: Path) -> None:
    spec = RunSpec("sim1", scenarios.build("sim1", {"timeout_s": 1.0}), TcuLaunch("none"),
                   tmp_path)
    result = run_one(spec)
    data = json.loads((tmp_path / "logs" / "sim1-none" / "tcu.json").read_text())
    steps = data["step_cpu_ms"]
    # the TCU steps every tick (period 1 ms)
    assert steps["steps"] == round(result.sim_time_s * 1000) == data["ticks"]
    assert 0.0 < steps["mean_ms"] <= steps["p99_ms"] <= steps["max_ms"]
    assert data["clock"] == "inproc" and data["bus"]["safe_state_entries"] == 0
