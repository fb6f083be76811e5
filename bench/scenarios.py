
"""Scenarios of docs/design.md section 7 as small pure state machines.

A scenario says how the plant starts (``plant-node --set`` settings) and, every
50 ms bench tick, turns what the bench sees on the bus
(:class:`Observation`) into what it commands (:class:`BenchCommand`: BENCH_CTRL,
TC1, LMC_CMD). No I/O, time passed in.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dbc.enums import DriveMode, Phase, RunState
from plant_node import config as plant_config
from plant_node.config import (
    Allowed,
    PlantConfig,
    SettingError,
    SettingValue,
    allowed_values,
    check_fields,
    format_setting,
    setting,
)

SETTLE_MS = 500  # ms of steady driving recorded after the last shift


class ScenarioError(ValueError):
    """Unknown scenario (one-line message; a bad setting is a
    :class:`~plant_node.config.SettingError`)."""


@dataclass(frozen=True)
class Observation:
    """What the bench reads off the bus (latest values; ``None`` before the first frame)."""

    t_ms: int
    current_gear: int | None = None  # ETC2
    tcu_phase: int | None = None  # TCU_STAT
    shift_number: int = 0
    fail_reason: int = 0
    input_speed_rpm: float | None = None  # EMT_SENS2
    vehicle_speed_kmh: float | None = None  # LMC_STAT


@dataclass(frozen=True)
class BenchCommand:
    """What the bench sends: BENCH_CTRL, TC1 and LMC_CMD content."""

    run_state: RunState = RunState.RUN
    drive_mode: DriveMode = DriveMode.EV
    pedal_pct: float = 0.0
    driver_torque_nm: float = 0.0  # at the gearbox input
    requested_gear: int = 0  # TC1 TransRequestedGear: the gear wanted (0 = neutral)
    mass_kg: float = 25_000.0
    grade_deg: float = 0.0
    extra_load_nm: float = 0.0
    disengage: bool = False  # TC1 DisengageDrivelineRequest: shift to neutral


def _plant(name: str) -> Allowed:
    """The plant's allowed values of a setting the scenario hands to the plant: the
    plant's table is the one range of it."""
    return allowed_values(PlantConfig)[name]


@dataclass(frozen=True)
class Settings:
    """Scenario settings a user may override with ``--set KEY=VALUE``; each field's
    allowed values are in its metadata (:func:`plant_node.config.setting`), checked on
    construction."""

    mass_kg: float = setting(25_000.0, _plant("mass_kg"))
    grade_deg: float = setting(0.0, _plant("grade_deg"))
    actuator_scale: float = setting(1.0, _plant("actuator_scale"))
    shift_noise_std_n: float = setting(0.0, _plant("shift_noise_std_n"))
    seed: int = setting(0, _plant("seed"))
    #: driver's demand at the gearbox input, Nm (bench-decel asks for its negative)
    torque_demand_nm: float = setting(800.0, Allowed.number(
        -2_900.0, 2_900.0, "Nm",
        "the engine's 2300 Nm full load plus the EM's 600 Nm peak at the gearbox input, "
        "either sign (negative: braking); inside BENCH_CTRL DriverTorqueDemand (+-6553 Nm)",
    ))
    #: a scenario that does not end by then is cut, s
    timeout_s: float = setting(30.0, Allowed.number(
        1.0, 600.0, "s",
        "past the first shift request (0.5 s into sim1, sim2 and sim3: a shorter cap ends "
        "them before they shift); ten minutes is seven times the longest scenario "
        "(bench-accel, about 87 s; cap 120 s) and about 25 MB of log",
    ))

    def __post_init__(self) -> None:
        check_fields(self, "scenario setting", SettingError)

    @classmethod
    def table(cls) -> dict[str, Allowed]:
        """Each setting's allowed values, in field order."""
        return allowed_values(cls)

    @classmethod
    def with_values(cls, base: Settings, values: Mapping[str, SettingValue]) -> Settings:
        """``base`` with typed values (:func:`parse_sets`) applied, checked.

        :raises SettingError: an unknown key (the valid ones listed) or a value out of
            its range.
        """
        unknown = [key for key in values if key not in cls.table()]
        if unknown:
            raise SettingError(
                f"scenario setting {unknown[0]}: unknown setting; valid: {', '.join(cls.table())}"
            )
        fields: dict[str, Any] = dict(values)  # typed per field by the table
        return dataclasses.replace(base, **fields)


def parse_sets(items: Sequence[str]) -> dict[str, SettingValue]:
    """``bench run --set KEY=VALUE`` flags as typed values, each checked against
    :class:`Settings`' table (a repeated key, an unknown key, a text that is not a
    number, a value out of range: :class:`~plant_node.config.SettingError`, one line)."""
    return plant_config.parse_sets(items, Settings.table())


class Scenario:
    """Base: constant commands, ended by :meth:`update` returning ``RunState.END``."""

    name = "base"
    description = ""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.done_at: int | None = None

    def plant_settings(self) -> dict[str, str]:
        """``plant-node --set`` settings of the initial state (texts that read back
        exactly, :func:`~plant_node.config.format_setting`)."""
        s = self.settings
        return {
            "mass_kg": format_setting(s.mass_kg),
            "grade_deg": format_setting(s.grade_deg),
            "actuator_scale": format_setting(s.actuator_scale),
            "shift_noise_std_n": format_setting(s.shift_noise_std_n),
            "seed": format_setting(s.seed),
        }

    def initial_command(self) -> BenchCommand:
        """What the bench sends before the scenario starts (a realtime bench waits for
        the nodes to be heard): the run stopped, and as the gear request the gear the
        plant starts in, so nothing on the bus asks for a shift nobody meant (J1939-71
        lets a TC1 request the present gear). Stopped, the TCU acts on no request."""
        start_gear = PlantConfig.from_overrides(self.plant_settings()).gear
        return self._command(run_state=RunState.STOP, requested_gear=start_gear)

    def _command(self, **changes: float | int) -> BenchCommand:
        s = self.settings
        base = BenchCommand(mass_kg=s.mass_kg, grade_deg=s.grade_deg)
        return dataclasses.replace(base, **changes)  # type: ignore[arg-type]

    #: how long the scenario usually runs, simulated s (``None``: up to its time-out)
    typical_s: float | None = None

    def expected_s(self) -> float:
        """The simulated length to expect, s, for a progress bar: the length the
        scenario states, capped by its time-out (it ends at the time-out at the
        latest; a bar may end early when the scenario ends)."""
        cap = self.settings.timeout_s
        return cap if self.typical_s is None else min(self.typical_s, cap)

    def update(self, obs: Observation) -> BenchCommand:
        raise NotImplementedError

    def _end_after_settle(self, obs: Observation, finished: bool) -> bool:
        if finished and self.done_at is None:
            self.done_at = obs.t_ms
        return self.done_at is not None and obs.t_ms - self.done_at >= SETTLE_MS


class SingleShift(Scenario):
    """One shift (simulation conditions 1 and 2): drive in ``start_gear``, request
    ``target_gear`` at ``request_ms``, end once the TCU is back to idle in it."""

    def __init__(
        self,
        settings: Settings,
        start_gear: int,
        target_gear: int,
        speed_kmh: float,
        engine_on: bool,
        mode_before: DriveMode,
        mode_after: DriveMode,
        request_ms: int = 500,
    ) -> None:
        super().__init__(settings)
        self.start_gear, self.target_gear = start_gear, target_gear
        self.speed_kmh, self.engine_on = speed_kmh, engine_on
        self.mode_before, self.mode_after = mode_before, mode_after
        self.request_ms = request_ms
        # the request, a shift (under 1 s on every strategy), the settling
        self.typical_s = (request_ms + 1_000 + SETTLE_MS) / 1e3

    def plant_settings(self) -> dict[str, str]:
        out = super().plant_settings()
        out.update(
            gear=format_setting(self.start_gear),
            vehicle_speed_kmh=format_setting(self.speed_kmh),
            engine_on=format_setting(self.engine_on),
        )
        return out

    def update(self, obs: Observation) -> BenchCommand:
        requested = self.start_gear if obs.t_ms < self.request_ms else self.target_gear
        mode = self.mode_before if obs.t_ms < self.request_ms else self.mode_after
        finished = (
            obs.t_ms >= self.request_ms
            and obs.current_gear == self.target_gear
            and obs.tcu_phase == Phase.IDLE
            and obs.shift_number > 0
        )
        end = self._end_after_settle(obs, finished) or obs.t_ms >= self.settings.timeout_s * 1e3
        return self._command(
            run_state=RunState.END if end else RunState.RUN,
            drive_mode=mode,
            driver_torque_nm=self.settings.torque_demand_nm,
            requested_gear=requested,
        )


class GearSweep(Scenario):
    """Shifts through the gears while driving: up from 1 (``bench-accel``) or down
    from 8 (``bench-decel``), one request whenever the TCU is idle and the input
    shaft passes the shift point."""

    def __init__(
        self,
        settings: Settings,
        upshift: bool,
        speed_kmh: float,
        shift_rpm: float,
        engine_on: bool,
        mode_first: int,
        mode_later: int,
        hybrid_above_kmh: float,
        torque_nm: float,
    ) -> None:
        super().__init__(settings)
        self.upshift, self.speed_kmh, self.shift_rpm = upshift, speed_kmh, shift_rpm
        self.engine_on, self.mode_first, self.mode_later = engine_on, mode_first, mode_later
        self.hybrid_above_kmh, self.torque_nm = hybrid_above_kmh, torque_nm
        self.requested = 1 if upshift else 8
        self.last_gear = 8 if upshift else 1
        # seven shifts while the truck speeds up (about 87 s) or slows down (about 72 s)
        self.typical_s = 90.0 if upshift else 75.0

    def plant_settings(self) -> dict[str, str]:
        out = super().plant_settings()
        out.update(
            gear=format_setting(self.requested),
            vehicle_speed_kmh=format_setting(self.speed_kmh),
            engine_on=format_setting(self.engine_on),
        )
        return out

    def update(self, obs: Observation) -> BenchCommand:
        idle = obs.tcu_phase == Phase.IDLE and obs.current_gear == self.requested
        speed = obs.input_speed_rpm or 0.0
        if idle and self.requested != self.last_gear:
            if self.upshift and speed >= self.shift_rpm:
                self.requested += 1
            elif not self.upshift and speed <= self.shift_rpm:
                self.requested -= 1
        vehicle = obs.vehicle_speed_kmh or 0.0
        mode = self.mode_later if vehicle >= self.hybrid_above_kmh else self.mode_first
        if not self.upshift:
            mode = self.mode_later
        finished = obs.current_gear == self.last_gear and obs.tcu_phase == Phase.IDLE
        end = self._end_after_settle(obs, finished) or obs.t_ms >= self.settings.timeout_s * 1e3
        return self._command(
            run_state=RunState.END if end else RunState.RUN,
            drive_mode=mode,
            driver_torque_nm=self.torque_nm,
            requested_gear=self.requested,
        )


class Pickup(Scenario):
    """Simulation condition 3: a pickup (4th to neutral, the shift motor turning
    about 10 rad) requested by TC1's disengage request, with the actuator's
    parameters scaled and/or white noise on the shift resistance (plant settings).
    The motor angle is compared with the expected curve :data:`REFERENCE_RATE_RAD_S`."""

    #: the expected curve of the angle: from its value at t1 towards neutral at this
    #: rate, rad/s (the rate of the position reference both closed loops track)
    REFERENCE_RATE_RAD_S = 200.0

    def __init__(self, settings: Settings, request_ms: int = 500) -> None:
        super().__init__(settings)
        self.request_ms = request_ms
        self.typical_s = (request_ms + 500 + SETTLE_MS) / 1e3  # a pickup takes < 0.5 s

    def plant_settings(self) -> dict[str, str]:
        out = super().plant_settings()
        out.update(gear="4", vehicle_speed_kmh="40", engine_on="true")
        return out

    def update(self, obs: Observation) -> BenchCommand:
        disengage = obs.t_ms >= self.request_ms
        finished = (
            disengage
            and obs.current_gear == 0
            and obs.tcu_phase == Phase.IDLE
            and obs.shift_number > 0
        )
        end = self._end_after_settle(obs, finished) or obs.t_ms >= self.settings.timeout_s * 1e3
        return self._command(
            run_state=RunState.END if end else RunState.RUN,
            drive_mode=DriveMode.HYBRID,
            driver_torque_nm=self.settings.torque_demand_nm,
            requested_gear=4,
            disengage=disengage,
        )


@dataclass(frozen=True)
class ScenarioSpec:
    """A named scenario: defaults and a factory."""

    name: str
    description: str
    defaults: Settings
    build: Callable[[Settings], Scenario]
    parts: tuple[str, ...] = field(default_factory=tuple)  # for composite scenarios


def _sim3(s: Settings) -> Scenario:
    return Pickup(s)


def _sim1(s: Settings) -> Scenario:
    # condition 1: 4 -> 5, the EM starts the engine through the clutch during the shift
    return SingleShift(
        s, 4, 5, speed_kmh=40.0, engine_on=False,
        mode_before=DriveMode.EV, mode_after=DriveMode.HYBRID,
    )


def _sim2(s: Settings) -> Scenario:
    # condition 2: climbing, engine running, hybrid mode
    return SingleShift(
        s, 4, 5, speed_kmh=40.0, engine_on=True,
        mode_before=DriveMode.HYBRID, mode_after=DriveMode.HYBRID,
    )


def _accel(s: Settings) -> Scenario:
    return GearSweep(
        s,
        upshift=True,
        speed_kmh=0.0,
        shift_rpm=1500.0,
        engine_on=False,
        mode_first=DriveMode.EV,
        mode_later=DriveMode.HYBRID,
        hybrid_above_kmh=15.0,
        torque_nm=s.torque_demand_nm,
    )


def _decel(s: Settings) -> Scenario:
    return GearSweep(
        s,
        upshift=False,
        speed_kmh=80.0,
        shift_rpm=900.0,
        engine_on=True,
        mode_first=DriveMode.HYBRID,
        mode_later=DriveMode.HYBRID,
        hybrid_above_kmh=0.0,
        torque_nm=-s.torque_demand_nm,
    )


SCENARIOS: dict[str, ScenarioSpec] = {
    spec.name: spec
    for spec in (
        ScenarioSpec(
            "sim1",
            "4->5 upshift, flat, 25 t, engine started through the clutch "
            "during the shift (condition 1, Table 3)",
            Settings(),
            _sim1,
        ),
        ScenarioSpec(
            "sim2-heavy",
            "4->5 upshift climbing 5 deg, 25 t (condition 2)",
            Settings(grade_deg=5.0, torque_demand_nm=1500.0),
            _sim2,
        ),
        ScenarioSpec(
            "sim2-light",
            "4->5 upshift climbing 5 deg, 9.2 t (condition 2)",
            Settings(mass_kg=9_200.0, grade_deg=5.0, torque_demand_nm=1000.0),
            _sim2,
        ),
        ScenarioSpec(
            "sim3-param",
            "pickup of about 10 rad, actuator parameters -10 %, white noise on the shift "
            "resistance (condition 3, Fig. 16)",
            Settings(actuator_scale=0.9, shift_noise_std_n=100.0, torque_demand_nm=400.0),
            _sim3,
        ),
        ScenarioSpec(
            "sim3-noise",
            "the same pickup with the noise only (condition 3, Fig. 17)",
            Settings(shift_noise_std_n=100.0, torque_demand_nm=400.0),
            _sim3,
        ),
        ScenarioSpec(
            "bench-accel",
            "EV launch, hybrid at speed, upshifts 1->8 (Tables 4-6)",
            Settings(torque_demand_nm=1200.0, timeout_s=120.0),
            _accel,
        ),
        ScenarioSpec(
            "bench-decel",
            "downshifts 8->1 while decelerating (Fig. 18)",
            Settings(torque_demand_nm=1200.0, timeout_s=120.0),
            _decel,
        ),
    )
}
COMPOSITES = {"bench": ("bench-accel", "bench-decel")}


def expand(names: list[str]) -> list[str]:
    """Scenario names with composites expanded, in order, without repeats.

    :raises ScenarioError: for an unknown name (the message lists the valid ones).
    """
    out: list[str] = []
    for name in names:
        parts = COMPOSITES.get(name, (name,))
        for part in parts:
            if part not in SCENARIOS:
                valid = ", ".join([*SCENARIOS, *COMPOSITES])
                raise ScenarioError(f"unknown scenario {name!r}; valid: {valid}")
            if part not in out:
                out.append(part)
    return out


def build(name: str, values: Mapping[str, SettingValue]) -> Scenario:
    """The scenario ``name`` with typed ``--set`` values (:func:`parse_sets`) applied;
    the plant settings it makes are checked against the plant's table too, so that a
    run that starts has settings the plant takes.

    :raises ScenarioError: an unknown scenario.
    :raises SettingError: an unknown setting, or one out of the scenario's or the
        plant's range.
    """
    spec = SCENARIOS.get(name)
    if spec is None:
        raise ScenarioError(f"unknown scenario {name!r}; valid: {', '.join(SCENARIOS)}")
    scenario = spec.build(Settings.with_values(spec.defaults, values))
    PlantConfig.from_overrides(scenario.plant_settings())
    return scenario
