"""Strategy ``none``: no active control, a calibrated open-loop baseline.

What a calibration engineer would ship without closed loops (docs/design.md section 6),
each profile calibrated on the nominal bench (:mod:`tcu.params`) so that shifts
complete, only slower and rougher than with feedback:

* TORQUE_UNLOAD (:class:`tcu.ramps.TorqueUnloadRamps`): engine and EM torque ramp to
  zero, the clutch opened with them;
* PICKUP (:class:`PickupProfile`): a breakaway voltage until the motor angle says the
  teeth are out of mesh, a travel voltage towards neutral until a cut-off near
  neutral, then the shorted bridge brakes and the detent centres the sleeve;
* SPEED_SYNC (:class:`SyncPulse`): a feed-forward EM torque pulse of a fixed size,
  sized by the nominal input inertia for the speed step, plus the nominal drag; fired
  again for a remaining error after a settle time; no engine speed control;
* ENGAGE (:class:`EngageProfile`): a fixed voltage towards the target gear until a
  cut-off depth, the EM holding the drag feed-forward until the teeth mesh;
* TORQUE_RECOVERY (:class:`tcu.ramps.TorqueRecoveryRamps`): clutch, EM and engine
  torque ramps (no engine speed control).

Unload and recovery are shared with ``pid``, which differs only in its closed loops.
"""

from __future__ import annotations

import math

from dbc.enums import Phase, StrategyId
from tcu.params import RAD_S_PER_RPM, TcuParams
from tcu.ramps import TorqueRecoveryRamps, TorqueUnloadRamps, em_limited
from tcu.signals import ActuatorCommands, PhaseInputs, sync_reference_rpm
from tcu.strategies.base import PhaseController, Strategy


def sleeve_from_angle_mm(inputs: PhaseInputs, params: TcuParams) -> float:
    """Sleeve position from the shift motor angle (EMT_SENS1, every 1 ms), mm.

    The motor angle is the fast, fine measurement (0.001 rad = 0.8 um); EMT_SENS2's
    sleeve position comes every 5 ms and is used for the phase conditions only.

    :param inputs: phase inputs.
    :param params: TCU parameters.
    """
    return params.plant.sleeve.position_mm(inputs.tcu.shift_motor_angle_rad)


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
