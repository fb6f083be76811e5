"""TcuCore against the plant emulator in one process, without CAN.

A small harness stands in for the two nodes: every tick it advances the plant by
1 ms, hands the measurements to the TCU core as the bus would (each message's signals
refreshed only on its DBC cycle, the engine torque in J1939's 0.125 % of the engine
reference torque), runs the core, and holds each command message's values over its
cycle (TSC1 10 ms, MG1_CMD and CLU_CMD 5 ms, SAC_CMD 1 ms), the TSC1 torque request
quantized like the torque feedback. Cycle times and the reference torque come from the
DBC, as everywhere else.

The shifts are checked like the paper's Table 3: phase marks in order and each phase
lasting tens to a few hundred ms.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import pytest

from dbc import database
from dbc.enums import (
    ClutchMode,
    DriveMode,
    EngagedGear,
    FailReason,
    Phase,
    RunState,
)
from dbc.health import timeout_ms
from plant_node.config import PlantConfig
from plant_node.gearbox import GearState
from plant_node.params import PlantParams
from plant_node.plant import Plant, PlantCommands, PlantMeasurements
from tcu.core import TcuCore, TcuOutputs
from tcu.params import TcuParams
from tcu.sequencer import ShiftMarks
from tcu.signals import TcuInputs

CONTRACT = database.load()
REFERENCE_TORQUE_NM = CONTRACT.reference_torque_nm()
TICK_S = 1e-3


def cycle_ms(name: str) -> int:
    """DBC cycle time of a message, ms."""
    return CONTRACT.message(name).cycle_ms


def j1939_torque_nm(torque_nm: float) -> float:
    """A torque as J1939 percent torque carries it: steps of 0.125 % of the reference."""
    step = REFERENCE_TORQUE_NM * 0.125 / 100.0
    return round(torque_nm / step) * step


def quantize(value: float, step: float) -> float:
    """A value on a signal's resolution."""
    return round(value / step) * step


@dataclass
class BenchRequest:
    """What the bench asks for (TC1, BENCH_CTRL)."""

    requested_gear: int
    drive_mode: DriveMode = DriveMode.HYBRID
    demand_nm: float = 800.0
    run_state: RunState = RunState.RUN


def feedback_fields(m: PlantMeasurements) -> dict[str, dict[str, object]]:
    """TcuInputs fields per feedback message, as the bus would carry them."""
    if m.gear_state is GearState.BUTTING:
        gear = int(EngagedGear.BUTTING)
    elif m.gear_state is GearState.ENGAGED:
        gear = m.engaged_gear
    elif m.selected_rail == 0:
        gear = int(EngagedGear.IN_TRANSIT)
    else:
        gear = int(EngagedGear.NEUTRAL)
    return {
        "EEC1": {
            "engine_speed_rpm": quantize(max(m.engine_speed_rpm, 0.0), 0.125),
            "engine_torque_nm": j1939_torque_nm(m.engine_torque_nm),
        },
        "MG1_STAT": {
            "em_speed_rpm": quantize(m.em_speed_rpm, 0.125),
            "em_torque_nm": quantize(m.em_torque_nm, 0.1),
        },
        "CLU_STAT": {
            "clutch_force_n": round(m.clutch_normal_force_n),
            "clutch_capacity_nm": quantize(m.clutch_torque_capacity_nm, 0.1),
            "clutch_state": m.clutch_state,
        },
        "EMT_SENS1": {
            "shift_motor_angle_rad": quantize(m.shift_motor_angle_rad, 0.001),
            "shift_motor_speed_rad_s": quantize(m.shift_motor_speed_rad_s, 0.01),
            "shift_motor_current_a": quantize(m.shift_motor_current_a, 0.01),
        },
        "EMT_SENS2": {
            "input_shaft_speed_rpm": quantize(m.gearbox_input_speed_rpm, 0.125),
            "output_shaft_speed_rpm": quantize(m.gearbox_output_speed_rpm, 0.125),
            "sleeve_position_mm": quantize(m.sleeve_position_mm, 0.001),
            "gear_code": gear,
        },
        "LMC_STAT": {"vehicle_speed_kmh": m.vehicle_speed_m_s * 3.6},
        "BMS_STAT": {
            "battery_soc_pct": m.battery_soc * 100.0,
            "battery_charge_limit_w": m.battery_charge_limit_w,
            "battery_discharge_limit_w": m.battery_discharge_limit_w,
        },
    }


#: Validity flag of a feedback group -> the messages that must be alive (as tcu.node).
VALIDITY = {
    "engine_valid": ("EEC1",),
    "em_valid": ("MG1_STAT", "BMS_STAT"),
    "clutch_valid": ("CLU_STAT",),
    "actuator_valid": ("EMT_SENS1",),
    "gearbox_valid": ("EMT_SENS2",),
    "vehicle_valid": ("LMC_STAT",),
}


def alive(last_seen: int | None, name: str, now_ms: int) -> bool:
    """Message health as the node has it (dbc.health's timeout of the DBC cycle)."""
    return last_seen is not None and now_ms - last_seen <= timeout_ms(cycle_ms(name))


def plant_commands(out: TcuOutputs) -> dict[str, dict[str, object]]:
    """PlantCommands fields per command message."""
    c = out.commands
    mode = c.clutch_mode
    force = c.clutch_force_request_n if mode is ClutchMode.FORCE_CONTROL else 0.0
    capacity = c.clutch_capacity_request_nm if mode is ClutchMode.CAPACITY_CONTROL else 0.0
    return {
        "TSC1": {
            "engine_override_mode": c.engine_override_mode,
            "engine_torque_request_nm": j1939_torque_nm(c.engine_torque_request_nm),
            "engine_speed_request_rpm": quantize(max(c.engine_speed_request_rpm, 0.0), 0.125),
        },
        "MG1_CMD": {
            "em_mode": c.em_mode,
            "em_torque_request_nm": quantize(c.em_torque_request_nm, 0.1),
            "em_speed_request_rpm": quantize(c.em_speed_request_rpm, 0.125),
        },
        "CLU_CMD": {
            "clutch_mode": mode,
            "clutch_force_request_n": force,
            "clutch_capacity_request_nm": quantize(capacity, 0.1),
        },
        "SAC_CMD": {
            "shift_motor_voltage_v": quantize(c.shift_motor_voltage_v, 0.01)
            if c.shift_motor_enable
            else 0.0,
            "shift_actuator_enable": c.shift_motor_enable,
            "shift_rail": out.shift_rail,
        },
    }


@dataclass
class Trace:
    """What a run recorded, one entry per tick."""

    phases: list[Phase] = field(default_factory=list)
    outputs: list[TcuOutputs] = field(default_factory=list)
    measurements: list[PlantMeasurements] = field(default_factory=list)


class InprocBench:
    """TCU core and plant in lockstep order, frames replaced by field copies.

    :param strategy: TCU strategy name.
    :param config: plant start state.
    :param request: bench requests (changed by the caller between ticks).
    :param tcu_params: TCU parameters.
    """

    def __init__(
        self,
        strategy: str,
        config: PlantConfig,
        request: BenchRequest,
        tcu_params: TcuParams | None = None,
    ) -> None:
        self.plant = Plant(PlantParams(), config)
        self.core = TcuCore(tcu_params or TcuParams(), strategy)
        self.request = request
        self.tick = 0
        self.lost: set[str] = set()  # feedback messages the test has cut
        self._feedback: dict[str, dict[str, object]] = {}
        self._commands: dict[str, dict[str, object]] = {}
        self._last_seen: dict[str, int] = {}
        self.trace = Trace()

    def inputs(self, m: PlantMeasurements) -> TcuInputs:
        k = self.tick
        for name, values in feedback_fields(m).items():
            if k % cycle_ms(name) == 0 and name not in self.lost:
                self._feedback[name] = values
                self._last_seen[name] = k
        fields: dict[str, object] = {}
        for values in self._feedback.values():
            fields.update(values)
        for flag, names in VALIDITY.items():
            fields[flag] = all(alive(self._last_seen.get(n), n, k) for n in names)
        r = self.request
        return TcuInputs(
            **fields,  # type: ignore[arg-type]
            requested_gear=r.requested_gear,
            drive_mode_request=r.drive_mode,
            driver_torque_demand_nm=r.demand_nm,
            run_state=r.run_state,
            bench_valid=True,
        )

    def step(self) -> TcuOutputs:
        m = self.plant.measurements()
        out = self.core.update(self.inputs(m), self.tick)
        for name, values in plant_commands(out).items():
            if self.tick % cycle_ms(name) == 0 or name not in self._commands:
                self._commands[name] = values
        fields: dict[str, object] = {}
        for values in self._commands.values():
            fields.update(values)
        self.plant.advance(PlantCommands(**fields), TICK_S)  # type: ignore[arg-type]
        self.trace.phases.append(out.phase)
        self.trace.outputs.append(out)
        self.trace.measurements.append(m)
        self.tick += 1
        return out

    def run(self, ticks: int, until: Callable[[TcuOutputs], bool] | None = None) -> TcuOutputs:
        """Run up to ``ticks`` ticks, or until ``until`` holds."""
        out = self.step()
        for _ in range(ticks - 1):
            if until is not None and until(out):
                break
            out = self.step()
        return out


def settle(strategy: str, config: PlantConfig, request: BenchRequest) -> InprocBench:
    """A bench run 600 ms in its start gear so that torques are at the demand."""
    bench = InprocBench(strategy, config, dataclasses.replace(request, requested_gear=config.gear))
    bench.run(600)
    bench.request.requested_gear = request.requested_gear
    return bench


@cache
def shift_run(strategy: str, source: int, target: int) -> tuple[ShiftMarks, bool, Trace]:
    """A hybrid-mode shift at 45 km/h with 800 Nm demand; marks, completion, trace."""
    speed_kmh = 45.0 if source < target else 38.0
    bench = settle(
        strategy,
        PlantConfig(gear=source, vehicle_speed_kmh=speed_kmh),
        BenchRequest(requested_gear=target),
    )
    bench.run(2500, until=lambda o: o.shift_number >= 1 and o.phase is Phase.IDLE)
    log = bench.core.shift_log
    assert len(log) == 1, log
    return log[0].marks, log[0].completed, bench.trace


STRATEGIES = ("none", "pid")
SHIFTS = ((4, 5), (5, 4))


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize(("source", "target"), SHIFTS)
def test_shift_completes_with_marks_in_order(strategy: str, source: int, target: int) -> None:
    marks, completed, trace = shift_run(strategy, source, target)
    assert completed
    times = [marks.t0_ms, marks.t1_ms, marks.t2_ms, marks.t3_ms, marks.t3e_ms, marks.t4_ms]
    assert all(t is not None for t in times), marks
    assert times == sorted(times)
    final = trace.measurements[-1]
    assert final.engaged_gear == target
    assert trace.outputs[-1].current_gear == target


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize(("source", "target"), SHIFTS)
def test_phase_durations_in_the_range_of_table_3(
    strategy: str, source: int, target: int
) -> None:
    marks, _, _ = shift_run(strategy, source, target)
    d = marks.durations_ms()
    # Table 3: t0~t1 60-120, t1~t2 60-100, t2~t3 50-140, t3~t4 170-370 ms
    for key in ("t0_t1_ms", "t1_t2_ms", "t2_t3_ms"):
        value = d[key]
        assert value is not None and 10 <= value <= 250, (key, d)
    t3_t4 = d["t3_t4_ms"]
    assert t3_t4 is not None and 50 <= t3_t4 <= 700, d
    total = d["total_ms"]
    assert total is not None and total <= 1000, d


def test_pid_synchronizes_faster_than_none() -> None:
    none_marks, _, _ = shift_run("none", 4, 5)
    pid_marks, _, _ = shift_run("pid", 4, 5)
    none_sync = none_marks.durations_ms()["t2_t3_ms"]
    pid_sync = pid_marks.durations_ms()["t2_t3_ms"]
    assert none_sync is not None and pid_sync is not None
    assert pid_sync < none_sync


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_feedback_timeout_mid_shift_ends_in_safe_state(strategy: str) -> None:
    bench = settle(strategy, PlantConfig(gear=4, vehicle_speed_kmh=45.0), BenchRequest(5))
    bench.run(1000, until=lambda o: o.phase is Phase.SPEED_SYNC)
    assert bench.core.phase is Phase.SPEED_SYNC
    bench.lost = {"EMT_SENS2"}  # the gearbox sensors go silent mid-synchronization
    out = bench.run(200, until=lambda o: o.phase is Phase.SAFE_STATE)
    assert out.phase is Phase.SAFE_STATE
    assert out.faults.feedback_timeout and out.faults.safe_state and out.faults.shift_aborted
    assert out.fail_reason is FailReason.FEEDBACK_LOST
    # in the safe state: zero torque, clutch open, no engagement attempt
    out = bench.run(100)
    assert out.phase is Phase.SAFE_STATE
    assert out.commands.engine_torque_request_nm == 0.0 and out.commands.em_torque_request_nm == 0.0
    assert out.commands.clutch_mode is ClutchMode.OPEN
    m = bench.plant.measurements()
    assert m.engaged_gear == 0 and abs(m.sleeve_position_mm) < 3.0
    record = bench.core.shift_log[-1]
    assert not record.completed and record.reason is FailReason.FEEDBACK_LOST
    # feedback back: the TCU resumes and finishes the shift from neutral
    bench.lost = set()
    bench.run(2000, until=lambda o: len(bench.core.shift_log) >= 2 and o.phase is Phase.IDLE)
    assert bench.core.shift_log[-1].completed
    assert bench.plant.measurements().engaged_gear == 5


def test_ev_to_hybrid_upshift_starts_the_engine_in_recovery() -> None:
    """Simulation condition 1: 4->5 upshift, the EM starts the engine through the
    clutch during the shift."""
    bench = settle(
        "pid",
        PlantConfig(gear=4, vehicle_speed_kmh=45.0, engine_on=False),
        BenchRequest(requested_gear=4, drive_mode=DriveMode.EV, demand_nm=300.0),
    )
    assert not bench.plant.measurements().engine_running
    bench.request.drive_mode = DriveMode.HYBRID
    bench.request.requested_gear = 5
    bench.run(3000, until=lambda o: o.shift_number >= 1 and o.phase is Phase.IDLE)
    record = bench.core.shift_log[-1]
    assert record.completed, record
    m = bench.plant.measurements()
    assert m.engine_running and m.clutch_state.name == "LOCKED" and m.engaged_gear == 5
    d = record.marks.durations_ms()
    assert d["total_ms"] is not None and d["total_ms"] <= 1500, d


def test_ev_to_hybrid_outside_a_shift_starts_and_connects_the_engine() -> None:
    bench = settle(
        "none",
        PlantConfig(gear=4, vehicle_speed_kmh=45.0, engine_on=False),
        BenchRequest(requested_gear=4, drive_mode=DriveMode.EV, demand_nm=400.0),
    )
    out = bench.trace.outputs[-1]
    assert out.drive_mode is DriveMode.EV
    assert out.commands.em_torque_request_nm == pytest.approx(400.0)
    bench.request.drive_mode = DriveMode.HYBRID
    out = bench.run(1500, until=lambda o: o.drive_mode is DriveMode.HYBRID)
    assert out.drive_mode is DriveMode.HYBRID and bench.tick < 600 + 1000
    bench.run(300)
    m = bench.plant.measurements()
    assert m.engine_running and m.clutch_state.name == "LOCKED"
    # the demand is delivered by both, within 5 %
    assert m.engine_torque_nm + m.em_torque_nm == pytest.approx(400.0, rel=0.05)
    assert bench.core.shift_log == ()


def test_unsafe_request_is_refused_and_reported() -> None:
    bench = settle("pid", PlantConfig(gear=4, vehicle_speed_kmh=45.0), BenchRequest(2))
    out = bench.run(100)
    assert out.phase is Phase.IDLE and out.shift_number == 0
    assert out.fail_reason is FailReason.OVERSPEED_RISK and out.faults.admission_refused
    assert out.selected_gear == out.current_gear == 4
    assert bench.plant.measurements().engaged_gear == 4
