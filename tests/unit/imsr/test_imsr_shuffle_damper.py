"""imsr's experimental shuffle damper (tcu.imsr.shuffle_damper): the gain of a viscous
damper of the stated ratio on the nominal shuffle mode, against the twist rate."""

from __future__ import annotations

import dataclasses
import math

import pytest

from dbc.enums import ClutchState
from tcu.imsr.shuffle_damper import ShuffleDamper
from tcu.imsr_params import ShuffleDampingCalibration
from tcu.params import RAD_S_PER_RPM, TcuParams
from tcu.signals import TcuInputs

PARAMS = TcuParams()
ON = ShuffleDampingCalibration(enabled=True, damping_ratio=0.5, max_torque_nm=1e6)


def _wheel_speed_kmh(output_rpm: float) -> float:
    """The vehicle speed whose wheels turn with an output shaft at ``output_rpm``."""
    g = PARAMS.plant.gearbox
    return output_rpm * RAD_S_PER_RPM / g.final_drive_ratio * g.wheel_radius_m * 3.6


def test_gain_is_twice_zeta_root_of_stiffness_times_the_modes_inertia() -> None:
    damper = ShuffleDamper(PARAMS, ON)
    p = PARAMS.plant
    # 4th gear, clutch locked: EM, input shaft and engine referred to the output
    ratio = p.gearbox.ratio(4)
    inertia = (0.417 + 1.52) * ratio**2 + 0.2
    assert damper.gain_nm_s_per_rad(4, engine_coupled=True) == pytest.approx(
        2 * 0.5 * math.sqrt(1.21e4 * inertia))
    # open clutch: the engine does not swing with the driveline
    inertia_open = 0.417 * ratio**2 + 0.2
    assert damper.gain_nm_s_per_rad(4, engine_coupled=False) == pytest.approx(
        math.sqrt(1.21e4 * inertia_open))
    # the added ratio, back from the gain: c / (2 sqrt(k J))
    c = damper.gain_nm_s_per_rad(1, engine_coupled=True)
    inertia_1 = (0.417 + 1.52) * p.gearbox.ratio(1) ** 2 + 0.2
    assert c / (2 * math.sqrt(p.vehicle.driveshaft_stiffness_nm_per_rad * inertia_1)) == (
        pytest.approx(0.5))


def test_torque_opposes_the_twist_rate_and_is_zero_without_one() -> None:
    damper = ShuffleDamper(PARAMS, ON)
    still = TcuInputs(output_shaft_speed_rpm=600.0, vehicle_speed_kmh=_wheel_speed_kmh(600.0),
                      clutch_state=ClutchState.LOCKED)
    assert damper.twist_rate_rad_s(still) == pytest.approx(0.0, abs=1e-9)
    assert damper.torque_nm(still, 4) == pytest.approx(0.0, abs=1e-6)
    # the output shaft 10 rpm ahead of the wheels: the EM pulls back, by the gain over i_g
    ahead = dataclasses.replace(still, output_shaft_speed_rpm=610.0)
    twist = 10.0 * RAD_S_PER_RPM
    assert damper.twist_rate_rad_s(ahead) == pytest.approx(twist)
    expected = -damper.gain_nm_s_per_rad(4, True) * twist / PARAMS.plant.gearbox.ratio(4)
    assert damper.torque_nm(ahead, 4) == pytest.approx(expected)
    assert expected < 0.0
    behind = dataclasses.replace(still, output_shaft_speed_rpm=590.0)
    assert damper.torque_nm(behind, 4) == pytest.approx(-expected)


def test_a_ramps_quasi_static_wind_up_is_no_swing() -> None:
    # the input torque rising at 8 kNm/s in 4th winds the driveshaft up at
    # i_g * 8000 / k rad/s: a twist rate of exactly that gives no damping torque,
    # and the same twist rate without the ramp is answered in full
    damper = ShuffleDamper(PARAMS, ON)
    ratio, k = PARAMS.plant.gearbox.ratio(4), PARAMS.plant.vehicle.driveshaft_stiffness_nm_per_rad
    rate = 8000.0
    wind_up = ratio * rate / k  # rad/s at the output
    out_rpm = 600.0 + wind_up / RAD_S_PER_RPM
    winding = TcuInputs(output_shaft_speed_rpm=out_rpm,
                        vehicle_speed_kmh=_wheel_speed_kmh(600.0), clutch_state=ClutchState.LOCKED)
    assert damper.twist_rate_rad_s(winding) == pytest.approx(wind_up)
    assert damper.torque_nm(winding, 4, rate) == pytest.approx(0.0, abs=1e-6)
    full = -damper.gain_nm_s_per_rad(4, True) * wind_up / ratio
    assert damper.torque_nm(winding, 4) == pytest.approx(full)
    # a swing on top of the ramp is answered as without one
    swinging = dataclasses.replace(winding, output_shaft_speed_rpm=out_rpm + 10.0)
    assert damper.torque_nm(swinging, 4, rate) == pytest.approx(
        -damper.gain_nm_s_per_rad(4, True) * 10.0 * RAD_S_PER_RPM / ratio)


def test_torque_is_limited_off_when_disabled_and_outside_the_gears() -> None:
    limited = ShuffleDamper(PARAMS, dataclasses.replace(ON, max_torque_nm=20.0))
    fast = TcuInputs(output_shaft_speed_rpm=700.0, vehicle_speed_kmh=_wheel_speed_kmh(600.0))
    assert limited.torque_nm(fast, 2) == -20.0
    off = dataclasses.replace(ON, enabled=False)
    assert ShuffleDamper(PARAMS, off).torque_nm(fast, 2) == 0.0
    assert ShuffleDamper(PARAMS, ON).torque_nm(fast, 0) == 0.0  # neutral: no shuffle


@pytest.mark.parametrize("bad", [{"damping_ratio": -0.1}, {"damping_ratio": math.nan},
                                 {"max_torque_nm": -1.0}])
def test_a_calibration_out_of_range_is_refused(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="shuffle damping"):
        ShuffleDamper(PARAMS, dataclasses.replace(ON, **bad))


def test_the_shipped_default_is_on_at_the_sweeps_ratio() -> None:
    # docs/imsr.md, "Shuffle damping": the best of scripts/shuffle_damping_sweep.py
    default = ShuffleDampingCalibration()
    assert default.enabled and default.damping_ratio == 1.2
