"""Shift admission: admit a requested gear or refuse it with a reason (pure functions).

Checked in this order, the first that fails gives the reason (TcuFailReason):

1. the request is not a gear 0..8 (0 = neutral): ``INVALID_GEAR``;
2. the TCU is in its safe state: ``SAFE_STATE``;
3. a shift is running to another gear: ``SHIFT_IN_PROGRESS`` (the running shift goes
   on to its target; asking again for that target is simply not a new request);
4. the gear is already engaged: ``SAME_GEAR`` (the steady state, not a refusal);
5. the bench is not in its Run state: ``NOT_RUNNING``;
6. TC1 inhibits shifts: ``SHIFT_INHIBITED``;
7. the feedback needed to shift is not valid: ``FEEDBACK_LOST``;
8. neutral is always admitted; for a gear, the input-shaft speed it would give at the
   present output speed, ``i_target * n_out``, must keep the machines that will drive
   after the shift within their speed range: the EM (always on the input shaft) under
   its maximum, and, when the drive mode after the shift uses the engine, the engine
   between its lugging limit and its maximum: ``OVERSPEED_RISK`` /
   ``UNDERSPEED_RISK``. This holds for upshifts, downshifts and skip shifts alike; the
   launch gear (1st) is exempt from the lugging check.
"""

from __future__ import annotations

from dataclasses import dataclass

from dbc.enums import FailReason, Phase
from tcu.params import AdmissionParams, GearboxNominal
from tcu.sequencer import SHIFT_PHASES


@dataclass(frozen=True, slots=True)
class AdmissionInputs:
    """The state a shift request is judged in."""

    #: TC1 TransRequestedGear (any integer the bus can carry).
    requested_gear: int
    #: Gear engaged now, 0 = neutral or not settled.
    current_gear: int
    #: Present phase, and the target of the running shift (when in a shift phase).
    phase: Phase = Phase.IDLE
    active_target_gear: int = 0
    #: Bench state and TC1 shift inhibit.
    bench_running: bool = True
    shift_inhibit: bool = False
    #: All feedback groups valid.
    feedback_valid: bool = True
    #: Gearbox output shaft speed, rpm.
    output_speed_rpm: float = 0.0
    #: The drive mode after the shift connects the engine (hybrid or engine mode).
    engine_connected_after: bool = False


@dataclass(frozen=True, slots=True)
class Admission:
    """Decision on a shift request."""

    accepted: bool
    reason: FailReason = FailReason.NONE

    @property
    def refused(self) -> bool:
        """Whether the request was refused (and TCU_STAT/ETC2 should say why): not
        for an accepted shift, the running shift's own target, or the gear already in."""
        return not self.accepted and self.reason not in (FailReason.NONE, FailReason.SAME_GEAR)


def target_input_speed_rpm(gear: int, output_speed_rpm: float, gearbox: GearboxNominal) -> float:
    """Input-shaft speed a gear gives at an output speed, rpm (0 for neutral).

    :param gear: gear 0..8.
    :param output_speed_rpm: output shaft speed.
    :param gearbox: nominal ratios.
    :raises ValueError: if the gear does not exist.
    """
    if gear == 0:
        return 0.0
    return gearbox.ratio(gear) * abs(output_speed_rpm)


def speed_check(
    gear: int,
    output_speed_rpm: float,
    engine_connected_after: bool,
    params: AdmissionParams,
    gearbox: GearboxNominal,
) -> FailReason:
    """Whether a gear keeps engine and EM in their speed range at an output speed.

    :param gear: target gear 1..8.
    :param output_speed_rpm: output shaft speed.
    :param engine_connected_after: the engine drives after the shift.
    :param params: speed limits.
    :param gearbox: nominal ratios.
    :returns: ``NONE``, ``OVERSPEED_RISK`` or ``UNDERSPEED_RISK``.
    :raises ValueError: if the gear does not exist.
    """
    speed = target_input_speed_rpm(gear, output_speed_rpm, gearbox)
    if speed > params.em_max_speed_rpm:
        return FailReason.OVERSPEED_RISK
    if engine_connected_after:
        if speed > params.engine_max_speed_rpm:
            return FailReason.OVERSPEED_RISK
        if speed < params.engine_min_speed_rpm and gear != params.launch_gear:
            return FailReason.UNDERSPEED_RISK
    return FailReason.NONE


def admit(inputs: AdmissionInputs, params: AdmissionParams, gearbox: GearboxNominal) -> Admission:
    """Admit or refuse a shift request (see the module docstring for the order).

    :param inputs: the request and the state it is judged in.
    :param params: speed limits.
    :param gearbox: nominal ratios.
    """
    gear = inputs.requested_gear
    if not 0 <= gear <= gearbox.top_gear:
        return Admission(False, FailReason.INVALID_GEAR)
    if inputs.phase is Phase.SAFE_STATE:
        return Admission(False, FailReason.SAFE_STATE)
    if inputs.phase in SHIFT_PHASES:
        if gear == inputs.active_target_gear:
            return Admission(False)
        return Admission(False, FailReason.SHIFT_IN_PROGRESS)
    if gear == inputs.current_gear:
        return Admission(False, FailReason.SAME_GEAR)
    if not inputs.bench_running:
        return Admission(False, FailReason.NOT_RUNNING)
    if inputs.shift_inhibit:
        return Admission(False, FailReason.SHIFT_INHIBITED)
    if not inputs.feedback_valid:
        return Admission(False, FailReason.FEEDBACK_LOST)
    if gear == 0:
        return Admission(True)
    reason = speed_check(
        gear, inputs.output_speed_rpm, inputs.engine_connected_after, params, gearbox
    )
    return Admission(reason is FailReason.NONE, reason)
