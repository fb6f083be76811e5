"""The ``imsr`` torque MPC in the in-process TcuCore <-> Plant harness (no CAN).

Simulation condition 1 (4->5 at 40 km/h, EV to hybrid: the engine is started through
the clutch during recovery) completes with the MPC in both torque phases; the QP's
fallback count is printed (``pytest -s``) and must stay a small share of the samples.
"""

from __future__ import annotations

from functools import cache

from dbc.enums import DriveMode, Phase
from plant_node.config import PlantConfig
from tcu.imsr.torque_mpc import TorqueRecoveryMpc, TorqueUnloadMpc
from tcu.sequencer import ShiftMarks
from tests.node_pair.test_tcu_plant_inproc import BenchRequest, InprocBench, settle


@cache
def _sim1(strategy: str) -> tuple[ShiftMarks, bool, InprocBench]:
    bench = settle(strategy, PlantConfig(gear=4, vehicle_speed_kmh=40.0, engine_on=False),
                   BenchRequest(requested_gear=4, drive_mode=DriveMode.EV, demand_nm=800.0))
    bench.request.drive_mode = DriveMode.HYBRID
    bench.request.requested_gear = 5
    bench.run(3000, until=lambda o: o.shift_number >= 1 and o.phase is Phase.IDLE)
    record = bench.core.shift_log[-1]
    return record.marks, record.completed, bench


def test_sim1_upshift_completes_with_the_mpc_in_both_torque_phases() -> None:
    marks, completed, bench = _sim1("imsr")
    assert completed, marks
    m = bench.plant.measurements()
    assert m.engaged_gear == 5 and m.engine_running and m.clutch_state.name == "LOCKED"
    unload = bench.core.strategy.controller(Phase.TORQUE_UNLOAD)
    recovery = bench.core.strategy.controller(Phase.TORQUE_RECOVERY)
    assert isinstance(unload, TorqueUnloadMpc) and isinstance(recovery, TorqueRecoveryMpc)
    stats = recovery.mpc.stats
    print(f"\nunload: {unload.samples} MPC samples, {unload.fallbacks} fallbacks; "
          f"recovery: {recovery.samples} samples, {recovery.fallbacks} fallbacks; "
          f"plans outside the band (slack): {stats.slack_active}; at the iteration "
          f"budget: {stats.iteration_limit}; by stage "
          f"{stats.samples_by_stage}; marks {marks.durations_ms()}")
    assert unload.samples >= 5 and recovery.samples >= 20
    assert set(stats.samples_by_stage) == {"slip", "locked"}  # both regimes were run
    assert unload.fallbacks + recovery.fallbacks <= 0.05 * (unload.samples + recovery.samples)


def test_sim1_recovery_is_shorter_than_with_the_ramps() -> None:
    ours, _, _ = _sim1("imsr")
    pid, _, _ = _sim1("pid")
    a, b = ours.durations_ms()["t3_t4_ms"], pid.durations_ms()["t3_t4_ms"]
    assert a is not None and b is not None and a < b, (ours, pid)
