"""Torque ramps of unload and recovery: the phase controllers ``none`` and ``pid``
share for TORQUE_UNLOAD and TORQUE_RECOVERY, and the fallback of ``imsr``'s torque MPC.

* :class:`TorqueUnloadRamps`: engine and EM torque ramp to zero (a ramp length per
  source gear: longer in low gears, where the driveline winds up); the clutch capacity
  follows the engine torque ramp (trailing it by a calibrated delay) with a margin
  while its reserve ramps out, so the clutch opens as the engine torque dies;
* :class:`TorqueRecoveryRamps`: clutch capacity ramp, EM torque ramp, engine torque
  ramp once the clutch is locked (the clutch pulls the engine to the new speed: no
  engine speed control); in an EV-to-hybrid shift the clutch cranks the engine
  (:class:`tcu.supervisor.EngineConnect` without speed control);
* :func:`em_limited`: an EM torque request within the EM's present limits.

Calibrated on the nominal bench (:mod:`tcu.params`, ``unload`` and ``recovery``).
"""

from __future__ import annotations

from dbc.enums import ClutchMode, ClutchState, EmMode, EngineOverrideMode
from tcu.blocks import Ramp, clamp
from tcu.params import TcuParams
from tcu.signals import ActuatorCommands, PhaseInputs, engine_running
from tcu.strategies.base import PhaseController
from tcu.supervisor import ConnectStage, EngineConnect, torque_limits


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
