"""A scenario says what it asked for and did not get (bench.scenarios.Scenario.unfinished),
and a run that ends on its time-out short of that is not valid.

The case it is for: a 9 t truck on -8 deg with 800 Nm in 2nd (upshift-2-3 requested at
2 s) is past the engine's governor when the request comes, the TCU refuses the shift
(TcuFltAdmissionRefused) and the run ends at its time-out with no shift at all; it was
reported valid with "0/0 shifts" before.
"""

from __future__ import annotations

from pathlib import Path

from bench import scenarios
from bench.run import RunSpec, TcuLaunch, run_one
from bench.scenarios import Observation
from dbc.enums import Phase


def test_single_shift_is_unfinished_until_its_shift_is_made_and_settled() -> None:
    scenario = scenarios.build("sim1", {"timeout_s": 5.0})
    assert scenario.unfinished() == (
        "the shift 4->5 requested at 0.5 s was not made by the run's 5 s time-out")
    for t in (0, 600, 1200):  # requested, still in 4th
        scenario.update(Observation(t, current_gear=4, tcu_phase=Phase.IDLE))
    assert scenario.unfinished() is not None
    done = Observation(1500, current_gear=5, tcu_phase=Phase.IDLE, shift_number=1)
    scenario.update(done)
    assert scenario.unfinished() is None


def test_gear_sweep_names_the_gear_it_ended_in() -> None:
    scenario = scenarios.build("bench-accel", {"timeout_s": 5.0})
    scenario.update(Observation(0, current_gear=1, tcu_phase=Phase.IDLE, input_speed_rpm=900.0))
    scenario.update(Observation(10, current_gear=3, tcu_phase=Phase.IDLE))
    assert scenario.unfinished() == "the sweep 1->8 ended in gear 3 at the run's 5 s time-out"


def test_a_run_cut_short_of_its_shift_is_not_valid(tmp_path: Path) -> None:
    # sim1 asks for 4->5 at 0.5 s; that shift takes some 0.6-0.7 s, so a 1 s time-out
    # ends the run before it is made
    spec = RunSpec("sim1", scenarios.build("sim1", {"timeout_s": 1.0}), TcuLaunch("none"),
                   tmp_path)
    result = run_one(spec)
    assert not result.valid
    assert ("scenario unfinished: the shift 4->5 requested at 0.5 s was not made by the "
            "run's 1 s time-out") in result.invalid_reasons
