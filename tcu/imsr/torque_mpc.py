"""Data-driven MPC of torque unload and torque recovery (paper section 3.1).

Inputs ``u = (T_e request, clutch torque, T_EM request)``, outputs ``y = (clutch slip
omega_e - omega_in, rad/s; torque at the gearbox input, Nm)``
(:func:`measured_outputs`), on the subspace predictors identified by
:mod:`bench.predictor_fit` (eq. 12-13, incremental) and the QP of eq. 14-16
(:class:`tcu.imsr.mpc.DataDrivenMpc`):

* two predictors per gear, one per regime (the clutch torque enters the input torque with the
  sign of the slip, and not at all when locked): ``slip`` (identified slipping with
  the engine above the input speed) and ``locked``. Slipping with the engine below
  the input speed (an engine start, a running engine being pulled up) the same
  predictor is used with the clutch input as the *signed* clutch torque
  ``sign(slip) * capacity``: the physics is the same with the sign of that torque
  flipped (eq. 3), the drag offsets vanish in the increments. The gear is the one the
  driveline is in: the source gear in unload, the target gear in recovery
  (:meth:`TorqueMpc.use_gear`; a file without that gear, or
  a point not in ``TorqueMpcCalibration.gear_scheduled``: the file's reference gear,
  5th);
* output 1, the slip, tracks a first-order reference to zero (the paper's output);
  output 2, the input torque, tracks a reference that moves to its end value no faster
  than the jerk bound allows, and is held by the y constraints of eq. 15 within a band
  around it (the "additional constraints");
* u, delta-u bounds from the nominal limits (engine full load when running, else 0;
  EM limits at its speed and the battery's; clutch 0..max capacity);
* the MPC runs every ``sample_ms`` (5 ms, the cycle of MG1_CMD and CLU_CMD) and holds
  its commands in between; one QP per sample, always feasible (the y bounds soft,
  :mod:`tcu.imsr.mpc`), within a fixed iteration budget; a sample whose plan leaves the
  band (``slack_active``) or stops at the budget (``iteration_limit``) is counted, and
  only one without a usable iterate (``fallbacks``) takes the command of ``none``'s
  ramp, which runs alongside (updated on the MPC's samples).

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

from dbc.enums import ClutchMode, ClutchState, EmMode, EngineOverrideMode, Phase
from tcu.blocks import clamp
from tcu.imsr.engine_match import EngineSpeedMatch
from tcu.imsr.mpc import DataDrivenMpc, MpcLimits
from tcu.imsr.shuffle_damper import ShuffleDamper
from tcu.imsr.spc import SubspacePredictor
from tcu.imsr_params import EngineMatchCalibration, ImsrParams, TorqueMpcCalibration
from tcu.mass_grade import jerk_bound_mass_kg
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


def torque_rate_nm_s(
    params: TcuParams, cal: TorqueMpcCalibration, gear: int, mass_kg: float | None = None
) -> float:
    """Input torque rate of the jerk bound in a gear, Nm/s: ``j r_w m / (i_g i_fd)``.

    ``m`` is the vehicle mass without the rotating inertias (they add 2-14 % by gear,
    so the bound is that much tighter than ``j``).

    :param params: TCU parameters (ratios, wheel radius).
    :param cal: MPC calibration (jerk limit, nominal mass).
    :param gear: gear engaged (1..8; other values: the highest gear's ratio).
    :param mass_kg: the vehicle mass to use (:func:`shift_mass_kg`); ``None``: the
        calibration's nominal mass.
    """
    g = params.plant.gearbox
    ratio = g.ratio(gear) if 1 <= gear <= g.top_gear else g.ratios[-1]
    mass = cal.nominal_mass_kg if mass_kg is None else mass_kg
    return cal.jerk_limit_m_s3 * g.wheel_radius_m * mass / (ratio * g.final_drive_ratio)


def unload_reserve_nm(params: TcuParams, cal: EngineMatchCalibration, gear: int) -> float:
    """The unload's clutch reserve over the engine torque in a gear, Nm:
    ``unload_reserve_nm (i_g / i_2) ** unload_reserve_ratio_exponent``, at most the 2nd
    gear's (:class:`~tcu.imsr_params.EngineMatchCalibration`).

    :param params: TCU parameters (ratios).
    :param cal: the calibration with the 2nd gear's reserve and the exponent.
    :param gear: the gear the driveline is in (1..8; others: the 2nd gear's reserve).
    """
    g = params.plant.gearbox
    if not 1 <= gear <= g.top_gear:
        return cal.unload_reserve_nm
    scale = (g.ratio(gear) / g.ratio(2)) ** cal.unload_reserve_ratio_exponent
    return cal.unload_reserve_nm * min(1.0, scale)


def shift_mass_kg(inputs: PhaseInputs, cal: TorqueMpcCalibration) -> float:
    """The mass of this shift's jerk bound (and of the late close's slip tolerance):
    the TCU's estimate at t0 once it has converged, before that its lighter bound
    where it has one, else the nominal mass (:func:`tcu.mass_grade.jerk_bound_mass_kg`;
    TCU_VEH EstState says which on the bus).

    :param inputs: phase inputs (the shift's context).
    :param cal: MPC calibration (the nominal mass).
    """
    return jerk_bound_mass_kg(inputs.context.vehicle, cal.nominal_mass_kg)


@dataclass
class MpcStats:
    """What the torque MPC did (shared by unload and recovery)."""

    solves: int = 0
    #: Samples whose plan leaves the input-torque band (a slack of the soft y bounds
    #: active: the hard bounds were infeasible, or worth more than the penalty).
    slack_active: int = 0
    #: Samples whose QP stopped at the iteration budget (its iterate was used).
    iteration_limit: int = 0
    #: Samples whose QP gave no usable iterate (the ramp's command was used).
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
        weights = {"slip": np.array([c.slip_weight, c.torque_weight]),
                   "locked": np.array([0.0, c.torque_weight])}

        def qps(preds: dict[str, SubspacePredictor]) -> dict[str, DataDrivenMpc]:
            # only the input torque (output 2) has bounds: the slip's are infinite
            return {stage: DataDrivenMpc(preds[stage], weights[stage], r, dummy,
                                         slack_penalty=c.slack_penalty,
                                         slack_weight=c.slack_weight, eps=c.qp_eps,
                                         max_iter=c.qp_max_iter, bounded_outputs=(False, True))
                    for stage in weights}

        #: the QPs of the reference gear (a format-1 file's only ones)
        self.reference_mpcs = qps(predictors.predictors)
        #: gear -> its QPs (gear-scheduled files, ``cal.gear_scheduled``): the gear's
        #: predictor of each scheduled stage whose experiment held its regime, else the
        #: reference's
        self.gear_mpcs: dict[int, dict[str, DataDrivenMpc]] = {}
        unknown = set(c.gear_scheduled) - set(weights)
        if unknown:
            raise ValueError(f"gear_scheduled: unknown operating points {sorted(unknown)}")
        if c.gear_scheduled:
            for g, preds in predictors.by_gear.items():
                ok = {stage: preds[stage] if (
                    stage in c.gear_scheduled
                    and predictors.share_in_regime(g, stage) >= c.min_share_in_regime)
                      else predictors.predictors[stage] for stage in weights}
                self.gear_mpcs[g] = qps(ok)
        self.mpcs = self.reference_mpcs
        #: the gear whose predictors the QPs use (``None``: the reference gear's)
        self.gear: int | None = None
        self.past = predictors.predictors["slip"].past
        self.future = predictors.predictors["slip"].future
        self.stats = MpcStats()
        self._dy: deque[np.ndarray] = deque(maxlen=self.past)
        self._du: deque[np.ndarray] = deque(maxlen=self.past)
        self._y_last: np.ndarray | None = None
        self._u_last: np.ndarray | None = None

    def use_gear(self, gear: int) -> None:
        """The QPs of the predictors identified in ``gear`` from now on (the gear the
        driveline is in), or the reference gear's if there are none for it.

        :param gear: gear 1..8 (others: the reference gear's).
        """
        mpcs = self.gear_mpcs.get(gear)
        self.gear = gear if mpcs is not None else None
        self.mpcs = mpcs if mpcs is not None else self.reference_mpcs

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
        slack, limit = mpc.slack_active, mpc.iteration_limit
        x = mpc.solve(y_s, w_p, u_s, ref_s, limits)  # one QP, never a second solve
        self.stats.solves += 1
        self.stats.slack_active += mpc.slack_active - slack
        self.stats.iteration_limit += mpc.iteration_limit - limit
        self.stats.samples_by_stage[stage] = self.stats.samples_by_stage.get(stage, 0) + 1
        if x is None:
            self.stats.fallbacks += 1
            return None
        return np.clip(u_s + x[:3], u_min / us, u_max / us) * us


class _MpcPhase(PhaseController):
    """Sampling, holding and the fallback shared by unload and recovery."""

    def __init__(self, params: TcuParams, imsr: ImsrParams, mpc: TorqueMpc,
                 fallback: PhaseController) -> None:
        self.params, self.cal, self.mpc, self.fallback = params, imsr.torque_mpc, mpc, fallback
        #: the EM's term against the driveline shuffle, on top of the MPC's EM torque
        #: (the MPC's own plan, ``_u_model``, stays without it)
        self.damper = ShuffleDamper(params, imsr.shuffle_damping)
        #: the damper's share of the last EM command, Nm (after the EM's limits)
        self._damping_nm = 0.0
        self._next_ms = 0
        self._held = ActuatorCommands()
        self._u_model = np.zeros(3)
        self._ref_torque = 0.0
        #: the input torque reference's planned rate on this sample, Nm/s
        self._ref_rate_nm_s = 0.0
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

    def _torque_reference(self, y_torque: float, end: float, rate: float,
                          lagging_side_only: bool = False) -> np.ndarray:
        """Input torque reference over the horizon: towards ``end`` at ``rate``, its
        start kept within the band of the measurement (no wind-up).

        ``lagging_side_only`` (the unload with the engine off line): the start is
        pulled back only when the measurement lags behind it, never ahead when the
        measurement leads towards ``end``. Pulled both ways, a measurement that falls
        faster than the bound drags the reference with it, sample after sample, and
        the jerk bound no longer binds (bench-accel 1->2: 600 Nm of EM unloaded in 74
        ms against the 196 ms of the 3.1 kNm/s bound in 1st). With the engine on line
        the reference keeps both sides: there the engine follows its own envelope, and
        the one-sided reference cost the robustness grid's 2->3 at 18 t up to 8 m/s^3."""
        c = self.cal
        step = rate * self.mpc.sample_ms * 1e-3
        r = self._ref_torque
        # the planned ramp's rate, Nm/s (the shuffle damper leaves its wind-up alone)
        self._ref_rate_nm_s = clamp(end - r, -step, step) / (self.mpc.sample_ms * 1e-3)
        r += clamp(end - r, -step, step)
        if not lagging_side_only:
            r = clamp(r, y_torque - c.torque_band_nm, y_torque + c.torque_band_nm)
        elif end < r or (end == r and y_torque > r):
            r = max(r, y_torque - c.torque_band_nm)  # falling: only a measurement above
        else:
            r = min(r, y_torque + c.torque_band_nm)  # rising: only a measurement below
        self._ref_torque = r
        j = np.arange(1, self.mpc.future + 1)
        return np.where(end > r, np.minimum(r + step * j, end), np.maximum(r - step * j, end))

    def _slip_reference(self, slip: float, target: float = 0.0) -> np.ndarray:
        """First order from the present slip to ``target``."""
        j = np.arange(1, self.mpc.future + 1)
        decay = np.exp(-j * self.mpc.sample_ms * 1e-3 / self.cal.slip_time_constant_s)
        return target + (slip - target) * decay

    def _damped_em(self, tcu: TcuInputs, gear: int, em: float, em_min: float,
                   em_max: float) -> tuple[float, float]:
        """The MPC's EM torque with the shuffle damper's on top, both within the EM's
        limits, and the damper's share of it (kept for the next sample's
        measurement), Nm."""
        em = clamp(em, em_min, em_max)
        damped = clamp(em + self.damper.torque_nm(tcu, gear, self._ref_rate_nm_s),
                       em_min, em_max)
        self._damping_nm = damped - em
        return damped, self._damping_nm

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
        self._ref_rate_nm_s = 0.0
        self._damping_nm = 0.0


class TorqueUnloadMpc(_MpcPhase):
    """Phase 1 of ``imsr``: input torque to zero by the MPC within the jerk bound.

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    :param mpc: the shared :class:`TorqueMpc`.
    """

    def __init__(self, params: TcuParams, imsr: ImsrParams, mpc: TorqueMpc,
                 match: EngineSpeedMatch | None = None) -> None:
        super().__init__(params, imsr, mpc, TorqueUnloadRamps(params))
        self.match = match or EngineSpeedMatch(params, imsr.engine_match)
        self._engine_connected = False
        #: the clutch has been reported open since the phase began (engine off line)
        self._opened = False
        self._requests: deque[tuple[int, float]] = deque(maxlen=64)
        self._start_ms = 0
        self._envelope_ms = 1.0
        self._start_u = np.zeros(3)
        #: when the engine's envelope ended (ms; ``None`` before) and the capacity a
        #: release in overrun starts from, Nm (:meth:`_capacity`)
        self._envelope_end_ms: int | None = None
        self._release_nm = 0.0
        #: the clutch's static reserve over the engine torque in this unload's gear, Nm
        self._reserve_nm = 0.0
        #: the coupled engine drives nothing at t0: its clutch opens at once
        self._open_at_t0 = False
        #: the planned duration, ms: the envelope, or longer once a release in overrun
        #: has started (:meth:`planned_duration_ms`)
        self._plan_ms = 1.0
        self._release_planned = False

    def reset(self, inputs: PhaseInputs) -> None:
        self._start(inputs)
        self.mpc.use_gear(inputs.context.source_gear)  # the driveline is in the source gear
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
        self._envelope_end_ms = None
        self._release_nm = 0.0
        self._reserve_nm = unload_reserve_nm(self.params, self.match.cal,
                                             inputs.context.source_gear)
        self._start_ms = inputs.now_ms
        self._opened = not self._engine_connected
        self.match.reset()
        # engine and EM leave along envelopes that reach zero together, at the jerk
        # rate for the whole input torque (never shorter than one MPC horizon)
        rate = torque_rate_nm_s(self.params, self.cal, inputs.context.source_gear,
                                shift_mass_kg(inputs, self.cal))
        total = abs(self._u_model[0]) + abs(self._u_model[2])
        self._envelope_ms = max(1e3 * total / rate, self.mpc.future * self.mpc.sample_ms)
        self._plan_ms = self._envelope_ms
        self._release_planned = False
        self._start_u = self._u_model.copy()
        # a coupled engine that drives nothing at t0 (its request and its torque at or
        # under the open threshold: overrun, a regenerating downshift) carries nothing
        # the driveline needs; held locked it only drags its friction (-100 to -250 Nm)
        # onto the input and keeps its speed governor from the target gear's speed, so
        # its clutch opens at once and the EM alone follows the input torque's envelope
        # (bench-decel's 3->2: 529 -> 379 ms, 108 -> 31 J; the late close, not a slip
        # of 400 rpm, then closes it in the recovery)
        m = self.match.cal
        self._open_at_t0 = (
            self._engine_connected and m.enabled
            and self._u_model[0] <= m.unload_open_torque_nm
            and inputs.tcu.engine_torque_nm <= m.unload_open_torque_nm
        )
        # a running engine leaves faster when its clutch is to open (the sooner it is
        # off line, the sooner its speed governor can bring it to the target gear's
        # input speed): its envelope ends when the rest of the input torque's envelope
        # is within the EM's reach, and the EM takes the difference over (its bound is
        # the whole envelope's rest, not its own)
        self._engine_envelope_ms = self._envelope_ms
        if self._engine_connected and self._u_model[0] > 0.0 and m.enabled:
            em_max = self._limits(inputs)[2]
            within = self._envelope_ms * max(0.0, 1.0 - em_max / max(total, 1.0))
            self._engine_envelope_ms = clamp(within, m.engine_unload_min_ms, self._envelope_ms)

    def planned_duration_ms(self) -> float:
        """The unload's plan, ms, which the sequencer's time-out must not cut short: the
        input torque's envelope (from :meth:`reset`: the jerk bound's unload), and once
        a release in overrun has started, the time to its start plus the release of
        the capacity it starts from at the jerk bound's torque rate (a dragged engine
        on a light truck: the 9 t truck of upshift-2-3 requested on the engine's
        governor released 250 Nm at 1.5 kNm/s from 380 ms on and timed out at 400)."""
        return self._plan_ms

    def _capacity(self, inputs: PhaseInputs, engine_request: float, left: float,
                  rate: float) -> float:
        """The clutch follows the engine torque down and opens once it is gone: static
        capacity ``margin max(|T_e req(t - delay)|, |T_e|) + reserve left`` with the
        reserve (the engine's inertia torque in the shuffle, SupervisorParams) ramped
        out with the envelopes (``left`` 1 -> 0), opened below 1 Nm. The measured
        engine torque is in it because the engine's response lags its request (20 ms
        delay, 20 ms lag down): a clutch that follows the request alone breaks away
        with the engine still at hundreds of Nm, and the driveline's release then
        slips it by hundreds of rpm under that capacity (bench-accel 2->3: some 750 J
        of friction in the unload)."""
        cal, c = self.params.unload, self.params.plant.clutch
        now = inputs.now_ms
        self._requests.append((now, engine_request))
        delayed = self._requests[0][1]
        for t, v in self._requests:
            if t <= now - cal.clutch_delay_ms:
                delayed = v
        torque = max(abs(delayed), abs(inputs.tcu.engine_torque_nm))
        m = self.match.cal
        if self._open_at_t0:
            return 0.0  # the engine drove nothing at t0 (reset)
        if m.enabled:
            if left <= 0.0 and torque <= m.unload_open_torque_nm:
                return 0.0  # the engine's torque is gone: open at once
            overrun = inputs.tcu.engine_torque_nm < -m.unload_open_torque_nm
            if left > 0.0 or not overrun:
                self._envelope_end_ms = None
            elif self._envelope_end_ms is None:
                self._envelope_end_ms = now
            elif now - self._envelope_end_ms >= m.unload_release_after_ms:
                # overrun: the engine's drag stays. The locked clutch carries that drag
                # only, so the reserve above it goes at once (no torque changes; a
                # positive engine torque still falling keeps its reserve: the tip-out's
                # inertia torque needs it); the rest falls at the jerk rate and the
                # clutch slips the engine off line
                step = rate * self.mpc.sample_ms * 1e-3
                held = cal.clutch_margin * abs(inputs.tcu.engine_torque_nm)
                if not self._release_planned:
                    # the release starts: plan its fall at the jerk rate
                    self._release_planned = True
                    self._plan_ms = max(self._plan_ms, now - self._start_ms
                                        + 1e3 * min(self._release_nm, held) / rate)
                self._release_nm = max(min(self._release_nm, held) - step, 0.0)
                return self._release_nm if self._release_nm >= 1.0 else 0.0
            reserve = self._reserve_nm
        else:
            reserve = self.params.supervisor.clutch_reserve_nm * left
        capacity = min((cal.clutch_margin * torque + reserve) / c.static_to_kinetic,
                       c.max_capacity_nm)
        self._release_nm = capacity  # where a release would start from
        return capacity if capacity >= 1.0 else 0.0

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        if not self._sample_due(inputs):
            return self._held
        # the ramp runs alongside on the MPC's samples only (its state follows time)
        fallback = self.fallback.update(inputs)
        tcu = inputs.tcu
        y = measured_outputs(tcu)
        # the MPC sees the input torque without the damper's share: its plan is the
        # drive torque, and it would otherwise answer the damper's swing as an error
        y[1] -= self._damping_nm
        if self._engine_connected and tcu.clutch_state is ClutchState.OPEN:
            self._opened = True  # the clutch is open: the engine is off line
        engine_max, em_min, em_max = self._limits(inputs)
        f = self.mpc.future
        rate = torque_rate_nm_s(self.params, self.cal, inputs.context.source_gear,
                                shift_mass_kg(inputs, self.cal))
        # the engine off line (EV, or its clutch open): the input torque is the EM's
        off_line = not (self._engine_connected and not self._opened)
        ref = np.column_stack([np.zeros(f), self._torque_reference(y[1], 0.0, rate,
                                                                   lagging_side_only=off_line)])
        band = self.cal.torque_band_nm
        y_min = np.column_stack([np.full(f, -_INF), ref[:, 1] - band])
        y_max = np.column_stack([np.full(f, _INF), ref[:, 1] + band])
        left = max(0.0, 1.0 - (inputs.now_ms - self._start_ms) / self._envelope_ms)
        # the engine follows its envelope (its predictor gain is the least reliable,
        # TorqueMpcCalibration.increment_weights); the EM is the MPC's within its own
        left_e = max(0.0, 1.0 - (inputs.now_ms - self._start_ms) / self._engine_envelope_ms)
        engine_env = clamp(self._start_u[0] * left_e, 0.0, engine_max)
        engine_env = 0.0 if off_line else engine_env
        em_env = self._start_u[2] * left
        if self._engine_envelope_ms < self._envelope_ms:
            # the EM carries what the engine has left early, within the whole envelope
            em_env = max(em_env, (self._start_u[0] + self._start_u[2]) * left)
        u_prev = self._u_model.copy()
        u_prev[0] = engine_env
        cap_prev = u_prev[1]
        # the EM between its envelope and zero
        em_lo, em_hi = min(0.0, em_env), max(0.0, em_env)
        if off_line:
            # the input torque is the EM's, so the EM follows its envelope within the
            # band on the side of zero too. The input torque's band alone does not hold
            # it there: its prediction is the reference gear's (5th), and in 1st the MPC
            # took the EM down 2.7 times faster than the bound (bench-accel 1->2:
            # -12.9 m/s^3 as the sleeve left); regenerating, the same (an EV 5->4
            # under -600 Nm unloaded in 21 ms against its 52 ms envelope)
            if em_env > 0.0:
                em_lo = em_env - self.cal.torque_band_nm
            elif em_env < 0.0:
                em_hi = em_env + self.cal.torque_band_nm
        u_min = np.array([engine_env, cap_prev, max(em_min, em_lo)])
        u_max = np.array([engine_env, cap_prev, min(em_max, em_hi)])
        u_prev[2] = clamp(u_prev[2], u_min[2], u_max[2])
        du = np.array([_INF, 0.0, self.cal.du_max_nm[2]])
        u = self.mpc.step("locked", y, u_prev, ref, u_min, u_max, y_min, y_max, du)
        self.samples += 1
        if u is None:
            return self._fallback(fallback)
        engine = float(u[0])
        capacity = (self._capacity(inputs, engine, left_e, rate)
                    if not off_line else 0.0)
        self._u_model = np.array([engine, capacity, float(u[2])])
        em_damped, damping = self._damped_em(tcu, inputs.context.source_gear, float(u[2]),
                                             em_min, em_max)
        self._held = ActuatorCommands(
            engine_torque_request_nm=engine,
            em_torque_request_nm=em_damped,
            clutch_mode=ClutchMode.CAPACITY_CONTROL if capacity > 0.0 else ClutchMode.OPEN,
            clutch_capacity_request_nm=capacity,
            em_damping_nm=damping,
        )
        if self._engine_connected and capacity == 0.0 and left_e <= 0.0:
            self._opened = True  # the clutch opens now: the engine goes off line
        if self._opened:
            # off line: the engine to the target gear's input speed (TSC1 speed control)
            self._held = self.match.apply(inputs, Phase.TORQUE_UNLOAD, self._held)
        return self._held


class TorqueRecoveryMpc(_MpcPhase):
    """Phase 5 of ``imsr``: slip to zero and input torque to the demand by the MPC.

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    :param mpc: the shared :class:`TorqueMpc`.
    """

    def __init__(self, params: TcuParams, imsr: ImsrParams, mpc: TorqueMpc,
                 match: EngineSpeedMatch | None = None) -> None:
        super().__init__(params, imsr, mpc, TorqueRecoveryRamps(params))
        self.match = match or EngineSpeedMatch(params, imsr.engine_match)
        self.stage = "ev"
        self._lock_start_ms = 0
        self._lock_from = 0.0
        self._em_from = 0.0
        self._stage_start_ms = 0
        #: clutch capacity request of the release (after a crank) and the closing, Nm
        self._capacity_cmd = 0.0
        #: the engine's speed request of the last sample, rpm (0: torque control)
        self._speed_rpm = 0.0
        #: this recovery cranked the engine (the match after it waits longer)
        self._cranked = False

    def reset(self, inputs: PhaseInputs) -> None:
        self._start(inputs)
        self.mpc.use_gear(inputs.context.target_gear)  # the driveline is in the target gear
        t, tcu = inputs.targets, inputs.tcu
        prev = inputs.previous
        self.match.reset()
        self._capacity_cmd = 0.0
        self._speed_rpm = 0.0
        self._cranked = False
        running = engine_running(tcu, self.params)
        if not t.engine_connected:
            self.stage = "ev"
        elif tcu.clutch_state is ClutchState.LOCKED and running:
            self._begin_lock(inputs)
        elif running and self.match.cal.enabled:
            self._set_stage("match", inputs)
        else:
            self.stage = "slip"
        engine = (prev.engine_torque_request_nm
                  if prev.engine_override_mode is EngineOverrideMode.TORQUE_CONTROL
                  else tcu.engine_torque_nm)
        self._u_model = np.array([engine, 0.0, prev.em_torque_request_nm])

    def _set_stage(self, stage: str, inputs: PhaseInputs) -> None:
        self.stage = stage
        self._stage_start_ms = inputs.now_ms

    def _begin_lock(self, inputs: PhaseInputs) -> None:
        self.stage = "locked"
        self._lock_start_ms = inputs.now_ms
        self._lock_from = inputs.tcu.clutch_capacity_nm
        self._em_from = self._held.em_torque_request_nm
        if self._speed_rpm > 0.0:
            # from speed control: the engine's torque request starts where the governor
            # left it (bumpless), then ramps to its share
            self._u_model[0] = inputs.tcu.engine_torque_nm
        self._speed_rpm = 0.0

    def _matched_capacity(self, inputs: PhaseInputs, rate: float) -> float:
        """Clutch capacity request of the ``match`` and ``close`` stages, Nm: after a
        crank it releases at the jerk bound's torque rate (the EM takes the clutch's
        torque over at the same rate); closing, it rises at ``close_rate_nm_s`` to the
        lock capacity."""
        m, dt = self.match.cal, self.mpc.sample_ms * 1e-3
        if self.stage == "match":
            self._capacity_cmd = max(self._capacity_cmd - rate * dt, 0.0)
        else:
            top = max(inputs.targets.clutch_lock_capacity_nm, m.close_start_nm)
            self._capacity_cmd = min(self._capacity_cmd + m.close_rate_nm_s * dt, top)
        return self._capacity_cmd

    def _late_close_slip_rad_s(self, inputs: PhaseInputs) -> float:
        """The slip the match stage closes on once its wait is over, rad/s:
        ``late_close_slip_rpm`` in proportion to the shift's mass (the locking
        impulse ``J_e dw`` moves a lighter truck more)."""
        mass = shift_mass_kg(inputs, self.cal)
        return (self.match.cal.late_close_slip_rpm * mass / self.cal.nominal_mass_kg
                * RAD_S_PER_RPM)

    def _stage_transitions(self, inputs: PhaseInputs, slip: float, running: bool) -> None:
        """Which stage runs this sample (docs/imsr.md, "Recovery stages")."""
        tcu, m = inputs.tcu, self.match.cal
        locked = tcu.clutch_state is ClutchState.LOCKED
        in_stage_ms = inputs.now_ms - self._stage_start_ms
        if self.stage == "slip" and locked and running:
            self._begin_lock(inputs)
            self.mpc.begin()
        elif self.stage == "slip" and running and m.enabled:
            # the crank fired the engine (the paper's start through the clutch): the
            # clutch releases at the jerk rate while the EM takes its torque over, and
            # the engine runs up under its own speed governor, not dragged by the clutch
            self._capacity_cmd = abs(self._u_model[1])
            self._cranked = True
            self._set_stage("match", inputs)
            self.mpc.begin()
        elif self.stage == "match" and (
            abs(slip) <= m.close_slip_rpm * RAD_S_PER_RPM
            or (in_stage_ms >= (m.close_after_crank_ms if self._cranked else m.close_after_ms)
                and (abs(slip) <= self._late_close_slip_rad_s(inputs)
                     or in_stage_ms >= m.close_wait_max_ms))
        ):
            self._capacity_cmd = max(self._capacity_cmd, m.close_start_nm)
            self._set_stage("close", inputs)
        elif self.stage == "close" and locked:
            self._begin_lock(inputs)
            self.mpc.begin()
        elif self.stage == "locked" and not locked:
            self.stage = "slip"  # slipped out: back to the slip predictor
            self.mpc.begin()

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        if not self._sample_due(inputs):
            return self._held
        # the ramp runs alongside on the MPC's samples only (its state follows time)
        fallback = self.fallback.update(inputs)
        tcu, t = inputs.tcu, inputs.targets
        y = measured_outputs(tcu)
        # the MPC sees the input torque without the damper's share: its plan is the
        # drive torque, and it would otherwise answer the damper's swing as an error
        y[1] -= self._damping_nm
        running = engine_running(tcu, self.params)
        self._stage_transitions(inputs, float(y[0]), running)
        engine_max, em_min, em_max = self._limits(inputs)
        f, c = self.mpc.future, self.cal
        rate = torque_rate_nm_s(self.params, c, inputs.context.target_gear,
                                shift_mass_kg(inputs, c))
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
        elif self.stage == "match" and abs(y[0]) > self.match.cal.hold_slip_rpm * RAD_S_PER_RPM:
            # the clutch is open: the EM alone carries the input torque
            end = clamp(end, em_min, em_max)
        elif self.stage in ("match", "close"):
            # the input torque held while the engine is near the input speed and while
            # the clutch closes (some 30 ms on a matched engine): a rising EM torque
            # would set the driveline swinging (+-200 rpm at the input in the low gears,
            # +-70 in 4th) under the slipping clutch
            end = self._ref_torque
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
        elif self.stage in ("match", "close"):
            # engine in speed control (its torque the governor's, an input the MPC is
            # given), clutch on its release or closing ramp, the EM by the MPC on the
            # slip predictor (which sees the signed clutch torque in the input torque)
            capacity = self._matched_capacity(inputs, rate)
            sign = 1.0 if y[0] >= 0.0 else -1.0
            ref = np.column_stack([self._slip_reference(y[0]), ref_t])
            u_prev[0] = tcu.engine_torque_nm
            u_prev[1] = sign * abs(u_prev[1])
            u_min = np.array([u_prev[0], sign * capacity, em_min])
            u_max = np.array([u_prev[0], sign * capacity, em_max])
            u_min[1], u_max[1] = min(u_min[1], u_max[1]), max(u_min[1], u_max[1])
            du = np.array([_INF, _INF, self.cal.du_max_nm[2]])
            u = self.mpc.step("slip", y, u_prev, ref, u_min, u_max, y_min, y_max, du)
            if u is not None:
                u[1] = capacity
            self._speed_rpm = self.match.request(inputs, Phase.TORQUE_RECOVERY)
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
            # the reserve: the engine's inertia torque when the driveline swings; after a
            # matched lock the engine torque is near zero and the EM's hand-over (regen
            # in the low gears) swings the input by 300 rad/s^2: the unload's reserve
            m = self.match.cal
            reserve = max(sup.clutch_reserve_nm, m.unload_reserve_nm if m.enabled else 0.0)
            capacity = min(clutch.max_capacity_nm, max(
                t.clutch_lock_capacity_nm,
                (sup.clutch_margin * engine_torque + reserve) / clutch.static_to_kinetic))
            # the engine may rise faster than the jerk rate by what the EM gives back
            # (the MPC holds the input torque on its rate-limited reference)
            e_step = rate * self.match.cal.handover_rate_factor * self.mpc.sample_ms * 1e-3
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
        speed = self._speed_rpm if self.stage in ("match", "close") else 0.0
        em_damped, damping = self._damped_em(tcu, inputs.context.target_gear, float(u[2]),
                                             em_min, em_max)
        self._held = ActuatorCommands(
            engine_override_mode=(EngineOverrideMode.SPEED_CONTROL if speed > 0.0
                                  else EngineOverrideMode.TORQUE_CONTROL),
            engine_torque_request_nm=engine if connected and speed <= 0.0 else 0.0,
            engine_speed_request_rpm=speed,
            em_mode=EmMode.TORQUE,
            em_torque_request_nm=em_damped,
            clutch_mode=ClutchMode.CAPACITY_CONTROL if capacity > 0.0 else ClutchMode.OPEN,
            clutch_capacity_request_nm=max(capacity, 0.0),
            em_damping_nm=damping,
        )
        return self._held


def build_torque_controllers(
    params: TcuParams, imsr: ImsrParams, predictors: PredictorSet,
    match: EngineSpeedMatch | None = None,
) -> tuple[TorqueUnloadMpc, TorqueRecoveryMpc]:
    """Unload and recovery MPC sharing one :class:`TorqueMpc`.

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    :param predictors: a :class:`tcu.predictor.PredictorSet`.
    :param match: the strategy's engine speed match (a new one if ``None``).
    """
    mpc = TorqueMpc(params, imsr, predictors)
    m = match or EngineSpeedMatch(params, imsr.engine_match)
    return (TorqueUnloadMpc(params, imsr, mpc, m), TorqueRecoveryMpc(params, imsr, mpc, m))

