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
    unload_reserve_nm,
)
from tcu.imsr_params import EngineMatchCalibration, ImsrParams, TorqueMpcCalibration
from tcu.params import TcuParams
from tcu.ramps import TorqueUnloadRamps
from tcu.signals import ActuatorCommands, PhaseInputs, ShiftContext, TcuInputs, TorqueSplit
from tcu.strategies import imsr


def test_jerk_bound_as_input_torque_rate() -> None:
    p, c = TcuParams(), TorqueMpcCalibration()
    # j r_w m / (i_g i_fd): 5 m/s^3 in 4th at 25 t
    assert torque_rate_nm_s(p, c, 4) == pytest.approx(8200.0, rel=0.01)
    assert torque_rate_nm_s(p, c, 5) > torque_rate_nm_s(p, c, 4)


@pytest.mark.parametrize(
    ("gear", "expected_nm"),
    [(1, 500.0), (2, 500.0), (4, 500.0 * (2.7957 / 5.3976) ** 0.5),
     (8, 500.0 * (0.75 / 5.3976) ** 0.5), (0, 500.0), (9, 500.0)],
)
def test_the_unloads_clutch_reserve_falls_as_the_root_of_the_ratio(
    gear: int, expected_nm: float
) -> None:
    # 2nd gear's 500 Nm, sqrt(i_g / i_2) below it, never more than 2nd's (1st, and a
    # gear out of range, keep it)
    assert unload_reserve_nm(TcuParams(), EngineMatchCalibration(), gear) == pytest.approx(
        expected_nm, rel=1e-4)
    fixed = EngineMatchCalibration(unload_reserve_ratio_exponent=0.0)
    assert unload_reserve_nm(TcuParams(), fixed, gear) == 500.0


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



def test_the_mpc_uses_the_predictors_of_the_gear_the_driveline_is_in() -> None:
    import dataclasses

    cal = dataclasses.replace(TorqueMpcCalibration(), gear_scheduled=("slip", "locked"))
    built = imsr.build(TcuParams(), ImsrParams(torque_mpc=cal))
    unload, recovery = built.controller(Phase.TORQUE_UNLOAD), built.controller(
        Phase.TORQUE_RECOVERY)
    assert isinstance(unload, TorqueUnloadMpc) and isinstance(recovery, TorqueRecoveryMpc)
    mpc = unload.mpc
    ps = mpc.set
    assert recovery.mpc is mpc and ps.gears == tuple(range(1, 9))

    def used(stage: str) -> object:
        return mpc.mpcs[stage].predictor

    unload.reset(_inputs(0))  # 4 -> 5: the unload runs in the source gear
    assert mpc.gear == 4 and used("locked") is ps.for_gear(4)["locked"]
    assert used("slip") is ps.for_gear(4)["slip"] is not ps.predictors["slip"]
    recovery.reset(_inputs(0))  # the recovery in the target gear
    assert mpc.gear == 5 and used("slip") is ps.predictors["slip"]
    # 2 -> 1: 1st's slipping experiment held its regime in 41 % of its samples only, so
    # 1st's slip stage uses the reference gear's predictor; its locked one is 1st's
    low = dataclasses.replace(_inputs(0), context=ShiftContext(1, 2, 1, 0, False))
    recovery.reset(low)
    assert ps.share_in_regime(1, "slip") < cal.min_share_in_regime
    assert used("slip") is ps.predictors["slip"] and used("locked") is ps.for_gear(1)["locked"]
    # the slip point only: the locked stage keeps the reference gear's
    only = dataclasses.replace(cal, gear_scheduled=("slip",))
    slip_only = imsr.build(TcuParams(), ImsrParams(torque_mpc=only)).controller(
        Phase.TORQUE_UNLOAD)
    assert isinstance(slip_only, TorqueUnloadMpc)
    slip_only.reset(_inputs(0))
    sm = slip_only.mpc
    assert sm.mpcs["slip"].predictor is sm.set.for_gear(4)["slip"] is not sm.set.predictors["slip"]
    assert sm.mpcs["locked"].predictor is sm.set.predictors["locked"]
    with pytest.raises(ValueError, match="unknown operating points"):
        imsr.build(TcuParams(), ImsrParams(torque_mpc=dataclasses.replace(
            cal, gear_scheduled=("coast",))))
    # the default (not scheduled): the reference gear's in every gear
    plain = imsr.build(TcuParams()).controller(Phase.TORQUE_UNLOAD)
    assert isinstance(plain, TorqueUnloadMpc)
    plain.reset(_inputs(0))
    assert plain.mpc.gear is None and not plain.mpc.gear_mpcs
    assert plain.mpc.mpcs["locked"].predictor is plain.mpc.set.predictors["locked"]
