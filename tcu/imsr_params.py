"""IMSR calibration: frozen dataclasses of the paper's strategy (``imsr``).

Tags as in :mod:`tcu.params`: ``[N]`` nominal plant data the TCU knows (a copy of the
value of the same name in ``plant_node/params.py``), ``[C]`` calibration chosen here
with its reasoning, ``[T]`` tuned by ``bench tune eso`` (the command and budget are in
:mod:`bench.tuning.eso`), ``[P]`` the paper's value.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class ShiftMotorElectrical:
    """What :class:`tcu.params.ShiftMotorNominal` lacks for the A21-A23 model [N]."""

    #: L_m [N]: Table 2 prints 0.022 H; the plant reads it as 0.022 mH (its documented
    #: unit slip, plant_node/params.py), tau_e = L/R = 67 us.
    inductance_h: float = 2.2e-5


@dataclass(frozen=True, slots=True)
class EsoGains:
    """The fourth-order extended state observer of eq. 20.

    The paper's beta01..04 = 90, 350, 1145, 7934 [P] are for its actuator as printed in
    Table 2 (L_m 0.022 H, J_m 0.002 kg m^2: c_m = 454); ours (the plant's consistent
    reading, c_m = 8.2e7) is some 1e5 times faster in x3, so the paper's values cannot
    observe it. The shipped values are [T]: ``bench tune eso`` (the pid tuning's
    budget: seed 20231, 25 generations, popsize 10), cost 6.51e-5 (eq. 21 ITAE).
    """

    beta01: float = 6500.0
    beta02: float = 10600.0
    beta03: float = 1.93e9
    beta04: float = 9.01e8
    #: Han's fal exponents of the z2, z3, z4 corrections [C] (Han's usual 0.5, 0.25,
    #: 0.125 make the observer stiffer for small errors than for large ones).
    alpha1: float = 0.5
    alpha2: float = 0.25
    alpha3: float = 0.125
    #: Linear zone of fal, rad [C]: 20 counts of the 0.001 rad angle resolution, so the
    #: quantization does not see the steep part of |e|^alpha.
    delta_rad: float = 0.02
    #: Integration substeps per 1 ms tick [C] (semi-implicit, see :mod:`tcu.imsr.eso`).
    substeps: int = 4


@dataclass(frozen=True, slots=True)
class SmcCalibration:
    """Sliding-mode control on the ESO (eq. 23-28) [C].

    ``Ns`` places the double pole of the sliding surface (eq. 23); ``eta`` is the
    switching gain of eq. 27 in volts. The paper's Ns = 40, eta = 0.68 [P] give, on
    our actuator, a 25 ms error time constant. Design rule here: the surface just
    slower than the motor's own mechanical pole (the slow root of
    ``s^2 - a_m s - b_m``, 477 rad/s nominal), so the 24 V supply can hold the state on
    it: Ns = 400 rad/s; eta = 2 V, a tenth of the supply, for the disturbance the ESO
    has not yet found (a sweep of Ns 80..400 and eta 0.68..6 V on the sim3 experiment:
    Ns dominates the tracking error, eta hardly matters; docs/imsr.md).
    """

    ns_rad_s: float = 400.0
    eta_v: float = 2.0
    #: Reference trajectory: the target angle through a rate limit, rad/s, as the pid
    #: position loop's (:class:`tcu.params.PidCalibration`), so both track the same
    #: reference [C].
    reference_rate_rad_s: float = 200.0


@dataclass(frozen=True, slots=True)
class SyncLqCalibration:
    """LQ speed control with disturbance observer (section 3.2, Appendix B) [C]."""

    #: Wanted time for the speed error to fall from its initial value to the tolerance
    #: band (eq. A13), s. 40 ms gives sqrt(q/R) = 39.7 Nm/(rad/s); a 4->5 step
    #: (45 rad/s) then starts in the EM's 600 Nm limit (the linear law would ask
    #: 1.8 kNm), so the real time is longer (docs/imsr.md).
    time_to_sync_s: float = 0.04
    #: Error at which eq. A13 starts, rad/s, and the band it ends in, rad/s (10 rpm at
    #: the input shaft: half the 20 rpm sequencer tolerance at the dog teeth times a
    #: ratio near 1).
    reference_error_rad_s: float = 45.0
    band_rad_s: float = 1.0
    #: Control weight R of eq. 18 (only q/R matters; R fixes the scale).
    r_weight: float = 1.0
    #: Disturbance observer bandwidth L b, 1/s (eq. A16: e_d decays as exp(-L b t)):
    #: 5 times the closed loop's |alpha| would be too fast for the 5 ms MG1_STAT cycle;
    #: 60 1/s is a 17 ms time constant, about 3 samples of the speed per time constant.
    observer_bandwidth_1_s: float = 60.0


@dataclass(frozen=True, slots=True)
class TorqueMpcCalibration:
    """Data-driven MPC of torque unload and recovery (section 3.1, eq. 12-16) [C].

    Reasoning (docs/imsr.md, "MPC calibration"):

    * sample time 5 ms: MG1_CMD and CLU_CMD are sent every 5 ms, so a faster MPC
      could not act more often on two of its three inputs; the output is held between
      samples (TSC1 every 10 ms takes every second value);
    * future horizon 10 (50 ms): longer than the engine's 20 ms delay + 20 ms lag and
      the clutch's hydraulic lag, so the predictor sees every input act; past horizon
      6 (30 ms) covers the same delays in the data;
    * ridge 1e-5 (relative): the quantized data make the normal matrix ill conditioned;
      of 1e-6..1e-2 it is the largest whose held-out input-torque fit is within 1 % of the
      best (docs/imsr.md);
    * weights in scaled units (10 rad/s of slip, 100 Nm of input torque, 1000 Nm of
      input): the output weights make 1 rad/s of slip error cost as much as 10 Nm of
      input torque error; the increment weight is set so that a 100 Nm step of one
      input per sample costs as much as a 10 Nm output error over the horizon, i.e. the
      MPC prefers moving the inputs to leaving an error (``r`` = 10);
    * slip weight 9: 1 rad/s of slip left over the 50 ms horizon is the engine torque
      ``J_e / 0.05 s`` = 30 Nm that would close it, so 1 rad/s weighs as 30 Nm of input
      torque: ``w_slip 0.1^2 = w_T 0.3^2``;
    * jerk bound (the "additional constraints" of eq. 15): in gear the vehicle's
      acceleration is ``T_in i_g i_fd / (r_w m)`` quasi-statically, so a jerk limit
      ``j`` is an input torque rate ``j r_w m / (i_g i_fd)`` (8.2 kNm/s in 4th, 11.4
      in 5th at 25 t for 5 m/s^3; the ramps of ``none`` unload at 12 kNm/s and measured
      6.9 m/s^3 against the 7.3 quasi-static). ``j`` = 5 m/s^3 is half the 10 m/s^3
      comfort limit the paper cites, the other half left to the driveline shuffle;
    * slip reference: first order from the present slip to zero with time constant
      ``slip_time_constant_s`` (the engine, once running, can follow 60 ms: its
      response is 40 ms).
    """

    sample_ms: int = 5
    past: int = 6
    future: int = 10
    ridge: float = 1e-5
    #: Output weights (scaled: slip per 10 rad/s, input torque per 100 Nm).
    slip_weight: float = 9.0
    torque_weight: float = 1.0
    #: Input increment weights (scaled: per 1000 Nm): engine, clutch, EM. Clutch and
    #: EM 10 (the rule above); the engine 10 times more: its torque rises with a 60 ms
    #: lag plus the turbocharger's boost lag (0.25-0.6 s at low speed), beyond the
    #: 50 ms horizon, so the predictor's engine gain is its least reliable part (the
    #: locked point's input-torque fit is 77 %, the slipping point's 99.7 %).
    increment_weights: tuple[float, float, float] = (100.0, 10.0, 10.0)
    #: Jerk bound, m/s^3, and the nominal vehicle mass it is converted with [N]
    #: (Table 2: 25 t) until the TCU's mass estimate has converged or shows a lighter
    #: truck (tcu.mass_grade.jerk_bound_mass_kg; then the estimate at t0 or its
    #: lighter bound, ``torque_mpc.shift_mass_kg``). The estimator's prior
    #: (``MassGradeCalibration.prior_mass_kg``) is the same 25 t: EstState "Lighter"
    #: is judged against the prior, the bound never exceeds this nominal mass.
    jerk_limit_m_s3: float = 5.0
    nominal_mass_kg: float = 25_000.0
    #: Band of the input torque around its rate-limited reference (eq. 15 y bounds), Nm.
    torque_band_nm: float = 150.0
    #: Slip reference time constant, s.
    slip_time_constant_s: float = 0.06
    #: Largest input increment per sample, Nm (engine, clutch capacity, EM): the EM
    #: and clutch can move 600 Nm in 50 ms; the engine request is kept to 200 Nm per
    #: sample (its 40 ms response makes larger steps useless).
    du_max_nm: tuple[float, float, float] = (200.0, 300.0, 300.0)
    #: Recovery: slip below this the clutch capacity ramps to lock, rad/s (the
    #: supervisor's start_lock_slip_rpm, 60 rpm).
    lock_slip_rad_s: float = 6.3
    #: The slip reference aims this far past zero, rad/s, so that the slip crosses zero
    #: and the clutch locks (an exponential to zero would only approach it): 2 rad/s,
    #: 19 rpm, a tenth of the slip the clutch ECU reports as slipping.
    lock_overshoot_rad_s: float = 2.0
    #: rho of the exact L1 penalty on the input-torque band's slacks
    #: (:mod:`tcu.imsr.mpc`), cost per scaled unit (100 Nm) outside the band on one
    #: horizon step. Exact (the soft QP returns the hard optimum whenever that exists)
    #: once rho exceeds the hard QP's largest Lagrange multiplier of a band row, the
    #: cost saved per 100 Nm the band is widened: over every sample of a bench-accel +
    #: bench-decel imsr run whose hard QP was feasible (857 of 1317; the other 460 had
    #: no hard solution) the largest was 696, p99 24, 3 above 100, so 1000 covers
    #: them all. In physical terms 1 Nm over the band on one step costs 10, as much as
    #: a 316 Nm input-torque error on one step (torque weight 1 per (100 Nm)^2): the
    #: MPC leaves the band only where it cannot stay in it.
    slack_penalty: float = 1000.0
    #: Quadratic weight beside it, cost per (100 Nm)^2 (``w/2 s^2``). It keeps the
    #: penalty exact (zero gradient at s = 0) and makes the QP strongly convex in the
    #: slacks, on which OSQP (ADMM) converges faster: replayed on the 1317 QPs of the
    #: run above with the budget below, OSQP's first move against the converged
    #: solution is off by p90 3.5 Nm, p99 89 Nm with it, 28 / 140 Nm without (150
    #: iterations); the budget is hit 170 times against 333. Where the band cannot be
    #: held, 100 spreads the violation: a step 100 Nm out costs 50 more than rho alone
    #: would charge.
    slack_weight: float = 100.0
    #: OSQP's absolute and relative tolerance, scaled units (0.1 Nm, 0.01 rad/s):
    #: below the bus resolution of the commands (0.1 Nm on MG1_CMD, 3 Nm on TSC1).
    qp_eps: float = 1e-3
    #: OSQP's iteration budget per sample, the real-time budget of the one QP: an
    #: iteration of this 40-variable, 90-row QP costs 1.5-4 us on the build machine
    #: (the spread is its load: about 10 us under the heaviest), so 100 are 0.15-0.4
    #: ms, which with building the QP (~0.05 ms) and the rest of the tick (~0.1 ms)
    #: fits the 1 ms tick on a machine that is not overloaded. Replayed on the 1317
    #: QPs of the run above against their converged solutions (first move): 75
    #: iterations p90 19 Nm, max 368 Nm, and in closed loop bench-accel's 1->2
    #: recovery went into a 20 ms limit cycle of the EM request (3 -> 303 -> 600 ->
    #: 300 Nm) and timed out; 100: p90 12 Nm, p99 113 Nm, budget hit by 327; 150: p90
    #: 3.5 Nm, p99 89 Nm, 170 hits, with bench-accel and bench-decel's shift figures
    #: within a few % of 100's (docs/imsr.md). At the budget the iterate is used; the
    #: next sample starts from it (warm start).
    qp_max_iter: int = 100
    #: The operating points (``slip``, ``locked``) whose predictor is the one of the
    #: gear the driveline is in (the source gear in unload, the target gear in
    #: recovery) when the predictor file has it (format 2, :mod:`tcu.predictor`;
    #: ``tcu --gear-scheduled [POINTS]``, ``bench run --gear-scheduled [POINTS]``); the
    #: others use the file's reference gear's (5th). Off (empty) by default: measured on
    #: bench-accel, bench-decel, sim1 and sim2 it helps some shifts and hurts others
    #: (docs/imsr.md, issue 15 item 2), so the default is 5th's predictors in every
    #: gear, the behaviour before it. A format-1 file has one gear's only, used in every
    #: gear either way.
    gear_scheduled: tuple[str, ...] = ()
    #: With ``gear_scheduled``: a gear's predictor of an operating point is used only
    #: if its experiment held the intended regime (slipping with the engine above the
    #: input, or locked) in at least this share of its samples (the file's
    #: ``share_in_regime``), else the reference gear's. The slipping experiment does
    #: not hold its regime in 1st and 2nd (41 % and 93 %: the driveline swings the
    #: input shaft through the engine speed), and a predictor of data from two regimes
    #: predicts neither (held-out slip fit -890 % and -14 %).
    min_share_in_regime: float = 0.99


@dataclass(frozen=True, slots=True)
class ShuffleDampingCalibration:
    """Active damping of the driveline shuffle by the EM in unload and recovery [C]
    (:mod:`tcu.imsr.shuffle_damper`); ``--shuffle-damping ZETA`` sets the ratio, 0 off.

    The shuffle is the input side (EM, input shaft, the engine when its clutch is
    locked) swinging against the vehicle on the driveshaft's compliance: 4-13 Hz by
    gear, with the plant's own damping ratio about 0.1. The input and output shafts
    swing together (the gearbox is stiff), so neither the MPC's outputs (slip, input
    torque) nor the input-torque rate that bounds the jerk see it; the vehicle feels it.
    The damper adds ``damping_ratio`` to that mode: an EM torque against the twist
    rate of the driveshaft (output-shaft speed minus the wheels' speed from LMC_STAT's
    vehicle speed, referred to the output), with the gain of a viscous damper of that
    ratio on the mode's nominal stiffness and inertia in the gear. 1.2 is the best of
    ``scripts/shuffle_damping_sweep.py`` over 0.2-1.5 on the shipped scenarios (15 of
    17 shifts under 10 m/s^3, against 12 without, the same total time); held out, the
    robustness grid and the shipped campaign confirm it (docs/imsr.md, "Shuffle
    damping"). ``max_torque_nm`` keeps the correction a quarter of the EM's 600 Nm.
    """

    enabled: bool = True
    damping_ratio: float = 1.2
    max_torque_nm: float = 150.0


@dataclass(frozen=True, slots=True)
class EngineMatchCalibration:
    """Engine speed matched by TSC1 speed control while the clutch is open
    (:mod:`tcu.imsr.engine_match`) [C].

    The expected phase durations place the moment the clutch will close, for the speed
    request's prediction ``i (n_out + n_out' t_close)``: the imsr figures of
    bench-accel, bench-decel and sim1 before this feature (pickup 45-100 ms, median
    45; synchronization 6-56, median 41; engage 44-49), and 20 ms for the recovery to
    close the clutch on a matched engine (its hydraulic dead time and lag). A wrong
    guess costs little: the vehicle's deceleration with the torque off is below
    1 m/s^2 on the bench's grades, 20 ms of it is 0.5 rpm at the output shaft.
    """

    enabled: bool = True
    pickup_ms: int = 45
    sync_ms: int = 40
    engage_ms: int = 45
    close_ms: int = 20
    #: Window of the least-squares slope of the output (input) shaft speed, ms: two
    #: shuffle half-periods of the high gears (0.23 s period in 4th), long enough that
    #: the 0.125 rpm quantization and the 10 ms EMT_SENS2 cycle average out.
    slope_window_ms: int = 60
    #: Recovery: the clutch starts to close once |engine - input speed| is below this,
    #: rpm (friction of the rest ``~ capacity * slip * t``: 300 Nm at 3 rad/s for 20 ms
    #: is 18 J), or after ``close_after_ms`` in any case (the governor cannot reach the
    #: speed: the clutch then pulls the engine, as without matching). On upshifts the
    #: engine falls on its drag alone (about 1100 rpm/s), so the wait trades time for
    #: friction: 150 ms gave bench-accel 92.8 % less friction than none but 10-40 ms
    #: more than pid from 4->5 up; 100 ms gives 90.4 % and no shift slower than pid;
    #: 90 ms 89.7 % (docs/imsr.md).
    close_slip_rpm: float = 30.0
    #: Recovery: within this slip the EM's torque is held until the clutch is locked,
    #: rpm (the input shaft's swing when the EM torque rises, some 70 rpm in 4th, would
    #: take the input away from a nearly matched engine).
    hold_slip_rpm: float = 100.0
    close_after_ms: int = 100
    #: The same after the recovery has cranked the engine (EV to hybrid, sim1), ms: the
    #: fired engine runs up under its governor at full torque, and closing on a run-up
    #: still 100 rpm short locks with a jerk (sim1: 11.9 m/s^3 with 100 ms, 8.7 with 150).
    close_after_crank_ms: int = 150
    #: ... but past that wait the clutch closes only once the slip is within this, rpm
    #: at the nominal mass and in proportion to the shift's mass (the jerk bound's:
    #: ``torque_mpc.shift_mass_kg``), or at ``close_wait_max_ms`` in any
    #: case. Closing on a slip ``dw`` brings the engine's inertia onto the input in
    #: the closing's few tens of ms: an impulse ``J_e dw`` that the vehicle feels as
    #: a jerk ``~ J_e dw / m``, so the same jerk allows a slip in proportion to the
    #: mass. At 25 t bench-accel's upshifts close at 86-131 rpm after the 100 ms
    #: (|jerk| 5.4-8.8 m/s^3); sim2-heavy's 4->5 at 9 t closed at 216 rpm (-12.9
    #: m/s^3, its engine 580 rpm above the target at t0 and falling on its drag at
    #: 1300 rpm/s); waiting to 50 rpm there: -6.3 m/s^3, 874 ms instead of 955 (the
    #: matched lock needs no slip stage) and 16 J instead of 151 (docs/imsr.md,
    #: "Closing on a light truck").
    late_close_slip_rpm: float = 140.0
    #: The longest wait of the match stage for that slip, ms (then it closes as
    #: without matching; the recovery's time-out is 1.5 s).
    close_wait_max_ms: int = 250
    #: Capacity ramp of the closing, Nm/s: 0.5 kNm in 25 ms, the clutch's own lag;
    #: the matched engine needs little torque to lock.
    close_rate_nm_s: float = 20_000.0
    #: Start capacity of the closing, Nm (just above the clutch's 5 Nm open threshold).
    close_start_nm: float = 30.0
    #: Unload: shortest engine envelope when the EM takes its torque over, ms (the
    #: ramps of ``none`` in the high gears, 50 ms: the engine's 20 ms delay and 20 ms
    #: lag then still smooth its fall).
    engine_unload_min_ms: float = 50.0
    #: Unload: the clutch stays locked with this static reserve over the engine torque
    #: until the engine's torque is below ``unload_open_torque_nm``, then opens at
    #: once, Nm. The reserve is the engine's inertia torque in the low gears' tip-out
    #: release: the input shaft decelerates by some 330 rad/s^2 (2nd gear, bench-accel
    #: 2->3), J_e 1.52 kg m^2 times that is 500 Nm; with less the clutch breaks away
    #: and the release slips it by 200 rpm under hundreds of Nm (some 700 J).
    unload_reserve_nm: float = 500.0
    #: ... in 2nd; in the other gears ``(i_g / i_2)`` to this power times it, at most
    #: the 2nd gear's. The release's engine inertia torque falls with the ratio:
    #: J_e |alpha_in| at the clutch, measured in bench-accel's unloads (20 ms slopes of
    #: the input shaft speed, clutch locked), is 300, 194, 224, 154, 126 and 131 Nm in
    #: 2nd to 7th, about as ``sqrt(i_g)`` (a fit's exponent 0.49); 0.5 keeps 2nd's
    #: margin (500 over 300) in every gear within 1.6-2.2, where a fixed 500 Nm held
    #: up to 2.4 times the drive torque's clutch capacity in 6th to 8th for nothing,
    #: and its hydraulic release (some 90 ms from 600 Nm to the 25 Nm open threshold)
    #: lengthened every unload (docs/imsr.md, "The unload's clutch reserve").
    unload_reserve_ratio_exponent: float = 0.5
    unload_open_torque_nm: float = 40.0
    #: Unload, overrun (the engine's torque below -``unload_open_torque_nm``): a dragged
    #: engine (its friction and the match's governor, -100 to -250 Nm) never comes
    #: within the open threshold, and a clutch that waits for it timed the unload out
    #: (400 ms: 3 of the robustness grid's 4 invalid runs, sim2-heavy on -8 deg). This
    #: long after the envelopes end (the engine's 20 ms delay and 20 ms lag) the
    #: capacity drops to what holds the engine's drag (the reserve above it carries
    #: nothing while the clutch is locked), then falls at the jerk bound's torque
    #: rate, and the clutch opens when it is gone, ms.
    unload_release_after_ms: float = 40.0
    #: Recovery, locked: the engine's torque ramp as a multiple of the jerk bound's
    #: input torque rate. After a matched lock the EM carries the input torque (up to
    #: its limit) and hands it back while the engine rises: the engine may rise by the
    #: input torque's rate plus the EM's fall, which the MPC keeps the input torque
    #: within (1.5: the EM's 360 Nm share of 600 given back over the engine's ramp).
    handover_rate_factor: float = 1.5
    #: Largest vehicle acceleration magnitude in the speed prediction, m/s^2: the
    #: bench's steepest grade, 8 deg, with the torque off is 1.4 m/s^2; a shaft rate
    #: beyond it is the driveline shuffle (the output shaft swings by +-50 rpm in the
    #: low gears' unload), not the vehicle.
    max_acceleration_m_s2: float = 1.5


@dataclass(frozen=True, slots=True)
class ImsrParams:
    """All IMSR calibration."""

    motor: ShiftMotorElectrical = field(default_factory=ShiftMotorElectrical)
    eso: EsoGains = field(default_factory=EsoGains)
    smc: SmcCalibration = field(default_factory=SmcCalibration)
    sync: SyncLqCalibration = field(default_factory=SyncLqCalibration)
    torque_mpc: TorqueMpcCalibration = field(default_factory=TorqueMpcCalibration)
    engine_match: EngineMatchCalibration = field(default_factory=EngineMatchCalibration)
    shuffle_damping: ShuffleDampingCalibration = field(default_factory=ShuffleDampingCalibration)
    #: Predictor file of the torque MPC; ``None``: the shipped
    #: ``tcu/data/spc_predictor.npz`` (:func:`tcu.predictor.load_predictors`).
    predictor_path: str | None = None
