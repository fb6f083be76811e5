"""The paper's drives in process: every shift of bench-accel completes, per strategy."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import scenarios
from bench.run import RunSpec, TcuLaunch, run_one
from tcu.strategies.registry import STRATEGY_NAMES

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("strategy", STRATEGY_NAMES)
def test_bench_accel_completes_all_seven_upshifts(strategy: str, tmp_path: Path) -> None:
    scenario = scenarios.build("bench-accel", {})
    result = run_one(RunSpec("bench-accel", scenario, TcuLaunch(strategy), tmp_path))
    assert result.error is None and result.valid
    done = [(s["from"], s["to"]) for s in result.shifts if s["completed"]]
    assert done == [(g, g + 1) for g in range(1, 8)], result.shifts
    for shift in result.shifts:
        # phase durations in the paper's range: tens to a few hundred ms, never seconds
        assert 0 < shift["total_ms"] < 1500, shift  # type: ignore[operator]
        assert abs(shift["max_jerk"]) < 40.0, shift  # type: ignore[arg-type]
