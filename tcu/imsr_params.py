"""IMSR calibration: frozen dataclasses of the paper's strategy (``imsr``).

Tags as in :mod:`tcu.params`: ``[N]`` nominal plant data the TCU knows (a copy of the
value of the same name in ``plant_node/params.py``), ``[C]`` calibration chosen here
with its reasoning, ``[T]`` tuned by ``python -m tcu.tune_imsr`` (the command and
budget are in :mod:`tcu.tune_imsr`), ``[P]`` the paper's value.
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
    observe it. The shipped values are [T]: ``python -m tcu.tune_imsr`` (tune_pid's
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
class ImsrParams:
    """All IMSR calibration."""

    motor: ShiftMotorElectrical = field(default_factory=ShiftMotorElectrical)
    eso: EsoGains = field(default_factory=EsoGains)
    smc: SmcCalibration = field(default_factory=SmcCalibration)
    sync: SyncLqCalibration = field(default_factory=SyncLqCalibration)
