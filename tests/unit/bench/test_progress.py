"""The run's progress: the inproc tick hook, the bar, the scenarios' expected lengths."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from bench import scenarios
from bench.progress import RunProgress
from bench.run import RunSpec, TcuLaunch, run_one


def test_inproc_run_reports_every_100_ticks_not_every_tick(tmp_path: Path) -> None:
    ticks: list[int] = []
    spec = RunSpec("sim1", scenarios.build("sim1", {}), TcuLaunch("none"), tmp_path)
    result = run_one(spec, on_tick=ticks.append)
    assert ticks, "no progress"
    assert ticks == list(range(100, 100 * len(ticks) + 1, 100))
    assert ticks[-1] <= result.sim_time_s * 1000 < ticks[-1] + 100


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_every_scenario_states_a_length_within_its_timeout(name: str) -> None:
    scenario = scenarios.build(name, {})
    assert 0 < scenario.expected_s() <= scenario.settings.timeout_s
    # the shortest cap the scenario takes: 1 s, or just past its request (sim2's at 2 s;
    # a cap before the request is refused, tests/unit/bench/test_settings.py)
    request_s = getattr(scenario, "request_ms", 0) / 1000
    cap = 1.0 if request_s < 1.0 else request_s + 0.5
    short = scenarios.build(name, {"timeout_s": cap})
    assert short.expected_s() == cap  # never past the time-out


def test_bar_counts_simulated_seconds_and_ends_full() -> None:
    out = io.StringIO()
    with RunProgress("3/6 bench-accel pid", 90.0, True, out) as bar:
        assert bar.hook is not None
        bar.hook(45_000)  # an interrupted run: its bar stays where it was
    assert "3/6 bench-accel pid:  50%" in out.getvalue()
    assert "45.0/90.0 s simulated" in out.getvalue()
    out = io.StringIO()
    with RunProgress("3/6 bench-accel pid", 90.0, True, out) as bar:
        bar.on_tick(45_000)
        bar.finish(86.6)  # ended before the estimate: full at its own length
    assert "86.6/86.6 s simulated" in out.getvalue()


def test_bar_past_its_estimate_moves_the_total() -> None:
    out = io.StringIO()
    with RunProgress("1/1 x none", 2.0, True, out) as bar:
        bar.on_tick(3_000)
    assert "3.0/3.0 s simulated" in out.getvalue()


def test_bar_off_has_no_hook_and_writes_nothing() -> None:
    out = io.StringIO()
    with RunProgress("1/1 x none", 2.0, False, out) as bar:
        assert bar.hook is None
        bar.finish(1.0)
    assert out.getvalue() == ""
