"""The ``imsr`` strategy in the in-process TcuCore <-> Plant harness (no CAN)."""

from __future__ import annotations

import pytest

from dbc.enums import Phase
from plant_node.config import PlantConfig
from tests.node_pair.test_tcu_plant_inproc import BenchRequest, settle


def _shift(strategy: str, source: int, target: int) -> dict[str, int | None]:
    speed_kmh = 45.0 if source < target else 38.0
    bench = settle(strategy, PlantConfig(gear=source, vehicle_speed_kmh=speed_kmh),
                   BenchRequest(requested_gear=target))
    bench.run(2500, until=lambda o: o.shift_number >= 1 and o.phase is Phase.IDLE)
    log = bench.core.shift_log
    assert len(log) == 1 and log[0].completed, log
    assert bench.plant.measurements().engaged_gear == target
    return log[0].marks.durations_ms()


@pytest.mark.parametrize(("source", "target"), [(4, 5), (5, 4)])
def test_imsr_shift_completes(source: int, target: int) -> None:
    d = _shift("imsr", source, target)
    for key in ("t0_t1_ms", "t1_t2_ms", "t2_t3_ms"):
        value = d[key]
        assert value is not None and 10 <= value <= 250, (key, d)


def test_imsr_picks_up_no_slower_than_pid() -> None:
    ours, pid = _shift("imsr", 4, 5), _shift("pid", 4, 5)
    # (the synchronization is not faster than pid's here: 51 vs 46 ms, docs/imsr.md)
    a, b = ours["t1_t2_ms"], pid["t1_t2_ms"]
    assert a is not None and b is not None and a <= b, (ours, pid)
