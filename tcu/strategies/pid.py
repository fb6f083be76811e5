"""Strategy ``pid``: ``none`` plus PID loops where the paper's PID baseline has them.

* PICKUP and ENGAGE (:class:`PositionPid`): PID position control of the shift motor
  angle (EMT_SENS1, 1 ms) on a reference that moves from the present angle to the
  target (neutral, or the target gear's engaged position) at a fixed rate; output the
  motor voltage within the 24 V supply, anti-windup by clamping, filtered derivative on
  the measurement. During ENGAGE the EM keeps the speed loop running until the teeth
  mesh.
* SPEED_SYNC (:class:`SpeedPid`): PID speed control of the EM on the input shaft, with
  the reference ``i_target * n_out`` and the nominal drag as feed-forward; output the
  EM torque request within the EM's present torque and battery limits.
* TORQUE_UNLOAD and TORQUE_RECOVERY: the same ramps as ``none`` (no engine speed
  control, which is what the paper's PID lacks in recovery).

Gains: :class:`tcu.params.PidCalibration`, tuned by ``bench tune pid`` (:mod:`bench.tuning.pid`).
"""

from __future__ import annotations

from dbc.enums import Phase, StrategyId
from tcu.blocks import Pid, RateLimiter
from tcu.params import RAD_S_PER_RPM, PidGains, TcuParams
from tcu.ramps import TorqueRecoveryRamps, TorqueUnloadRamps
from tcu.signals import ActuatorCommands, PhaseInputs, sync_reference_rpm
from tcu.strategies.base import PhaseController, Strategy
from tcu.supervisor import torque_limits


class SpeedPid:
    """The EM speed loop of ``pid`` (shared by SPEED_SYNC and ENGAGE).

    :param params: TCU parameters.
    :param gains: speed-loop gains (default: the calibration's).
    """

    def __init__(self, params: TcuParams, gains: PidGains | None = None) -> None:
        self.params = params
        g = gains or params.pid.speed
        peak = params.plant.electric_machine.peak_torque_nm
        self.pid = Pid(g.kp, g.ki, g.kd, g.derivative_filter_s, -peak, peak)

    def reset(self, integral_nm: float = 0.0) -> None:
        """Clear the loop; the integrator starts at ``integral_nm``.

        :param integral_nm: initial integrator output, Nm.
        """
        self.pid.reset(integral_nm)

    def torque_nm(self, inputs: PhaseInputs) -> float:
        """EM torque request of this tick, Nm.

        :param inputs: phase inputs (a shift to a gear).
        """
        limits = torque_limits(inputs.tcu, self.params)
        self.pid.set_limits(limits.em_min_nm, limits.em_max_nm)
        reference = sync_reference_rpm(inputs, self.params) * RAD_S_PER_RPM
        measured = inputs.tcu.input_shaft_speed_rpm * RAD_S_PER_RPM
        drag = self.params.plant.gearbox.input_drag_nm(inputs.tcu.input_shaft_speed_rpm)
        return self.pid.update(reference, measured, inputs.dt_s, feed_forward=drag)


class SpeedSyncPid(PhaseController):
    """Phase 3 of ``pid``: EM speed control to the target gear's speed.

    :param loop: the speed loop (shared with ENGAGE).
    """

    def __init__(self, loop: SpeedPid) -> None:
        self.loop = loop

    def reset(self, inputs: PhaseInputs) -> None:
        self.loop.reset(0.0)

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        return ActuatorCommands(em_torque_request_nm=self.loop.torque_nm(inputs))


class PositionPid:
    """Shift motor angle loop on a rate-limited reference.

    :param params: TCU parameters.
    :param gains: position-loop gains (default: the calibration's).
    """

    def __init__(self, params: TcuParams, gains: PidGains | None = None) -> None:
        self.params = params
        g = gains or params.pid.position
        supply = params.plant.shift_motor.supply_voltage_v
        self.pid = Pid(g.kp, g.ki, g.kd, g.derivative_filter_s, -supply, supply)
        self.reference = RateLimiter(params.pid.position_reference_rate_rad_s)
        self.target_rad = 0.0

    def reset(self, angle_rad: float, target_rad: float) -> None:
        """Start a move from the present angle to a target angle.

        :param angle_rad: present motor angle.
        :param target_rad: target motor angle.
        """
        self.pid.reset(0.0)
        self.reference.reset(angle_rad)
        self.target_rad = target_rad

    def voltage_v(self, angle_rad: float, dt_s: float) -> float:
        """Motor voltage of this tick, V.

        :param angle_rad: measured motor angle.
        :param dt_s: step, s.
        """
        reference = self.reference.update(self.target_rad, dt_s)
        return self.pid.update(reference, angle_rad, dt_s)


class PickupPid(PhaseController):
    """Phase 2 of ``pid``: position control of the motor angle to neutral.

    :param loop: the position loop.
    """

    def __init__(self, loop: PositionPid) -> None:
        self.loop = loop

    def reset(self, inputs: PhaseInputs) -> None:
        self.loop.reset(inputs.tcu.shift_motor_angle_rad, 0.0)

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        voltage = self.loop.voltage_v(inputs.tcu.shift_motor_angle_rad, inputs.dt_s)
        return ActuatorCommands(shift_motor_voltage_v=voltage, shift_motor_enable=True)


class EngagePid(PhaseController):
    """Phase 4 of ``pid``: position control into the target gear; the EM speed loop
    holds the synchronization until the teeth mesh.

    :param params: TCU parameters.
    :param position: the position loop.
    :param speed: the speed loop (shared with SPEED_SYNC, not reset here).
    """

    def __init__(self, params: TcuParams, position: PositionPid, speed: SpeedPid) -> None:
        self.params = params
        self.position = position
        self.speed = speed

    def reset(self, inputs: PhaseInputs) -> None:
        target = inputs.context.target_gear
        sleeve = self.params.plant.sleeve
        target_rad = self.params.plant.gearbox.side_of(target) * sleeve.angle_rad(
            sleeve.engaged_position_mm
        )
        self.position.reset(inputs.tcu.shift_motor_angle_rad, target_rad)

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        em = 0.0
        if inputs.tcu.gear_code != inputs.context.target_gear:
            em = self.speed.torque_nm(inputs)
        voltage = self.position.voltage_v(inputs.tcu.shift_motor_angle_rad, inputs.dt_s)
        return ActuatorCommands(
            em_torque_request_nm=em, shift_motor_voltage_v=voltage, shift_motor_enable=True
        )


def build(params: TcuParams) -> Strategy:
    """The ``pid`` strategy.

    :param params: TCU parameters.
    """
    position = PositionPid(params)
    speed = SpeedPid(params)
    return Strategy(
        id=StrategyId.PID,
        controllers={
            Phase.TORQUE_UNLOAD: TorqueUnloadRamps(params),
            Phase.PICKUP: PickupPid(position),
            Phase.SPEED_SYNC: SpeedSyncPid(speed),
            Phase.ENGAGE: EngagePid(params, position, speed),
            Phase.TORQUE_RECOVERY: TorqueRecoveryRamps(params),
        },
    )
