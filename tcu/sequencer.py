"""The five-phase shift sequencer (Table 1 of the paper) as a pure transition function.

Phases and their exit conditions (docs/design.md section 6; thresholds in
:class:`tcu.params.SequencerParams`):

========================  =====================================================  =====
phase                     leaves when                                            mark
========================  =====================================================  =====
IDLE                      a shift was admitted                                   t0
TORQUE_UNLOAD (1)         |input torque| <= tolerance and, engine running, the   t1
                          clutch capacity <= the open threshold
PICKUP (2)                out of gear and |sleeve| <= neutral tolerance          t2
SPEED_SYNC (3)            target rail selected and the speed at the dog teeth    t3
                          within tolerance over the whole hold window
ENGAGE (4)                target gear meshed and |sleeve| >= engaged depth       t3e
TORQUE_RECOVERY (5)       |input torque - target| <= 5 % (floor) and, if the     t4
                          drive mode uses the engine, engine running and clutch
                          locked
SAFE_STATE                in it and all feedback valid for ``resume_after_ms``,
                          the sleeve settled (in the neutral gate or fully
                          engaged), and no second controller heard (the node
                          holds that input for its fault hold time after the
                          last conflicting frame)
========================  =====================================================  =====

A shift to neutral (target 0, the disengage request) ends after PICKUP (t2) in IDLE; a
shift from neutral passes UNLOAD and PICKUP at once when nothing is to be done.

A second controller (``second_controller``: frames of the TCU's own messages under
its own source address that it did not send, J1939-81's address conflict without the
address claim) sends IDLE and every shift phase to SAFE_STATE, ``ADDRESS_CONFLICT``:
two controllers commanding the engine, the EM, the clutch and the shift motor.

Aborts, checked before the exit condition in every shift phase:

* a second controller -> SAFE_STATE, ``ADDRESS_CONFLICT``;
* feedback lost (any feedback group invalid) -> SAFE_STATE, ``FEEDBACK_LOST``;
* time-out of UNLOAD, PICKUP or SPEED_SYNC -> SAFE_STATE, ``PHASE_TIMEOUT``;
* time-out of ENGAGE -> SAFE_STATE, ``ENGAGE_FAILED``;
* time-out of TORQUE_RECOVERY -> IDLE, ``PHASE_TIMEOUT``: the gear is in, the
  supervisor takes the torque over within its limits (the shift is logged as not
  completed).

An exit condition met on the same tick as a time-out wins (the phase did finish).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dbc.enums import EngagedGear, FailReason, Phase
from tcu.params import SequencerParams

#: The phases during which a shift is in process.
SHIFT_PHASES = frozenset(
    {Phase.TORQUE_UNLOAD, Phase.PICKUP, Phase.SPEED_SYNC, Phase.ENGAGE, Phase.TORQUE_RECOVERY}
)


@dataclass(frozen=True, slots=True)
class SequencerInputs:
    """What the transition function decides on, in physical units.

    The core fills it every tick from the decoded feedback; ``dog_slip_max_rpm`` is the
    largest |speed at the dog teeth| over the last ``sync_hold_ms`` (the only summary of
    the past the function needs, so that it stays pure).
    """

    #: Time since the present phase was entered, ms.
    time_in_phase_ms: int
    #: IDLE: a shift request was admitted this tick.
    shift_admitted: bool = False
    #: Gear before and after the shift (0 = neutral).
    source_gear: int = 0
    target_gear: int = 0
    #: All feedback groups valid now, and since how long, ms.
    feedback_valid: bool = True
    feedback_valid_for_ms: int = 0
    #: Torque at the gearbox input: EM torque plus what the clutch passes, Nm.
    input_torque_nm: float = 0.0
    #: The engine runs (speed at least its running speed).
    engine_running: bool = False
    #: Kinetic capacity of the clutch (CLU_STAT), Nm, and whether it reports locked.
    clutch_capacity_nm: float = 0.0
    clutch_locked: bool = False
    #: Sleeve position of the selected rail, mm, and the EMT_SENS2 EngagedGear code.
    sleeve_position_mm: float = 0.0
    gear_code: int = EngagedGear.NEUTRAL
    #: The finger is on the target gear's rail (selection finished).
    rail_ready: bool = False
    #: Largest |input speed / i_target - output speed| over the hold window, rpm.
    dog_slip_max_rpm: float = math.inf
    #: Recovery: the torque the supervisor wants at the input, Nm, and whether the
    #: drive mode after the shift uses the engine.
    torque_target_nm: float = 0.0
    engine_needed: bool = False
    #: Another sender of the TCU's own messages (TSC1, MG1_CMD, ..., TCU_STAT) under its
    #: source address was heard within the node's fault hold time: a second controller.
    second_controller: bool = False
    #: The phase controller's planned duration of this phase, ms
    #: (:meth:`~tcu.strategies.base.PhaseController.planned_duration_ms`; ``None``:
    #: no plan, the phase's fixed time-out alone).
    planned_phase_ms: float | None = None


@dataclass(frozen=True, slots=True)
class Transition:
    """Result of :func:`next_phase`: the phase for the next tick and why.

    ``reason`` is ``NONE`` for a normal transition (or none at all) and the abort reason
    otherwise.
    """

    phase: Phase
    reason: FailReason = FailReason.NONE

    @property
    def aborted(self) -> bool:
        """Whether the transition ends a shift without completing it."""
        return self.reason is not FailReason.NONE


@dataclass(frozen=True, slots=True)
class ShiftMarks:
    """Time marks of one shift, ms (docs/design.md section 6); ``None`` if not reached."""

    t0_ms: int | None = None
    t1_ms: int | None = None
    t2_ms: int | None = None
    t3_ms: int | None = None
    t3e_ms: int | None = None
    t4_ms: int | None = None

    def durations_ms(self) -> dict[str, int | None]:
        """Phase durations as the paper reports them: t0~t1, t1~t2, t2~t3, t3~t4 and
        engage alone (t3~t3e), ``None`` where a mark is missing."""

        def span(a: int | None, b: int | None) -> int | None:
            return None if a is None or b is None else b - a

        return {
            "t0_t1_ms": span(self.t0_ms, self.t1_ms),
            "t1_t2_ms": span(self.t1_ms, self.t2_ms),
            "t2_t3_ms": span(self.t2_ms, self.t3_ms),
            "t3_t4_ms": span(self.t3_ms, self.t4_ms),
            "engage_ms": span(self.t3_ms, self.t3e_ms),
            "total_ms": span(self.t0_ms, self.t4_ms),
        }


#: Which mark a normal transition sets: (from, to) -> field of ShiftMarks.
_MARKS: dict[tuple[Phase, Phase], str] = {
    (Phase.IDLE, Phase.TORQUE_UNLOAD): "t0_ms",
    (Phase.TORQUE_UNLOAD, Phase.PICKUP): "t1_ms",
    (Phase.PICKUP, Phase.SPEED_SYNC): "t2_ms",
    (Phase.PICKUP, Phase.IDLE): "t2_ms",  # shift to neutral
    (Phase.SPEED_SYNC, Phase.ENGAGE): "t3_ms",
    (Phase.ENGAGE, Phase.TORQUE_RECOVERY): "t3e_ms",
    (Phase.TORQUE_RECOVERY, Phase.IDLE): "t4_ms",
}


def mark_of(old: Phase, transition: Transition) -> str | None:
    """The :class:`ShiftMarks` field a transition sets, ``None`` for none.

    :param old: phase before the transition.
    :param transition: the transition.
    """
    if transition.aborted:
        return None
    return _MARKS.get((old, transition.phase))


def _timeouts(params: SequencerParams) -> dict[Phase, int]:
    return {
        Phase.TORQUE_UNLOAD: params.unload_timeout_ms,
        Phase.PICKUP: params.pickup_timeout_ms,
        Phase.SPEED_SYNC: params.sync_timeout_ms,
        Phase.ENGAGE: params.engage_timeout_ms,
        Phase.TORQUE_RECOVERY: params.recovery_timeout_ms,
    }


def phase_timeout_ms(phase: Phase, planned_ms: float | None, params: SequencerParams) -> float:
    """The time-out of a shift phase: its fixed one, or the controller's plan plus the
    margin when that is longer, never beyond the planned time-outs' ceiling (a plan
    cannot switch the fault detection off).

    :param phase: one of the five shift phases.
    :param planned_ms: the controller's planned duration, ms (``None``: no plan).
    :param params: the time-outs, margin and ceiling.
    """
    fixed = _timeouts(params)[phase]
    if planned_ms is None:
        return fixed
    ceiling = max(fixed, params.planned_timeout_max_ms)
    return min(max(fixed, planned_ms + params.planned_timeout_margin_ms), ceiling)


def unload_done(inputs: SequencerInputs, params: SequencerParams) -> bool:
    """Exit condition of TORQUE_UNLOAD (t1).

    :param inputs: sequencer inputs.
    :param params: thresholds.
    """
    if abs(inputs.input_torque_nm) > params.unload_torque_tolerance_nm:
        return False
    return not inputs.engine_running or inputs.clutch_capacity_nm <= params.clutch_open_capacity_nm


def neutral_reached(inputs: SequencerInputs, params: SequencerParams) -> bool:
    """Exit condition of PICKUP (t2): out of gear, sleeve within the neutral tolerance.

    :param inputs: sequencer inputs.
    :param params: thresholds.
    """
    return (
        inputs.gear_code == EngagedGear.NEUTRAL
        and abs(inputs.sleeve_position_mm) <= params.neutral_tolerance_mm
    )


def synchronized(inputs: SequencerInputs, params: SequencerParams) -> bool:
    """Exit condition of SPEED_SYNC (t3): rail ready, dog speed in tolerance over the
    hold window (which must lie inside the phase).

    :param inputs: sequencer inputs.
    :param params: thresholds.
    """
    return (
        inputs.rail_ready
        and inputs.gear_code == EngagedGear.NEUTRAL
        and inputs.time_in_phase_ms >= params.sync_hold_ms
        and inputs.dog_slip_max_rpm <= params.sync_tolerance_rpm
    )


def engaged(inputs: SequencerInputs, params: SequencerParams) -> bool:
    """Exit condition of ENGAGE (t3e): target meshed, sleeve at the engaged depth.

    :param inputs: sequencer inputs.
    :param params: thresholds.
    """
    return (
        inputs.gear_code == inputs.target_gear
        and abs(inputs.sleeve_position_mm) >= params.engaged_depth_mm
    )


def recovered(inputs: SequencerInputs, params: SequencerParams) -> bool:
    """Exit condition of TORQUE_RECOVERY (t4).

    :param inputs: sequencer inputs.
    :param params: thresholds.
    """
    tolerance = max(
        params.recovery_torque_fraction * abs(inputs.torque_target_nm),
        params.recovery_torque_floor_nm,
    )
    if abs(inputs.input_torque_nm - inputs.torque_target_nm) > tolerance:
        return False
    return not inputs.engine_needed or (inputs.engine_running and inputs.clutch_locked)


def sleeve_settled(inputs: SequencerInputs, params: SequencerParams) -> bool:
    """Whether the sleeve rests where the TCU may hand over: in the neutral gate out of
    gear, or fully engaged in some gear.

    :param inputs: sequencer inputs.
    :param params: thresholds.
    """
    depth = abs(inputs.sleeve_position_mm)
    if inputs.gear_code == EngagedGear.NEUTRAL:
        return depth <= params.neutral_tolerance_mm
    return 1 <= inputs.gear_code <= 8 and depth >= params.engaged_depth_mm


def next_phase(phase: Phase, inputs: SequencerInputs, params: SequencerParams) -> Transition:
    """The phase of the next tick (pure; see the module docstring for the table).

    :param phase: present phase.
    :param inputs: conditions of this tick.
    :param params: thresholds and time-outs.
    :returns: the new phase (possibly the same) and the abort reason, if any.
    """
    if phase is Phase.SAFE_STATE:
        if (
            not inputs.second_controller
            and inputs.feedback_valid
            and inputs.feedback_valid_for_ms >= params.resume_after_ms
            and inputs.time_in_phase_ms >= params.resume_after_ms
            and sleeve_settled(inputs, params)
        ):
            return Transition(Phase.IDLE)
        return Transition(Phase.SAFE_STATE)
    if inputs.second_controller:
        return Transition(Phase.SAFE_STATE, FailReason.ADDRESS_CONFLICT)
    if phase is Phase.IDLE:
        if inputs.shift_admitted and inputs.feedback_valid:
            return Transition(Phase.TORQUE_UNLOAD)
        return Transition(Phase.IDLE)

    if not inputs.feedback_valid:
        return Transition(Phase.SAFE_STATE, FailReason.FEEDBACK_LOST)
    if phase is Phase.TORQUE_UNLOAD:
        if unload_done(inputs, params):
            return Transition(Phase.PICKUP)
    elif phase is Phase.PICKUP:
        if neutral_reached(inputs, params):
            return Transition(Phase.IDLE if inputs.target_gear == 0 else Phase.SPEED_SYNC)
    elif phase is Phase.SPEED_SYNC:
        if synchronized(inputs, params):
            return Transition(Phase.ENGAGE)
    elif phase is Phase.ENGAGE:
        if engaged(inputs, params):
            return Transition(Phase.TORQUE_RECOVERY)
    elif phase is Phase.TORQUE_RECOVERY and recovered(inputs, params):
        return Transition(Phase.IDLE)

    if inputs.time_in_phase_ms >= phase_timeout_ms(phase, inputs.planned_phase_ms, params):
        if phase is Phase.TORQUE_RECOVERY:
            return Transition(Phase.IDLE, FailReason.PHASE_TIMEOUT)
        if phase is Phase.ENGAGE:
            return Transition(Phase.SAFE_STATE, FailReason.ENGAGE_FAILED)
        return Transition(Phase.SAFE_STATE, FailReason.PHASE_TIMEOUT)
    return Transition(phase)
