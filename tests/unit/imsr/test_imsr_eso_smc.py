"""ESO (eq. 20), the A21-A23 model and SMC-ADRC (eq. 23-28) against the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbc.enums import EmMode
from plant_node.config import PlantConfig
from plant_node.params import PlantParams
from plant_node.plant import Plant, PlantCommands
from plant_node.shift_actuator import appendix_c_model
from tcu.imsr.eso import ExtendedStateObserver, fal, motor_model
from tcu.imsr.smc_adrc import PositionSmcAdrc, zoh_matrices
from tcu.imsr_params import EsoGains, ImsrParams
from tcu.params import TcuParams
from tcu.strategies.pid import PositionPid

TICK_S = 1e-3


def test_fal_is_linear_inside_delta_and_a_power_outside() -> None:
    assert fal(0.01, 0.5, 0.04) == pytest.approx(0.01 / 0.04**0.5)
    assert fal(-0.25, 0.5, 0.04) == pytest.approx(-0.5)
    assert fal(0.04, 0.25, 0.04) == pytest.approx(0.04**0.25)  # continuous at delta


def test_model_is_the_plants_appendix_c_model_at_nominal_values() -> None:
    ours = motor_model(TcuParams())
    plant = appendix_c_model(PlantParams().shift_actuator)
    for name in ("a_m", "b_m", "c_m", "d_m"):
        assert getattr(ours, name) == pytest.approx(getattr(plant, name), rel=1e-9), name


def test_zoh_matrices_match_a_fine_euler_integration() -> None:
    model = motor_model(TcuParams())
    ad, bd, ed = zoh_matrices(model, TICK_S)
    x, n = np.array([0.3, 20.0, 100.0]), 200_000
    h = TICK_S / n
    for _ in range(n):
        dx3 = model.a_m * x[2] + model.b_m * x[1] + model.c_m * 1.0 + 5e6
        x = x + h * np.array([x[1], x[2], dx3])
    expected = ad @ np.array([0.3, 20.0, 100.0]) + bd * 1.0 + ed * 5e6
    np.testing.assert_allclose(x, expected, rtol=1e-3, atol=1e-6)


def _open_loop_run(voltage: float, load_nm: float, ticks: int) -> tuple[list[float], ...]:
    """The nominal A23 model, finely integrated, as the 'true' actuator."""
    model = motor_model(TcuParams())
    x = np.zeros(3)
    n = 50
    h = TICK_S / n
    angles, speeds, accels = [], [], []
    for _ in range(ticks):
        angles.append(x[0])
        speeds.append(x[1])
        accels.append(x[2])
        for _ in range(n):
            dx3 = model.a_m * x[2] + model.b_m * x[1] + model.c_m * voltage
            dx3 += model.d_m * load_nm
            x = x + h * np.array([x[1], x[2], dx3])
    return angles, speeds, accels


def test_eso_tracks_the_states_and_a_step_disturbance() -> None:
    model = motor_model(TcuParams())
    load = 0.2  # Nm of T_L1 (226 N of shift resistance), a step at t = 0
    angles, speeds, _ = _open_loop_run(6.0, load, 120)
    eso = ExtendedStateObserver(model, EsoGains())
    eso.reset(0.0)
    for k in range(120):
        eso.update(round(angles[k], 3), 6.0, TICK_S)
    # after 120 ms: angle, speed (the estimate after the update with y(k) is that of
    # t_k, as the SMC uses it: it is corrected hard towards the latest measurement)
    # and the disturbance d_m T_L1
    assert eso.z1 == pytest.approx(angles[-1], abs=0.01)
    assert eso.z2 == pytest.approx(speeds[-1], rel=0.06)
    # the tuned gains (eq. 21 rewards angle and speed errors only) find the step
    # disturbance slowly: the right sign, a few % after 120 ms (docs/imsr.md)
    ratio = eso.z4 / (model.d_m * load)
    assert 0.02 < ratio < 1.0, ratio


def _sim3_rmse(loop: PositionSmcAdrc | PositionPid, seed: int) -> float:
    """Pickup from 4th (+10.05 rad) to neutral, actuator -10 %, 100 N noise (Fig. 16)."""
    p = TcuParams()
    plant = Plant(
        PlantParams(),
        PlantConfig(gear=4, vehicle_speed_kmh=45.0, engine_on=False, actuator_scale=0.9,
                    shift_noise_std_n=100.0, seed=seed),
    )
    ratio = p.plant.gearbox.ratio(4)
    m = plant.measurements()
    loop.reset(round(m.shift_motor_angle_rad, 3), 0.0)
    squares = 0.0
    ticks = 150
    for _ in range(ticks):
        voltage = loop.voltage_v(round(m.shift_motor_angle_rad, 3), TICK_S)
        squares += (loop.reference.value - m.shift_motor_angle_rad) ** 2
        plant.advance(
            PlantCommands(em_mode=EmMode.SPEED,
                          em_speed_request_rpm=ratio * m.gearbox_output_speed_rpm,
                          shift_motor_voltage_v=round(voltage, 2), shift_actuator_enable=True,
                          shift_rail=2),
            TICK_S,
        )
        m = plant.measurements()
    assert abs(m.shift_motor_angle_rad) < 0.1  # both end in neutral
    return math.sqrt(squares / ticks)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_smc_adrc_tracks_better_than_pid_with_perturbed_actuator(seed: int) -> None:
    p = TcuParams()
    smc = _sim3_rmse(PositionSmcAdrc(p), seed)
    pid = _sim3_rmse(PositionPid(p), seed)
    assert smc < 0.5 * pid, (smc, pid)


def test_paper_gains_are_accepted_as_a_starting_point() -> None:
    paper = ImsrParams(eso=EsoGains(beta01=90.0, beta02=350.0, beta03=1145.0, beta04=7934.0))
    loop = PositionSmcAdrc(TcuParams(), paper)
    loop.reset(10.0, 0.0)
    assert math.isfinite(loop.voltage_v(10.0, TICK_S))
