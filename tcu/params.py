"""TCU parameters: the nominal plant knowledge and the calibration, as frozen dataclasses.

The TCU is the program a user takes to a real bench, so it never imports the plant
emulator: what it knows about the hardware is written here once, as a supplier's data
sheet would give it, and every value is traced to where it comes from:

* ``[N]`` nominal plant data: the value of the same name in ``plant_node/params.py``
  (Table 2 of the paper, or the plant's documented assumption). The TCU knows only the
  nominal values; the plant may run with other ones (``actuator_scale``, noise, mass,
  grade). ``tests/unit/tcu/test_params.py`` checks that these copies still match.
* ``[C]`` calibration: chosen for this TCU, with the reasoning next to the value.
* ``[T]`` tuned: written by ``bench tune pid`` (:mod:`bench.tuning.pid`, offline on the
  plant emulator; see ``docs/tcu.md``).

Units are in the names (``_ms`` times are integers of the 1 ms base tick).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field

RPM_PER_RAD_S = 30.0 / math.pi
RAD_S_PER_RPM = math.pi / 30.0


@dataclass(frozen=True, slots=True)
class GearboxNominal:
    """Ratios, final drive, wheel and input-shaft inertia."""

    #: i_AMT of gears 1..8 [N]: geometric 7.5 to 0.75 (docs/design.md section 5).
    ratios: tuple[float, ...] = tuple(7.5 * 0.1 ** (k / 7.0) for k in range(8))
    #: i_fd [N] (Table 2).
    final_drive_ratio: float = 2.87
    #: R_w [N] (Table 2).
    wheel_radius_m: float = 0.528
    #: J_EM + J_AMT [N] (Table 2: 0.047 + 0.37): what the EM accelerates in neutral with
    #: the clutch open.
    input_inertia_kg_m2: float = 0.417
    #: Input-shaft drag a tanh(omega) + b omega [N]: feed-forward of the synchronization.
    input_drag_base_nm: float = 4.0
    input_drag_nm_per_rad_s: float = 0.03
    #: Rails [N]: rail r carries gear 2r - 1 at negative and gear 2r at positive sleeve
    #: positions (1/2, 3/4, 5/6, 7/8).
    rails: int = 4

    @property
    def top_gear(self) -> int:
        """Highest gear number."""
        return len(self.ratios)

    def ratio(self, gear: int) -> float:
        """Ratio of a gear.

        :param gear: gear 1..8.
        :raises ValueError: if the gear does not exist.
        """
        if not 1 <= gear <= len(self.ratios):
            raise ValueError(f"gear {gear} does not exist (1..{len(self.ratios)})")
        return self.ratios[gear - 1]

    @staticmethod
    def rail_of(gear: int) -> int:
        """Rail 1..4 that carries a gear 1..8."""
        return (gear + 1) // 2

    @staticmethod
    def side_of(gear: int) -> int:
        """Side of the rail's neutral of a gear: -1 for odd gears, +1 for even gears."""
        return -1 if gear % 2 else 1

    def input_drag_nm(self, input_speed_rpm: float) -> float:
        """Nominal input-shaft drag torque at a speed (sign of the speed), Nm.

        :param input_speed_rpm: input shaft speed.
        """
        omega = input_speed_rpm * RAD_S_PER_RPM
        return self.input_drag_base_nm * math.tanh(omega) + self.input_drag_nm_per_rad_s * omega


@dataclass(frozen=True, slots=True)
class SleeveNominal:
    """Dog-clutch geometry and the nut screw that moves the sleeve."""

    #: Engaged position (centre of the in-gear detent notch) [N], mm from neutral.
    engaged_position_mm: float = 8.0
    #: Tooth tips: moving in, the teeth mesh here or butt [N].
    engage_position_mm: float = 3.5
    #: Moving out, the gear is out past this position [N].
    disengage_position_mm: float = 3.0
    #: Half width of the neutral gate, where a rail can be selected [N].
    neutral_gate_mm: float = 1.0
    #: Time the shift finger takes to move to another rail [N] (30 ms).
    select_time_ms: int = 30
    #: Largest relative speed at the dog teeth (loose gear minus main shaft) at which
    #: the teeth enter [N], rpm.
    engage_speed_limit_rpm: float = 40.0
    #: Screw lead h [N] (Table 2: 5 mm per motor revolution).
    lead_mm: float = 5.0

    @property
    def rad_per_mm(self) -> float:
        """Shift motor angle per mm of sleeve travel, 2 pi / h."""
        return 2.0 * math.pi / self.lead_mm

    def angle_rad(self, position_mm: float) -> float:
        """Motor angle of a sleeve position (zero at the rail's neutral).

        :param position_mm: sleeve position from neutral.
        """
        return position_mm * self.rad_per_mm

    def position_mm(self, angle_rad: float) -> float:
        """Sleeve position of a motor angle.

        :param angle_rad: shift motor angle from the rail's neutral.
        """
        return angle_rad / self.rad_per_mm


@dataclass(frozen=True, slots=True)
class ShiftMotorNominal:
    """Shift motor data sheet (eq. 7, with the Table 2 deviations of the plant) [N]."""

    resistance_ohm: float = 0.33
    emf_constant_v_s_per_rad: float = 0.04
    torque_constant_nm_per_a: float = 0.04
    #: J_m + m_s h^2 / (4 pi^2 (1 - mu_nut)) [N]: 2e-5 + 3 * 0.005^2 / (4 pi^2 * 0.9).
    effective_inertia_kg_m2: float = 2.0e-5 + 3.0 * 0.005**2 / (4.0 * math.pi**2 * 0.9)
    viscous_nm_s_per_rad: float = 0.0054
    #: H-bridge supply [N] (24 V truck network).
    supply_voltage_v: float = 24.0


@dataclass(frozen=True, slots=True)
class EngineNominal:
    """Engine data: inertia, speeds, full-load curve."""

    #: J_e [N] (Table 2).
    inertia_kg_m2: float = 1.52
    #: Full-load brake torque curve [N] (rpm -> Nm, held outside the table).
    full_load_speed_rpm: tuple[float, ...] = (
        500.0, 600.0, 800.0, 1000.0, 1400.0, 1600.0, 1800.0, 1900.0,
    )
    full_load_torque_nm: tuple[float, ...] = (
        800.0, 1100.0, 1700.0, 2300.0, 2300.0, 2100.0, 1850.0, 1700.0,
    )
    #: Rated speed [N]: above it the governor droops the fuel to zero at high idle.
    rated_speed_rpm: float = 1900.0
    high_idle_speed_rpm: float = 2100.0
    #: Idle speed of the engine's idle governor [N].
    idle_speed_rpm: float = 600.0
    #: The engine fires when cranked above 400 rpm and stalls below 250 rpm [N]; the TCU
    #: takes it as running from this speed up [C] (between the two, with margin).
    running_speed_rpm: float = 400.0

    def full_load_nm(self, speed_rpm: float) -> float:
        """Nominal full-load brake torque at a speed, Nm.

        The table up to rated speed, then a linear droop to zero at high idle (the
        plant droops the fuel, so its brake torque reaches zero a little earlier; the
        TCU never asks for torque up there: admission keeps it under rated speed).

        :param speed_rpm: engine speed.
        """
        xs, ys = self.full_load_speed_rpm, self.full_load_torque_nm
        if speed_rpm >= xs[-1]:
            span = self.high_idle_speed_rpm - xs[-1]
            return max(ys[-1] * (1.0 - (speed_rpm - xs[-1]) / span), 0.0)
        if speed_rpm <= xs[0]:
            return ys[0]
        k = bisect_right(xs, speed_rpm)
        x0, x1 = xs[k - 1], xs[k]
        return ys[k - 1] + (ys[k] - ys[k - 1]) * (speed_rpm - x0) / (x1 - x0)


@dataclass(frozen=True, slots=True)
class ElectricMachineNominal:
    """EM data sheet [N]: peak torque and power, speed range, efficiency."""

    peak_torque_nm: float = 600.0
    peak_power_w: float = 120_000.0
    #: Torque fades out above this speed [N].
    max_speed_rpm: float = 3500.0
    #: Motoring/generating efficiency used to turn battery power limits into torque
    #: limits [C]: the plant's loss model gives 95-96 % at 600 Nm, 1500 rpm; 0.93 keeps
    #: the request inside the battery limit at part load too.
    efficiency: float = 0.93

    def torque_limits_nm(
        self, speed_rpm: float, discharge_limit_w: float, charge_limit_w: float
    ) -> tuple[float, float]:
        """Motoring (>= 0) and generating (<= 0) torque limits at a speed.

        :param speed_rpm: EM speed (positive forward).
        :param discharge_limit_w: battery discharge power limit.
        :param charge_limit_w: battery charge power limit.
        :returns: (largest torque, smallest torque).
        """
        omega = max(abs(speed_rpm) * RAD_S_PER_RPM, 1.0)  # 1 rad/s: no division by 0
        peak = min(self.peak_torque_nm, self.peak_power_w / omega)
        if abs(speed_rpm) > self.max_speed_rpm:
            peak = 0.0
        motoring = min(peak, max(discharge_limit_w, 0.0) * self.efficiency / omega)
        generating = min(peak, max(charge_limit_w, 0.0) / (self.efficiency * omega))
        return motoring, -generating


@dataclass(frozen=True, slots=True)
class ClutchNominal:
    """Wet clutch [N]: eq. 3 and 4 with Table 2's geometry."""

    #: 2/3 (R1^3 - R2^3)/(R1^2 - R2^2) z mu_k [N]: 0.031372 Nm per N.
    torque_per_newton_kinetic: float = 0.031372
    #: mu_0 / mu_k [N]: the locked clutch holds 1.2 times its kinetic capacity.
    static_to_kinetic: float = 1.2
    #: Largest normal force [N].
    max_normal_force_n: float = 90_000.0

    @property
    def max_capacity_nm(self) -> float:
        """Largest kinetic torque capacity, Nm."""
        return self.torque_per_newton_kinetic * self.max_normal_force_n


@dataclass(frozen=True, slots=True)
class VehicleNominal:
    """Road load of eq. 6 and the inertias behind the gearbox output [N]: what the
    mass and grade estimator (:mod:`tcu.mass_grade`) subtracts as known. The mass and
    the grade are what it estimates (the plant may run with any)."""

    #: g [N] (Table 2: 9.8 m/s^2).
    gravity_m_s2: float = 9.8
    #: f, C_D, A_f, rho [N] (Table 2).
    rolling_resistance: float = 0.004
    drag_coefficient: float = 0.5
    frontal_area_m2: float = 6.5
    air_density_kg_m3: float = 1.2258
    #: All wheels [N] (plant: 10 wheels at 16 kg m^2): 574 kg of equivalent mass.
    wheel_inertia_kg_m2: float = 160.0
    #: Gearbox output (main) shaft [N].
    output_inertia_kg_m2: float = 0.2
    #: Torsional stiffness of the propeller and half shafts, referred to the gearbox
    #: output [N] (plant: DrivelineParams): the spring of the driveline shuffle, which
    #: IMSR's shuffle damper (:mod:`tcu.imsr.shuffle_damper`) sizes its gain on.
    driveshaft_stiffness_nm_per_rad: float = 1.21e4

    def aero_drag_n(self, speed_m_s: float) -> float:
        """Aerodynamic drag 0.5 C_D A_f rho V |V|, N.

        :param speed_m_s: vehicle speed.
        """
        return (0.5 * self.drag_coefficient * self.frontal_area_m2 * self.air_density_kg_m3
                * speed_m_s * abs(speed_m_s))


@dataclass(frozen=True, slots=True)
class PlantNominal:
    """All nominal plant knowledge of the TCU."""

    gearbox: GearboxNominal = field(default_factory=GearboxNominal)
    sleeve: SleeveNominal = field(default_factory=SleeveNominal)
    shift_motor: ShiftMotorNominal = field(default_factory=ShiftMotorNominal)
    engine: EngineNominal = field(default_factory=EngineNominal)
    electric_machine: ElectricMachineNominal = field(default_factory=ElectricMachineNominal)
    clutch: ClutchNominal = field(default_factory=ClutchNominal)
    vehicle: VehicleNominal = field(default_factory=VehicleNominal)


# --------------------------------------------------------------------------- sequencer
@dataclass(frozen=True, slots=True)
class SequencerParams:
    """Entry/exit thresholds and time-outs of the five phases [C].

    Time-outs are about three times the slowest phase the paper reports (Tables 3-6:
    unload 60-120 ms, pickup 58-115 ms, sync 46-178 ms, engage + recovery 170-370 ms)
    and long enough for the slowest strategy on the nominal bench; they exist to end a
    shift that cannot finish, not to shape one.
    """

    #: Unload done: |torque at the gearbox input| below this, Nm. 30 Nm through 4th gear
    #: is 84 Nm on the dog teeth: 180 N of flank friction (mu 0.15, r 0.07 m), a few %
    #: of the 3.3 kN the shift motor can push.
    unload_torque_tolerance_nm: float = 30.0
    #: Unload done, engine running: the clutch's kinetic capacity below this, Nm (the
    #: clutch ECU reports "open" only below 5 Nm, which the hydraulic lag reaches 40 ms
    #: later; 25 Nm cannot disturb a 600 Nm synchronization).
    clutch_open_capacity_nm: float = 25.0
    #: Neutral reached: out of gear and |sleeve| within this, mm (inside the +-1.0 mm
    #: neutral gate, where the finger can change rail).
    neutral_tolerance_mm: float = 0.8
    #: Synchronized: |input speed / i_target - output speed| (speed at the dog teeth)
    #: within this, rpm, over the whole hold window: half the 40 rpm engage limit, so
    #: the drift during the 10-20 ms until the teeth meet stays inside it.
    sync_tolerance_rpm: float = 20.0
    #: Hold window of the synchronization condition, ms: EMT_SENS2 (the shaft speeds)
    #: comes every 5 ms, so 6 ms always spans two fresh samples.
    sync_hold_ms: int = 6
    #: Engaged: the target gear meshed and |sleeve| at least this deep, mm (the teeth
    #: mesh at 3.5 mm; 7.0 mm is 7/8 of the 8 mm engaged position: full tooth overlap).
    engaged_depth_mm: float = 7.0
    #: Recovered: |input torque - target| within this fraction of the target (docs/design.md
    #: section 6: 5 %) or within the absolute floor, whichever is larger.
    recovery_torque_fraction: float = 0.05
    recovery_torque_floor_nm: float = 20.0
    #: Time-outs per phase, ms. The pickup's is the longest relative to its nominal
    #: 50-60 ms: after a tip-out in 1st or 2nd gear the sleeve slides out only near the
    #: zero crossings of the driveline shuffle (3.6 Hz), which took up to 290 ms.
    unload_timeout_ms: int = 400
    pickup_timeout_ms: int = 500
    sync_timeout_ms: int = 500
    engage_timeout_ms: int = 200
    recovery_timeout_ms: int = 1500
    #: A phase whose controller plans its duration (imsr's unload: the jerk bound's
    #: envelope, half a second for a 9 t truck at 1470 Nm in 4th) times out this long
    #: after the plan's end, ms, if that is later than the fixed time-out: the release
    #: after the envelope (40 ms, then the drag at the jerk rate) and the same reserve
    #: the fixed 400 ms leaves over a 25 t unload's envelope of 150-200 ms.
    planned_timeout_margin_ms: int = 200
    #: ... but never later than this, ms (a plan from a wrong mass estimate must not
    #: leave a stuck clutch undetected for long).
    planned_timeout_max_ms: int = 1000
    #: Safe state: at least this long in it, all feedback valid for this long, before
    #: the TCU leaves it, ms (20 cycles of the 5 ms messages, 10 of EEC1: a short
    #: outage does not toggle the state, an aborted shift is not retried at once).
    resume_after_ms: int = 100


@dataclass(frozen=True, slots=True)
class AdmissionParams:
    """Speed limits of shift admission [C] (checked at the target gear's input speed)."""

    #: Engine connected after the shift: at most rated speed [N] minus a margin for the
    #: speed the vehicle gains during the shift (0.5 s at 1 m/s^2 is 4 % at 45 km/h).
    engine_max_speed_rpm: float = 1850.0
    #: Engine connected after the shift: at least this (lugging): 800 rpm still gives
    #: 1700 Nm of full load [N] and 200 rpm above idle for the governor.
    engine_min_speed_rpm: float = 800.0
    #: EM after the shift: at most this, 100 rpm under its 3500 rpm fade-out [N].
    em_max_speed_rpm: float = 3400.0
    #: Shifts into 1st gear are launch shifts: no lugging check (the supervisor slips
    #: or opens the clutch below the engine's connect speed).
    launch_gear: int = 1


# --------------------------------------------------------------------------- supervisor
@dataclass(frozen=True, slots=True)
class SupervisorParams:
    """Torque split, clutch capacity and engine start outside shifts [C]."""

    #: Rate limit of the driver's demand, Nm/s: a 1000 Nm step is spread over 0.25 s
    #: (the shuffle period of 4th gear is 0.23 s), as a pedal filter of a heavy truck.
    demand_rate_nm_per_s: float = 4000.0
    #: Hybrid mode: share of a positive demand the EM delivers while the SOC allows.
    hybrid_em_share: float = 0.2
    #: Hybrid mode: no EM assist below this SOC, %; below the charge SOC the engine
    #: adds the charge torque and the EM generates it.
    assist_min_soc_pct: float = 30.0
    charge_below_soc_pct: float = 25.0
    charge_torque_nm: float = 150.0
    #: Locked clutch: static capacity = margin * |engine torque| + reserve, so that the
    #: clutch never slips in normal driving (reserve: the engine inertia torque J_e alpha
    #: of a shuffle oscillation, about 100 Nm) but can still be opened quickly.
    clutch_margin: float = 1.3
    clutch_reserve_nm: float = 200.0
    #: The engine may be connected (clutch locked) from this input speed up and must be
    #: disconnected below the lower one, rpm (idle 600 rpm [N] plus governor margin).
    engine_connect_speed_rpm: float = 700.0
    engine_disconnect_speed_rpm: float = 650.0
    #: Engine start through the clutch (EV to hybrid): the clutch cranks the engine with
    #: this kinetic capacity, Nm (1.52 kg m^2 to 1200 rpm in about 0.4 s against 100 Nm of
    #: drag), reached by a ramp of this length, ms.
    start_clutch_capacity_nm: float = 450.0
    start_clutch_ramp_ms: int = 40
    #: Once fired, the engine helps itself up with this torque until the slip is small,
    #: Nm (a torque feed-forward, not a speed control).
    start_engine_torque_nm: float = 400.0
    #: Start done: |engine speed - input speed| below this, rpm; then the clutch is
    #: locked by a ramp to the lock capacity of this length, ms.
    start_lock_slip_rpm: float = 60.0
    start_lock_ramp_ms: int = 30
    #: A start that does not finish in this time is abandoned (clutch opened), ms.
    start_timeout_ms: int = 2000


# --------------------------------------------------------------------------- strategies
@dataclass(frozen=True, slots=True)
class UnloadCalibration:
    """Torque unload (phase 1), shared by ``none`` and ``pid`` [C]."""

    #: Engine and EM torque ramp from their values at t0 to zero, ms, by source gear
    #: 1..8 (from neutral: the last value). 50 ms from 3rd up: the paper's unload phases
    #: are 60-120 ms, and the engine adds 20 ms of delay and a 20 ms lag. Longer in 1st
    #: and 2nd: there a tip-out releases the wound-up driveshaft (1500 Nm in 1st is
    #: 11.5 kNm at the gearbox output, 5 kJ in the spring) and the dog teeth carry the
    #: shuffle that follows; a 150 ms ramp in 1st leaves 4.6 instead of 7.1 kNm of it
    #: (measured in process), which flank friction lets the sleeve slide through.
    torque_ramp_ms: tuple[int, ...] = (150, 100, 50, 50, 50, 50, 50, 50)
    #: The clutch pressure ramp follows the engine torque ramp: static capacity
    #: ``margin * |engine request (t - delay)| + reserve`` (the reserve ramps out with
    #: the torque), a smaller margin than in
    #: driving (the torque only falls now). The delay stands for part of the engine's
    #: nominal response (20 ms transport delay, 20 ms lag down): with the whole 40 ms the
    #: clutch would stay locked to the end but open 40 ms later; with 20 ms the engine
    #: flares by some 10 rpm while the clutch slips out.
    clutch_margin: float = 1.1
    clutch_delay_ms: int = 20

    def ramp_ms(self, source_gear: int) -> int:
        """Torque ramp length of a shift from a gear (0: neutral), ms.

        :param source_gear: gear before the shift, 0..8.
        """
        if 1 <= source_gear <= len(self.torque_ramp_ms):
            return self.torque_ramp_ms[source_gear - 1]
        return self.torque_ramp_ms[-1]


@dataclass(frozen=True, slots=True)
class PickupCalibration:
    """Open-loop pickup profile of ``none`` (phase 2) [C].

    Two fixed voltages towards neutral with position thresholds on the motor angle: the
    breakaway voltage until the sleeve is out of mesh (past the disengage position
    with a margin), the travel voltage from there until the cut-off distance from
    neutral, then 0 V with the bridge enabled (the shorted winding brakes the motor
    within its 4 ms mechanical time constant) and the neutral detent centres the sleeve.

    Breakaway: after a tip-out in a low gear the driveshaft unwinds and the dog teeth
    carry a decaying oscillation (1st gear, 1500 Nm: +-7 kNm at 3.6 Hz); flank friction
    (0.15 |T| / 0.07 m) holds the sleeve except near the torque's zero crossings. 20 V
    (2.7 kN of stall force) opens a window of |T| < 1.3 kNm, wide enough to slide the
    teeth out in one or two crossings; 12 V (1.6 kN) needed more than the 300 ms
    time-out. Travel: 12 V moves at about 130 rad/s; the coast after the cut-off is
    omega tau_m = 0.5 rad = 0.4 mm.
    """

    breakaway_voltage_v: float = 20.0
    out_of_mesh_mm: float = 2.5
    voltage_v: float = 12.0
    cutoff_mm: float = 0.5


@dataclass(frozen=True, slots=True)
class EngageCalibration:
    """Open-loop engage profile of ``none`` (phase 4) [C].

    A fixed voltage towards the target gear until the sleeve is this deep, then 0 V
    with the bridge enabled; the in-gear detent pulls it into its notch at 8 mm.
    """

    voltage_v: float = 16.0
    cutoff_mm: float = 7.4


@dataclass(frozen=True, slots=True)
class SyncCalibration:
    """Feed-forward synchronization pulse of ``none`` (phase 3) [C].

    The EM gives a torque pulse of this size for ``J_in |delta omega| / T`` (nominal
    input inertia), then only the nominal drag compensation; if the speed is still out
    of tolerance after the settle time, the pulse is fired again for the remaining
    error. 300 Nm is half the EM's peak: a 4->5 step (45 rad/s) takes 63 ms.
    """

    pulse_torque_nm: float = 300.0
    settle_ms: int = 15
    #: Smallest pulse worth firing, ms (below it the drag compensation finishes it).
    min_pulse_ms: int = 2


@dataclass(frozen=True, slots=True)
class RecoveryCalibration:
    """Torque recovery (phase 5), shared by ``none`` and ``pid`` [C].

    A time schedule from t3e, as calibrated on the bench without engine speed control:
    the clutch capacity ramps to its lock capacity and drags the engine to the new input
    speed; the engine torque ramp starts when the clutch locks or after a fixed delay,
    whichever comes first (in a downshift the engine's own torque helps it up).
    """

    #: EM torque ramp from its value at t3e to its target, ms.
    em_ramp_ms: int = 100
    #: Clutch capacity ramp from zero to the lock capacity, ms (engine running).
    clutch_ramp_ms: int = 120
    #: The engine torque ramp starts at the latest this long after t3e, ms.
    engine_delay_ms: int = 100
    #: Engine torque ramp from zero to its target, ms.
    engine_ramp_ms: int = 100


@dataclass(frozen=True, slots=True)
class PidGains:
    """Gains of one PID loop with its output limits."""

    kp: float
    ki: float
    kd: float
    #: Time constant of the first-order filter on the derivative, s.
    derivative_filter_s: float


@dataclass(frozen=True, slots=True)
class PidCalibration:
    """The ``pid`` strategy's loops [T] and their fixed structure [C]."""

    #: Shift motor angle loop, V/rad, V/(rad s), V s/rad [T].
    position: PidGains = PidGains(kp=30.0, ki=12.5, kd=5.46e-05, derivative_filter_s=0.002)
    #: Reference of the position loop: the target angle through a rate limit, rad/s
    #: [C] (200 rad/s: 70 % of the no-load speed at 24 V, so the loop keeps authority).
    position_reference_rate_rad_s: float = 200.0
    #: EM speed loop on the input shaft, Nm/(rad/s), Nm/rad, Nm s/rad [T].
    speed: PidGains = PidGains(kp=69.7, ki=65.2, kd=0.0878, derivative_filter_s=0.005)


@dataclass(frozen=True, slots=True)
class SafeStateParams:
    """Return to neutral in the safe state [C]: a slow P-D position loop on the motor
    angle, independent of the strategy (it must work when the strategy is the cause)."""

    kp_v_per_rad: float = 2.0
    kd_v_s_per_rad: float = 0.01
    max_voltage_v: float = 8.0


@dataclass(frozen=True, slots=True)
class TcuParams:
    """Everything the TCU core is parameterized with."""

    plant: PlantNominal = field(default_factory=PlantNominal)
    sequencer: SequencerParams = field(default_factory=SequencerParams)
    admission: AdmissionParams = field(default_factory=AdmissionParams)
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    unload: UnloadCalibration = field(default_factory=UnloadCalibration)
    pickup: PickupCalibration = field(default_factory=PickupCalibration)
    sync: SyncCalibration = field(default_factory=SyncCalibration)
    engage: EngageCalibration = field(default_factory=EngageCalibration)
    recovery: RecoveryCalibration = field(default_factory=RecoveryCalibration)
    pid: PidCalibration = field(default_factory=PidCalibration)
    safe_state: SafeStateParams = field(default_factory=SafeStateParams)
