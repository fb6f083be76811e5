"""Strategy ``none``: no active control, a calibrated open-loop baseline.

What a calibration engineer would ship without closed loops (DESIGN.md section 6),
each profile calibrated on the nominal bench (:mod:`tcu.params`) so that shifts
complete, only slower and rougher than with feedback:

* TORQUE_UNLOAD (:class:`TorqueUnloadRamps`): engine and EM torque ramp to zero (a
  ramp length per source gear: longer in low gears, where the driveline winds up); the
  clutch capacity follows the engine torque ramp (trailing it by a calibrated delay)
  with a margin while its reserve ramps out, so the clutch opens as the engine torque
  dies;
* PICKUP (:class:`PickupProfile`): a breakaway voltage until the motor angle says the
  teeth are out of mesh, a travel voltage towards neutral until a cut-off near
  neutral, then the shorted bridge brakes and the detent centres the sleeve;
* SPEED_SYNC (:class:`SyncPulse`): a feed-forward EM torque pulse of a fixed size,
  sized by the nominal input inertia for the speed step, plus the nominal drag; fired
  again for a remaining error after a settle time; no engine speed control;
* ENGAGE (:class:`EngageProfile`): a fixed voltage towards the target gear until a
  cut-off depth, the EM holding the drag feed-forward until the teeth mesh;
* TORQUE_RECOVERY (:class:`TorqueRecoveryRamps`): clutch capacity ramp, EM torque ramp,
  engine torque ramp once the clutch is locked (the clutch pulls the engine to the new
  speed: no engine speed control); in an EV-to-hybrid shift the clutch cranks the
  engine (:class:`tcu.supervisor.EngineConnect` without speed control).

Unload and recovery are shared with ``pid``, which differs only in its closed loops.
"""

from __future__ import annotations

import math

from dbc.enums import ClutchMode, ClutchState, EmMode, EngineOverrideMode, Phase, StrategyId
from tcu.blocks import Ramp, clamp
from tcu.params import RAD_S_PER_RPM, TcuParams
from tcu.strategies.base import (
    ActuatorCommands,
    PhaseController,
    PhaseInputs,
    Strategy,
    engine_running,
)
from tcu.supervisor import ConnectStage, EngineConnect, torque_limits


def sleeve_from_angle_mm(inputs: PhaseInputs, params: TcuParams) -> float:
    """Sleeve position from the shift motor angle (EMT_SENS1, every 1 ms), mm.

    The motor angle is the fast, fine measurement (0.001 rad = 0.8 um); EMT_SENS2's
    sleeve position comes every 5 ms and is used for the phase conditions only.

    :param inputs: phase inputs.
    :param params: TCU parameters.
    """
    return params.plant.sleeve.position_mm(inputs.tcu.shift_motor_angle_rad)


def sync_reference_rpm(inputs: PhaseInputs, params: TcuParams) -> float:
    """Input-shaft speed at which the target gear's dog teeth have no relative speed.

    :param inputs: phase inputs (a shift to a gear).
    :param params: TCU parameters.
    :raises ValueError: for a shift to neutral (no target ratio).
    """
    ratio = params.plant.gearbox.ratio(inputs.context.target_gear)
    return ratio * inputs.tcu.output_shaft_speed_rpm


def em_limited(torque_nm: float, inputs: PhaseInputs, params: TcuParams) -> float:
    """An EM torque request within the EM's present limits.

    :param torque_nm: wanted torque.
    :param inputs: phase inputs.
    :param params: TCU parameters.
    """
    limits = torque_limits(inputs.tcu, params)
    return clamp(torque_nm, limits.em_min_nm, limits.em_max_nm)


class TorqueUnloadRamps(PhaseController):
    """Phase 1 of ``none`` and ``pid``: torque ramps to zero, clutch opened with them.

    :param params: TCU parameters.
    """

    def __init__(self, params: TcuParams) -> None:
        self.params = params
        self._engine = Ramp(params.unload.ramp_ms(0))
        self._em = Ramp(params.unload.ramp_ms(0))
        self._reserve = Ramp(params.unload.ramp_ms(0))
        self._clutch_closed = False

    def reset(self, inputs: PhaseInputs) -> None:
        duration = self.params.unload.ramp_ms(inputs.context.source_gear)
        for ramp in (self._engine, self._em, self._reserve):
            ramp.duration_ms = duration
        prev = inputs.previous
        engine_start = (
            prev.engine_torque_request_nm
            if prev.engine_override_mode is EngineOverrideMode.TORQUE_CONTROL
            else inputs.tcu.engine_torque_nm
        )
        self._engine.reset(engine_start, 0.0, inputs.now_ms)
        self._em.reset(prev.em_torque_request_nm, 0.0, inputs.now_ms)
        self._clutch_closed = prev.clutch_mode is not ClutchMode.OPEN
        reserve = self.params.supervisor.clutch_reserve_nm if self._clutch_closed else 0.0
        self._reserve.reset(reserve, 0.0, inputs.now_ms)

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        now = inputs.now_ms
        engine = self._engine.update(now)
        capacity = 0.0
        if self._clutch_closed:
            cal, c = self.params.unload, self.params.plant.clutch
            # the clutch pressure ramp trails the engine torque ramp by a calibrated
            # delay (the engine's torque lags its request)
            carried = abs(self._engine.update(now - cal.clutch_delay_ms))
            static = cal.clutch_margin * carried + self._reserve.update(now)
            capacity = min(static / c.static_to_kinetic, c.max_capacity_nm)
            if capacity < 1.0:
                capacity = 0.0
        return ActuatorCommands(
            engine_torque_request_nm=engine,
            em_torque_request_nm=em_limited(self._em.update(now), inputs, self.params),
            clutch_mode=ClutchMode.CAPACITY_CONTROL if capacity > 0.0 else ClutchMode.OPEN,
            clutch_capacity_request_nm=capacity,
        )


class PickupProfile(PhaseController):
    """Phase 2 of ``none``: breakaway voltage until out of mesh, travel voltage to
    neutral, cut off near neutral.

    :param params: TCU parameters.
    """

    def __init__(self, params: TcuParams) -> None:
        self.params = params
        self._side = 0.0
        self._driving = False

    def reset(self, inputs: PhaseInputs) -> None:
        position = sleeve_from_angle_mm(inputs, self.params)
        self._side = math.copysign(1.0, position)
        self._driving = abs(position) > self.params.pickup.cutoff_mm

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        cal = self.params.pickup
        depth = self._side * sleeve_from_angle_mm(inputs, self.params)
        if self._driving and depth <= cal.cutoff_mm:
            self._driving = False
        voltage = 0.0
        if self._driving:
            voltage = cal.breakaway_voltage_v if depth > cal.out_of_mesh_mm else cal.voltage_v
        return ActuatorCommands(shift_motor_voltage_v=-self._side * voltage,
                                shift_motor_enable=True)


class SyncPulse(PhaseController):
    """Phase 3 of ``none``: feed-forward EM torque pulse sized by the speed step.

    :param params: TCU parameters.
    """

    def __init__(self, params: TcuParams) -> None:
        self.params = params
        self._pulse_torque = 0.0
        self._pulse_end_ms = 0
        self._next_check_ms = 0

    def reset(self, inputs: PhaseInputs) -> None:
        self._fire(inputs, self.params.sync.pulse_torque_nm)

    def _fire(self, inputs: PhaseInputs, largest_torque_nm: float) -> None:
        cal = self.params.sync
        inertia = self.params.plant.gearbox.input_inertia_kg_m2
        step_rpm = sync_reference_rpm(inputs, self.params) - inputs.tcu.input_shaft_speed_rpm
        step_rad_s = step_rpm * RAD_S_PER_RPM
        # a correction pulse lasts at least settle_ms so that its length is not
        # dominated by the 5 ms cycle of MG1_CMD
        torque = min(largest_torque_nm, inertia * abs(step_rad_s) / (cal.settle_ms * 1e-3))
        duration_ms = (
            round(inertia * abs(step_rad_s) / torque * 1e3) if torque > 0.0 else 0
        )
        if duration_ms < cal.min_pulse_ms:
            duration_ms = 0
        self._pulse_torque = math.copysign(torque, step_rad_s)
        self._pulse_end_ms = inputs.now_ms + duration_ms
        self._next_check_ms = self._pulse_end_ms + cal.settle_ms

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        now = inputs.now_ms
        if now >= self._next_check_ms:
            slip = abs(
                inputs.tcu.input_shaft_speed_rpm / self.params.plant.gearbox.ratio(
                    inputs.context.target_gear
                )
                - inputs.tcu.output_shaft_speed_rpm
            )
            if slip > self.params.sequencer.sync_tolerance_rpm:
                self._fire(inputs, self.params.sync.pulse_torque_nm)
            else:
                self._next_check_ms = now + self.params.sync.settle_ms
        drag = self.params.plant.gearbox.input_drag_nm(inputs.tcu.input_shaft_speed_rpm)
        torque = drag + (self._pulse_torque if now < self._pulse_end_ms else 0.0)
        return ActuatorCommands(em_torque_request_nm=em_limited(torque, inputs, self.params))


class EngageProfile(PhaseController):
    """Phase 4 of ``none``: fixed voltage into the target gear, cut off at a depth.

    The EM keeps the nominal drag feed-forward until the teeth mesh, then zero.

    :param params: TCU parameters.
    """

    def __init__(self, params: TcuParams) -> None:
        self.params = params
        self._side = 1.0
        self._driving = True

    def reset(self, inputs: PhaseInputs) -> None:
        self._side = float(self.params.plant.gearbox.side_of(inputs.context.target_gear))
        self._driving = True

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        cal = self.params.engage
        if self._driving and self._side * sleeve_from_angle_mm(inputs, self.params) >= (
            cal.cutoff_mm
        ):
            self._driving = False
        em = 0.0
        if inputs.tcu.gear_code != inputs.context.target_gear:
            em = self.params.plant.gearbox.input_drag_nm(inputs.tcu.input_shaft_speed_rpm)
        return ActuatorCommands(
            em_torque_request_nm=em_limited(em, inputs, self.params),
            shift_motor_voltage_v=self._side * cal.voltage_v if self._driving else 0.0,
            shift_motor_enable=True,
        )


class TorqueRecoveryRamps(PhaseController):
    """Phase 5 of ``none`` and ``pid``: clutch, EM and engine torque ramps.

    * EM: ramp from its request at t3e to its target over ``em_ramp_ms`` (the ramp's
      end follows the target as the demand changes);
    * engine to be connected and running: clutch capacity ramp to the lock capacity
      over ``clutch_ramp_ms``; the engine torque stays at zero until the clutch locks
      or ``engine_delay_ms`` has passed, then ramps to its target over
      ``engine_ramp_ms``;
    * engine to be connected but off (EV to hybrid): the clutch cranks it
      (:class:`tcu.supervisor.EngineConnect`, no speed control), the EM adding the
      torque the clutch takes; then the same engine ramp.

    :param params: TCU parameters.
    """

    def __init__(self, params: TcuParams) -> None:
        self.params = params
        cal = params.recovery
        self._em = Ramp(cal.em_ramp_ms)
        self._clutch = Ramp(cal.clutch_ramp_ms)
        self._engine = Ramp(cal.engine_ramp_ms)
        self._connect = EngineConnect(params, speed_control=False)
        self._engine_ramping = False
        self._starting = False
        self._handed_over = False

    def reset(self, inputs: PhaseInputs) -> None:
        now = inputs.now_ms
        self._clutch.reset(inputs.tcu.clutch_capacity_nm, 0.0, now)
        self._engine_ramping = False
        self._handed_over = False
        self._starting = inputs.targets.engine_connected and not engine_running(
            inputs.tcu, self.params
        )
        em_target = inputs.targets.total_nm if self._starting else inputs.targets.em_torque_nm
        self._em.reset(inputs.previous.em_torque_request_nm, em_target, now)
        if self._starting:
            self._connect.reset(inputs.tcu, now)

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        now = inputs.now_ms
        targets = inputs.targets
        if self._starting and not self._handed_over:
            if inputs.tcu.clutch_state is ClutchState.LOCKED:
                # engine connected: the EM hands its share over with a ramp
                self._handed_over = True
                self._em.reset(self._em.update(now), targets.em_torque_nm, now)
            else:
                # the engine delivers nothing yet: the EM aims at the whole demand
                self._em.end = targets.total_nm
        else:
            self._em.end = targets.em_torque_nm
        em = self._em.update(now)
        if not targets.engine_connected:
            return ActuatorCommands(em_torque_request_nm=em_limited(em, inputs, self.params))

        capacity_target = targets.clutch_lock_capacity_nm
        compensation = 0.0
        if self._starting:
            step = self._connect.update(inputs.tcu, capacity_target, now)
            capacity = step.clutch_capacity_nm
            engine = step.engine_torque_nm
            compensation = step.em_compensation_nm
            if step.stage in (ConnectStage.DONE, ConnectStage.FAILED):
                self._starting = False
                self._clutch.reset(capacity, capacity_target, now - self._clutch.duration_ms)
            if inputs.tcu.clutch_state is ClutchState.LOCKED and not self._engine_ramping:
                self._engine_ramping = True
                self._engine.reset(engine, targets.engine_torque_nm, now)
            if self._engine_ramping:
                self._engine.end = targets.engine_torque_nm
                engine = self._engine.update(now)
        else:
            self._clutch.end = capacity_target
            capacity = self._clutch.update(now)
            locked = inputs.tcu.clutch_state is ClutchState.LOCKED
            delay_over = now - inputs.phase_start_ms >= self.params.recovery.engine_delay_ms
            if not self._engine_ramping and (locked or delay_over):
                self._engine_ramping = True
                self._engine.reset(0.0, targets.engine_torque_nm, now)
            self._engine.end = targets.engine_torque_nm
            engine = self._engine.update(now) if self._engine_ramping else 0.0
        return ActuatorCommands(
            engine_override_mode=EngineOverrideMode.TORQUE_CONTROL,
            engine_torque_request_nm=engine,
            em_mode=EmMode.TORQUE,
            em_torque_request_nm=em_limited(em + compensation, inputs, self.params),
            clutch_mode=ClutchMode.CAPACITY_CONTROL if capacity > 0.0 else ClutchMode.OPEN,
            clutch_capacity_request_nm=max(capacity, 0.0),
        )


def build(params: TcuParams) -> Strategy:
    """The ``none`` strategy.

    :param params: TCU parameters.
    """
    return Strategy(
        id=StrategyId.NONE,
        controllers={
            Phase.TORQUE_UNLOAD: TorqueUnloadRamps(params),
            Phase.PICKUP: PickupProfile(params),
            Phase.SPEED_SYNC: SyncPulse(params),
            Phase.ENGAGE: EngageProfile(params),
            Phase.TORQUE_RECOVERY: TorqueRecoveryRamps(params),
        },
    )
