"""Strategy ``imsr``: the paper's integrated multistage robust shift control.

* TORQUE_UNLOAD and TORQUE_RECOVERY: data-driven MPC (:mod:`tcu.imsr.torque_mpc`)
  when the predictor file (:func:`tcu.predictor.load_predictors`) loads, else the
  ramps of ``none`` (:class:`tcu.ramps.TorqueUnloadRamps`, ``TorqueRecoveryRamps``);
* PICKUP and ENGAGE: sliding-mode ADRC on the extended state observer
  (:mod:`tcu.imsr.smc_adrc`);
* SPEED_SYNC: LQ P control with disturbance observer (:mod:`tcu.imsr.sync_lq`), which
  also holds the speed during ENGAGE until the teeth mesh.
"""

from __future__ import annotations

import logging

from dbc.enums import Phase, StrategyId
from tcu.imsr.smc_adrc import EngageSmc, PickupSmc, PositionSmcAdrc
from tcu.imsr.sync_lq import LqSpeedControl, SpeedSyncLq
from tcu.imsr.torque_mpc import build_torque_controllers
from tcu.imsr_params import ImsrParams
from tcu.params import TcuParams
from tcu.predictor import load_predictors
from tcu.ramps import TorqueRecoveryRamps, TorqueUnloadRamps
from tcu.strategies.base import PhaseController, Strategy

_LOG = logging.getLogger(__name__)


def torque_controllers(
    params: TcuParams, imsr: ImsrParams
) -> tuple[PhaseController, PhaseController]:
    """Unload and recovery controllers: the MPC on the predictor file
    (``imsr.predictor_path``, default the shipped one) if it loads, else the ramps
    (the reason is logged).

    :param params: TCU parameters.
    :param imsr: IMSR parameters.
    """
    try:
        predictors = load_predictors(imsr.predictor_path)
    except (OSError, ValueError, KeyError) as exc:
        _LOG.warning("imsr: no torque MPC (%s), unload and recovery use the ramps", exc)
        return TorqueUnloadRamps(params), TorqueRecoveryRamps(params)
    return build_torque_controllers(params, imsr, predictors)


def build(params: TcuParams, imsr: ImsrParams | None = None) -> Strategy:
    """The ``imsr`` strategy.

    :param params: TCU parameters.
    :param imsr: IMSR calibration (defaults if ``None``).
    """
    ip = imsr or ImsrParams()
    position = PositionSmcAdrc(params, ip)
    speed = LqSpeedControl(params, ip)
    unload, recovery = torque_controllers(params, ip)
    return Strategy(
        id=StrategyId.IMSR,
        controllers={
            Phase.TORQUE_UNLOAD: unload,
            Phase.PICKUP: PickupSmc(position),
            Phase.SPEED_SYNC: SpeedSyncLq(speed),
            Phase.ENGAGE: EngageSmc(params, position, speed),
            Phase.TORQUE_RECOVERY: recovery,
        },
    )
