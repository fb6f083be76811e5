
"""Scenarios of docs/design.md section 7 as small pure state machines.

A scenario says how the plant starts (``plant-node --set`` settings) and, every
50 ms bench tick, turns what the bench sees on the bus
(:class:`Observation`) into what it commands (:class:`BenchCommand`: BENCH_CTRL,
TC1, LMC_CMD). No I/O, time passed in.

What a scenario is, is data: a TOML file (:mod:`bench.scenario_file`); the built-in
ones are shipped in ``bench/scenario_data/``. The API ``bench run`` and ``bench sweep``
use (stable)::

    load(ref: str | Path) -> ScenarioSpec        # a built-in name, or a .toml path
    keys(spec: ScenarioSpec) -> dict[str, Allowed | Choice]   # what --set may change
    parse_sets(items: Sequence[str], spec: ScenarioSpec | None = None)
        -> dict[str, KeyValue]                     # --set texts, typed and checked
    build(spec: ScenarioSpec | str, values: Mapping[str, KeyValue]) -> Scenario
    SCENARIOS: dict[str, ScenarioSpec]             # the built-ins, by name
    expand(names: list[str]) -> list[str]          # composites (bench) expanded

Every error is a :class:`~plant_node.config.SettingError` (a ``ValueError``) of one
line naming the file or flag and the key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench import scenario_file
from bench.scenario_file import (
    Choice,
    KeyValue,
    ScenarioFileError,
    ScenarioSpec,
    demand_at,
    keys,
)
from dbc.enums import DriveMode, Phase, RunState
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

__all__ = [
    "SCENARIOS",
    "BenchCommand",
    "Choice",
    "KeyValue",
    "Observation",
    "Scenario",
    "ScenarioError",
    "ScenarioFileError",
    "ScenarioSpec",
    "Settings",
    "build",
    "expand",
    "keys",
    "load",
    "parse_sets",
]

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
    torque_demand_nm: float = setting(800.0, scenario_file.number("torque_demand_nm"))
    #: a scenario that does not end by then is cut, s
    timeout_s: float = setting(30.0, scenario_file.number("timeout_s"))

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


def parse_sets(
    items: Sequence[str], spec: ScenarioSpec | None = None
) -> dict[str, KeyValue]:
    """``bench run --set KEY=VALUE`` flags as typed values, each checked against the
    keys of ``spec`` (:func:`keys`), or of the whole namespace when ``None`` (a
    repeated key, an unknown key, a text that is not of the key's kind, a value out of
    range: :class:`~plant_node.config.SettingError`, one line; an unknown key lists the
    valid ones)."""
    table = keys(spec) if spec is not None else scenario_file.namespace()
    return scenario_file.parse_sets(items, table)


@dataclass(frozen=True)
class Origin:
    """Where a built scenario came from, for metrics.json: the file and its SHA-256,
    the built-in's name, and every key's value the run used."""

    path: str
    sha256: str
    builtin: str | None
    values: Mapping[str, KeyValue]

    def as_json(self) -> dict[str, object]:
        return {
            "path": self.path,
            "builtin": self.builtin,
            "sha256": self.sha256,
            "values": dict(self.values),
        }


class Scenario:
    """Base: constant commands, ended by :meth:`update` returning ``RunState.END``.

    :ivar extra_load_nm: the load motor's extra torque at the gearbox output, Nm
        (LMC_CMD and the plant's start value).
    :ivar rolling_resistance, drag_coefficient: the road load's f and C_D (eq. 6), the
        plant's settings for the run.
    :ivar profile: the driver's demand as (t_s, Nm) points (``None``: the constant
        ``settings.torque_demand_nm``); :attr:`braking` applies the negative.
    :ivar origin: the file it was built from (``None``: built in code).
    """

    name = "base"
    description = ""
    extra_load_nm = 0.0
    #: the road load's coefficients f and C_D of eq. 6 (the plant's defaults, Table 2)
    rolling_resistance = 0.004
    drag_coefficient = 0.5
    profile: tuple[tuple[float, float], ...] | None = None
    braking = False
    origin: Origin | None = None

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
            "extra_load_torque_nm": format_setting(self.extra_load_nm),
            "rolling_resistance": format_setting(self.rolling_resistance),
            "drag_coefficient": format_setting(self.drag_coefficient),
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
        base = BenchCommand(mass_kg=s.mass_kg, grade_deg=s.grade_deg,
                            extra_load_nm=self.extra_load_nm)
        return dataclasses.replace(base, **changes)  # type: ignore[arg-type]

    def demand_nm(self, t_ms: int, constant: float) -> float:
        """The driver's demand at the gearbox input at ``t_ms``, Nm: the profile's, or
        ``constant``; negated when braking."""
        demand = constant if self.profile is None else demand_at(self.profile, t_ms)
        return -demand if self.braking else demand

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

    def unfinished(self) -> str | None:
        """What the scenario asked for and did not get, in one phrase; ``None`` once it
        has reached its goal (its last shift made and the TCU back to idle). A run
        that ends on its time-out short of the goal is not valid (bench.verdict): a
        refused or never-started shift is not a completed one."""
        if self.done_at is not None:
            return None
        return f"{self.goal()} was not made by the run's {self.settings.timeout_s:g} s time-out"

    def goal(self) -> str:
        """The scenario's goal in one phrase (for :meth:`unfinished`)."""
        return "its goal"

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

    def goal(self) -> str:
        return (f"the shift {self.start_gear}->{self.target_gear} requested at "
                f"{self.request_ms / 1e3:g} s")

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
            driver_torque_nm=self.demand_nm(obs.t_ms, self.settings.torque_demand_nm),
            requested_gear=requested,
        )


class GearSweep(Scenario):
    """Shifts through the gears while driving: up from ``first_gear`` (``bench-accel``:
    1 to 8) or down (``bench-decel``: 8 to 1) to ``last_gear``, one request whenever
    the TCU is idle and the input shaft passes the shift point.

    :param torque_nm: the driver's demand at the gearbox input, Nm (what a profile
        replaces); given as is, not negated by :attr:`braking`.
    """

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
        first_gear: int | None = None,
        last_gear: int | None = None,
    ) -> None:
        super().__init__(settings)
        self.upshift, self.speed_kmh, self.shift_rpm = upshift, speed_kmh, shift_rpm
        self.engine_on, self.mode_first, self.mode_later = engine_on, mode_first, mode_later
        self.hybrid_above_kmh, self.torque_nm = hybrid_above_kmh, torque_nm
        self.requested = first_gear if first_gear is not None else (1 if upshift else 8)
        if last_gear is None:
            last_gear = 8 if upshift else 1
        self.last_gear = last_gear
        self.first_gear = self.requested
        #: the gear the TCU last reported (ETC2), for :meth:`unfinished`
        self.gear_seen: int | None = None
        # seven shifts while the truck speeds up (about 87 s) or slows down (about 72 s)
        shifts = abs(self.last_gear - self.requested)
        self.typical_s = (90.0 if upshift else 75.0) * shifts / 7

    def unfinished(self) -> str | None:
        if self.done_at is not None:
            return None
        return (f"the sweep {self.first_gear}->{self.last_gear} ended in gear "
                f"{self.gear_seen if self.gear_seen is not None else '-'} at the run's "
                f"{self.settings.timeout_s:g} s time-out")

    def plant_settings(self) -> dict[str, str]:
        out = super().plant_settings()
        out.update(
            gear=format_setting(self.requested),
            vehicle_speed_kmh=format_setting(self.speed_kmh),
            engine_on=format_setting(self.engine_on),
        )
        return out

    def update(self, obs: Observation) -> BenchCommand:
        if obs.current_gear is not None:
            self.gear_seen = obs.current_gear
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
        demand = self.torque_nm
        if self.profile is not None:
            demand = self.demand_nm(obs.t_ms, 0.0)
        return self._command(
            run_state=RunState.END if end else RunState.RUN,
            drive_mode=mode,
            driver_torque_nm=demand,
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

    def __init__(
        self,
        settings: Settings,
        request_ms: int = 500,
        start_gear: int = 4,
        speed_kmh: float = 40.0,
        engine_on: bool = True,
        mode: DriveMode = DriveMode.HYBRID,
    ) -> None:
        super().__init__(settings)
        self.request_ms = request_ms
        self.start_gear, self.speed_kmh, self.engine_on = start_gear, speed_kmh, engine_on
        self.mode = mode
        self.typical_s = (request_ms + 500 + SETTLE_MS) / 1e3  # a pickup takes < 0.5 s

    def goal(self) -> str:
        return f"the pickup {self.start_gear}->neutral requested at {self.request_ms / 1e3:g} s"

    def plant_settings(self) -> dict[str, str]:
        out = super().plant_settings()
        out.update(
            gear=format_setting(self.start_gear),
            vehicle_speed_kmh=format_setting(self.speed_kmh),
            engine_on=format_setting(self.engine_on),
        )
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
            drive_mode=self.mode,
            driver_torque_nm=self.demand_nm(obs.t_ms, self.settings.torque_demand_nm),
            requested_gear=self.start_gear,
            disengage=disengage,
        )


def _mode(value: KeyValue) -> DriveMode:
    return DriveMode[str(value).upper()]


def _from_spec(spec: ScenarioSpec) -> Scenario:
    """The state machine of a checked spec."""
    v = spec.values
    settings = Settings(**{name: v[name] for name in Settings.table()})  # type: ignore[arg-type]
    start, speed, engine_on = int(v["start_gear"]), float(v["speed_kmh"]), bool(v["engine_on"])
    scenario: Scenario
    if spec.schedule == "single":
        scenario = SingleShift(
            settings, start, int(v["target_gear"]), speed_kmh=speed, engine_on=engine_on,
            mode_before=_mode(v["drive_mode"]), mode_after=_mode(v["mode_after"]),
            request_ms=int(v["request_ms"]),
        )
    elif spec.schedule == "sweep":
        target = int(v["target_gear"])
        scenario = GearSweep(
            settings,
            upshift=target > start,
            speed_kmh=speed,
            shift_rpm=float(v["shift_rpm"]),
            engine_on=engine_on,
            mode_first=_mode(v["drive_mode"]),
            mode_later=_mode(v["mode_after"]),
            hybrid_above_kmh=float(v["mode_switch_kmh"]),
            torque_nm=-settings.torque_demand_nm if v["braking"] else settings.torque_demand_nm,
            first_gear=start,
            last_gear=target,
        )
    else:
        scenario = Pickup(settings, int(v["request_ms"]), start, speed, engine_on,
                          _mode(v["drive_mode"]))
    scenario.extra_load_nm = float(v["extra_load_nm"])
    scenario.rolling_resistance = float(v["rolling_resistance"])
    scenario.drag_coefficient = float(v["drag_coefficient"])
    scenario.braking = bool(v["braking"])
    scenario.profile = spec.profile
    scenario.name, scenario.description = spec.name, spec.description
    path = scenario_file.builtin_label(spec.builtin) if spec.builtin else str(spec.path)
    scenario.origin = Origin(path, spec.sha256, spec.builtin, dict(v))
    return scenario


#: the built-in scenarios, read from their shipped files (bench/scenario_data/)
SCENARIOS: dict[str, ScenarioSpec] = scenario_file.load_builtins()
COMPOSITES = {"bench": ("bench-accel", "bench-decel")}


def load(ref: str | Path) -> ScenarioSpec:
    """A built-in scenario by name, or a scenario file by path (a ``Path``, or a text
    that names a ``.toml`` file or has a ``/``).

    :raises ScenarioError: an unknown built-in name (the valid ones listed).
    :raises ScenarioFileError: the file cannot be read or fails its checks.
    """
    if isinstance(ref, Path) or ref.endswith(".toml") or "/" in ref:
        return scenario_file.read(Path(ref))
    spec = SCENARIOS.get(ref)
    if spec is None:
        raise ScenarioError(f"unknown scenario {ref!r}; valid: {', '.join(SCENARIOS)}")
    return spec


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


def build(spec: ScenarioSpec | str, values: Mapping[str, KeyValue]) -> Scenario:
    """The scenario ``spec`` (or the built-in of that name) with typed ``--set`` values
    (:func:`parse_sets`) applied; the plant settings it makes are checked against the
    plant's table too, so that a run that starts has settings the plant takes.

    :raises ScenarioError: an unknown built-in name.
    :raises SettingError: a key the scenario does not have, a value out of the
        scenario's or the plant's range, keys that disagree (one line).
    """
    if isinstance(spec, str):
        spec = load(spec)
    scenario = _from_spec(scenario_file.with_values(spec, values))
    PlantConfig.from_overrides(scenario.plant_settings())
    return scenario
