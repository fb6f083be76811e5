"""imsr's jerk bound on a light truck before the mass estimate has converged (bench run
in process, as the robustness grid runs it).

downshift-5-4 on a 9 t truck, flat: regenerating at -1200 Nm from 31 km/h, the 5->4
requested at 0.5 s. The TCU's estimate has had half a second of data, under the one
excited second convergence asks for; as built the jerk bound kept the nominal 25 t,
2.8 times the truck's mass, and the recovery reached -14.9 m/s^3 (the grid's 9 t
cells 15.0 / 14.9 / 13.7 over -8 / 0 / +8 deg; none and pid 15-25 there). The
estimate was already 9.0 t +- 0.3 t, so the TCU now takes its upper bound (estimate
plus two standard errors, :attr:`tcu.mass_grade.MassGradeCalibration.lighter_sigmas`)
where that is under the nominal mass: EstState ``Lighter``. Checked from the run's
metrics (the log): the state, the bound within 30 % of the truth, and the jerk under
the paper's 10 m/s^3 over t0..t4 + 300 ms (measured 7.46 when built).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import api

MASS_KG = 9_000.0


@pytest.mark.slow
def test_unconverged_light_truck_gets_a_light_jerk_bound(tmp_path: Path) -> None:
    figures = api.run("downshift-5-4", strategy="imsr",
                      settings={"mass_kg": MASS_KG, "grade_deg": 0.0}, out_dir=tmp_path)
    assert figures.valid, figures.invalid_reasons
    shift = figures.shift
    assert shift.completed
    estimate = shift.vehicle_estimate
    assert estimate is not None
    assert not estimate.converged and estimate.state == "lighter"
    bound = estimate.mass_kg + 2.0 * estimate.mass_std_kg
    assert MASS_KG * 0.85 <= bound <= MASS_KG * 1.3, (estimate, bound)
    assert abs(shift.max_jerk) < 10.0, shift.max_jerk_by_phase
