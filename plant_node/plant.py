"""The assembled plant: engine, clutch, EM, AMT with shift actuator, driveline, vehicle.

Layout (Fig. 2, 3): engine -- wet clutch -- EM on the gearbox input shaft -- AMT (a dog
clutch per rail) -- output shaft -- driveline spring-damper -- final drive -- wheels and
vehicle (the load motor's emulation), plus the shift actuator that moves the sleeve of
the selected rail, and the battery that feeds the EM.

Time is passed in: :meth:`Plant.advance` integrates one tick (1 ms on the bench) with
the commands held, in fixed substeps (:class:`plant_node.params.IntegrationParams`).
Per tick, the ECUs and slow actuators (engine torque build-up, inverter, clutch
hydraulics, battery, rail selection, noise sample) are advanced once with exact
first-order solutions; the mean of each torque over the tick is applied in the
substeps. Per substep, the mechanics are advanced with a semi-implicit (symplectic)
Euler step: forces from the present positions and speeds, new speeds, then new
positions from the new speeds; the locked clutch is a constraint (Karnopp), the shift
motor current is integrated exactly and its Coulomb resistances as an implicit
stick-slip. The cores read no clock and do no I/O.

The plant also keeps an energy ledger (:meth:`Plant.energy`): work put in by the engine
(fuel torque), the EM shaft and the shift motor supply; energy stored as kinetic,
elastic and potential energy; and what the clutch, drags, dampers, road load and
actuator dissipate.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

from dbc.enums import ClutchMode, ClutchState, EmMode, EngineOverrideMode
from plant_node.battery import Battery
from plant_node.clutch import (
    OPEN_CAPACITY_NM,
    ClutchActuator,
    locked_clutch_torque_nm,
    slipping_clutch_torque_nm,
)
from plant_node.config import PlantConfig
from plant_node.driveline import (
    aerodynamic_drag_force_n,
    driveshaft_torque_nm,
    equivalent_mass_kg,
    grade_force_n,
    load_torque_nm,
    road_load_force_n,
    rolling_resistance_force_n,
)
from plant_node.electric_machine import ElectricMachine
from plant_node.engine import Engine, drag_torque_nm
from plant_node.gearbox import (
    GearboxParams,
    GearState,
    axial_contact_force_n,
    can_engage,
    dog_contact_energy_j,
    dog_contact_torque_nm,
    input_drag_torque_nm,
    ratchet_block_position_m,
)
from plant_node.params import GRAVITY_M_S2, PlantParams
from plant_node.shift_actuator import ShiftMotor, detent_force_n

RPM_PER_RAD_S = 30.0 / math.pi
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class PlantCommands:
    """Everything the ECUs and the load motor are commanded with, held over a tick.

    Defaults are the safe state: no engine override, EM off, clutch open, shift motor
    disabled, the rail kept. The load motor's settings (LMC_CMD: mass, grade, extra load
    torque) are not commands of every tick but state: :meth:`Plant.set_load`.
    """

    #: TSC1 override mode and requests.
    engine_override_mode: EngineOverrideMode = EngineOverrideMode.NO_OVERRIDE
    engine_torque_request_nm: float = 0.0
    engine_speed_request_rpm: float = 0.0
    #: Driver's demand brake torque (accelerator pedal); used with override
    #: NO_OVERRIDE and SPEED_TORQUE_LIMIT_CONTROL.
    driver_demand_torque_nm: float = 0.0
    #: Ignition/fuel enable: the engine runs once cranked above its firing speed.
    engine_fuel_enable: bool = True
    #: MG1_CMD: inverter mode and requests.
    em_mode: EmMode = EmMode.OFF
    em_torque_request_nm: float = 0.0
    em_speed_request_rpm: float = 0.0
    #: CLU_CMD: normal force, or kinetic torque capacity, request (the default, 0 N of
    #: force, is the open clutch).
    clutch_mode: ClutchMode = ClutchMode.FORCE_CONTROL
    clutch_force_request_n: float = 0.0
    clutch_capacity_request_nm: float = 0.0
    #: SAC_CMD: shift motor voltage (clipped to the 24 V supply), bridge enable, and
    #: selected rail 1..4 (0: keep the present rail).
    shift_motor_voltage_v: float = 0.0
    shift_actuator_enable: bool = False
    shift_rail: int = 0


@dataclass(frozen=True, slots=True)
class PlantMeasurements:
    """What the plant's sensors and ECUs report at the end of a tick."""

    time_s: float
    # Engine (EEC1)
    engine_speed_rpm: float
    engine_torque_nm: float  # net brake torque at the crankshaft, mean over the tick
    engine_friction_torque_nm: float  # drag (friction and pumping), >= 0
    engine_driver_demand_torque_nm: float
    engine_running: bool
    # EM inverter (MG1_STAT)
    em_speed_rpm: float
    em_torque_nm: float
    em_max_torque_nm: float
    em_min_torque_nm: float
    em_dc_voltage_v: float
    em_dc_current_a: float
    # Clutch (CLU_STAT)
    clutch_normal_force_n: float
    clutch_torque_capacity_nm: float  # kinetic, eq. 3
    clutch_static_capacity_nm: float  # eq. 4
    clutch_torque_nm: float  # transmitted to the EM side, mean over the tick
    clutch_state: ClutchState
    clutch_slip_speed_rpm: float  # engine minus EM side
    clutch_friction_power_w: float  # mean |T_cl (omega_e - omega_EM)| over the tick
    clutch_friction_work_j: float  # its integral since the start
    # Shift actuator (EMT_SENS1)
    shift_motor_angle_rad: float
    shift_motor_speed_rad_s: float
    shift_motor_current_a: float
    # Gearbox (EMT_SENS2)
    gearbox_input_speed_rpm: float
    gearbox_output_speed_rpm: float
    gearbox_output_torque_nm: float  # through the dog teeth, mean over the tick
    sleeve_position_mm: float  # of the selected rail (shift finger when changing rail)
    selected_rail: int  # 1..4, 0 while the finger moves to another rail
    engaged_gear: int  # 0 neutral, 1..8
    gear_state: GearState
    # Load motor (LMC_STAT)
    load_motor_speed_rpm: float  # wheel side, referred to the gearbox output
    load_torque_nm: float  # eq. 6 plus extra load torque, at the same shaft
    driveshaft_torque_nm: float
    vehicle_speed_m_s: float
    # Battery (BMS_STAT)
    battery_soc: float
    battery_voltage_v: float
    battery_current_a: float
    battery_charge_limit_w: float
    battery_discharge_limit_w: float
    # DAQ
    vehicle_acceleration_m_s2: float  # mean over the tick


@dataclass(frozen=True, slots=True)
class EnergyLedger:
    """Energy put in, stored and dissipated since the plant started, J.

    Inputs: the engine's fuel (indicated) torque, the EM's air-gap torque and the shift
    motor's supply, each times its speed or current. The balance
    ``energy_in = change of stored + change of dissipated`` holds between two ledgers
    taken while the load settings (:meth:`Plant.set_load`) stay the same.
    """

    engine_fuel_work_j: float
    em_shaft_work_j: float
    actuator_electric_work_j: float
    kinetic_energy_j: float
    potential_energy_j: float  # vehicle height, driveline and dog-teeth springs
    actuator_stored_energy_j: float  # shift motor kinetic and magnetic energy
    clutch_loss_j: float
    engine_drag_loss_j: float
    input_drag_loss_j: float
    damper_loss_j: float  # driveline and dog-teeth dampers, tooth release
    road_load_loss_j: float  # rolling, aerodynamic, extra load torque
    actuator_loss_j: float  # winding, viscous, shift resistance

    @property
    def energy_in_j(self) -> float:
        """Total work put in."""
        return self.engine_fuel_work_j + self.em_shaft_work_j + self.actuator_electric_work_j

    @property
    def stored_j(self) -> float:
        """Total stored energy."""
        return self.kinetic_energy_j + self.potential_energy_j + self.actuator_stored_energy_j

    @property
    def dissipated_j(self) -> float:
        """Total dissipated energy."""
        return (
            self.clutch_loss_j + self.engine_drag_loss_j + self.input_drag_loss_j
            + self.damper_loss_j + self.road_load_loss_j + self.actuator_loss_j
        )


class Plant:
    """The plant emulator's physics.

    :param params: plant parameters.
    :param config: initial state and scenario settings.
    """

    __slots__ = (
        "_accel",
        "_altitude_m",
        "_butting",
        "_clutch",
        "_clutch_locked",
        "_clutch_torque",
        "_dog_angle",
        "_dog_torque",
        "_e_clutch",
        "_e_damper",
        "_e_edrag",
        "_e_em",
        "_e_fuel",
        "_e_indrag",
        "_e_road",
        "_extra_load_nm",
        "_friction_power",
        "_friction_work",
        "_grade_rad",
        "_mass_kg",
        "_meshed_gear",
        "_noise_n",
        "_noise_std_n",
        "_rail",
        "_rng",
        "_select_target",
        "_select_timer_s",
        "_twist",
        "_v",
        "_w_e",
        "_w_in",
        "_w_out",
        "battery",
        "config",
        "em",
        "engine",
        "motor",
        "params",
        "time_s",
    )

    def __init__(self, params: PlantParams, config: PlantConfig) -> None:
        # the road-load coefficients are the run's settings (a scenario's file)
        params = replace(params, vehicle=replace(
            params.vehicle,
            rolling_resistance=config.rolling_resistance,
            drag_coefficient=config.drag_coefficient,
        ))
        self.params = params
        self.config = config
        gb, dog, vp = params.gearbox, params.dog_clutch, params.vehicle
        kv = params.driveline.final_drive_ratio / vp.wheel_radius_m
        self.time_s = 0.0
        self._v = config.vehicle_speed_kmh / 3.6
        self._w_out = self._v * kv
        self._twist = 0.0
        self._dog_angle = 0.0
        self._altitude_m = 0.0
        self._mass_kg = config.mass_kg
        self._grade_rad = math.radians(config.grade_deg)
        self._butting = False
        self._select_target = 0
        self._select_timer_s = 0.0

        gear = config.gear
        engaged_angle = dog.engaged_position_mm * 1e-3 * TWO_PI / params.shift_actuator.lead_m
        if gear:
            self._meshed_gear = gear
            self._rail = GearboxParams.rail_of(gear)
            angle = GearboxParams.side_of(gear) * engaged_angle
            self._w_in = self._w_out * gb.ratio(gear)
        else:
            self._meshed_gear = 0
            self._rail = 1
            angle = 0.0
            self._w_in = 0.0
        self.motor = ShiftMotor(params.shift_actuator.scaled(config.actuator_scale), angle)

        idle = params.engine.idle_speed_rpm / RPM_PER_RAD_S
        locked = False
        if config.engine_on:
            if gear and self._w_in >= idle:
                self._w_e = self._w_in
                locked = True
            elif gear:
                self._w_e = idle
            else:
                self._w_e = self._w_in = idle
                locked = True
        else:
            self._w_e = 0.0
        self._clutch_locked = locked
        fuel = -drag_torque_nm(params.engine, self._w_e) if config.engine_on else 0.0
        self.engine = Engine(params.engine, config.engine_on, fuel)
        self._clutch = ClutchActuator(
            params.clutch, params.clutch.max_normal_force_n if locked else 0.0
        )
        self.em = ElectricMachine(params.electric_machine)
        self.battery = Battery(params.battery, config.battery_soc)

        self._rng = random.Random(config.seed)
        self._noise_std_n = config.shift_noise_std_n
        self._noise_n = 0.0
        self._clutch_torque = 0.0
        self._dog_torque = 0.0
        self._friction_power = 0.0
        self._friction_work = 0.0
        self._accel = 0.0
        self._extra_load_nm = config.extra_load_torque_nm
        self._e_fuel = self._e_em = self._e_clutch = self._e_edrag = 0.0
        self._e_indrag = self._e_damper = self._e_road = 0.0

    # ------------------------------------------------------------------ load motor
    def set_load(self, mass_kg: float, grade_deg: float, extra_load_torque_nm: float) -> None:
        """Change what the load motor emulates (LMC_CMD); the config gives the start values.

        The vehicle keeps its speed (the load motor's inertia emulation changes at once).
        The energy ledger's kinetic and potential energies are of the present vehicle, so
        a balance across a mass or grade change does not close; the height reference
        restarts at zero.

        :param mass_kg: vehicle mass.
        :param grade_deg: road grade, positive uphill.
        :param extra_load_torque_nm: extra load torque at the gearbox output side.
        :raises ValueError: if a value is out of the range PlantConfig accepts.
        """
        checked = PlantConfig(
            mass_kg=mass_kg, grade_deg=grade_deg, extra_load_torque_nm=extra_load_torque_nm
        )
        if (checked.mass_kg, math.radians(checked.grade_deg)) != (self._mass_kg, self._grade_rad):
            self._altitude_m = 0.0
        self._mass_kg = checked.mass_kg
        self._grade_rad = math.radians(checked.grade_deg)
        self._extra_load_nm = checked.extra_load_torque_nm

    # ------------------------------------------------------------------ stepping
    def advance(self, commands: PlantCommands, dt_s: float) -> None:
        """Integrate one tick with the commands held.

        :param commands: commands for this tick.
        :param dt_s: tick length, s (1 ms on the bench); integrated in
            ``round(dt / substep)`` equal substeps.
        :raises ValueError: if ``dt_s`` is not positive.
        """
        if not dt_s > 0.0:
            raise ValueError(f"tick length must be > 0, got {dt_s}")
        p = self.params
        c = commands
        steps = max(1, round(dt_s / p.integration.substep_s))
        h = dt_s / steps

        # ---- once per tick: ECUs, slow actuators, loads
        engine = self.engine
        engine.update(
            c.engine_override_mode, c.engine_torque_request_nm, c.engine_speed_request_rpm,
            c.driver_demand_torque_nm, c.engine_fuel_enable, self._w_e, dt_s,
        )
        em = self.em
        battery = self.battery
        em.update(
            c.em_mode, c.em_torque_request_nm, c.em_speed_request_rpm, self._w_in,
            battery.discharge_limit_w, battery.charge_limit_w, dt_s,
        )
        self._clutch.update(
            c.clutch_mode, c.clutch_force_request_n, c.clutch_capacity_request_nm, dt_s
        )
        motor = self.motor
        motor.set_drive(c.shift_motor_voltage_v, c.shift_actuator_enable)
        self._noise_n = self._rng.gauss(0.0, self._noise_std_n) if self._noise_std_n > 0 else 0.0
        self._select_rail(c.shift_rail, dt_s)

        cp, gb, dog, dl, vp = p.clutch, p.gearbox, p.dog_clutch, p.driveline, p.vehicle
        t_fuel = engine.fuel_torque_mean_nm
        t_edrag = engine.drag_torque_nm
        t_e = t_fuel + t_edrag
        t_em = em.torque_mean_nm
        normal_force = self._clutch.normal_force_mean_n
        cap_k = cp.torque_per_newton_kinetic * normal_force
        cap_s = cp.torque_per_newton_static * normal_force
        c_drag = cp.drag_nm_per_rad_s
        j_e = p.engine.inertia_kg_m2
        j_in = p.electric_machine.inertia_kg_m2 + gb.input_inertia_kg_m2
        j_out = gb.output_inertia_kg_m2
        j_sum = j_e + j_in
        t_indrag = input_drag_torque_nm(gb, self._w_in)

        mass, grade = self._mass_kg, self._grade_rad
        kv = dl.final_drive_ratio / vp.wheel_radius_m
        v0 = self._v
        f_loss = (
            rolling_resistance_force_n(vp, mass, grade, v0) + aerodynamic_drag_force_n(vp, v0)
            + self._extra_load_nm * kv
        )
        f_grade = grade_force_n(mass, grade)
        f_road = f_loss + f_grade
        m_eq = equivalent_mass_kg(vp, mass)
        k_ds = dl.driveshaft_stiffness_nm_per_rad
        c_ds = dl.driveshaft_damping_nm_s_per_rad

        # Dog clutch and shift resistance constants.
        lead_per_rad = motor.params.lead_m / TWO_PI
        torque_per_n = motor.params.torque_per_newton_m
        x_engaged = dog.engaged_position_mm * 1e-3
        x_stop = dog.end_stop_mm * 1e-3
        x_engage = dog.engage_position_mm * 1e-3
        x_disengage = dog.disengage_position_mm * 1e-3
        x_gate = dog.neutral_gate_mm * 1e-3
        k_ax, c_ax = dog.axial_stiffness_n_per_m, dog.axial_damping_n_s_per_m
        speed_limit = dog.engage_speed_limit_rpm / RPM_PER_RAD_S
        backlash = dog.backlash_rad
        k_dog, c_dog = dog.contact_stiffness_nm_per_rad, dog.contact_damping_nm_s_per_rad
        tooth_mu_per_m = dog.tooth_friction_coefficient / dog.tooth_radius_m
        ratchet_depth = dog.ratchet_depth_mm * 1e-3
        detent_peak = p.shift_resistance.detent_peak_force_n
        detent_width = p.shift_resistance.detent_half_width_mm * 1e-3
        fork_friction = p.shift_resistance.friction_n
        ratios = gb.ratios
        rail = self._rail
        noise = self._noise_n

        # State into locals.
        w_e, w_in, w_out, v = self._w_e, self._w_in, self._w_out, v0
        twist, dog_angle = self._twist, self._dog_angle
        locked, meshed, butting = self._clutch_locked, self._meshed_gear, self._butting
        inv_ratio = 1.0 / ratios[meshed - 1] if meshed else 0.0
        e_fuel = e_em = e_clutch = e_edrag = e_indrag = e_damper = e_road = 0.0
        sum_t_cl = sum_fp = sum_t_dog = 0.0
        altitude, altitude_rate = self._altitude_m, math.sin(grade)

        for _ in range(steps):
            # ---- dog clutch and sleeve forces (positions and speeds at the step start)
            x = lead_per_rad * motor.angle_rad
            x_speed = lead_per_rad * motor.speed_rad_s
            side = 1.0 if x >= 0.0 else -1.0
            depth = side * x
            depth_speed = side * x_speed
            force = noise  # position-type forces along +x
            friction = fork_friction  # Coulomb-type resistance magnitude
            t_dog = t_dog_spring = 0.0
            approach_ratio = 0.0
            if rail:
                force += detent_force_n(x, x_engaged, detent_peak, detent_width)
                if depth > x_stop:
                    force -= side * axial_contact_force_n(
                        depth - x_stop, depth_speed, k_ax, c_ax
                    )
                if meshed:
                    if depth < x_disengage:
                        # Teeth slide out: out of gear. Elastic energy left in the teeth
                        # is lost in the release.
                        e_damper += dog_contact_energy_j(dog_angle, backlash, k_dog)
                        meshed = 0
                        inv_ratio = 0.0
                        dog_angle = 0.0
                    else:
                        t_dog, t_dog_spring = dog_contact_torque_nm(
                            dog_angle, w_in * inv_ratio - w_out, backlash, k_dog, c_dog
                        )
                        friction += dog.sliding_resistance_n + tooth_mu_per_m * abs(t_dog)
                if not meshed:
                    butting = False
                    if depth >= x_disengage:
                        gear = GearboxParams.gear_at(rail, side)
                        approach_ratio = 1.0 / ratios[gear - 1]
                        block = ratchet_block_position_m(
                            x_engage, dog_angle, dog.teeth, ratchet_depth
                        )
                        if depth >= block:
                            if can_engage(w_in * approach_ratio - w_out, speed_limit):
                                meshed = gear
                                inv_ratio = approach_ratio
                                approach_ratio = 0.0
                                dog_angle = 0.0
                            else:
                                butting = True
                                force -= side * axial_contact_force_n(
                                    depth - block, depth_speed, k_ax, c_ax
                                )
                    else:
                        dog_angle = 0.0
            else:  # the finger moves to another rail: only the gate walls hold it
                butting = False
                if depth > x_gate:
                    force -= side * axial_contact_force_n(
                        depth - x_gate, depth_speed, k_ax, c_ax
                    )
            motor.step(h, -torque_per_n * force, torque_per_n * friction)

            # ---- driveline (eq. 1, 2, 3-5, 6 with the spring-dampers)
            w_load = v * kv
            t_ds = driveshaft_torque_nm(twist, w_out - w_load, k_ds, c_ds)
            t_in_rest = t_em - t_indrag - t_dog * inv_ratio
            if locked:
                alpha, t_cl = locked_clutch_torque_nm(t_e, t_in_rest, j_e, j_in)
                if -cap_s <= t_cl <= cap_s:
                    w_e_new = w_in_new = w_in + h * alpha
                else:
                    locked = False
                    t_cl = math.copysign(cap_k, t_cl)
                    w_e_new = w_e + h * (t_e - t_cl) / j_e
                    w_in_new = w_in + h * (t_in_rest + t_cl) / j_in
            else:
                slip = w_e - w_in
                t_cl = slipping_clutch_torque_nm(slip, cap_k, c_drag)
                w_e_new = w_e + h * (t_e - t_cl) / j_e
                w_in_new = w_in + h * (t_in_rest + t_cl) / j_in
                slip_new = w_e_new - w_in_new
                if cap_s > 0.0 and slip * slip_new <= 0.0:
                    _, t_need = locked_clutch_torque_nm(t_e, t_in_rest, j_e, j_in)
                    if -cap_s <= t_need <= cap_s:
                        locked = True
                        w_common = (j_e * w_e_new + j_in * w_in_new) / j_sum
                        e_clutch += 0.5 * j_e * j_in / j_sum * slip_new * slip_new
                        w_e_new = w_in_new = w_common
            w_out_new = w_out + h * (t_dog - t_ds) / j_out
            v_new = v + h * (t_ds * kv - f_road) / m_eq

            # ---- energy ledger with the mean speeds of the step
            w_e_mean = 0.5 * (w_e + w_e_new)
            w_in_mean = 0.5 * (w_in + w_in_new)
            w_out_mean = 0.5 * (w_out + w_out_new)
            v_mean = 0.5 * (v + v_new)
            e_fuel += t_fuel * w_e_mean * h
            e_edrag -= t_edrag * w_e_mean * h
            e_em += t_em * w_in_mean * h
            e_indrag += t_indrag * w_in_mean * h
            friction_power = t_cl * (w_e_mean - w_in_mean)
            e_clutch += friction_power * h
            e_damper += (
                c_ds * (w_out - w_load) * (w_out_mean - v_mean * kv)
                + (t_dog - t_dog_spring) * (w_in_mean * inv_ratio - w_out_mean)
            ) * h
            e_road += f_loss * v_mean * h
            sum_t_cl += t_cl
            sum_fp += abs(friction_power)
            sum_t_dog += t_dog

            # ---- positions from the new speeds
            twist += h * (w_out_new - v_new * kv)
            if meshed:
                dog_angle += h * (w_in_new * inv_ratio - w_out_new)
            elif approach_ratio:
                dog_angle += h * (w_in_new * approach_ratio - w_out_new)
            altitude += h * v_mean * altitude_rate
            w_e, w_in, w_out, v = w_e_new, w_in_new, w_out_new, v_new

        self._w_e, self._w_in, self._w_out, self._v = w_e, w_in, w_out, v
        self._twist, self._dog_angle, self._altitude_m = twist, dog_angle, altitude
        self._clutch_locked, self._meshed_gear, self._butting = locked, meshed, butting
        self._e_fuel += e_fuel
        self._e_em += e_em
        self._e_clutch += e_clutch
        self._e_edrag += e_edrag
        self._e_indrag += e_indrag
        self._e_damper += e_damper
        self._e_road += e_road
        self._clutch_torque = sum_t_cl / steps
        self._dog_torque = sum_t_dog / steps
        self._friction_power = sum_fp / steps
        self._friction_work += sum_fp * h
        self._accel = (v - v0) / dt_s
        battery.update(em.electric_power_w, dt_s)
        self.time_s += dt_s

    def _select_rail(self, requested: int, dt_s: float) -> None:
        """Move the shift finger to another rail (only from the neutral gate)."""
        dog = self.params.dog_clutch
        if self._rail == 0:
            if 1 <= requested <= self.params.gearbox.rails:
                self._select_target = requested
            self._select_timer_s -= dt_s
            if self._select_timer_s <= 1e-12:
                self._rail = self._select_target
            return
        if not 1 <= requested <= self.params.gearbox.rails or requested == self._rail:
            return
        position_mm = self.motor.angle_rad * self.motor.params.lead_m / TWO_PI * 1e3
        if self._meshed_gear or abs(position_mm) > dog.neutral_gate_mm:
            return  # the gate blocks the select movement; retried while requested
        self._rail = 0
        self._select_target = requested
        self._select_timer_s = dog.select_time_s

    # ------------------------------------------------------------------ outputs
    def measurements(self) -> PlantMeasurements:
        """What the sensors and ECUs report now."""
        p = self.params
        kv = p.driveline.final_drive_ratio / p.vehicle.wheel_radius_m
        engine, em, battery, clutch = self.engine, self.em, self.battery, self._clutch
        force = clutch.normal_force_n
        capacity = p.clutch.torque_per_newton_kinetic * force
        if self._clutch_locked:
            state = ClutchState.LOCKED
        elif capacity < OPEN_CAPACITY_NM:
            state = ClutchState.OPEN
        else:
            state = ClutchState.SLIPPING
        if self._meshed_gear:
            gear_state = GearState.ENGAGED
        elif self._butting:
            gear_state = GearState.BUTTING
        else:
            gear_state = GearState.NEUTRAL
        v = self._v
        road = road_load_force_n(p.vehicle, self._mass_kg, self._grade_rad, v)
        w_load = v * kv
        motor = self.motor
        return PlantMeasurements(
            time_s=self.time_s,
            engine_speed_rpm=self._w_e * RPM_PER_RAD_S,
            engine_torque_nm=engine.brake_torque_nm,
            engine_friction_torque_nm=-engine.drag_torque_nm,
            engine_driver_demand_torque_nm=engine.driver_demand_torque_nm,
            engine_running=engine.running,
            em_speed_rpm=self._w_in * RPM_PER_RAD_S,
            em_torque_nm=em.torque_mean_nm,
            em_max_torque_nm=em.max_torque_nm,
            em_min_torque_nm=em.min_torque_nm,
            em_dc_voltage_v=battery.voltage_v,
            em_dc_current_a=em.electric_power_w / battery.voltage_v,
            clutch_normal_force_n=force,
            clutch_torque_capacity_nm=capacity,
            clutch_static_capacity_nm=p.clutch.torque_per_newton_static * force,
            clutch_torque_nm=self._clutch_torque,
            clutch_state=state,
            clutch_slip_speed_rpm=(self._w_e - self._w_in) * RPM_PER_RAD_S,
            clutch_friction_power_w=self._friction_power,
            clutch_friction_work_j=self._friction_work,
            shift_motor_angle_rad=motor.angle_rad,
            shift_motor_speed_rad_s=motor.speed_rad_s,
            shift_motor_current_a=motor.current_a,
            gearbox_input_speed_rpm=self._w_in * RPM_PER_RAD_S,
            gearbox_output_speed_rpm=self._w_out * RPM_PER_RAD_S,
            gearbox_output_torque_nm=self._dog_torque,
            sleeve_position_mm=motor.angle_rad * motor.params.lead_m / TWO_PI * 1e3,
            selected_rail=self._rail,
            engaged_gear=self._meshed_gear,
            gear_state=gear_state,
            load_motor_speed_rpm=w_load * RPM_PER_RAD_S,
            load_torque_nm=load_torque_nm(
                road, p.vehicle.wheel_radius_m, p.driveline.final_drive_ratio
            ) + self._extra_load_nm,
            driveshaft_torque_nm=driveshaft_torque_nm(
                self._twist, self._w_out - w_load, p.driveline.driveshaft_stiffness_nm_per_rad,
                p.driveline.driveshaft_damping_nm_s_per_rad,
            ),
            vehicle_speed_m_s=v,
            battery_soc=battery.soc,
            battery_voltage_v=battery.voltage_v,
            battery_current_a=battery.current_a,
            battery_charge_limit_w=battery.charge_limit_w,
            battery_discharge_limit_w=battery.discharge_limit_w,
            vehicle_acceleration_m_s2=self._accel,
        )

    def energy(self) -> EnergyLedger:
        """The energy ledger now (cumulative since the start, stored energies now)."""
        p = self.params
        j_in = p.electric_machine.inertia_kg_m2 + p.gearbox.input_inertia_kg_m2
        m_eq = equivalent_mass_kg(p.vehicle, self._mass_kg)
        kinetic = 0.5 * (
            p.engine.inertia_kg_m2 * self._w_e**2 + j_in * self._w_in**2
            + p.gearbox.output_inertia_kg_m2 * self._w_out**2 + m_eq * self._v**2
        )
        potential = (
            self._mass_kg * GRAVITY_M_S2 * self._altitude_m
            + 0.5 * p.driveline.driveshaft_stiffness_nm_per_rad * self._twist**2
        )
        if self._meshed_gear:
            potential += dog_contact_energy_j(
                self._dog_angle, p.dog_clutch.backlash_rad,
                p.dog_clutch.contact_stiffness_nm_per_rad,
            )
        motor = self.motor
        return EnergyLedger(
            engine_fuel_work_j=self._e_fuel,
            em_shaft_work_j=self._e_em,
            actuator_electric_work_j=motor.electric_work_j,
            kinetic_energy_j=kinetic,
            potential_energy_j=potential,
            actuator_stored_energy_j=motor.stored_energy_j(),
            clutch_loss_j=self._e_clutch,
            engine_drag_loss_j=self._e_edrag,
            input_drag_loss_j=self._e_indrag,
            damper_loss_j=self._e_damper,
            road_load_loss_j=self._e_road,
            actuator_loss_j=motor.winding_loss_j + motor.viscous_loss_j + motor.load_work_j,
        )
