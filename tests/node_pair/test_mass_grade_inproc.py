"""The TCU's mass and grade estimate against the plant's truth, TCU core and plant in
one process (the harness of test_tcu_plant_inproc: each message on its DBC cycle and
resolution).

The driver's demand alternates between two levels every 3 s (tip-in, tip-out: the
excitation an AMT TCU learns the mass from), then a 4->5 upshift is requested. The
estimate is read from the core's outputs (what TCU_VEH carries): it converges to the
plant's mass and grade, is the shift's context at t0, is held through the shift and
resumes afterwards.
"""

from __future__ import annotations

import pytest

from dbc.enums import DriveMode, Phase
from plant_node.config import PlantConfig
from tcu.imsr.torque_mpc import torque_rate_nm_s
from tcu.imsr_params import TorqueMpcCalibration
from tcu.mass_grade import MassGradeEstimate
from tests.node_pair.test_tcu_plant_inproc import BenchRequest, InprocBench

PERIOD_MS = 3000


def drive(mass_kg: float, grade_deg: float, high_nm: float, low_nm: float, ms: int,
          strategy: str = "imsr") -> tuple[InprocBench, list[MassGradeEstimate]]:
    """Hybrid mode in 4th from 40 km/h, the demand high and low in turns."""
    config = PlantConfig(gear=4, vehicle_speed_kmh=40.0, mass_kg=mass_kg, grade_deg=grade_deg,
                         engine_on=True)
    bench = InprocBench(strategy, config, BenchRequest(requested_gear=4,
                                                       drive_mode=DriveMode.HYBRID,
                                                       demand_nm=high_nm))
    seen = []
    for k in range(ms):
        bench.request.demand_nm = high_nm if (k // PERIOD_MS) % 2 == 0 else low_nm
        out = bench.step()
        assert out.vehicle is not None
        if k % 100 == 0:
            seen.append(out.vehicle)
    return bench, seen


@pytest.mark.slow
def test_light_truck_on_a_grade_converges_and_the_shift_uses_it() -> None:
    """sim2-light's vehicle (9.2 t, 5 deg): within 2 % and 0.15 deg after 9 s of
    driving; converged within 2 s; the 4->5 shift takes it at t0 and it is held."""
    bench, seen = drive(9_200.0, 5.0, 1000.0, 300.0, 9_000)
    first = next(i for i, e in enumerate(seen) if e.converged) * 100
    assert first <= 2_000
    est = seen[-1]
    assert est.converged
    assert est.mass_kg == pytest.approx(9_200.0, rel=0.02)
    assert est.grade_deg == pytest.approx(5.0, abs=0.15)
    # the shift
    bench.request.requested_gear = 5
    bench.request.demand_nm = 1000.0
    start = len(bench.trace.outputs)
    bench.run(1500, until=lambda o: o.phase is not Phase.IDLE)
    context = bench.core.shift_context
    assert context is not None and context.vehicle is not None
    at_t0 = context.vehicle  # what the strategy's jerk bound reads
    assert bench.trace.outputs[-1].vehicle == at_t0  # and TCU_VEH carries
    assert at_t0.mass_kg == pytest.approx(9_200.0, rel=0.02) and at_t0.converged
    bench.run(2000, until=lambda o: o.phase is Phase.IDLE)
    during = [o.vehicle for o in bench.trace.outputs[start:] if o.phase is not Phase.IDLE]
    assert during and all(v == at_t0 for v in during)
    # the jerk bound of this shift: 9.2/25 of the nominal's input torque rate
    cal = TorqueMpcCalibration()
    assert torque_rate_nm_s(bench.core.params, cal, 4, at_t0.mass_kg) == pytest.approx(
        torque_rate_nm_s(bench.core.params, cal, 4) * 9_200.0 / 25_000.0, rel=0.02)
    # driving again in 5th: the estimator runs on (a new segment) and stays put
    bench.run(3000)
    after = bench.trace.outputs[-1].vehicle
    assert after is not None and after.updates > at_t0.updates
    assert after.mass_kg == pytest.approx(9_200.0, rel=0.03)


@pytest.mark.slow
def test_heavy_truck_converges() -> None:
    """sim2-heavy's vehicle (25 t, 5 deg), demand 1500 / 800 Nm: within 2 % and
    0.15 deg after 6 s."""
    _, seen = drive(25_000.0, 5.0, 1500.0, 800.0, 6_000, strategy="none")
    est = seen[-1]
    assert est.converged
    assert est.mass_kg == pytest.approx(25_000.0, rel=0.02)
    assert est.grade_deg == pytest.approx(5.0, abs=0.15)
