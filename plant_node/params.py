"""Parameters of the plant emulator, as frozen dataclasses with units in their names.

Every value is traced either to Table 2 of the reference paper ("An Integrated Control
Approach for Shifting Process of Single-Axis Parallel Hybrid Electric Vehicle with a
Multi-Speed AMT Gearbox", MDPI 2023; ``[T2]`` below) or to a written assumption
(``[A]``: the source or the reasoning is given next to the value). Values of Table 2
that we changed are marked ``[T2*]`` and explained in :class:`ShiftActuatorParams`
(and in ``docs/model.md``).

The actuator consistency question (docs/design.md section 5)
-------------------------------------------------------
With Table 2 as printed (R_m = 0.33 ohm, L_m = 0.022 H, K_emf = 0.04 V s/rad,
K_m = 0.02 Nm/A, J_m = 0.002 kg m^2, b_m = 0.0054 Nm s/rad, h = 5 mm) and a 24 V
supply, eq. 7 from rest against a 300 N shift resistance reaches 10 rad after
271-288 ms (mu_nut = 0 ... 0.3; 276 ms with our mu_nut = 0.1, m_s = 3 kg), and the
fastest possible stop-to-stop move of 10 rad (+24 V, then -24 V braking) takes
335 ms. The paper's pickup phase, which moves the motor by about 10 rad
(simulation condition 3 uses a 10 rad pickup reference; 10 rad is 8 mm of sleeve
travel through the 5 mm lead), takes 58-115 ms (Tables 3-6). The reason is three
values that cannot belong to one 24 V motor:

* the electrical time constant L_m / R_m = 0.022 / 0.33 = 67 ms (24 V motors of
  0.3 ohm have 0.05-0.3 ms): the current needs about 0.2 s to build up;
* the mechanical time constant J_m R_m / (K_m K_emf) = 0.002 * 0.33 / 0.0008 = 0.83 s
  (such motors: 3-20 ms), because J_m = 0.002 kg m^2 is the rotor inertia of a
  5 kW class machine, 100 times that of a motor with this resistance and torque
  constant (order 1e-5 kg m^2);
* K_m = 0.02 Nm/A differs from K_emf = 0.04 V s/rad, while in SI units the torque
  constant of a DC motor equals its back-emf constant (power balance
  K_m i omega = K_emf omega i). With K_m < K_emf the model is not even
  energy-consistent: back-driven, it would return more electrical power than the
  mechanical power it absorbs.

No single change of one value reaches the reported times (best single change,
J_m / 100: 136 ms stop to stop). The smallest set that does, found by trying the
unit and decimal slips of each value (``docs/model.md`` has the table), is:

* L_m = 0.022 mH instead of 0.022 H (unit slip H -> mH): tau_e = 67 us;
* J_m = 2e-5 kg m^2 instead of 0.002 kg m^2 (slip of two decimal places, 0.2 kg cm^2):
  tau_m = J R / (K_m K_emf) = 4.1 ms;
* K_m = K_emf = 0.04 Nm/A (the SI identity; 0.04 rather than 0.02 because with 0.02
  the fastest move still takes 60 ms, so the paper's 58-66 ms pickups would be
  impossible).

With these, the stop-to-stop 10 rad move against 300 N takes 42 ms, the
no-load speed is K_m U / (R_m b_m + K_m K_emf) = 0.96 / 0.003382 = 284 rad/s and
the stall torque K_m U / R_m = 2.9 Nm; a closed-loop pickup of 60-70 ms and an
open-loop one of about 100 ms are then what the model gives, as in Tables 3-6.
R_m, K_emf, b_m and h keep their Table 2 values (b_m's printed unit "Nm/rad" is
read as Nm s/rad, the unit of a viscous coefficient).

The other Table 2 values are consistent with the paper's results and are kept:
the clutch gives 2/3 (R1^3 - R2^3) / (R1^2 - R2^2) z mu_k = 0.03137 Nm per N, so
2300 Nm of engine torque need about 60-75 kN of normal force (we allow 90 kN);
starting the engine through the clutch dissipates about 1/2 J_e omega^2 =
0.5 * 1.52 * 120^2 = 11 kJ, the order of the 8.5-9.9 kJ friction work of
Tables 4-5; a 25 t truck in 4th gear with 1000-2000 Nm at the gearbox input
accelerates at 0.6-1.2 m/s^2, so removing that torque in 60-120 ms gives the
reported 8-20 m/s^3 of jerk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

#: Standard gravity used by the paper [T2] (g = 9.8 m/s^2).
GRAVITY_M_S2 = 9.8


@dataclass(frozen=True, slots=True)
class EngineParams:
    """Diesel engine and its ECU (eq. 1 plus the effects the paper leaves out)."""

    #: J_e [T2].
    inertia_kg_m2: float = 1.52
    #: Full-load (brake) torque curve up to rated speed, speeds in rpm [A]: a 13 l, 460 hp
    #: class engine of a 40 t truck (docs/design.md section 5: about 2300 Nm from 1000 to
    #: 1400 rpm), 349 kW at 1800 rpm, 338 kW at the rated 1900 rpm.
    full_load_speed_rpm: tuple[float, ...] = (
        500.0, 600.0, 800.0, 1000.0, 1400.0, 1600.0, 1800.0, 1900.0,
    )
    full_load_torque_nm: tuple[float, ...] = (
        800.0, 1100.0, 1700.0, 2300.0, 2300.0, 2100.0, 1850.0, 1700.0,
    )
    #: High idle [A]: above rated speed the governor droops the fuel linearly to zero at
    #: this speed (overspeed limit); beyond it there is no fuel and only drag acts.
    high_idle_speed_rpm: float = 2100.0
    #: Motoring (drag) torque magnitude -(a + b n) [A]: about 110 Nm at idle, 180 Nm at
    #: 1500 rpm, 230 Nm at 2100 rpm, the usual range of a 13 l diesel without exhaust brake.
    drag_torque_base_nm: float = 60.0
    drag_torque_per_rpm_nm: float = 0.08
    #: Below this speed the drag fades to zero (tanh regularization) [A]: no static
    #: friction model; 1 rad/s keeps the creep of a stopped engine under 1 rpm.
    drag_regularization_rad_s: float = 1.0
    #: Idle speed held by the idle governor when running [A].
    idle_speed_rpm: float = 600.0
    #: Combustion starts when cranked above this speed with fuel enabled [A]
    #: (starting through the clutch, docs/design.md section 6).
    firing_speed_rpm: float = 400.0
    #: The engine stalls below this speed [A].
    stall_speed_rpm: float = 250.0
    #: Transport delay from torque decision to combustion [A]: ECU task (about 10 ms)
    #: plus half an injection interval (6 cylinders at 1200 rpm: 17 ms).
    torque_delay_s: float = 0.02
    #: First-order lag of the fuel torque, rising and falling [A] (faster down than up:
    #: fuel cut is immediate, rising torque waits for the smoke limiter).
    torque_lag_up_s: float = 0.06
    torque_lag_down_s: float = 0.02
    #: Turbocharger: torque available without boost, as a fraction of full load, and the
    #: boost lag [A]. docs/design.md section 5: a heavy diesel builds full-load torque with a
    #: lag of roughly 0.25-0.6 s.
    unboosted_torque_fraction: float = 0.5
    boost_lag_s: float = 0.4
    #: Speed governor of the ECU (TSC1 speed mode and idle governor), PI [A]: crossover
    #: about Kp / J_e = 10 rad/s, 50 deg of phase margin with the delay and the lag.
    governor_kp_nm_per_rad_s: float = 15.0
    governor_ki_nm_per_rad: float = 30.0


@dataclass(frozen=True, slots=True)
class ClutchParams:
    """Wet multi-plate clutch between engine and EM (eq. 3 and 4)."""

    #: R1, R2: radii of the friction surface [T2] (the formula is symmetric in R1, R2).
    outer_radius_m: float = 0.071
    inner_radius_m: float = 0.035
    #: z: number of friction surfaces [T2].
    friction_surfaces: int = 6
    #: mu_k [T2].
    kinetic_friction_coefficient: float = 0.095
    #: mu_0 [A]: paper-based wet friction materials show mu_static / mu_kinetic of about
    #: 1.1-1.3; we take 1.2 (0.114).
    static_friction_coefficient: float = 0.114
    #: Largest normal force of the actuator [A]: static capacity 0.0376 Nm/N * 90 kN =
    #: 3390 Nm, 1.47 times the 2300 Nm engine peak.
    max_normal_force_n: float = 90_000.0
    #: Hydraulic dead time and first-order lag of the normal force [A] (proportional
    #: valve and piston: 5-20 ms dead time, 20-50 ms lag are usual).
    dead_time_s: float = 0.008
    force_lag_s: float = 0.025
    #: Viscous drag of the open clutch [A]: 3 Nm at 100 rad/s of slip.
    drag_nm_per_rad_s: float = 0.03

    @property
    def torque_per_newton_kinetic(self) -> float:
        """Kinetic torque capacity per newton of normal force (eq. 3), Nm/N."""
        r1, r2 = self.outer_radius_m, self.inner_radius_m
        effective_radius_m = 2.0 / 3.0 * (r1**3 - r2**3) / (r1**2 - r2**2)
        return effective_radius_m * self.friction_surfaces * self.kinetic_friction_coefficient

    @property
    def torque_per_newton_static(self) -> float:
        """Static (breakaway) torque capacity per newton of normal force (eq. 4), Nm/N."""
        return (
            self.torque_per_newton_kinetic
            * self.static_friction_coefficient
            / self.kinetic_friction_coefficient
        )


@dataclass(frozen=True, slots=True)
class ElectricMachineParams:
    """Electric machine on the gearbox input shaft and its inverter (eq. 2)."""

    #: J_EM [T2].
    inertia_kg_m2: float = 0.047
    #: Peak torque and power [A]: a P2 machine of a heavy hybrid truck, sized so that it
    #: can synchronize the neutral input shaft (J_EM + J_AMT = 0.417 kg m^2) over a
    #: 4->5 step (about 45 rad/s) in 31 ms at full torque, inside the paper's 46-60 ms
    #: sync phases, and launch 25 t in 1st gear at about 1 m/s^2 in EV mode.
    peak_torque_nm: float = 600.0
    peak_power_w: float = 120_000.0
    #: Torque falls linearly to zero between these speeds [A].
    max_speed_rpm: float = 3500.0
    cutoff_speed_rpm: float = 3700.0
    #: Current-loop torque lag [A] (docs/design.md section 5: a few ms).
    torque_lag_s: float = 0.003
    #: Inverter speed controller (speed mode), PI [A]: crossover about
    #: Kp / (J_EM + J_AMT) = 96 rad/s in neutral, 68 deg phase margin with the lag.
    speed_kp_nm_per_rad_s: float = 40.0
    speed_ki_nm_per_rad: float = 400.0
    #: Loss model P_loss = copper * T^2 + proportional * |T omega| [A]: 95-96 % at
    #: 600 Nm, 1500 rpm.
    copper_loss_w_per_nm2: float = 0.004
    proportional_loss: float = 0.03


@dataclass(frozen=True, slots=True)
class GearboxParams:
    """8-speed clutch-less AMT (eq. 5) with its input-shaft drag."""

    #: i_AMT of gears 1..8 [A]: docs/design.md plan, geometric from 7.5 to 0.75.
    ratios: tuple[float, ...] = tuple(7.5 * 0.1 ** (k / 7.0) for k in range(8))
    #: J_AMT: input side of the gearbox (input shaft, countershaft, loose gears,
    #: referred to the input shaft) [T2].
    input_inertia_kg_m2: float = 0.37
    #: Output (main) shaft, output flange and the gearbox half of the propeller shaft
    #: [A]: a 60 mm main shaft with sleeves and flange, order 0.1-0.3 kg m^2.
    output_inertia_kg_m2: float = 0.2
    #: Input-shaft drag T = a tanh(omega / eps) + b omega [A]: bearings and churning,
    #: about 9 Nm (1.4 kW) at 1500 rpm.
    drag_torque_base_nm: float = 4.0
    drag_nm_per_rad_s: float = 0.03
    drag_regularization_rad_s: float = 1.0
    #: Gears per rail [A]: rail r carries gear 2r - 1 on the negative side of its neutral
    #: and gear 2r on the positive side (1/2, 3/4, 5/6, 7/8: the usual four-rail layout).
    rails: int = 4

    def ratio(self, gear: int) -> float:
        """Ratio i_AMT of a gear.

        :param gear: gear number 1..8.
        :raises ValueError: if the gear does not exist.
        """
        if not 1 <= gear <= len(self.ratios):
            raise ValueError(f"gear {gear} does not exist (1..{len(self.ratios)})")
        return self.ratios[gear - 1]

    @staticmethod
    def rail_of(gear: int) -> int:
        """Rail that carries a gear (1..4)."""
        return (gear + 1) // 2

    @staticmethod
    def side_of(gear: int) -> int:
        """Side of the rail's neutral where a gear is engaged: -1 (odd gears) or +1."""
        return -1 if gear % 2 else 1

    @staticmethod
    def gear_at(rail: int, side: float) -> int:
        """Gear engaged on a rail when its sleeve is on a side of neutral.

        :param rail: rail number 1..4.
        :param side: sleeve position or its sign (negative: odd gear).
        """
        return 2 * rail - 1 if side < 0.0 else 2 * rail


@dataclass(frozen=True, slots=True)
class DogClutchParams:
    """Sleeve with dog teeth, one per rail, and the selector gate.

    Positions are distances of the sleeve from the rail's neutral, the same on both
    sides. Travel from engaged to neutral is 8 mm = 10.05 rad of shift motor through the
    5 mm lead, the 10 rad of the paper's pickup reference (simulation condition 3).
    """

    #: Nominal engaged position (centre of the in-gear detent notch) [A].
    engaged_position_mm: float = 8.0
    #: Mechanical end stop of the sleeve against the gear [A].
    end_stop_mm: float = 8.5
    #: Engage position: the tooth tips (chamfers passed); moving in, the sleeve meshes
    #: here or butts [A].
    engage_position_mm: float = 3.5
    #: Disengage position: moving out, the teeth lose overlap here (out of gear) [A].
    disengage_position_mm: float = 3.0
    #: Half width of the neutral gate: a rail can be selected only within it [A].
    neutral_gate_mm: float = 1.0
    #: Time to move the shift finger to another rail [A] (a select stroke of an X-Y
    #: actuator, done during the speed synchronization).
    select_time_s: float = 0.03
    #: Largest relative speed of loose gear and sleeve at which the teeth can enter [A]:
    #: synchronizer-less dog clutches engage up to a few tens of rpm (80 rpm at the
    #: input shaft in 5th gear).
    engage_speed_limit_rpm: float = 40.0
    #: Backlash on each side of the centred teeth, relative angle gear/sleeve [A]:
    #: generous (4 deg total) as synchronizer-less dogs need.
    backlash_rad: float = math.radians(2.0)
    #: Torsional stiffness and damping of the engaged teeth, referred to the output shaft
    #: [A]: the 60 mm x 0.3 m main shaft, G J / L = 80e9 * 1.27e-6 / 0.3 = 3.4e5 Nm/rad,
    #: in series with the stiffer tooth contact; damping ratio about 0.05.
    contact_stiffness_nm_per_rad: float = 3.0e5
    contact_damping_nm_s_per_rad: float = 35.0
    #: Tooth flank friction that resists sliding the sleeve under torque,
    #: F = mu |T| / r [A] (includes the back-taper holding effect; the reason torque
    #: must be unloaded before pickup).
    tooth_friction_coefficient: float = 0.15
    tooth_radius_m: float = 0.07
    #: Spline drag of the sleeve sliding in mesh, part of the engagement resistance [A].
    sliding_resistance_n: float = 40.0
    #: Number of dog teeth and depth of the tip chamfer: while butting with a speed
    #: difference the tips push the sleeve back once per tooth (ratcheting) [A].
    teeth: int = 24
    ratchet_depth_mm: float = 0.4
    #: Axial contact of sleeve on tooth tips, end stops and gate walls [A]: stiff enough
    #: that a 250 rad/s motor stops within 0.3 mm; damping ratio about 0.3 with the
    #: 31 kg axial equivalent of the motor inertia.
    axial_stiffness_n_per_m: float = 2.0e7
    axial_damping_n_s_per_m: float = 1.5e4


@dataclass(frozen=True, slots=True)
class ShiftActuatorParams:
    """Electric shift actuator: DC motor, nut screw, fork and sleeve (eq. 7-10, A18-A23).

    Table 2 values except the three deviations explained in the module docstring
    (inductance, torque constant, rotor inertia).
    """

    #: R_m [T2].
    resistance_ohm: float = 0.33
    #: L_m [T2*]: printed 0.022 H; read as 0.022 mH (unit slip), tau_e = 67 us.
    inductance_h: float = 2.2e-5
    #: K_emf [T2].
    emf_constant_v_s_per_rad: float = 0.04
    #: K_m [T2*]: printed 0.02 Nm/A; set equal to K_emf as SI units require.
    torque_constant_nm_per_a: float = 0.04
    #: J_m [T2*]: printed 0.002 kg m^2; read as 2e-5 kg m^2 (0.2 kg cm^2).
    rotor_inertia_kg_m2: float = 2.0e-5
    #: b_m [T2] (printed unit Nm/rad read as Nm s/rad).
    viscous_nm_s_per_rad: float = 0.0054
    #: h: lead of the nut screw [T2].
    lead_m: float = 0.005
    #: mu_nut of eq. 10 [A]: a ball screw, efficiency about 0.9.
    nut_resistance_coefficient: float = 0.1
    #: m_s of eq. A19: sleeve, fork and shift rail [A] (heavy-truck parts, 1.5 + 0.5 + 1 kg).
    sleeve_mass_kg: float = 3.0
    #: Supply of the H-bridge [A] (docs/design.md section 5: 24 V truck network).
    supply_voltage_v: float = 24.0

    @classmethod
    def table2_as_printed(cls) -> ShiftActuatorParams:
        """The actuator of Table 2 exactly as printed (for the consistency check)."""
        return cls(
            inductance_h=0.022, torque_constant_nm_per_a=0.02, rotor_inertia_kg_m2=0.002
        )

    def scaled(self, factor: float) -> ShiftActuatorParams:
        """Motor parameters scaled by ``factor`` (simulation condition 3: 0.9 = -10 %).

        Scales R_m, L_m, K_emf, K_m, J_m and b_m, the "parameters of the shifting motor
        mechanism"; the screw lead, nut coefficient and sleeve mass are geometry and
        stay.

        :param factor: scale factor, > 0.
        :raises ValueError: if the factor is not positive.
        """
        if not factor > 0.0:
            raise ValueError(f"actuator scale must be > 0, got {factor}")
        return replace(
            self,
            resistance_ohm=self.resistance_ohm * factor,
            inductance_h=self.inductance_h * factor,
            emf_constant_v_s_per_rad=self.emf_constant_v_s_per_rad * factor,
            torque_constant_nm_per_a=self.torque_constant_nm_per_a * factor,
            rotor_inertia_kg_m2=self.rotor_inertia_kg_m2 * factor,
            viscous_nm_s_per_rad=self.viscous_nm_s_per_rad * factor,
        )

    @property
    def effective_inertia_kg_m2(self) -> float:
        """Motor inertia plus the sleeve mass seen through the screw (eq. A19, A20)."""
        return self.rotor_inertia_kg_m2 + self.sleeve_mass_kg * self.lead_m**2 / (
            4.0 * math.pi**2 * (1.0 - self.nut_resistance_coefficient)
        )

    @property
    def torque_per_newton_m(self) -> float:
        """Motor load torque per newton of shift resistance, h / (2 pi (1 - mu_nut)) (A19)."""
        return self.lead_m / (2.0 * math.pi * (1.0 - self.nut_resistance_coefficient))

    @property
    def no_load_speed_rad_s(self) -> float:
        """Steady speed of eq. 7 at full supply and zero load, K_m U / (R b + K_m K_emf)."""
        return (
            self.torque_constant_nm_per_a
            * self.supply_voltage_v
            / (
                self.resistance_ohm * self.viscous_nm_s_per_rad
                + self.torque_constant_nm_per_a * self.emf_constant_v_s_per_rad
            )
        )


@dataclass(frozen=True, slots=True)
class ShiftResistanceParams:
    """Shift resistance force F_f on the sleeve (eq. A19) other than the dog teeth."""

    #: Coulomb friction of fork and rail in their bushings [A].
    friction_n: float = 60.0
    #: Detent (spring-loaded ball in notches at neutral and at both engaged positions):
    #: peak force and half width of a notch [A]; the force is
    #: -F_peak sin(pi d / w) within |d| < w of a notch centre.
    detent_peak_force_n: float = 150.0
    detent_half_width_mm: float = 2.0


@dataclass(frozen=True, slots=True)
class DrivelineParams:
    """Compliance between gearbox output and wheels, and the final drive."""

    #: i_fd [T2].
    final_drive_ratio: float = 2.87
    #: Torsional stiffness of propeller shaft and half shafts, referred to the gearbox
    #: output [A]: propeller tube 100 x 4 mm, 1.5 m: G J / L = 1.49e5 Nm/rad; two 50 mm
    #: half shafts of 0.9 m: 1.09e5 Nm/rad at the wheels = 1.32e4 at the pinion
    #: (/ i_fd^2); in series 1.21e4 Nm/rad. Shuffle mode 4.4 Hz in 4th gear, clutch locked.
    driveshaft_stiffness_nm_per_rad: float = 1.21e4
    #: Damping [A]: damping ratio about 0.1 of the 4th-gear shuffle mode
    #: (2 * 0.1 * sqrt(1.21e4 * 15.3) = 86), tyres included.
    driveshaft_damping_nm_s_per_rad: float = 80.0


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Vehicle and road load (eq. 6), emulated on the bench by the load motor."""

    #: m [T2]; the scenario can set another mass.
    mass_kg: float = 25_000.0
    #: f, C_D, A_f, rho, R_w [T2].
    rolling_resistance: float = 0.004
    drag_coefficient: float = 0.5
    frontal_area_m2: float = 6.5
    air_density_kg_m3: float = 1.2258
    wheel_radius_m: float = 0.528
    #: All wheels, tyres, brake drums and axle shafts [A]: 10 wheels of 315/80 R22.5 at
    #: about 16 kg m^2 each (tyre 60 kg at 0.45 m, rim 30 kg at 0.25 m, drum).
    wheel_inertia_kg_m2: float = 160.0
    #: Rolling resistance fades to zero below this speed (tanh) [A], so that a stopped
    #: vehicle is not pushed backwards.
    rolling_regularization_m_s: float = 0.1


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """High-voltage battery (SOC, voltage, power limits) [A]: a 650 V, 40 kWh pack."""

    capacity_ah: float = 60.0
    #: Open-circuit voltage, linear in SOC between these values.
    open_circuit_voltage_empty_v: float = 600.0
    open_circuit_voltage_full_v: float = 700.0
    internal_resistance_ohm: float = 0.12
    min_voltage_v: float = 520.0
    max_voltage_v: float = 760.0
    max_discharge_power_w: float = 150_000.0
    max_charge_power_w: float = 120_000.0
    #: Power limits fall linearly to zero over these SOC bands.
    soc_discharge_derate_start: float = 0.15
    soc_min: float = 0.05
    soc_charge_derate_start: float = 0.90
    soc_max: float = 0.98


@dataclass(frozen=True, slots=True)
class IntegrationParams:
    """Numerical settings of the plant's fixed-step integrator."""

    #: Internal fixed substep [A]: 0.2 ms, 5 per 1 ms tick. Halving it changes the maximum
    #: jerk and the friction work of the reference 4->5 shift by well under 1 %
    #: (tests/unit/plant/test_plant_shift_4_5.py, docs/model.md).
    substep_s: float = 2.0e-4


@dataclass(frozen=True, slots=True)
class PlantParams:
    """All parameters of the plant."""

    engine: EngineParams = field(default_factory=EngineParams)
    clutch: ClutchParams = field(default_factory=ClutchParams)
    electric_machine: ElectricMachineParams = field(default_factory=ElectricMachineParams)
    gearbox: GearboxParams = field(default_factory=GearboxParams)
    dog_clutch: DogClutchParams = field(default_factory=DogClutchParams)
    shift_actuator: ShiftActuatorParams = field(default_factory=ShiftActuatorParams)
    shift_resistance: ShiftResistanceParams = field(default_factory=ShiftResistanceParams)
    driveline: DrivelineParams = field(default_factory=DrivelineParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    integration: IntegrationParams = field(default_factory=IntegrationParams)
