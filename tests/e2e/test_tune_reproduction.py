"""``bench tune --check``: the shipped pid and ESO gains are what the tuning gives.

The full budget (differential_evolution, fixed seed, every generation) of both
tunings, about two minutes; a change of the plant, the loops or the cost that moves
the optimum makes this fail until the gains are re-tuned and shipped with it.
(``bench identify --check`` for the predictor: tests/node_pair/test_identify_bus.py.)
"""

from __future__ import annotations

import pytest

from bench.cli import main

pytestmark = pytest.mark.slow


def test_bench_tune_check_reproduces_the_shipped_gains(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tune", "all", "--check"]) == 0
    out = capsys.readouterr().out
    for loop in ("position:", "speed:", "eso:"):
        assert loop in out, out
