"""Lower bounds from the plant model on the phase times of one shift.

Issue 15 asks for the paper's shift times beside ours, with a bound from our model for
any phase the paper's time is physically out of reach in. Each bound here is what the
plant's own parameters (:class:`plant_node.params.PlantParams`) allow a perfect
controller. Every simplification is optimistic, so each figure is a true lower bound:
a controller may be slower, never faster. The phase marks are the sequencer's
(:class:`tcu.params.SequencerParams`: the neutral tolerance, the engaged depth, the
sync tolerance). Three kinds of limit appear:

* **comfort**: a phase that changes the vehicle's acceleration by ``da`` under
  ``|jerk| <= j`` takes at least ``da / j`` (the linear ramp is the fastest profile).
  ``da`` is the input torque through the gear and final drive over the wheel radius and
  the effective mass. The effective mass counts every inertia still coupled (vehicle,
  wheels, output side, input side and engine), so ``da`` is not overstated. The
  driveshaft's compliance only adds oscillation on top.
* **actuators**: the sleeve moves no faster than the shift motor's no-load speed
  through the nut screw (``V / K_emf * h / 2 pi``, no inertia, detents or friction).
  The EM changes the input shaft's speed with at most its torque limit (peak torque,
  then peak power), helped by the gearbox drag when that helps.
* **the engine**: started through the clutch, it is cranked with the EM's whole peak
  torque (no traction kept, the clutch capacity there at once after its dead time) to
  its firing speed. It then adds its full-load torque from the ECU's transport delay
  on (no lag, no boost limit), up to the input shaft's speed after the shift.
  Running, with the clutch to close at no more than the sync tolerance of slip (the
  engine speed match of ``tcu/imsr/engine_match.py``), it falls on its drag alone
  (there is no exhaust brake) from its fuel cut, the transport delay after ``t0``.

``t3..t4`` holds the engagement and the recovery; the recovery is bounded by the
larger of its torque ramp and the engine's start (they may overlap).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from plant_node.electric_machine import RPM_PER_RAD_S, torque_limit_nm
from plant_node.engine import drag_torque_nm, fuel_torque_limit_nm
from plant_node.params import PlantParams
from tcu.params import SequencerParams

#: the verdict's comfort target on |max jerk|, m/s^3 (DESIGN.md section 6)
JERK_TARGET_M_S3 = 10.0
#: integration step of the engine start, s (its error is under 0.1 ms per phase)
_DT_S = 1e-5


@dataclass(frozen=True, slots=True)
class ShiftCondition:
    """The operating point of one shift, as a scenario gives it.

    :param from_gear: gear engaged before the shift (1..8).
    :param to_gear: gear engaged after it (1..8).
    :param speed_kmh: vehicle speed at the shift (taken as constant through it).
    :param mass_kg: vehicle mass.
    :param input_torque_nm: torque at the gearbox input before and after the shift
        (the driver's demand, as far as the machines that drive can give it).
    :param engine_start: the engine is off before and started through the clutch in
        the recovery (simulation condition 1).
    :param engine_running: the engine runs throughout and the clutch closes only once
        it is matched (our IMSR's engine speed match).
    :param jerk_limit_m_s3: the comfort limit the unload and recovery keep.
    """

    from_gear: int
    to_gear: int
    speed_kmh: float
    mass_kg: float
    input_torque_nm: float
    engine_start: bool = False
    engine_running: bool = False
    jerk_limit_m_s3: float = JERK_TARGET_M_S3

    def __post_init__(self) -> None:
        if self.from_gear == self.to_gear or not (
            1 <= self.from_gear <= 8 and 1 <= self.to_gear <= 8
        ):
            raise ValueError(f"a shift between two gears 1..8: {self.from_gear}->{self.to_gear}")
        if self.speed_kmh <= 0.0 or self.mass_kg <= 0.0 or self.jerk_limit_m_s3 <= 0.0:
            raise ValueError("speed, mass and jerk limit must be positive")
        if self.engine_start and self.engine_running:
            raise ValueError("an engine started in the shift was not running before it")

    @classmethod
    def from_scenario(cls, values: Mapping[str, object]) -> ShiftCondition:
        """The condition of a single-shift scenario file's flat values
        (:func:`bench.scenario_file.load_builtins`)."""
        engine_on = bool(values["engine_on"])
        engine_after = str(values["mode_after"]) != "ev"
        return cls(
            from_gear=int(str(values["start_gear"])),
            to_gear=int(str(values["target_gear"])),
            speed_kmh=float(str(values["speed_kmh"])),
            mass_kg=float(str(values["mass_kg"])),
            input_torque_nm=float(str(values["torque_demand_nm"])),
            engine_start=engine_after and not engine_on,
            engine_running=engine_on and engine_after,
        )


@dataclass(frozen=True, slots=True)
class Bound:
    """A lower bound on a time and the limit that sets it."""

    ms: float
    limit: str


@dataclass(frozen=True, slots=True)
class PhaseBounds:
    """Lower bounds on the phases of :data:`bench.paper.ROWS` and on the total."""

    t0_t1: Bound
    t1_t2: Bound
    t2_t3: Bound
    t3_t4: Bound
    total: Bound

    def as_rows(self) -> dict[str, Bound]:
        """Keyed like the paper's rows (``t0_t1_ms`` ...)."""
        return {
            "t0_t1_ms": self.t0_t1,
            "t1_t2_ms": self.t1_t2,
            "t2_t3_ms": self.t2_t3,
            "t3_t4_ms": self.t3_t4,
            "total_ms": self.total,
        }


class PhaseBoundModel:
    """The plant's limits, set up once; :meth:`bounds` for a shift condition."""

    def __init__(
        self, plant: PlantParams | None = None, sequencer: SequencerParams | None = None
    ) -> None:
        self.plant = plant or PlantParams()
        self.sequencer = sequencer or SequencerParams()

    # ------------------------------------------------------------ building blocks
    def output_speed_rad_s(self, speed_kmh: float) -> float:
        """Gearbox output shaft speed at a vehicle speed (no wheel slip)."""
        p = self.plant
        return speed_kmh / 3.6 / p.vehicle.wheel_radius_m * p.driveline.final_drive_ratio

    def input_speed_rad_s(self, gear: int, speed_kmh: float) -> float:
        """Input shaft speed in a gear at a vehicle speed."""
        return self.plant.gearbox.ratio(gear) * self.output_speed_rad_s(speed_kmh)

    def effective_mass_kg(self, gear: int, mass_kg: float) -> float:
        """Vehicle mass plus every rotating inertia referred to the wheels, the input side
        and the engine included (the largest effective mass: ``da`` is not overstated)."""
        p = self.plant
        r, i_fd = p.vehicle.wheel_radius_m, p.driveline.final_drive_ratio
        i_total = p.gearbox.ratio(gear) * i_fd
        input_side = (
            p.gearbox.input_inertia_kg_m2
            + p.electric_machine.inertia_kg_m2
            + p.engine.inertia_kg_m2
        )
        return mass_kg + (
            p.vehicle.wheel_inertia_kg_m2
            + p.gearbox.output_inertia_kg_m2 * i_fd**2
            + input_side * i_total**2
        ) / r**2

    def input_torque_nm(self, gear: int, condition: ShiftCondition) -> float:
        """The input torque's magnitude in a gear: the demand, at most what the machines
        that drive there give at that gear's input speed (the EM, and the engine when it
        runs: before the shift if ``engine_running``, after it also if ``engine_start``)."""
        p = self.plant
        w = self.input_speed_rad_s(gear, condition.speed_kmh)
        limit = torque_limit_nm(p.electric_machine, w)
        engine_runs = condition.engine_running or (
            condition.engine_start and gear == condition.to_gear
        )
        if engine_runs:
            limit += fuel_torque_limit_nm(p.engine, w) + drag_torque_nm(p.engine, w)
        return min(abs(condition.input_torque_nm), limit)

    def acceleration_step_m_s2(self, gear: int, condition: ShiftCondition) -> float:
        """The change of vehicle acceleration when the input torque goes to zero."""
        p = self.plant
        wheel_force = (
            self.input_torque_nm(gear, condition)
            * p.gearbox.ratio(gear)
            * p.driveline.final_drive_ratio
            / p.vehicle.wheel_radius_m
        )
        return wheel_force / self.effective_mass_kg(gear, condition.mass_kg)

    def comfort_ms(self, gear: int, condition: ShiftCondition) -> float:
        """``da / j``: the input torque ramped to or from zero under the jerk limit."""
        return 1e3 * self.acceleration_step_m_s2(gear, condition) / condition.jerk_limit_m_s3

    def sleeve_speed_m_s(self) -> float:
        """The shift motor's no-load speed at the supply voltage, through the nut screw."""
        a = self.plant.shift_actuator
        return a.supply_voltage_v / a.emf_constant_v_s_per_rad * a.lead_m / (2.0 * math.pi)

    def sleeve_travel_ms(self, distance_mm: float) -> float:
        """The sleeve's travel over ``distance_mm`` at its no-load speed."""
        return distance_mm * 1e-3 / self.sleeve_speed_m_s() * 1e3

    def sync_ms(self, condition: ShiftCondition) -> float:
        """The EM alone brings the input side (EM rotor and gearbox input, the clutch
        open) to within the sync tolerance of the target speed at its torque limit; the
        gearbox drag counts where it helps (upshifts)."""
        p = self.plant
        inertia = p.electric_machine.inertia_kg_m2 + p.gearbox.input_inertia_kg_m2
        w = self.input_speed_rad_s(condition.from_gear, condition.speed_kmh)
        target = self.input_speed_rad_s(condition.to_gear, condition.speed_kmh)
        tolerance = self.sequencer.sync_tolerance_rpm / RPM_PER_RAD_S
        down = target < w
        end = target + tolerance if down else target - tolerance
        gearbox = p.gearbox
        t, dt = 0.0, _DT_S
        while (w > end) if down else (w < end):
            torque = torque_limit_nm(p.electric_machine, w)
            if down:  # the drag decelerates the input shaft too
                torque += gearbox.drag_torque_base_nm + gearbox.drag_nm_per_rad_s * w
            w += (-torque if down else torque) / inertia * dt
            t += dt
        return t * 1e3

    def engine_start_ms(self, target_rad_s: float) -> float:
        """From rest to ``target_rad_s``: the clutch's dead time, the EM's peak torque
        through it, and from the firing speed plus the ECU's transport delay on, the
        engine's full-load fuel torque as well; the drag against it."""
        p = self.plant
        engine, em = p.engine, p.electric_machine
        firing = engine.firing_speed_rpm / RPM_PER_RAD_S
        t, w, dt = p.clutch.dead_time_s, 0.0, _DT_S
        fired_at: float | None = None
        while w < target_rad_s:
            torque = em.peak_torque_nm + drag_torque_nm(engine, w)
            if fired_at is None and w >= firing:
                fired_at = t
            if fired_at is not None and t >= fired_at + engine.torque_delay_s:
                torque += fuel_torque_limit_nm(engine, w)
            w += torque / engine.inertia_kg_m2 * dt
            t += dt
        return t * 1e3

    def engine_rundown_ms(self, condition: ShiftCondition) -> float:
        """An upshift's engine speed match: from ``t0`` the transport delay, then the drag
        alone ``-(a + b w)`` from the source gear's input speed to within the sync
        tolerance of the target's: ``(J_e / b) ln((a + b w1) / (a + b w2))``. A downshift's
        engine rises under full load: bounded by the sync, not here (0)."""
        e = self.plant.engine
        w1 = self.input_speed_rad_s(condition.from_gear, condition.speed_kmh)
        w2 = self.input_speed_rad_s(condition.to_gear, condition.speed_kmh)
        w2 += self.sequencer.sync_tolerance_rpm / RPM_PER_RAD_S
        if w2 >= w1:
            return 0.0
        a = e.drag_torque_base_nm
        b = e.drag_torque_per_rpm_nm * RPM_PER_RAD_S  # Nm per rad/s
        rundown_s = e.inertia_kg_m2 / b * math.log((a + b * w1) / (a + b * w2))
        return 1e3 * (e.torque_delay_s + rundown_s)

    # -------------------------------------------------------------------- the shift
    def bounds(self, condition: ShiftCondition) -> PhaseBounds:
        """Lower bounds on each phase and on the whole shift."""
        p, seq = self.plant, self.sequencer
        unload = Bound(self.comfort_ms(condition.from_gear, condition), "jerk")
        pickup = Bound(
            self.sleeve_travel_ms(p.dog_clutch.engaged_position_mm - seq.neutral_tolerance_mm),
            "sleeve speed",
        )
        sync = Bound(self.sync_ms(condition), "EM torque")
        engage = self.sleeve_travel_ms(seq.engaged_depth_mm)
        ramp = self.comfort_ms(condition.to_gear, condition)
        recovery = Bound(engage + ramp, "sleeve speed + jerk")
        if condition.engine_start:
            start = self.engine_start_ms(
                self.input_speed_rad_s(condition.to_gear, condition.speed_kmh)
            )
            if start > ramp:
                recovery = Bound(engage + start, "sleeve speed + engine start")
        phases = unload.ms + pickup.ms + sync.ms + recovery.ms
        total = Bound(phases, "sum of the phases")
        if condition.engine_running:
            rundown = self.engine_rundown_ms(condition)
            if rundown > phases:
                total = Bound(rundown, "engine on its drag (IMSR's match)")
        return PhaseBounds(unload, pickup, sync, recovery, total)
