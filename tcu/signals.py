"""The TCU's signal types: what its parts exchange on every tick, in physical units.

* :class:`TcuInputs`: the decoded feedback and bench requests (the node fills it from
  the bus, :func:`tcu.node.inputs_from_bus`);
* :class:`ActuatorCommands`: what the TCU commands every tick (TSC1, MG1_CMD, CLU_CMD,
  SAC_CMD): the supervisor's outside shifts, a phase controller's during one;
* :class:`TorqueSplit`: the supervisor's torque targets;
* :class:`ShiftContext` and :class:`PhaseInputs`: what a phase controller of a strategy
  gets on each call (:mod:`tcu.strategies.base`);
* derived signals: whether the engine runs, the torque the clutch passes and the torque
  at the gearbox input, the speed at the dog teeth and the input speed of synchronism.

The command and state enumerations are the bus's (:mod:`dbc.enums`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dbc.enums import (
    ClutchMode,
    ClutchState,
    DriveMode,
    EmMode,
    EngagedGear,
    EngineOverrideMode,
    RunState,
)
from tcu.params import TcuParams


@dataclass(frozen=True, slots=True)
class MassGradeEstimate:
    """The vehicle mass and road grade estimate (:mod:`tcu.mass_grade`), held while
    gated off."""

    mass_kg: float
    grade_rad: float
    #: The mass's standard error, kg.
    mass_std_kg: float
    converged: bool
    #: RLS updates so far and the time spent gated on with excitation, s.
    updates: int = 0
    excited_s: float = 0.0
    #: Not converged, but the data already place the truck below the prior mass: the
    #: estimate's upper bound for the noise (mass plus
    #: :attr:`~tcu.mass_grade.MassGradeCalibration.lighter_sigmas` standard errors;
    #: the tip-in's bias is not in it), kg; ``None`` otherwise
    #: (:func:`tcu.mass_grade.jerk_bound_mass_kg`).
    lighter_bound_kg: float | None = None

    @property
    def grade_deg(self) -> float:
        return math.degrees(self.grade_rad)


@dataclass(frozen=True, slots=True)
class TcuInputs:
    """Decoded feedback and bench requests, in physical units (the node fills it).

    Validity flags say whether the messages of a group are alive and pass E2E (the
    node sets them from its message health). They default to ``False``: a field left
    out means "not received".
    """

    # Engine (EEC1)
    engine_speed_rpm: float = 0.0
    #: Actual net brake torque, Nm (ActualEngPercentTorque + high-res part).
    engine_torque_nm: float = 0.0
    # EM inverter (MG1_STAT)
    em_speed_rpm: float = 0.0
    em_torque_nm: float = 0.0
    # Clutch (CLU_STAT)
    clutch_force_n: float = 0.0
    #: Kinetic torque capacity, Nm.
    clutch_capacity_nm: float = 0.0
    clutch_state: ClutchState = ClutchState.OPEN
    # Shift actuator (EMT_SENS1)
    shift_motor_angle_rad: float = 0.0
    shift_motor_speed_rad_s: float = 0.0
    shift_motor_current_a: float = 0.0
    # Gearbox (EMT_SENS2)
    input_shaft_speed_rpm: float = 0.0
    output_shaft_speed_rpm: float = 0.0
    sleeve_position_mm: float = 0.0
    #: EngagedGear: 0 neutral, 1..8, 9 in transit (finger between rails), 10 butting.
    gear_code: int = EngagedGear.NEUTRAL
    # Load motor (LMC_STAT)
    vehicle_speed_kmh: float = 0.0
    # Battery (BMS_STAT)
    battery_soc_pct: float = 0.0
    battery_charge_limit_w: float = 0.0
    battery_discharge_limit_w: float = 0.0
    # Bench requests (TC1, BENCH_CTRL)
    requested_gear: int = 0
    shift_inhibit: bool = False
    disengage_request: bool = False
    drive_mode_request: DriveMode = DriveMode.EV
    #: Driver's demand at the gearbox input, Nm.
    driver_torque_demand_nm: float = 0.0
    run_state: RunState = RunState.STOP
    # Validity of the groups: EEC1; MG1_STAT (with BMS_STAT, whose limits bound the EM
    # torque); CLU_STAT; EMT_SENS1; EMT_SENS2; TC1 and BENCH_CTRL.
    engine_valid: bool = False
    em_valid: bool = False
    clutch_valid: bool = False
    actuator_valid: bool = False
    gearbox_valid: bool = False
    #: LMC_STAT (the wheel-based vehicle speed; only the mass estimator reads it)
    vehicle_valid: bool = False
    bench_valid: bool = False
    # Faults the node detects (reported in TCU_STAT, not acted on by the core).
    e2e_error: bool = False
    foreign_source: bool = False
    deadline_miss: bool = False
    #: A frame under the TCU's own source address that it did not send was heard within
    #: the fault hold time (J1939-81 address conflict; reported in TCU_STAT).
    address_conflict: bool = False
    #: Such frames were the TCU's own messages (TSC1, MG1_CMD, ..., TCU_STAT): a second
    #: controller on the bus. The core acts on it: its safe state (tcu.sequencer).
    second_controller: bool = False

    @property
    def feedback_valid(self) -> bool:
        """All plant feedback groups needed to shift are valid."""
        return (
            self.engine_valid
            and self.em_valid
            and self.clutch_valid
            and self.actuator_valid
            and self.gearbox_valid
        )


@dataclass(frozen=True, slots=True)
class ActuatorCommands:
    """What the TCU commands every tick (TSC1, MG1_CMD, CLU_CMD, SAC_CMD).

    Defaults are the safe commands: engine torque override at 0 Nm (the engine's idle
    governor keeps it running), EM torque 0, clutch open, shift motor bridge disabled.
    The rail is chosen by the core, not here.
    """

    engine_override_mode: EngineOverrideMode = EngineOverrideMode.TORQUE_CONTROL
    engine_torque_request_nm: float = 0.0
    engine_speed_request_rpm: float = 0.0
    em_mode: EmMode = EmMode.TORQUE
    em_torque_request_nm: float = 0.0
    em_speed_request_rpm: float = 0.0
    clutch_mode: ClutchMode = ClutchMode.OPEN
    clutch_force_request_n: float = 0.0
    #: Kinetic capacity request, Nm (CAPACITY_CONTROL mode).
    clutch_capacity_request_nm: float = 0.0
    shift_motor_voltage_v: float = 0.0
    shift_motor_enable: bool = False
    #: The share of ``em_torque_request_nm`` that is active damping of the driveline
    #: shuffle (imsr's experimental shuffle damper), Nm: zero-mean, so the sequencer
    #: judges the drive torque without it.
    em_damping_nm: float = 0.0


@dataclass(frozen=True, slots=True)
class TorqueSplit:
    """The supervisor's steady-state torque targets at this tick (outside shifts they
    are commanded; during a shift, recovery returns to them)."""

    #: Engine brake torque target, Nm.
    engine_torque_nm: float = 0.0
    #: EM torque target, Nm.
    em_torque_nm: float = 0.0
    #: The engine drives through a locked clutch.
    engine_connected: bool = False
    #: Kinetic capacity request that keeps the clutch locked, Nm.
    clutch_lock_capacity_nm: float = 0.0
    #: The drive mode the TCU runs (TCU_STAT), and whether the requested mode uses the
    #: engine (it may still have to be started).
    drive_mode: DriveMode = DriveMode.EV
    engine_needed: bool = False

    @property
    def total_nm(self) -> float:
        """Torque target at the gearbox input, Nm (engine through a locked clutch)."""
        return self.em_torque_nm + (self.engine_torque_nm if self.engine_connected else 0.0)


@dataclass(frozen=True, slots=True)
class ShiftContext:
    """What a shift is: fixed from t0 to its end."""

    number: int
    source_gear: int
    target_gear: int
    t0_ms: int
    #: The engine was running at t0 (its clutch has to be opened and closed again).
    engine_running_at_start: bool
    #: The mass and grade estimate at t0 (:mod:`tcu.mass_grade`; held during the
    #: shift), ``None`` if the core has none (a context built by hand).
    vehicle: MassGradeEstimate | None = None


@dataclass(frozen=True, slots=True)
class PhaseInputs:
    """Everything a phase controller gets on each call."""

    tcu: TcuInputs
    context: ShiftContext
    targets: TorqueSplit
    #: Commands sent on the previous tick (a phase starts from them without a bump).
    previous: ActuatorCommands
    phase_start_ms: int
    now_ms: int
    #: Time since the previous update, s (1 ms on the bench).
    dt_s: float

    @property
    def time_in_phase_ms(self) -> int:
        """Time since the phase was entered, ms."""
        return self.now_ms - self.phase_start_ms


# ----------------------------------------------------------------- derived signals
def engine_running(inputs: TcuInputs, params: TcuParams) -> bool:
    """Whether the engine runs (valid EEC1 and at least its running speed).

    :param inputs: decoded feedback.
    :param params: TCU parameters.
    """
    return inputs.engine_valid and inputs.engine_speed_rpm >= params.plant.engine.running_speed_rpm


def clutch_torque_estimate_nm(inputs: TcuInputs) -> float:
    """Torque the clutch passes to the input shaft, Nm (positive: engine drives).

    Locked: the engine's brake torque (minus its inertia torque, neglected: 1.52 kg m^2
    at the 15 rad/s^2 of 1 m/s^2 in 4th gear is 23 Nm). Slipping: the kinetic capacity
    with the sign of the slip. Open: zero.

    :param inputs: decoded feedback.
    """
    if inputs.clutch_state is ClutchState.LOCKED:
        return inputs.engine_torque_nm
    if inputs.clutch_state is ClutchState.SLIPPING:
        slip = inputs.engine_speed_rpm - inputs.input_shaft_speed_rpm
        return math.copysign(inputs.clutch_capacity_nm, slip) if slip != 0.0 else 0.0
    return 0.0


def input_torque_estimate_nm(inputs: TcuInputs) -> float:
    """Torque at the gearbox input, Nm: EM torque plus the clutch torque.

    :param inputs: decoded feedback.
    """
    return inputs.em_torque_nm + clutch_torque_estimate_nm(inputs)


def dog_slip_rpm(inputs: TcuInputs, gear: int, params: TcuParams) -> float:
    """Relative speed at the dog teeth of a gear, loose gear minus main shaft, rpm.

    :param inputs: decoded feedback.
    :param gear: gear 1..8.
    :param params: TCU parameters.
    :raises ValueError: if the gear does not exist.
    """
    return (
        inputs.input_shaft_speed_rpm / params.plant.gearbox.ratio(gear)
        - inputs.output_shaft_speed_rpm
    )


def sync_reference_rpm(inputs: PhaseInputs, params: TcuParams) -> float:
    """Input-shaft speed at which the target gear's dog teeth have no relative speed.

    :param inputs: phase inputs (a shift to a gear).
    :param params: TCU parameters.
    :raises ValueError: for a shift to neutral (no target ratio).
    """
    ratio = params.plant.gearbox.ratio(inputs.context.target_gear)
    return ratio * inputs.tcu.output_shaft_speed_rpm
