"""imsr's recovery closes a light truck's clutch on a nearly matched engine (in-process
TcuCore <-> Plant harness, no CAN).

sim2-heavy's 4->5 on a 9 t truck (hybrid, 1500 Nm from 40 km/h, the shift requested
after 2 s, when the TCU's mass estimate has converged): the light truck is fast, so at
t0 the engine is some 580 rpm above the 5th gear's input speed and falls on its drag
alone (about 1300 rpm/s, no exhaust brake). ``close_after_ms`` after the recovery's
start it is still some 200 rpm off. Closing there brought the engine's inertia onto a
truck of a third of the nominal mass (-12.9 m/s^3 as built); the match stage waits
instead until the slip is within ``late_close_slip_rpm`` scaled by the estimated mass
(:class:`tcu.imsr_params.EngineMatchCalibration`). Checked on the plant's truth:

* the estimate is converged at t0 (the precondition: an unconverged one means the
  nominal mass and the nominal tolerance);
* at ``close_after_ms`` the slip is still beyond the scaled tolerance (the case the
  rule is for: without it the clutch closes there);
* the closing starts within the scaled tolerance plus the slip that 10 ms of the
  engine's fall and the feedback's cycle leave (``FEEDBACK_MARGIN_RPM``), and before
  ``close_wait_max_ms``;
* the friction work of the shift is a small fraction of what the 216 rpm closing
  cost (151 J): at most 50 J (measured 18 J when the rule was built).
"""

from __future__ import annotations

from functools import cache

import pytest

from dbc.enums import DriveMode, Phase
from plant_node.config import PlantConfig
from tcu.imsr_params import EngineMatchCalibration, TorqueMpcCalibration
from tcu.mass_grade import MassGradeEstimate
from tests.node_pair.test_tcu_plant_inproc import BenchRequest, InprocBench, Trace

MASS_KG = 9_000.0
#: Slip the engine's fall (1300 rpm/s) covers in one 10 ms EEC1 cycle, rpm: the TCU
#: judges the slip on feedback up to a cycle old.
FEEDBACK_MARGIN_RPM = 15.0


@cache
def _run() -> tuple[Trace, MassGradeEstimate]:
    config = PlantConfig(gear=4, vehicle_speed_kmh=40.0, mass_kg=MASS_KG, grade_deg=0.0,
                         engine_on=True)
    bench = InprocBench("imsr", config, BenchRequest(requested_gear=4,
                                                     drive_mode=DriveMode.HYBRID,
                                                     demand_nm=1500.0))
    bench.run(2000)
    bench.request.requested_gear = 5
    bench.run(1000, until=lambda o: o.phase is not Phase.IDLE)
    context = bench.core.shift_context
    assert context is not None and context.vehicle is not None
    bench.run(3000, until=lambda o: o.shift_number >= 1 and o.phase is Phase.IDLE)
    (record,) = bench.core.shift_log
    assert record.completed, record
    return bench.trace, context.vehicle


@pytest.mark.slow
def test_light_truck_clutch_closes_near_the_matched_speed() -> None:
    trace, at_t0 = _run()
    assert at_t0.converged
    assert at_t0.mass_kg == pytest.approx(MASS_KG, rel=0.03)
    match, mpc = EngineMatchCalibration(), TorqueMpcCalibration()
    tolerance = match.late_close_slip_rpm * at_t0.mass_kg / mpc.nominal_mass_kg
    recovery = [k for k, p in enumerate(trace.phases) if p is Phase.TORQUE_RECOVERY]
    start = recovery[0]  # the match stage starts with the recovery (engine running)
    closing = next(k for k in recovery
                   if trace.outputs[k].commands.clutch_capacity_request_nm > 0.0)
    m = trace.measurements
    # the case the rule is for: still far off when the plain wait ends
    assert abs(m[start + match.close_after_ms].clutch_slip_speed_rpm) > tolerance + 50.0
    assert closing - start < match.close_wait_max_ms
    assert abs(m[closing].clutch_slip_speed_rpm) <= tolerance + FEEDBACK_MARGIN_RPM, (
        m[closing].clutch_slip_speed_rpm, tolerance, closing - start)
    shift = [k for k, p in enumerate(trace.phases) if p is not Phase.IDLE]
    friction = m[shift[-1] + 1].clutch_friction_work_j - m[shift[0]].clutch_friction_work_j
    assert friction <= 50.0, friction
