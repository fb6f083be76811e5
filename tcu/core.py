"""The TCU core: sequencer, admission, supervisor and strategy, with no I/O.

:class:`TcuCore` is called once per 1 ms tick with the decoded feedback and the
bench's requests (:class:`TcuInputs`) and the time; it returns every command and
status the node puts on the bus (:class:`TcuOutputs`). Per tick:

1. feedback health: how long all feedback groups have been valid;
2. the supervisor's torque targets (:mod:`tcu.supervisor`);
3. shift admission of the requested gear (:mod:`tcu.admission`): TC1's gear, or
   neutral on a disengage request;
4. the sequencer's transition (:func:`tcu.sequencer.next_phase`), the time mark it
   sets (at this tick's time), the shift log on completion or abort; a phase entered
   is run from this tick on (its controller is reset first);
5. commands: the supervisor's in IDLE, the strategy's phase controller in a shift
   phase, the safe-state commands in SAFE_STATE; the rail to select;
6. status for TCU_STAT, ETC1 and ETC2.

Safe state (docs/design.md section 10): zero torque requests (engine override at 0 Nm, EM
0 Nm), clutch open, the sleeve returned to neutral by a slow position loop if it is
between neutral and fully engaged and the actuator feedback is valid, else the bridge
disabled (the detents hold it); never an engagement. A second controller (frames of
the TCU's own messages under its address that it did not send) sends it there from
IDLE too (``ADDRESS_CONFLICT``). It is left for IDLE once all feedback has been valid
for ``resume_after_ms`` with the sleeve settled and no second controller is heard
(the node holds that for its fault hold time after the last such frame); from neutral
a requested gear is then admitted as a new shift. After ``max_consecutive_aborts``
aborted shifts in a row the TCU admits no new shift until the requested gear changes.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

from dbc.enums import ClutchState, DriveMode, EngagedGear, FailReason, Phase, RunState, StrategyId
from tcu.admission import Admission, AdmissionInputs, admit
from tcu.blocks import clamp
from tcu.mass_grade import (
    MassGradeCalibration,
    MassGradeEstimate,
    MassGradeEstimator,
    longitudinal_sample,
)
from tcu.params import TcuParams
from tcu.sequencer import (
    SHIFT_PHASES,
    SequencerInputs,
    ShiftMarks,
    Transition,
    mark_of,
    next_phase,
)
from tcu.signals import (
    ActuatorCommands,
    PhaseInputs,
    ShiftContext,
    TcuInputs,
    TorqueSplit,
    dog_slip_rpm,
    engine_running,
    input_torque_estimate_nm,
)
from tcu.strategies.base import Strategy
from tcu.strategies.registry import make_strategy
from tcu.supervisor import Supervisor

#: Consecutive aborted shifts after which the TCU waits for a new request.
MAX_CONSECUTIVE_ABORTS = 3
#: Below this output speed the measured ratio is meaningless; ETC2 gets the nominal one.
_RATIO_MIN_OUTPUT_RPM = 50.0


@dataclass(frozen=True, slots=True)
class FaultFlags:
    """TCU_STAT fault bits."""

    #: A plant feedback group (EEC1, MG1_STAT/BMS_STAT, CLU_STAT, EMT_SENS1/2) is lost.
    feedback_timeout: bool = False
    #: TC1 or BENCH_CTRL lost.
    bench_timeout: bool = False
    #: The node dropped frames on E2E (counter, checksum) recently.
    e2e_error: bool = False
    #: The last shift was aborted (until the next shift is admitted).
    shift_aborted: bool = False
    #: The present shift request is refused.
    admission_refused: bool = False
    #: A TC1 from a foreign source address was ignored (node).
    foreign_source: bool = False
    #: A realtime deadline was missed (node).
    deadline_miss: bool = False
    #: The TCU is in its safe state.
    safe_state: bool = False
    #: A frame under the TCU's address that it did not send was heard (node, held).
    address_conflict: bool = False


@dataclass(frozen=True, slots=True)
class ShiftRecord:
    """One completed or aborted shift of :attr:`TcuCore.shift_log`."""

    number: int
    source_gear: int
    target_gear: int
    strategy: StrategyId
    marks: ShiftMarks
    completed: bool
    #: ``NONE`` when completed, else why it was aborted.
    reason: FailReason
    end_ms: int


@dataclass(frozen=True, slots=True)
class TcuOutputs:
    """Commands and status of one tick, in physical units."""

    #: TSC1, MG1_CMD, CLU_CMD and SAC_CMD (but the rail).
    commands: ActuatorCommands = field(default_factory=ActuatorCommands)
    #: SAC_CMD: rail to select, 1..4 (SacRailSelect 0..3).
    shift_rail: int = 1
    # TCU_STAT
    phase: Phase = Phase.IDLE
    #: The phase changed on this tick (TCU_STAT is sent at once).
    phase_changed: bool = False
    strategy: StrategyId = StrategyId.NONE
    shift_number: int = 0
    source_gear: int = 0
    target_gear: int = 0
    drive_mode: DriveMode = DriveMode.EV
    fail_reason: FailReason = FailReason.NONE
    faults: FaultFlags = field(default_factory=FaultFlags)
    # ETC1
    shift_in_process: bool = False
    driveline_engaged: bool = False
    input_shaft_speed_rpm: float = 0.0
    output_shaft_speed_rpm: float = 0.0
    #: (engine speed - input speed) / engine speed, 0..100 % (100: fully slipping).
    clutch_slip_pct: float = 0.0
    # ETC2
    selected_gear: int = 0
    current_gear: int = 0
    actual_ratio: float = 0.0
    #: Time marks of the current shift, or of the last one.
    marks: ShiftMarks = field(default_factory=ShiftMarks)
    # TCU_VEH: the mass and grade estimate (tcu.mass_grade), ``None`` before the first tick
    vehicle: MassGradeEstimate | None = None


class TcuCore:
    """The transmission control unit without its bus.

    :param params: TCU parameters (defaults if ``None``).
    :param strategy_name: one of :data:`tcu.strategies.registry.STRATEGY_NAMES`.
    :param strategy: a prebuilt strategy, run instead of ``strategy_name``'s.
    :param mass_grade: calibration of the mass and grade estimator (default if ``None``).
    :raises tcu.strategies.registry.StrategyUnavailableError: for an unknown strategy.
    """

    def __init__(
        self,
        params: TcuParams | None = None,
        strategy_name: str = "pid",
        strategy: Strategy | None = None,
        mass_grade: MassGradeCalibration | None = None,
    ) -> None:
        self.params = params or TcuParams()
        #: mass and grade from the bus while driving; held during shifts
        self.estimator = MassGradeEstimator(
            self.params.plant.vehicle, self.params.plant.gearbox.wheel_radius_m, mass_grade
        )
        #: a prebuilt strategy (e.g. imsr with another predictor file) wins over the name
        self.strategy = (
            strategy if strategy is not None else make_strategy(strategy_name, self.params)
        )
        self.supervisor = Supervisor(self.params)
        self._log: list[ShiftRecord] = []
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the start-up state (IDLE, no shift, log cleared)."""
        self.supervisor.reset()
        self.estimator.reset()
        self.phase = Phase.IDLE
        self._phase_start_ms = 0
        self._last_ms: int | None = None
        self._valid_since_ms: int | None = None
        self._context: ShiftContext | None = None
        self._marks = ShiftMarks()
        self._shift_number = 0
        self._previous = ActuatorCommands()
        self._rail = 1
        self._rail_pending = False
        self._rail_change_ms = 0
        self._transit_seen = False
        self._slip_window: deque[tuple[int, float]] = deque()
        self._abort_reason = FailReason.NONE
        #: why the safe state was entered outside a shift (a second controller)
        self._safe_reason = FailReason.NONE
        self._aborts_in_row = 0
        self._lockout_gear: int | None = None
        self._log.clear()

    @property
    def shift_context(self) -> ShiftContext | None:
        """The running shift's context (``None`` outside a shift)."""
        return self._context

    @property
    def shift_log(self) -> tuple[ShiftRecord, ...]:
        """Completed and aborted shifts, oldest first."""
        return tuple(self._log)

    # ------------------------------------------------------------------ tick
    def update(self, inputs: TcuInputs, now_ms: int) -> TcuOutputs:
        """Run one tick.

        :param inputs: decoded feedback, bench requests and validity.
        :param now_ms: time of this tick, ms (monotonic; the 1 ms tick count).
        """
        p = self.params
        dt_s = 1e-3 if self._last_ms is None else max(now_ms - self._last_ms, 1) * 1e-3
        self._last_ms = now_ms
        old_phase = self.phase

        if inputs.feedback_valid:
            if self._valid_since_ms is None:
                self._valid_since_ms = now_ms
        else:
            self._valid_since_ms = None
        valid_for = 0 if self._valid_since_ms is None else now_ms - self._valid_since_ms
        # from decoded feedback only, gated off outside IDLE: held through a shift
        self.estimator.update(
            now_ms, longitudinal_sample(inputs, p, shifting=self.phase is not Phase.IDLE)
        )

        current_gear = inputs.gear_code if 1 <= inputs.gear_code <= 8 else 0
        shifting = self.phase in SHIFT_PHASES
        gear_for_targets = (
            self._context is not None and self._context.target_gear != 0
            if shifting
            else current_gear != 0 and inputs.gearbox_valid
        )
        split = self.supervisor.update(inputs, gear_for_targets, dt_s)

        requested = self._requested_gear(inputs, current_gear)
        admission = self._admission(inputs, requested, current_gear, split)

        if self.phase is Phase.SPEED_SYNC and self._context is not None:
            self._track_sync(inputs, now_ms)
        transition = next_phase(
            self.phase,
            self._sequencer_inputs(inputs, now_ms, admission, split, valid_for),
            p.sequencer,
        )
        if self.phase is Phase.IDLE and transition.phase is Phase.TORQUE_UNLOAD:
            self._start_shift(inputs, requested, current_gear, now_ms)
        self._apply(transition, inputs, split, now_ms)

        commands = self._commands(inputs, split, current_gear, now_ms, dt_s)
        self._previous = commands
        return self._outputs(inputs, commands, split, admission, current_gear, old_phase)

    # ------------------------------------------------------------------ pieces
    def _requested_gear(self, inputs: TcuInputs, current_gear: int) -> int:
        if not inputs.bench_valid:
            return self._context.target_gear if self._context else current_gear
        return 0 if inputs.disengage_request else inputs.requested_gear

    def _admission(
        self, inputs: TcuInputs, requested: int, current_gear: int, split: TorqueSplit
    ) -> Admission:
        if self._lockout_gear is not None:
            if requested == self._lockout_gear:
                return Admission(False, self._abort_reason)
            self._lockout_gear = None
            self._aborts_in_row = 0
        return admit(
            AdmissionInputs(
                requested_gear=requested,
                current_gear=current_gear,
                phase=self.phase,
                active_target_gear=self._context.target_gear if self._context else 0,
                bench_running=inputs.bench_valid and inputs.run_state is RunState.RUN,
                shift_inhibit=inputs.shift_inhibit,
                feedback_valid=inputs.feedback_valid,
                output_speed_rpm=inputs.output_shaft_speed_rpm,
                engine_connected_after=split.engine_needed,
            ),
            self.params.admission,
            self.params.plant.gearbox,
        )

    def _track_sync(self, inputs: TcuInputs, now_ms: int) -> None:
        """Dog-slip window and rail selection progress of SPEED_SYNC."""
        assert self._context is not None
        window = self._slip_window
        window.append((now_ms, abs(dog_slip_rpm(inputs, self._context.target_gear, self.params))))
        horizon = now_ms - self.params.sequencer.sync_hold_ms
        while window and window[0][0] < horizon:
            window.popleft()
        if self._rail_pending:
            if inputs.gear_code == EngagedGear.IN_TRANSIT:
                self._transit_seen = True
            elif (
                self._transit_seen
                and now_ms - self._rail_change_ms >= self.params.plant.sleeve.select_time_ms
            ):
                self._rail_pending = False

    def _sequencer_inputs(
        self,
        inputs: TcuInputs,
        now_ms: int,
        admission: Admission,
        split: TorqueSplit,
        valid_for: int,
    ) -> SequencerInputs:
        ctx = self._context
        slip_max = max((v for _, v in self._slip_window), default=float("inf"))
        return SequencerInputs(
            time_in_phase_ms=now_ms - self._phase_start_ms,
            shift_admitted=admission.accepted,
            source_gear=ctx.source_gear if ctx else 0,
            target_gear=ctx.target_gear if ctx else 0,
            feedback_valid=inputs.feedback_valid,
            feedback_valid_for_ms=valid_for,
            input_torque_nm=input_torque_estimate_nm(inputs) - self._previous.em_damping_nm,
            engine_running=engine_running(inputs, self.params),
            clutch_capacity_nm=inputs.clutch_capacity_nm,
            clutch_locked=inputs.clutch_state is ClutchState.LOCKED,
            sleeve_position_mm=inputs.sleeve_position_mm,
            gear_code=inputs.gear_code,
            rail_ready=not self._rail_pending,
            dog_slip_max_rpm=slip_max,
            torque_target_nm=split.total_nm,
            engine_needed=split.engine_connected,
            second_controller=inputs.second_controller,
            planned_phase_ms=(self.strategy.controller(self.phase).planned_duration_ms()
                              if self.phase in SHIFT_PHASES else None),
        )

    def _start_shift(
        self, inputs: TcuInputs, requested: int, current_gear: int, now_ms: int
    ) -> None:
        self._shift_number += 1
        self._context = ShiftContext(
            number=self._shift_number,
            source_gear=current_gear,
            target_gear=requested,
            t0_ms=now_ms,
            engine_running_at_start=engine_running(inputs, self.params),
            vehicle=self.estimator.estimate,
        )
        self._marks = ShiftMarks()
        self._abort_reason = FailReason.NONE

    def _apply(
        self, transition: Transition, inputs: TcuInputs, split: TorqueSplit, now_ms: int
    ) -> None:
        old = self.phase
        new = transition.phase
        if new is old:
            return
        mark = mark_of(old, transition)
        if mark is not None:
            self._marks = replace(self._marks, **{mark: now_ms})
        ctx = self._context
        if ctx is not None and old in SHIFT_PHASES and new not in SHIFT_PHASES:
            completed = not transition.aborted
            self._log.append(
                ShiftRecord(
                    number=ctx.number,
                    source_gear=ctx.source_gear,
                    target_gear=ctx.target_gear,
                    strategy=self.strategy.id,
                    marks=self._marks,
                    completed=completed,
                    reason=transition.reason,
                    end_ms=now_ms,
                )
            )
            if completed:
                self._aborts_in_row = 0
            else:
                self._abort_reason = transition.reason
                self._aborts_in_row += 1
                if self._aborts_in_row >= MAX_CONSECUTIVE_ABORTS:
                    self._lockout_gear = ctx.target_gear
            self._context = None
        self._safe_reason = transition.reason if new is Phase.SAFE_STATE else FailReason.NONE
        self.phase = new
        self._phase_start_ms = now_ms
        if new is Phase.IDLE:
            self.supervisor.handover(inputs, self._previous)
        elif new is Phase.SPEED_SYNC and self._context is not None:
            self._slip_window.clear()
            target_rail = self.params.plant.gearbox.rail_of(self._context.target_gear)
            self._rail_pending = target_rail != self._rail
            if self._rail_pending:
                self._rail = target_rail
                self._rail_change_ms = now_ms
                self._transit_seen = False
        if new in SHIFT_PHASES:
            self.strategy.controller(new).reset(self._phase_inputs(inputs, split, now_ms, 1e-3))

    def _phase_inputs(
        self, inputs: TcuInputs, split: TorqueSplit, now_ms: int, dt_s: float
    ) -> PhaseInputs:
        assert self._context is not None
        return PhaseInputs(
            tcu=inputs,
            context=self._context,
            targets=split,
            previous=self._previous,
            phase_start_ms=self._phase_start_ms,
            now_ms=now_ms,
            dt_s=dt_s,
        )

    def _commands(
        self,
        inputs: TcuInputs,
        split: TorqueSplit,
        current_gear: int,
        now_ms: int,
        dt_s: float,
    ) -> ActuatorCommands:
        gearbox = self.params.plant.gearbox
        if self.phase is Phase.IDLE:
            if current_gear:
                self._rail = gearbox.rail_of(current_gear)
            return self.supervisor.commands(
                inputs, split, current_gear != 0 and inputs.gearbox_valid, now_ms, dt_s
            )
        if self.phase is Phase.SAFE_STATE:
            return self._safe_commands(inputs)
        ctx = self._context
        assert ctx is not None
        if self.phase in (Phase.TORQUE_UNLOAD, Phase.PICKUP) and ctx.source_gear:
            self._rail = gearbox.rail_of(ctx.source_gear)
        return self.strategy.controller(self.phase).update(
            self._phase_inputs(inputs, split, now_ms, dt_s)
        )

    def _safe_commands(self, inputs: TcuInputs) -> ActuatorCommands:
        """Zero torque, clutch open, sleeve to neutral if it is between positions."""
        p = self.params
        voltage, enable = 0.0, False
        if inputs.actuator_valid:
            depth = abs(p.plant.sleeve.position_mm(inputs.shift_motor_angle_rad))
            in_gear = 1 <= inputs.gear_code <= 8 and depth >= p.sequencer.engaged_depth_mm
            if not in_gear and depth > p.sequencer.neutral_tolerance_mm / 2.0:
                s = p.safe_state
                voltage = clamp(
                    -s.kp_v_per_rad * inputs.shift_motor_angle_rad
                    - s.kd_v_s_per_rad * inputs.shift_motor_speed_rad_s,
                    -s.max_voltage_v,
                    s.max_voltage_v,
                )
                enable = True
        return ActuatorCommands(shift_motor_voltage_v=voltage, shift_motor_enable=enable)

    def _outputs(
        self,
        inputs: TcuInputs,
        c: ActuatorCommands,
        split: TorqueSplit,
        admission: Admission,
        current_gear: int,
        old_phase: Phase,
    ) -> TcuOutputs:
        ctx = self._context
        shifting = self.phase in SHIFT_PHASES
        refused = admission.refused
        reason: FailReason
        if self._abort_reason is not FailReason.NONE:
            reason = self._abort_reason
        elif self._safe_reason is not FailReason.NONE:
            reason = self._safe_reason
        elif refused:
            reason = admission.reason
        else:
            reason = FailReason.NONE
        n_in, n_out, n_e = (
            inputs.input_shaft_speed_rpm,
            inputs.output_shaft_speed_rpm,
            inputs.engine_speed_rpm,
        )
        if abs(n_out) >= _RATIO_MIN_OUTPUT_RPM and current_gear:
            ratio = n_in / n_out
        elif current_gear:
            ratio = self.params.plant.gearbox.ratio(current_gear)
        else:
            ratio = 0.0
        slip_pct = clamp((n_e - n_in) / n_e * 100.0, 0.0, 100.0) if n_e > 1.0 else 0.0
        last = self._log[-1] if self._log else None
        return TcuOutputs(
            commands=c,
            shift_rail=self._rail,
            phase=self.phase,
            phase_changed=self.phase is not old_phase,
            strategy=self.strategy.id,
            shift_number=self._shift_number,
            source_gear=ctx.source_gear if ctx else (last.source_gear if last else 0),
            target_gear=ctx.target_gear if ctx else (last.target_gear if last else 0),
            drive_mode=split.drive_mode,
            fail_reason=reason,
            faults=FaultFlags(
                feedback_timeout=not inputs.feedback_valid,
                bench_timeout=not inputs.bench_valid,
                e2e_error=inputs.e2e_error,
                shift_aborted=self._abort_reason is not FailReason.NONE,
                admission_refused=refused,
                foreign_source=inputs.foreign_source,
                deadline_miss=inputs.deadline_miss,
                safe_state=self.phase is Phase.SAFE_STATE,
                address_conflict=inputs.address_conflict,
            ),
            shift_in_process=shifting,
            driveline_engaged=current_gear != 0,
            input_shaft_speed_rpm=n_in,
            output_shaft_speed_rpm=n_out,
            clutch_slip_pct=slip_pct,
            selected_gear=ctx.target_gear if ctx else current_gear,
            current_gear=current_gear,
            actual_ratio=ratio,
            marks=self._marks,
            vehicle=self.estimator.estimate,
        )


__all__ = ["MAX_CONSECUTIVE_ABORTS", "FaultFlags", "ShiftRecord", "TcuCore", "TcuOutputs"]
