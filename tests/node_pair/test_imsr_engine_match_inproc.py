"""imsr's engine speed match in the in-process TcuCore <-> Plant harness (no CAN).

A hybrid 4->5 upshift (the engine must fall to the lower input speed, on its drag
alone: no exhaust brake) and a hybrid 5->4 downshift (the engine must rise), engine
running and needed after the shift. While the clutch is open the TCU holds the engine
in TSC1 speed control at the target gear's input speed; the recovery closes the
clutch only on a matched engine. Checked on the plant's truth (not the TCU's view):

* the engine is in TSC1 speed control from the unload's opening to the closing;
* the slip when the recovery first asks for clutch capacity (the match's result: the
  clutch closes from there to its lock) is under ``SLIP_BOUND_RPM``. The bound's
  reason: pulling an engine that is ``dw`` off the input speed onto it through the
  clutch dissipates at least its kinetic energy difference ``1/2 J_e dw^2`` (more
  with the engine's own torque); the bound is the slip whose energy is a tenth of the
  1.7 kJ pid spends on the smaller of the two shifts (the issue's 90 %): 143 rpm with
  J_e 1.52 kg m^2 (until 2026-12-24 a round 130 rpm, 141 J). It is not near zero on
  an upshift because the engine falls on its drag alone (no exhaust brake, about 1100
  rpm/s) and the recovery waits for it ``close_after_ms`` (100 ms: the choice that
  keeps imsr no slower than pid on bench-accel, docs/imsr.md), then closes once within
  ``late_close_slip_rpm`` (140 rpm at this 25 t truck's nominal mass). Measured: 4->5
  121 rpm without the shuffle damper, 135 with it (250 rpm off at t3e), 159 with the
  damper's ramp correction (3217bd1; an expected failure until the late close), 126
  rpm since; 5->4 18-28 rpm (the governor raises the engine at full torque; the input
  shaft's swing then takes the slip to 112 rpm for a moment while the clutch closes:
  the driveline's, not the engine's);
* the clutch's friction work from t0 to t4 is at most a tenth of pid's on the same
  shift (the issue's 90 %), whose closing starts hundreds of rpm off (the baselines
  do not control the engine speed: decided, DESIGN.md section 6). Measured when the
  match was built: 73 J against 1701 J (4->5), 131 J against 2349 J (5->4); with the
  soft-constrained QP the 5->4 rose to 284 J (12 %; the input shaft swung to 152 rpm
  of slip under the closing clutch), and the shuffle damper brings it back to 162 J
  (7 %); 4->5 70 J; with the late close (140 rpm) 145 J (6 %) and 72 J.
"""

from __future__ import annotations

import math
from functools import cache

import pytest

from dbc.enums import ClutchState, EngineOverrideMode, Phase
from plant_node.config import PlantConfig
from plant_node.params import PlantParams
from tests.node_pair.test_tcu_plant_inproc import BenchRequest, Trace, settle

#: Largest slip while the matched clutch closes, rpm (module docstring): the slip
#: whose kinetic energy 1/2 J_e dw^2 is a tenth of pid's 1.7 kJ on the 4->5.
SLIP_BOUND_RPM = math.sqrt(2.0 * 0.1 * 1700.0 / 1.52) / (2.0 * math.pi / 60.0)


@cache
def _run(strategy: str, source: int, target: int) -> Trace:
    speed_kmh = 45.0 if source < target else 38.0
    bench = settle(strategy, PlantConfig(gear=source, vehicle_speed_kmh=speed_kmh),
                   BenchRequest(requested_gear=target))
    bench.run(3000, until=lambda o: o.shift_number >= 1 and o.phase is Phase.IDLE)
    (record,) = bench.core.shift_log
    assert record.completed, record
    assert bench.plant.measurements().engaged_gear == target
    return bench.trace


def _shift_span(trace: Trace) -> tuple[int, int]:
    ticks = [k for k, p in enumerate(trace.phases) if p is not Phase.IDLE]
    return ticks[0], ticks[-1] + 1


def _closing(trace: Trace) -> tuple[int, int]:
    """Ticks from the recovery's first capacity request to the clutch's lock."""
    recovery = [k for k, p in enumerate(trace.phases) if p is Phase.TORQUE_RECOVERY]
    start = next(k for k in recovery
                 if trace.outputs[k].commands.clutch_capacity_request_nm > 0.0)
    lock = next(k for k in range(start, len(trace.measurements))
                if trace.measurements[k].clutch_state is ClutchState.LOCKED)
    return start, lock


def _friction_j(trace: Trace) -> float:
    t0, t4 = _shift_span(trace)
    m = trace.measurements
    return m[t4].clutch_friction_work_j - m[t0].clutch_friction_work_j


@pytest.mark.parametrize(("source", "target"), [(4, 5), (5, 4)])
def test_engine_matched_before_the_clutch_locks(source: int, target: int) -> None:
    trace = _run("imsr", source, target)
    start, lock = _closing(trace)
    slip = abs(trace.measurements[start].clutch_slip_speed_rpm)
    assert slip < SLIP_BOUND_RPM, (source, target, slip, lock - start)
    # what there was to match: at t0 the engine is the ratio step off the target gear's
    # input speed (hundreds of rpm)
    t0, _ = _shift_span(trace)
    m0 = trace.measurements[t0]
    step = m0.engine_speed_rpm - PlantParams().gearbox.ratio(target) * m0.gearbox_output_speed_rpm
    assert abs(step) > 3 * SLIP_BOUND_RPM, step
    # the engine was in speed control while the clutch was open, up to the closing
    opened = next(k for k in range(*_shift_span(trace))
                  if trace.measurements[k].clutch_state is ClutchState.OPEN)
    modes = {trace.outputs[k].commands.engine_override_mode for k in range(opened, start)}
    assert modes == {EngineOverrideMode.SPEED_CONTROL}, modes
    # ... and in torque control once locked (the locked stage hands the torque over)
    assert trace.outputs[-1].commands.engine_override_mode is not \
        EngineOverrideMode.SPEED_CONTROL


@pytest.mark.parametrize(("source", "target"), [(4, 5), (5, 4)])
def test_friction_work_falls_with_the_match(source: int, target: int) -> None:
    ours, pid = _friction_j(_run("imsr", source, target)), _friction_j(_run("pid", source, target))
    assert ours <= 0.1 * pid, (ours, pid)
    # pid's closing starts far off: the kinetic energy of its slip is beyond the bound's
    trace = _run("pid", source, target)
    start, _ = _closing(trace)
    assert abs(trace.measurements[start].clutch_slip_speed_rpm) > 2 * SLIP_BOUND_RPM
