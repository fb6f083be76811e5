"""The paper's integrated multistage robust (IMSR) shift control.

* :mod:`.eso`: the shift motor's A21-A23 model and the extended state observer (eq. 20);
* :mod:`.smc_adrc`: sliding-mode control on the observer (eq. 22-28), PICKUP and ENGAGE;
* :mod:`.sync_lq`: LQ speed control with disturbance observer (eq. 19, A8-A17),
  SPEED_SYNC;
* :mod:`.spc`, :mod:`.mpc`: subspace predictor (eq. A4-A7) and data-driven MPC
  (eq. 12-16), TORQUE_UNLOAD and TORQUE_RECOVERY.

The strategy is assembled in :mod:`tcu.strategies.imsr`.
"""
