"""Table tests of the sequencer's pure transition function: every phase, every abort."""

from __future__ import annotations

import dataclasses

import pytest

from dbc.enums import EngagedGear, FailReason, Phase
from tcu.params import SequencerParams
from tcu.sequencer import (
    SequencerInputs,
    ShiftMarks,
    Transition,
    mark_of,
    next_phase,
    phase_timeout_ms,
)

P = SequencerParams()
F = FailReason
G = EngagedGear


def inp(**changes: object) -> SequencerInputs:
    """A 4->5 upshift tick where nothing has happened yet (engine running, in gear)."""
    base = SequencerInputs(
        time_in_phase_ms=1,
        source_gear=4,
        target_gear=5,
        feedback_valid=True,
        feedback_valid_for_ms=10_000,
        input_torque_nm=800.0,
        engine_running=True,
        clutch_capacity_nm=900.0,
        clutch_locked=True,
        sleeve_position_mm=8.0,
        gear_code=4,
        rail_ready=False,
        dog_slip_max_rpm=250.0,
        torque_target_nm=800.0,
        engine_needed=True,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


UNLOADED = {"input_torque_nm": 10.0, "clutch_capacity_nm": 20.0, "clutch_locked": False}
NEUTRAL = {"gear_code": G.NEUTRAL, "sleeve_position_mm": 0.3}
SYNCED = {"rail_ready": True, "dog_slip_max_rpm": 8.0, "time_in_phase_ms": 20}
ENGAGED = {"gear_code": 5, "sleeve_position_mm": -7.6}
RECOVERED = {"input_torque_nm": 790.0, "clutch_locked": True}
RESUMED = {"time_in_phase_ms": P.resume_after_ms, "feedback_valid_for_ms": P.resume_after_ms}

CASES: list[tuple[str, Phase, dict[str, object], Transition]] = [
    # IDLE
    ("idle, nothing requested", Phase.IDLE, {}, Transition(Phase.IDLE)),
    ("idle, shift admitted", Phase.IDLE, {"shift_admitted": True}, Transition(Phase.TORQUE_UNLOAD)),
    ("idle, admitted but feedback lost", Phase.IDLE,
     {"shift_admitted": True, "feedback_valid": False}, Transition(Phase.IDLE)),
    # TORQUE_UNLOAD
    ("unload, torque still on", Phase.TORQUE_UNLOAD, {}, Transition(Phase.TORQUE_UNLOAD)),
    ("unload, torque off, clutch still closed", Phase.TORQUE_UNLOAD,
     {"input_torque_nm": 10.0, "clutch_capacity_nm": 200.0}, Transition(Phase.TORQUE_UNLOAD)),
    ("unload done", Phase.TORQUE_UNLOAD, UNLOADED, Transition(Phase.PICKUP)),
    ("unload done, engine off: clutch does not matter", Phase.TORQUE_UNLOAD,
     {"input_torque_nm": -10.0, "engine_running": False, "clutch_capacity_nm": 500.0},
     Transition(Phase.PICKUP)),
    ("unload, negative torque still on", Phase.TORQUE_UNLOAD,
     {"input_torque_nm": -100.0, "engine_running": False}, Transition(Phase.TORQUE_UNLOAD)),
    ("unload feedback lost", Phase.TORQUE_UNLOAD, {"feedback_valid": False},
     Transition(Phase.SAFE_STATE, F.FEEDBACK_LOST)),
    ("unload time-out", Phase.TORQUE_UNLOAD, {"time_in_phase_ms": P.unload_timeout_ms},
     Transition(Phase.SAFE_STATE, F.PHASE_TIMEOUT)),
    ("unload done on the time-out tick wins", Phase.TORQUE_UNLOAD,
     {**UNLOADED, "time_in_phase_ms": P.unload_timeout_ms}, Transition(Phase.PICKUP)),
    # a planned unload longer than the fixed time-out (imsr's jerk envelope of a light
    # truck): the time-out is the plan plus the margin, capped by the ceiling
    ("unload planned long: no time-out at the fixed one", Phase.TORQUE_UNLOAD,
     {"time_in_phase_ms": P.unload_timeout_ms, "planned_phase_ms": 500.0},
     Transition(Phase.TORQUE_UNLOAD)),
    ("unload planned long: time-out after plan and margin", Phase.TORQUE_UNLOAD,
     {"time_in_phase_ms": 500 + P.planned_timeout_margin_ms, "planned_phase_ms": 500.0},
     Transition(Phase.SAFE_STATE, F.PHASE_TIMEOUT)),
    ("unload planned long: one tick before plan and margin", Phase.TORQUE_UNLOAD,
     {"time_in_phase_ms": 499 + P.planned_timeout_margin_ms, "planned_phase_ms": 500.0},
     Transition(Phase.TORQUE_UNLOAD)),
    ("unload planned short: the fixed time-out holds", Phase.TORQUE_UNLOAD,
     {"time_in_phase_ms": P.unload_timeout_ms, "planned_phase_ms": 50.0},
     Transition(Phase.SAFE_STATE, F.PHASE_TIMEOUT)),
    ("unload planned past the ceiling: time-out at the ceiling", Phase.TORQUE_UNLOAD,
     {"time_in_phase_ms": P.planned_timeout_max_ms, "planned_phase_ms": 1e6},
     Transition(Phase.SAFE_STATE, F.PHASE_TIMEOUT)),
    # PICKUP
    ("pickup, still in gear", Phase.PICKUP, UNLOADED, Transition(Phase.PICKUP)),
    ("pickup, out of gear but outside the gate", Phase.PICKUP,
     {"gear_code": G.NEUTRAL, "sleeve_position_mm": 2.0}, Transition(Phase.PICKUP)),
    ("pickup, neutral reached", Phase.PICKUP, NEUTRAL, Transition(Phase.SPEED_SYNC)),
    ("pickup, neutral reached on the other side", Phase.PICKUP,
     {"gear_code": G.NEUTRAL, "sleeve_position_mm": -0.7}, Transition(Phase.SPEED_SYNC)),
    ("pickup to neutral (target 0) ends the shift", Phase.PICKUP,
     {**NEUTRAL, "target_gear": 0}, Transition(Phase.IDLE)),
    ("pickup feedback lost", Phase.PICKUP, {"feedback_valid": False},
     Transition(Phase.SAFE_STATE, F.FEEDBACK_LOST)),
    ("pickup time-out", Phase.PICKUP, {"time_in_phase_ms": P.pickup_timeout_ms},
     Transition(Phase.SAFE_STATE, F.PHASE_TIMEOUT)),
    # SPEED_SYNC
    ("sync, speeds apart", Phase.SPEED_SYNC, {**NEUTRAL, "rail_ready": True},
     Transition(Phase.SPEED_SYNC)),
    ("sync, in tolerance but rail not selected yet", Phase.SPEED_SYNC,
     {**NEUTRAL, **SYNCED, "rail_ready": False}, Transition(Phase.SPEED_SYNC)),
    ("sync, finger in transit", Phase.SPEED_SYNC,
     {**NEUTRAL, **SYNCED, "gear_code": G.IN_TRANSIT}, Transition(Phase.SPEED_SYNC)),
    ("sync, hold window not yet inside the phase", Phase.SPEED_SYNC,
     {**NEUTRAL, **SYNCED, "time_in_phase_ms": P.sync_hold_ms - 1}, Transition(Phase.SPEED_SYNC)),
    ("sync, window maximum just outside the tolerance", Phase.SPEED_SYNC,
     {**NEUTRAL, **SYNCED, "dog_slip_max_rpm": P.sync_tolerance_rpm + 0.1},
     Transition(Phase.SPEED_SYNC)),
    ("synchronized", Phase.SPEED_SYNC, {**NEUTRAL, **SYNCED}, Transition(Phase.ENGAGE)),
    ("sync feedback lost", Phase.SPEED_SYNC, {**NEUTRAL, "feedback_valid": False},
     Transition(Phase.SAFE_STATE, F.FEEDBACK_LOST)),
    ("sync time-out", Phase.SPEED_SYNC, {**NEUTRAL, "time_in_phase_ms": P.sync_timeout_ms},
     Transition(Phase.SAFE_STATE, F.PHASE_TIMEOUT)),
    # ENGAGE
    ("engage, moving", Phase.ENGAGE, {"gear_code": G.NEUTRAL, "sleeve_position_mm": -2.0},
     Transition(Phase.ENGAGE)),
    ("engage, butting", Phase.ENGAGE, {"gear_code": G.BUTTING, "sleeve_position_mm": -3.5},
     Transition(Phase.ENGAGE)),
    ("engage, meshed but not deep", Phase.ENGAGE, {"gear_code": 5, "sleeve_position_mm": -5.0},
     Transition(Phase.ENGAGE)),
    ("engage, deep in the wrong gear", Phase.ENGAGE, {"gear_code": 6, "sleeve_position_mm": 7.6},
     Transition(Phase.ENGAGE)),
    ("engaged", Phase.ENGAGE, ENGAGED, Transition(Phase.TORQUE_RECOVERY)),
    ("engage feedback lost", Phase.ENGAGE, {"feedback_valid": False},
     Transition(Phase.SAFE_STATE, F.FEEDBACK_LOST)),
    ("engage time-out", Phase.ENGAGE,
     {"gear_code": G.BUTTING, "time_in_phase_ms": P.engage_timeout_ms},
     Transition(Phase.SAFE_STATE, F.ENGAGE_FAILED)),
    # TORQUE_RECOVERY
    ("recovery, torque rising", Phase.TORQUE_RECOVERY, {**ENGAGED, "input_torque_nm": 500.0},
     Transition(Phase.TORQUE_RECOVERY)),
    ("recovery, torque in 5 % but clutch slipping", Phase.TORQUE_RECOVERY,
     {**ENGAGED, **RECOVERED, "clutch_locked": False}, Transition(Phase.TORQUE_RECOVERY)),
    ("recovery, torque in 5 % but engine not running", Phase.TORQUE_RECOVERY,
     {**ENGAGED, **RECOVERED, "engine_running": False}, Transition(Phase.TORQUE_RECOVERY)),
    ("recovered", Phase.TORQUE_RECOVERY, {**ENGAGED, **RECOVERED}, Transition(Phase.IDLE)),
    ("recovered, 5 % below", Phase.TORQUE_RECOVERY,
     {**ENGAGED, **RECOVERED, "input_torque_nm": 760.0}, Transition(Phase.IDLE)),
    ("recovery, 5.1 % below", Phase.TORQUE_RECOVERY,
     {**ENGAGED, **RECOVERED, "input_torque_nm": 759.0}, Transition(Phase.TORQUE_RECOVERY)),
    ("recovered in EV: no clutch condition", Phase.TORQUE_RECOVERY,
     {**ENGAGED, "input_torque_nm": 795.0, "clutch_locked": False, "engine_needed": False},
     Transition(Phase.IDLE)),
    ("recovered to zero demand within the floor", Phase.TORQUE_RECOVERY,
     {**ENGAGED, **RECOVERED, "torque_target_nm": 0.0, "input_torque_nm": 15.0},
     Transition(Phase.IDLE)),
    ("recovery feedback lost", Phase.TORQUE_RECOVERY, {**ENGAGED, "feedback_valid": False},
     Transition(Phase.SAFE_STATE, F.FEEDBACK_LOST)),
    ("recovery time-out hands over to IDLE", Phase.TORQUE_RECOVERY,
     {**ENGAGED, "input_torque_nm": 100.0, "time_in_phase_ms": P.recovery_timeout_ms},
     Transition(Phase.IDLE, F.PHASE_TIMEOUT)),
    # SAFE_STATE
    ("safe, feedback still lost", Phase.SAFE_STATE, {**NEUTRAL, "feedback_valid": False},
     Transition(Phase.SAFE_STATE)),
    ("safe, feedback back but not long enough", Phase.SAFE_STATE,
     {**NEUTRAL, **RESUMED, "feedback_valid_for_ms": P.resume_after_ms - 1},
     Transition(Phase.SAFE_STATE)),
    ("safe, entered just now (after a time-out)", Phase.SAFE_STATE,
     {**NEUTRAL, "time_in_phase_ms": P.resume_after_ms - 1}, Transition(Phase.SAFE_STATE)),
    ("safe, resumes in neutral", Phase.SAFE_STATE, {**NEUTRAL, **RESUMED}, Transition(Phase.IDLE)),
    ("safe, resumes fully engaged", Phase.SAFE_STATE, {**ENGAGED, **RESUMED},
     Transition(Phase.IDLE)),
    ("safe, sleeve half in: waits", Phase.SAFE_STATE,
     {"gear_code": 4, "sleeve_position_mm": 4.2}, Transition(Phase.SAFE_STATE)),
    ("safe, butting: waits", Phase.SAFE_STATE,
     {"gear_code": G.BUTTING, "sleeve_position_mm": 3.5}, Transition(Phase.SAFE_STATE)),
    ("safe, finger between rails: waits", Phase.SAFE_STATE,
     {"gear_code": G.IN_TRANSIT, "sleeve_position_mm": 0.0}, Transition(Phase.SAFE_STATE)),
    # a second controller: frames of the TCU's own messages under its address that it did
    # not send (J1939-81 address conflict, no address claim)
    ("idle, a second controller", Phase.IDLE, {"second_controller": True},
     Transition(Phase.SAFE_STATE, F.ADDRESS_CONFLICT)),
    ("idle, admitted beside a second controller", Phase.IDLE,
     {"shift_admitted": True, "second_controller": True},
     Transition(Phase.SAFE_STATE, F.ADDRESS_CONFLICT)),
    ("unload, a second controller", Phase.TORQUE_UNLOAD, {"second_controller": True},
     Transition(Phase.SAFE_STATE, F.ADDRESS_CONFLICT)),
    ("unload done, but a second controller", Phase.TORQUE_UNLOAD,
     {**UNLOADED, "second_controller": True}, Transition(Phase.SAFE_STATE, F.ADDRESS_CONFLICT)),
    ("pickup, a second controller", Phase.PICKUP, {**UNLOADED, "second_controller": True},
     Transition(Phase.SAFE_STATE, F.ADDRESS_CONFLICT)),
    ("sync, a second controller (feedback lost too)", Phase.SPEED_SYNC,
     {**NEUTRAL, "second_controller": True, "feedback_valid": False},
     Transition(Phase.SAFE_STATE, F.ADDRESS_CONFLICT)),
    ("engage, a second controller", Phase.ENGAGE, {"second_controller": True},
     Transition(Phase.SAFE_STATE, F.ADDRESS_CONFLICT)),
    ("recovery, a second controller", Phase.TORQUE_RECOVERY,
     {**ENGAGED, **RECOVERED, "second_controller": True},
     Transition(Phase.SAFE_STATE, F.ADDRESS_CONFLICT)),
    ("safe, resume conditions met but a second controller heard", Phase.SAFE_STATE,
     {**NEUTRAL, **RESUMED, "second_controller": True}, Transition(Phase.SAFE_STATE)),
    ("safe, fully engaged, a second controller heard", Phase.SAFE_STATE,
     {**ENGAGED, **RESUMED, "second_controller": True}, Transition(Phase.SAFE_STATE)),
]


@pytest.mark.parametrize(
    ("phase", "changes", "expected"),
    [case[1:] for case in CASES],
    ids=[case[0] for case in CASES],
)
def test_next_phase(phase: Phase, changes: dict[str, object], expected: Transition) -> None:
    assert next_phase(phase, inp(**changes), P) == expected


def test_every_phase_and_every_abort_reason_is_covered() -> None:
    phases = {case[1] for case in CASES}
    assert phases == set(Phase)
    reasons = {case[3].reason for case in CASES}
    assert {F.FEEDBACK_LOST, F.PHASE_TIMEOUT, F.ENGAGE_FAILED, F.ADDRESS_CONFLICT} <= reasons
    for phase in (Phase.TORQUE_UNLOAD, Phase.PICKUP, Phase.SPEED_SYNC, Phase.ENGAGE,
                  Phase.TORQUE_RECOVERY):
        aborts = {case[3].reason for case in CASES if case[1] is phase and case[3].aborted}
        # loss, time-out and a second controller
        assert {F.FEEDBACK_LOST, F.ADDRESS_CONFLICT} <= aborts and len(aborts) == 3, phase


def test_a_shift_from_neutral_passes_unload_and_pickup_at_once() -> None:
    neutral = inp(source_gear=0, input_torque_nm=0.0, engine_running=False, clutch_locked=False,
                  clutch_capacity_nm=0.0, **NEUTRAL)  # type: ignore[arg-type]
    assert next_phase(Phase.TORQUE_UNLOAD, neutral, P).phase is Phase.PICKUP
    assert next_phase(Phase.PICKUP, neutral, P).phase is Phase.SPEED_SYNC


@pytest.mark.parametrize(
    ("old", "transition", "mark"),
    [
        (Phase.IDLE, Transition(Phase.TORQUE_UNLOAD), "t0_ms"),
        (Phase.TORQUE_UNLOAD, Transition(Phase.PICKUP), "t1_ms"),
        (Phase.PICKUP, Transition(Phase.SPEED_SYNC), "t2_ms"),
        (Phase.PICKUP, Transition(Phase.IDLE), "t2_ms"),
        (Phase.SPEED_SYNC, Transition(Phase.ENGAGE), "t3_ms"),
        (Phase.ENGAGE, Transition(Phase.TORQUE_RECOVERY), "t3e_ms"),
        (Phase.TORQUE_RECOVERY, Transition(Phase.IDLE), "t4_ms"),
        (Phase.TORQUE_RECOVERY, Transition(Phase.IDLE, F.PHASE_TIMEOUT), None),
        (Phase.SPEED_SYNC, Transition(Phase.SAFE_STATE, F.FEEDBACK_LOST), None),
        (Phase.SAFE_STATE, Transition(Phase.IDLE), None),
        (Phase.PICKUP, Transition(Phase.PICKUP), None),
    ],
)
def test_time_marks(old: Phase, transition: Transition, mark: str | None) -> None:
    assert mark_of(old, transition) == mark


def test_durations_like_the_paper_reports_them() -> None:
    marks = ShiftMarks(t0_ms=1000, t1_ms=1060, t2_ms=1120, t3_ms=1170, t3e_ms=1200, t4_ms=1340)
    assert marks.durations_ms() == {
        "t0_t1_ms": 60, "t1_t2_ms": 60, "t2_t3_ms": 50, "t3_t4_ms": 170, "engage_ms": 30,
        "total_ms": 340,
    }
    assert ShiftMarks(t0_ms=5, t1_ms=9).durations_ms()["t1_t2_ms"] is None


def test_phase_and_reason_values_are_the_dbc_value_tables() -> None:
    from dbc import database

    stat = database.load().db.get_message_by_name("TCU_STAT")
    phase_choices = {int(k): str(v) for k, v in stat.get_signal_by_name("TcuPhase").choices.items()}
    assert phase_choices == {
        0: "Idle", 1: "TorqueUnload", 2: "Pickup", 3: "SpeedSync", 4: "Engage",
        5: "TorqueRecovery", 6: "SafeState",
    }
    assert {p.value for p in Phase} == set(phase_choices)
    reasons = stat.get_signal_by_name("TcuFailReason").choices
    names = {int(k): str(v).lower() for k, v in reasons.items()}
    for reason in FailReason:
        assert names[reason.value] == reason.name.replace("_", "").lower()


def test_the_planned_time_out_never_falls_below_the_fixed_one() -> None:
    for phase in (Phase.TORQUE_UNLOAD, Phase.PICKUP, Phase.SPEED_SYNC, Phase.ENGAGE,
                  Phase.TORQUE_RECOVERY):
        fixed = phase_timeout_ms(phase, None, P)
        for planned in (0.0, 100.0, 700.0, 5000.0):
            timeout = phase_timeout_ms(phase, planned, P)
            assert fixed <= timeout <= max(fixed, P.planned_timeout_max_ms)
            assert timeout == min(max(fixed, planned + P.planned_timeout_margin_ms),
                                  max(fixed, P.planned_timeout_max_ms))
    # recovery's fixed 1500 ms is above the ceiling: a plan does not shorten it
    assert phase_timeout_ms(Phase.TORQUE_RECOVERY, 5000.0, P) == P.recovery_timeout_ms
