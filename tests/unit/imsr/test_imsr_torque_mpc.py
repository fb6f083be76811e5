"""The torque MPC phase controllers (tcu.imsr.torque_mpc) and their wiring."""

from __future__ import annotations

import numpy as np
import pytest

from dbc.enums import ClutchState, DriveMode, Phase
from tcu.imsr.torque_mpc import (
    TorqueRecoveryMpc,
    TorqueUnloadMpc,
    measured_outputs,
    torque_rate_nm_s,
)
from tcu.imsr_params import ImsrParams, TorqueMpcCalibration
from tcu.params import TcuParams
from tcu.ramps import TorqueUnloadRamps
from tcu.signals import ActuatorCommands, PhaseInputs, ShiftContext, TcuInputs, TorqueSplit
from tcu.strategies import imsr


def test_jerk_bound_as_input_torque_rate() -> None:
    p, c = TcuParams(), TorqueMpcCalibration()
    # j r_w m / (i_g i_fd): 5 m/s^3 in 4th at 25 t
    assert torque_rate_nm_s(p, c, 4) == pytest.approx(8200.0, rel=0.01)
    assert torque_rate_nm_s(p, c, 5) > torque_rate_nm_s(p, c, 4)


def test_measured_outputs() -> None:
    tcu = TcuInputs(engine_speed_rpm=1000.0, input_shaft_speed_rpm=1200.0,
                    em_torque_nm=300.0, clutch_capacity_nm=100.0,
                    clutch_state=ClutchState.SLIPPING)
    slip, torque = measured_outputs(tcu)
    assert slip == pytest.approx(-200.0 * np.pi / 30.0)
    assert torque == pytest.approx(200.0)  # the clutch pulls the engine up


def test_strategy_uses_the_mpc_and_refuses_to_run_without_its_file() -> None:
    s = imsr.build(TcuParams())
    assert isinstance(s.controller(Phase.TORQUE_UNLOAD), TorqueUnloadMpc)
    assert isinstance(s.controller(Phase.TORQUE_RECOVERY), TorqueRecoveryMpc)
    # no silent fall-back to the ramps: imsr without its MPC would not be imsr
    with pytest.raises(FileNotFoundError, match="no such predictor file"):
        imsr.build(TcuParams(), ImsrParams(predictor_path="/nonexistent/p.npz"))


def _inputs(now: int, em: float = 400.0) -> PhaseInputs:
    tcu = TcuInputs(engine_valid=True, em_valid=True, clutch_valid=True, actuator_valid=True,
                    gearbox_valid=True, input_shaft_speed_rpm=1500.0, em_speed_rpm=1500.0,
                    output_shaft_speed_rpm=535.0, em_torque_nm=em, battery_soc_pct=60.0,
                    battery_discharge_limit_w=2e5, battery_charge_limit_w=2e5,
                    drive_mode_request=DriveMode.EV)
    return PhaseInputs(tcu=tcu, context=ShiftContext(1, 4, 5, 0, False),
                       targets=TorqueSplit(em_torque_nm=400.0),
                       previous=ActuatorCommands(em_torque_request_nm=em),
                       phase_start_ms=0, now_ms=now, dt_s=1e-3)


def test_unload_samples_every_5_ms_and_moves_the_em_towards_zero() -> None:
    ctl = imsr.build(TcuParams()).controller(Phase.TORQUE_UNLOAD)
    assert isinstance(ctl, TorqueUnloadMpc)
    ctl.reset(_inputs(0))
    first = ctl.update(_inputs(0))
    held = [ctl.update(_inputs(k)) for k in range(1, 5)]
    assert all(h == first for h in held)  # held between samples
    assert ctl.samples == 1 and ctl.fallbacks == 0
    assert 0.0 <= first.em_torque_request_nm < 400.0
    assert first.engine_torque_request_nm == 0.0 and first.clutch_capacity_request_nm == 0.0


def test_unsolved_qp_takes_the_ramp_and_is_counted(monkeypatch: pytest.MonkeyPatch) -> None:
    ctl = imsr.build(TcuParams()).controller(Phase.TORQUE_UNLOAD)
    assert isinstance(ctl, TorqueUnloadMpc)
    for mpc in ctl.mpc.mpcs.values():
        monkeypatch.setattr(mpc, "solve", lambda *a, **k: None)
    ramp = TorqueUnloadRamps(TcuParams())
    ramp.reset(_inputs(0))
    ctl.reset(_inputs(0))
    out = ctl.update(_inputs(0))
    assert out == ramp.update(_inputs(0))
    assert ctl.fallbacks == 1 and ctl.mpc.stats.fallbacks == 1

