"""Shift admission: refusals with their reasons, upshifts, downshifts, skip shifts."""

from __future__ import annotations

import dataclasses

import pytest

from dbc.enums import FailReason, Phase
from tcu.admission import Admission, AdmissionInputs, admit, target_input_speed_rpm
from tcu.params import AdmissionParams, GearboxNominal

A = AdmissionParams()
G = GearboxNominal()
F = FailReason


def req(requested: int, current: int = 4, **changes: object) -> AdmissionInputs:
    """A request at 45 km/h (output shaft 654 rpm) in hybrid mode."""
    base = AdmissionInputs(
        requested_gear=requested,
        current_gear=current,
        output_speed_rpm=654.0,
        engine_connected_after=True,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


def out_rpm(kmh: float) -> float:
    """Output shaft speed at a vehicle speed."""
    import math

    return kmh / 3.6 * G.final_drive_ratio / G.wheel_radius_m * 30.0 / math.pi


CASES: list[tuple[str, AdmissionInputs, Admission]] = [
    ("upshift 4->5 at 45 km/h", req(5), Admission(True)),
    ("downshift 5->4 at 38 km/h", req(4, 5, output_speed_rpm=out_rpm(38.0)), Admission(True)),
    ("shift to neutral", req(0), Admission(True)),
    ("gear 9 does not exist", req(9), Admission(False, F.INVALID_GEAR)),
    ("reverse is not a gear here", req(-1), Admission(False, F.INVALID_GEAR)),
    ("in the safe state", req(5, phase=Phase.SAFE_STATE), Admission(False, F.SAFE_STATE)),
    ("another target while shifting",
     req(6, phase=Phase.SPEED_SYNC, active_target_gear=5), Admission(False, F.SHIFT_IN_PROGRESS)),
    ("the running shift's own target", req(5, phase=Phase.ENGAGE, active_target_gear=5),
     Admission(False)),
    ("already in gear", req(4), Admission(False, F.SAME_GEAR)),
    ("bench stopped", req(5, bench_running=False), Admission(False, F.NOT_RUNNING)),
    ("shift inhibited", req(5, shift_inhibit=True), Admission(False, F.SHIFT_INHIBITED)),
    ("feedback lost", req(5, feedback_valid=False), Admission(False, F.FEEDBACK_LOST)),
    # downshift overspeed: 4th at 45 km/h is 1830 rpm, 3rd would be 2541 rpm
    ("downshift 4->3 would overspeed the engine", req(3), Admission(False, F.OVERSPEED_RISK)),
    ("downshift 4->3 in EV: the EM may", req(3, engine_connected_after=False), Admission(True)),
    ("downshift 4->1 overspeeds even the EM", req(1, engine_connected_after=False),
     Admission(False, F.OVERSPEED_RISK)),
    # upshift lugging: 8th at 45 km/h is 491 rpm
    ("upshift 4->8 would lug the engine", req(8), Admission(False, F.UNDERSPEED_RISK)),
    ("upshift 4->8 in EV: no lugging limit", req(8, engine_connected_after=False),
     Admission(True)),
    ("skip shift 4->6 at 45 km/h is safe", req(6), Admission(True)),
    ("skip shift 6->3 at 25 km/h is safe", req(3, 6, output_speed_rpm=out_rpm(25.0)),
     Admission(True)),
    ("skip shift 8->2 at 60 km/h overspeeds", req(2, 8, output_speed_rpm=out_rpm(60.0)),
     Admission(False, F.OVERSPEED_RISK)),
    ("launch gear at walking pace: no lugging check", req(1, 2, output_speed_rpm=out_rpm(3.0)),
     Admission(True)),
    ("2nd at walking pace lugs", req(2, 1, output_speed_rpm=out_rpm(3.0)),
     Admission(False, F.UNDERSPEED_RISK)),
    ("from neutral into 5th at 45 km/h", req(5, 0), Admission(True)),
]


@pytest.mark.parametrize(
    ("inputs", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_admission(inputs: AdmissionInputs, expected: Admission) -> None:
    assert admit(inputs, A, G) == expected


def test_refused_means_a_reason_to_report() -> None:
    assert Admission(False, F.OVERSPEED_RISK).refused
    assert not Admission(False, F.SAME_GEAR).refused  # the steady state
    assert not Admission(False).refused  # the running shift's own target
    assert not Admission(True).refused


def test_limits_at_the_boundary() -> None:
    # the engine maximum after a downshift into 4th: exactly at the limit is admitted
    n_out = A.engine_max_speed_rpm / G.ratio(4)
    assert admit(req(4, 5, output_speed_rpm=n_out), A, G).accepted
    assert admit(req(4, 5, output_speed_rpm=n_out * 1.001), A, G).reason is F.OVERSPEED_RISK
    n_out = A.engine_min_speed_rpm / G.ratio(5)
    assert admit(req(5, output_speed_rpm=n_out), A, G).accepted
    assert admit(req(5, output_speed_rpm=n_out * 0.999), A, G).reason is F.UNDERSPEED_RISK


def test_target_speed_uses_the_speed_magnitude_and_neutral_is_zero() -> None:
    assert target_input_speed_rpm(0, 700.0, G) == 0.0
    assert target_input_speed_rpm(5, -700.0, G) == pytest.approx(700.0 * G.ratio(5))
