"""Data-driven MPC of torque unload and torque recovery (paper section 3.1).

Inputs ``u = (T_e request, clutch torque, T_EM request)``, outputs ``y = (clutch slip
omega_e - omega_in, rad/s; torque at the gearbox input, Nm)``
(:func:`measured_outputs`), on the subspace predictors identified by
:mod:`bench.predictor_fit` (eq. 12-13, incremental) and the QP of eq. 14-16
(:class:`tcu.imsr.mpc.DataDrivenMpc`):

* two predictors, one per regime (the clutch torque enters the input torque with the
  sign of the slip, and not at all when locked): ``slip`` (identified slipping with
  the engine above the input speed) and ``locked``. Slipping with the engine below
  the input speed (an engine start, a running engine being pulled up) the same
  predictor is used with the clutch input as the *signed* clutch torque
  ``sign(slip) * capacity``: the physics is the same with the sign of that torque
  flipped (eq. 3), the drag offsets vanish in the increments;
* output 1, the slip, tracks a first-order reference to zero (the paper's output);
  output 2, the input torque, tracks a reference that moves to its end value no faster
  than the jerk bound allows, and is held by the y constraints of eq. 15 within a band
  around it (the "additional constraints");
* u, delta-u bounds from the nominal limits (engine full load when running, else 0;
  EM limits at its speed and the battery's; clutch 0..max capacity);
* the MPC runs every ``sample_ms`` (5 ms, the cycle of MG1_CMD and CLU_CMD) and holds
  its commands in between; an unsolved QP is counted
  (``fallbacks``) and that sample takes the command of ``none``'s ramp, which runs
  alongside (updated on the MPC's samples).

Unload: engine off or clutch already open -- the EM alone, its torque to zero; engine
connected -- engine and EM to zero on the ``locked`` predictor, the clutch capacity
following the engine request as in ``none`` (the locked clutch passes no capacity
information to the input torque), then opened. Recovery: EV -- the EM to its target;
engine to connect -- ``slip`` stage until the clutch locks (the engine cranked by the
clutch if it is off, its torque an input once it runs), then ``locked`` stage: the
clutch capacity ramps to its lock capacity, the EM hands over to its target share no
faster than the jerk rate, the engine fills the input torque to the demand.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dbc.enums import ClutchMode, ClutchState, EmMode, EngineOverrideMode
from tcu.blocks import clamp
from tcu.imsr.mpc import DataDrivenMpc, MpcLimits
from tcu.imsr_params import ImsrParams, TorqueMpcCalibration
from tcu.params import RAD_S_PER_RPM, TcuParams
from tcu.predictor import PredictorSet
from tcu.ramps import TorqueRecoveryRamps, TorqueUnloadRamps
from tcu.signals import (
    ActuatorCommands,
    PhaseInputs,
    TcuInputs,
    engine_running,
    input_torque_estimate_nm,
)
from tcu.strategies.base import PhaseController
from tcu.supervisor import torque_limits

_INF = 1e30


def measured_outputs(tcu: TcuInputs) -> np.ndarray:
    """The MPC's outputs from the decoded feedback: clutch slip speed
    ``omega_e - omega_in`` (rad/s) and the torque at the gearbox input (Nm, the
    sequencer's estimate: EM torque plus the clutch's).

    :param tcu: decoded feedback.
    """
    slip = (tcu.engine_speed_rpm - tcu.input_shaft_speed_rpm) * RAD_S_PER_RPM
    return np.array([slip, input_torque_estimate_nm(tcu)])


def torque_rate_nm_s(params: TcuParams, cal: TorqueMpcCalibration, gear: int) -> float:
    """Input torque rate of the jerk bound in a gear, Nm/s: ``j r_w m / (i_g i_fd)``.

    :param params: TCU parameters (ratios, wheel radius).
    :param cal: MPC calibration (jerk limit, nominal mass).
    :param gear: gear engaged (1..8; other values: the highest gear's ratio).
    """
    g = params.plant.gearbox
    ratio = g.ratio(gear) if 1 <= gear <= g.top_gear else g.ratios[-1]
    return cal.jerk_limit_m_s3 * g.wheel_radius_m * cal.nominal_mass_kg / (
        ratio * g.final_drive_ratio)


@dataclass
class MpcStats:
    """What the torque MPC did (shared by unload and recovery)."""

    solves: int = 0
    #: Samples whose QP was infeasible with the y bounds and was solved without them.
    relaxed: int = 0
    #: Samples whose QP was not solved at all (the ramp's command was used).
    fallbacks: int = 0
    samples_by_stage: dict[str, int] = field(default_factory=dict)


class TorqueMpc:
    """The two QPs on the loaded predictors, with the past increments they need.

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    :param predictors: a :class:`tcu.predictor.PredictorSet`.
    """

    def __init__(self, params: TcuParams, imsr: ImsrParams, predictors: PredictorSet) -> None:
        self.params, self.cal = params, imsr.torque_mpc
        self.set = predictors
        self.sample_ms = predictors.sample_ms
        c = self.cal
        r = np.asarray(c.increment_weights, float)
        dummy = MpcLimits(*(np.zeros(k) for k in (3, 3, 3, 3, 2, 2)))
        self.mpcs = {
            "slip": DataDrivenMpc(predictors.predictors["slip"],
                                  np.array([c.slip_weight, c.torque_weight]), r, dummy,
                                  eps=1e-3, max_iter=150),
            "locked": DataDrivenMpc(predictors.predictors["locked"],
                                    np.array([0.0, c.torque_weight]), r, dummy,
                                    eps=1e-3, max_iter=150),
        }
        self.past = predictors.predictors["slip"].past
        self.future = predictors.predictors["slip"].future
        self.stats = MpcStats()
        self._dy: deque[np.ndarray] = deque(maxlen=self.past)
        self._du: deque[np.ndarray] = deque(maxlen=self.past)
        self._y_last: np.ndarray | None = None
        self._u_last: np.ndarray | None = None

    def begin(self) -> None:
        """Forget the past increments (a new phase: they start at zero)."""
        self._dy.clear()
        self._du.clear()
        self._y_last = self._u_last = None

    def step(
        self,
        stage: str,
        y: np.ndarray,
        u_prev: np.ndarray,
        reference: np.ndarray,
        u_min: np.ndarray,
        u_max: np.ndarray,
        y_min: np.ndarray,
        y_max: np.ndarray,
        du_max: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """One MPC sample in physical units; the inputs to apply, or ``None`` (counted).

        :param stage: ``"slip"`` or ``"locked"`` (the predictor).
        :param y: measured outputs now (2,).
        :param u_prev: inputs applied over the last sample, model units (3,).
        :param reference: output reference over the horizon (f x 2).
        :param u_min: input bounds (3,).
        :param u_max: input bounds (3,).
        :param y_min: output bounds over the horizon (f x 2).
        :param y_max: output bounds over the horizon (f x 2).
        :param du_max: largest increment per sample (3,), default the calibration's.
        """
        us, ys = self.set.input_scale, self.set.output_scale
        y_s, u_s = y / ys, u_prev / us
        if self._y_last is not None and self._u_last is not None:
            self._dy.append(y_s - self._y_last)
            self._du.append(u_s - self._u_last)
        self._y_last, self._u_last = y_s, u_s
        zero_y, zero_u = np.zeros(2), np.zeros(3)
        dys = [zero_y] * (self.past - len(self._dy)) + list(self._dy)
        dus = [zero_u] * (self.past - len(self._du)) + list(self._du)
        # W_p(k) = dy(k-p+1..k), du(k-p..k-1): du(k-1) = u(k-1) - u(k-2) is the last known
        w_p = np.concatenate([np.ravel(dys), np.ravel(dus)])
        dmax = (np.asarray(self.cal.du_max_nm) if du_max is None else du_max) / us
        limits = MpcLimits(u_min / us, u_max / us, -dmax, dmax,
                           (y_min / ys).ravel(), (y_max / ys).ravel())
        mpc = self.mpcs[stage]
        ref_s = (reference / ys).ravel()
        x = mpc.solve(y_s, w_p, u_s, ref_s, limits)
        self.stats.solves += 1
        self.stats.samples_by_stage[stage] = self.stats.samples_by_stage.get(stage, 0) + 1
        if x is None:
            # the y bounds of eq. 15 cannot be met (the model's free response already
            # leaves them, or an input is saturated): drop them for this sample
            free = np.full(limits.y_min.shape, _INF)
            x = mpc.solve(y_s, w_p, u_s, ref_s,
                          MpcLimits(limits.u_min, limits.u_max, limits.du_min,
                                    limits.du_max, -free, free))
            self.stats.relaxed += 1
        if x is None:
            self.stats.fallbacks += 1
            return None
        return np.clip(u_s + x[:3], u_min / us, u_max / us) * us


class _MpcPhase(PhaseController):
    """Sampling, holding and the fallback shared by unload and recovery."""

    def __init__(self, params: TcuParams, imsr: ImsrParams, mpc: TorqueMpc,
                 fallback: PhaseController) -> None:
        self.params, self.cal, self.mpc, self.fallback = params, imsr.torque_mpc, mpc, fallback
        self._next_ms = 0
        self._held = ActuatorCommands()
        self._u_model = np.zeros(3)
        self._ref_torque = 0.0
        #: MPC samples run in this phase and those that took the ramp's command
        #: (unsolved QP), since the controller was built.
        self.samples = 0
        self.fallbacks = 0

    def _fallback(self, command: ActuatorCommands) -> ActuatorCommands:
        self.fallbacks += 1
        self._held = command
        self._u_model = np.array([command.engine_torque_request_nm,
                                  command.clutch_capacity_request_nm,
                                  command.em_torque_request_nm])
        return command

    def _limits(self, inputs: PhaseInputs) -> tuple[float, float, float]:
        lim = torque_limits(inputs.tcu, self.params)
        return lim.engine_max_nm, lim.em_min_nm, lim.em_max_nm

    def _torque_reference(self, y_torque: float, end: float, rate: float) -> np.ndarray:
        """Input torque reference over the horizon: towards ``end`` at ``rate``, its
        start kept within the band of the measurement (no wind-up)."""
        c = self.cal
        step = rate * self.mpc.sample_ms * 1e-3
        r = self._ref_torque
        r += clamp(end - r, -step, step)
        r = clamp(r, y_torque - c.torque_band_nm, y_torque + c.torque_band_nm)
        self._ref_torque = r
        j = np.arange(1, self.mpc.future + 1)
        return np.where(end > r, np.minimum(r + step * j, end), np.maximum(r - step * j, end))

    def _slip_reference(self, slip: float, target: float = 0.0) -> np.ndarray:
        """First order from the present slip to ``target``."""
        j = np.arange(1, self.mpc.future + 1)
        decay = np.exp(-j * self.mpc.sample_ms * 1e-3 / self.cal.slip_time_constant_s)
        return target + (slip - target) * decay

    def _sample_due(self, inputs: PhaseInputs) -> bool:
        if inputs.now_ms >= self._next_ms:
            self._next_ms = inputs.now_ms + self.mpc.sample_ms
            return True
        return False

    def _start(self, inputs: PhaseInputs) -> None:
        self.fallback.reset(inputs)
        self.mpc.begin()
        self._next_ms = inputs.now_ms
        self._held = inputs.previous
        self._ref_torque = input_torque_estimate_nm(inputs.tcu)


class TorqueUnloadMpc(_MpcPhase):
    """Phase 1 of ``imsr``: input torque to zero by the MPC within the jerk bound.

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    :param mpc: the shared :class:`TorqueMpc`.
    """

    def __init__(self, params: TcuParams, imsr: ImsrParams, mpc: TorqueMpc) -> None:
        super().__init__(params, imsr, mpc, TorqueUnloadRamps(params))
        self._engine_connected = False
        self._requests: deque[tuple[int, float]] = deque(maxlen=64)
        self._start_ms = 0
        self._envelope_ms = 1.0
        self._start_u = np.zeros(3)

    def reset(self, inputs: PhaseInputs) -> None:
        self._start(inputs)
        prev = inputs.previous
        self._engine_connected = (
            prev.clutch_mode is not ClutchMode.OPEN and engine_running(inputs.tcu, self.params)
        )
        engine = (prev.engine_torque_request_nm
                  if prev.engine_override_mode is EngineOverrideMode.TORQUE_CONTROL
                  else inputs.tcu.engine_torque_nm)
        self._u_model = np.array([engine if self._engine_connected else 0.0,
                                  prev.clutch_capacity_request_nm, prev.em_torque_request_nm])
        self._requests.clear()
        self._start_ms = inputs.now_ms
        # engine and EM leave along envelopes that reach zero together, at the jerk
        # rate for the whole input torque (never shorter than one MPC horizon)
        rate = torque_rate_nm_s(self.params, self.cal, inputs.context.source_gear)
        total = abs(self._u_model[0]) + abs(self._u_model[2])
        self._envelope_ms = max(1e3 * total / rate, self.mpc.future * self.mpc.sample_ms)
        self._start_u = self._u_model.copy()

    def _capacity(self, inputs: PhaseInputs, engine_request: float) -> float:
        """The clutch follows the engine request as ``none``'s: static capacity
        ``margin |T_e req(t - delay)| + reserve`` (the reserve ramped out over the
        source gear's ramp), opened once it falls below 1 Nm."""
        cal, c = self.params.unload, self.params.plant.clutch
        now = inputs.now_ms
        self._requests.append((now, engine_request))
        delayed = self._requests[0][1]
        for t, v in self._requests:
            if t <= now - cal.clutch_delay_ms:
                delayed = v
        ramp = max(cal.ramp_ms(inputs.context.source_gear), 1)
        reserve = self.params.supervisor.clutch_reserve_nm * max(
            0.0, 1.0 - (now - self._start_ms) / ramp)
        capacity = min((cal.clutch_margin * abs(delayed) + reserve) / c.static_to_kinetic,
                       c.max_capacity_nm)
        return capacity if capacity >= 1.0 else 0.0

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        if not self._sample_due(inputs):
            return self._held
        # the ramp runs alongside on the MPC's samples only (its state follows time)
        fallback = self.fallback.update(inputs)
        tcu = inputs.tcu
        y = measured_outputs(tcu)
        if self._engine_connected and tcu.clutch_state is not ClutchState.LOCKED:
            self._engine_connected = False  # the clutch slips out: the engine is off line
        engine_max, em_min, em_max = self._limits(inputs)
        f = self.mpc.future
        rate = torque_rate_nm_s(self.params, self.cal, inputs.context.source_gear)
        ref = np.column_stack([np.zeros(f), self._torque_reference(y[1], 0.0, rate)])
        band = self.cal.torque_band_nm
        y_min = np.column_stack([np.full(f, -_INF), ref[:, 1] - band])
        y_max = np.column_stack([np.full(f, _INF), ref[:, 1] + band])
        left = max(0.0, 1.0 - (inputs.now_ms - self._start_ms) / self._envelope_ms)
        # the engine follows its envelope (its predictor gain is the least reliable,
        # TorqueMpcCalibration.increment_weights); the EM is the MPC's within its own
        engine_env = clamp(self._start_u[0] * left, 0.0, engine_max)
        engine_env = engine_env if self._engine_connected else 0.0
        em_env = self._start_u[2] * left
        u_prev = self._u_model.copy()
        u_prev[0] = engine_env
        cap_prev = u_prev[1]
        u_min = np.array([engine_env, cap_prev, max(em_min, min(0.0, em_env))])
        u_max = np.array([engine_env, cap_prev, min(em_max, max(0.0, em_env))])
        u_prev[2] = clamp(u_prev[2], u_min[2], u_max[2])
        du = np.array([_INF, 0.0, self.cal.du_max_nm[2]])
        u = self.mpc.step("locked", y, u_prev, ref, u_min, u_max, y_min, y_max, du)
        self.samples += 1
        if u is None:
            return self._fallback(fallback)
        engine = float(u[0])
        capacity = self._capacity(inputs, engine) if self._engine_connected else 0.0
        self._u_model = np.array([engine, capacity, float(u[2])])
        self._held = ActuatorCommands(
            engine_torque_request_nm=engine,
            em_torque_request_nm=clamp(float(u[2]), em_min, em_max),
            clutch_mode=ClutchMode.CAPACITY_CONTROL if capacity > 0.0 else ClutchMode.OPEN,
            clutch_capacity_request_nm=capacity,
        )
        return self._held


class TorqueRecoveryMpc(_MpcPhase):
    """Phase 5 of ``imsr``: slip to zero and input torque to the demand by the MPC.

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    :param mpc: the shared :class:`TorqueMpc`.
    """

    def __init__(self, params: TcuParams, imsr: ImsrParams, mpc: TorqueMpc) -> None:
        super().__init__(params, imsr, mpc, TorqueRecoveryRamps(params))
        self.stage = "ev"
        self._lock_start_ms = 0
        self._lock_from = 0.0
        self._em_from = 0.0

    def reset(self, inputs: PhaseInputs) -> None:
        self._start(inputs)
        t, tcu = inputs.targets, inputs.tcu
        prev = inputs.previous
        if not t.engine_connected:
            self.stage = "ev"
        elif tcu.clutch_state is ClutchState.LOCKED and engine_running(tcu, self.params):
            self._begin_lock(inputs)
        else:
            self.stage = "slip"
        engine = (prev.engine_torque_request_nm
                  if prev.engine_override_mode is EngineOverrideMode.TORQUE_CONTROL else 0.0)
        self._u_model = np.array([engine, 0.0, prev.em_torque_request_nm])

    def _begin_lock(self, inputs: PhaseInputs) -> None:
        self.stage = "locked"
        self._lock_start_ms = inputs.now_ms
        self._lock_from = inputs.tcu.clutch_capacity_nm
        self._em_from = self._held.em_torque_request_nm

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        if not self._sample_due(inputs):
            return self._held
        # the ramp runs alongside on the MPC's samples only (its state follows time)
        fallback = self.fallback.update(inputs)
        tcu, t = inputs.tcu, inputs.targets
        y = measured_outputs(tcu)
        running = engine_running(tcu, self.params)
        if self.stage == "slip" and tcu.clutch_state is ClutchState.LOCKED and running:
            self._begin_lock(inputs)
            self.mpc.begin()
        elif self.stage == "locked" and tcu.clutch_state is not ClutchState.LOCKED:
            self.stage = "slip"  # slipped out: back to the slip predictor
            self.mpc.begin()
        engine_max, em_min, em_max = self._limits(inputs)
        f, c = self.mpc.future, self.cal
        rate = torque_rate_nm_s(self.params, c, inputs.context.target_gear)
        end = t.total_nm
        if self.stage == "slip" and y[0] < 0.0:
            # the clutch pulls the engine up and the EM carries the input torque and the
            # clutch: keep it the headroom of the start capacity (the supervisor's crank
            # torque). Near the lock the engine's brake torque is about -capacity (slip
            # rate ~0), so the input torque does not jump when it locks.
            end = min(end, em_max - self.params.supervisor.start_clutch_capacity_nm)
        elif self.stage == "slip" and y[0] > 0.0:
            # the mirror case (a running engine above the input, e.g. overrun after a
            # downshift under regenerative torque): the clutch pulls the engine down and
            # pushes the input, so keep it the same headroom above the EM's lower limit;
            # without it the input torque band pins the clutch at zero while the EM
            # holds its limit, and only the engine's drag closes the slip
            end = max(end, em_min + self.params.supervisor.start_clutch_capacity_nm)
        ref_t = self._torque_reference(y[1], end, rate)
        band = c.torque_band_nm
        y_min = np.column_stack([np.full(f, -_INF), ref_t - band])
        y_max = np.column_stack([np.full(f, _INF), ref_t + band])
        u_prev = self._u_model.copy()
        capacity = 0.0
        if self.stage == "ev":
            ref = np.column_stack([np.zeros(f), ref_t])
            u_min = np.array([0.0, 0.0, em_min])
            u_max = np.array([0.0, 0.0, em_max])
            u_prev[:2] = 0.0
            u = self.mpc.step("locked", y, u_prev, ref, u_min, u_max, y_min, y_max)
        elif self.stage == "slip":
            sign = 1.0 if (running and y[0] > 0.0) else -1.0
            cap_max = self.params.plant.clutch.max_capacity_nm
            ref = np.column_stack([self._slip_reference(y[0], -sign * c.lock_overshoot_rad_s),
                                   ref_t])
            e_hi = engine_max if running else 0.0
            if running:
                # the EM only hands over towards its share (no circulating torque
                # between engine, clutch and EM, which the input torque cannot see)
                em_lo_ok = min(t.em_torque_nm, u_prev[2])
                em_hi_ok = max(t.em_torque_nm, u_prev[2])
                em_min, em_max = max(em_min, em_lo_ok), min(em_max, em_hi_ok)
            u_prev[0] = min(u_prev[0], e_hi)
            u_prev[1] = sign * abs(u_prev[1])
            # the static part of the input torque bound (eq. 15): slipping, T_in = T_EM +
            # signed clutch torque exactly, so the band maps onto the clutch's range
            if sign < 0:
                cap_lim = clamp(em_max - (ref_t[0] - band), 0.0, cap_max)
            else:
                cap_lim = clamp(ref_t[0] + band - em_min, 0.0, cap_max)
            u_min = np.array([0.0, 0.0 if sign > 0 else -cap_lim, em_min])
            u_max = np.array([e_hi, cap_lim if sign > 0 else 0.0, em_max])
            u_prev[1] = clamp(u_prev[1], u_min[1], u_max[1])
            u = self.mpc.step("slip", y, u_prev, ref, u_min, u_max, y_min, y_max)
            if u is not None:
                capacity = abs(float(u[1]))
                u[1] = capacity
        else:  # locked: capacity held above lock, engine ramps to its share, EM by MPC
            sup, clutch = self.params.supervisor, self.params.plant.clutch
            engine_torque = max(abs(tcu.engine_torque_nm), abs(self._held.engine_torque_request_nm))
            capacity = min(clutch.max_capacity_nm, max(
                t.clutch_lock_capacity_nm,
                (sup.clutch_margin * engine_torque + sup.clutch_reserve_nm)
                / clutch.static_to_kinetic))
            e_step = rate * self.mpc.sample_ms * 1e-3
            engine = u_prev[0] + clamp(t.engine_torque_nm - u_prev[0], -e_step, e_step)
            engine = clamp(engine, 0.0, engine_max)
            ref = np.column_stack([np.zeros(f), ref_t])
            u_prev[1] = capacity
            u_min = np.array([engine, capacity, em_min])
            u_max = np.array([engine, capacity, em_max])
            du = np.array([_INF, _INF, self.cal.du_max_nm[2]])
            u = self.mpc.step("locked", y, u_prev, ref, u_min, u_max, y_min, y_max, du)
        self.samples += 1
        if u is None:
            return self._fallback(fallback)
        engine = float(u[0])
        self._u_model = np.array([engine, capacity, float(u[2])])
        connected = t.engine_connected
        self._held = ActuatorCommands(
            engine_override_mode=EngineOverrideMode.TORQUE_CONTROL,
            engine_torque_request_nm=engine if connected else 0.0,
            em_mode=EmMode.TORQUE,
            em_torque_request_nm=clamp(float(u[2]), em_min, em_max),
            clutch_mode=ClutchMode.CAPACITY_CONTROL if capacity > 0.0 else ClutchMode.OPEN,
            clutch_capacity_request_nm=max(capacity, 0.0),
        )
        return self._held


def build_torque_controllers(
    params: TcuParams, imsr: ImsrParams, predictors: PredictorSet
) -> tuple[TorqueUnloadMpc, TorqueRecoveryMpc]:
    """Unload and recovery MPC sharing one :class:`TorqueMpc`.

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    :param predictors: a :class:`tcu.predictor.PredictorSet`.
    """
    mpc = TorqueMpc(params, imsr, predictors)
    return TorqueUnloadMpc(params, imsr, mpc), TorqueRecoveryMpc(params, imsr, mpc)

