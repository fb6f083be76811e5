"""Strategy ``imsr``: the paper's integrated multistage robust shift control.

* TORQUE_UNLOAD and TORQUE_RECOVERY: data-driven MPC (:mod:`tcu.imsr.torque_mpc`) on
  the predictor file (:func:`tcu.predictor.load_predictors`); a file that does not
  load or fails its checks stops the TCU (without its MPC, imsr would not be imsr);
* PICKUP and ENGAGE: sliding-mode ADRC on the extended state observer
  (:mod:`tcu.imsr.smc_adrc`);
* SPEED_SYNC: LQ P control with disturbance observer (:mod:`tcu.imsr.sync_lq`), which
  also holds the speed during ENGAGE until the teeth mesh;
* while the clutch is open (from the unload's opening to the recovery's closing) the
  engine, running and needed after the shift, is in TSC1 speed control at the target
  gear's input speed predicted to the clutch's closing (:mod:`tcu.imsr.engine_match`).
"""

from __future__ import annotations

from dbc.enums import Phase, StrategyId
from tcu.imsr.engine_match import EngineSpeedMatch, MatchedPhase
from tcu.imsr.smc_adrc import EngageSmc, PickupSmc, PositionSmcAdrc
from tcu.imsr.sync_lq import LqSpeedControl, SpeedSyncLq
from tcu.imsr.torque_mpc import build_torque_controllers
from tcu.imsr_params import ImsrParams
from tcu.params import TcuParams
from tcu.predictor import load_predictors
from tcu.strategies.base import PhaseController, Strategy


def torque_controllers(
    params: TcuParams, imsr: ImsrParams, match: EngineSpeedMatch | None = None
) -> tuple[PhaseController, PhaseController]:
    """Unload and recovery controllers: the MPC on the predictor file
    (``imsr.predictor_path``, default the shipped one).

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    :param match: the engine speed match shared with the other phases.
    :raises FileNotFoundError, PredictorError: the file is missing or not usable.
    """
    return build_torque_controllers(params, imsr, load_predictors(imsr.predictor_path), match)


def build(params: TcuParams, imsr: ImsrParams | None = None) -> Strategy:
    """The ``imsr`` strategy.

    :param params: TCU parameters.
    :param imsr: IMSR calibration (defaults if ``None``).
    """
    ip = imsr or ImsrParams()
    position = PositionSmcAdrc(params, ip)
    speed = LqSpeedControl(params, ip)
    match = EngineSpeedMatch(params, ip.engine_match)
    unload, recovery = torque_controllers(params, ip, match)
    return Strategy(
        id=StrategyId.IMSR,
        controllers={
            Phase.TORQUE_UNLOAD: unload,
            Phase.PICKUP: MatchedPhase(PickupSmc(position), match, Phase.PICKUP),
            Phase.SPEED_SYNC: MatchedPhase(SpeedSyncLq(speed), match, Phase.SPEED_SYNC),
            Phase.ENGAGE: MatchedPhase(EngageSmc(params, position, speed), match,
                                       Phase.ENGAGE),
            Phase.TORQUE_RECOVERY: recovery,
        },
    )
