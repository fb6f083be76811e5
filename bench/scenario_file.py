"""Scenario files: a scenario as TOML data, read and checked here (docs/design.md section 7).

A file has a few tables; every key in them is unique across the tables, so that one flat
namespace (:data:`KEYS`) serves the file, ``bench run --set KEY=VALUE`` and
``bench sweep``. Which table a key sits in is for the reader; a key in the wrong table is
an error that names the right one::

    description = "4->5 upshift, flat, 25 t (condition 1)"   # optional; name = the stem

    [start]    start_gear, speed_kmh, engine_on, drive_mode
    [vehicle]  mass_kg, grade_deg, rolling_resistance, drag_coefficient, extra_load_nm
    [driver]   torque_demand_nm or demand_profile = [[t_s, Nm], ...], braking
    [shift]    schedule = "single" | "sweep" | "pickup", and by schedule:
               single: target_gear, request_ms, mode_after
               sweep:  target_gear (the last gear), shift_rpm, mode_after, mode_switch_kmh
               pickup: request_ms
    [actuator] actuator_scale, shift_noise_std_n, seed
    [run]      timeout_s

The checks are the project's settings tables (:class:`plant_node.config.Allowed` in field
metadata, as ``--set`` uses): the keys the scenario hands to the plant take the plant's
entries, the others have their own here, and the drive modes are a :class:`Choice`.
A schema library (pydantic) would have been a second description of the same ranges,
with messages of its own shape; these checks give the one-line
``FILE: table.key=VALUE: problem, allowed RANGE`` the CLI prints, from the one table.

Everything here is pure data; :mod:`bench.scenarios` turns a :class:`ScenarioSpec` into
the state machine that runs (:func:`bench.scenarios.build`).

API (for ``bench sweep``), all in :mod:`bench.scenarios`::

    load(ref: str | Path) -> ScenarioSpec              # a built-in name or a .toml file
    keys(spec: ScenarioSpec) -> dict[str, Allowed | Choice]  # what --set may change
    parse_sets(items: Sequence[str], spec: ScenarioSpec | None = None)
        -> dict[str, KeyValue]                           # --set texts, typed, checked
    build(spec: ScenarioSpec | str, values: Mapping[str, KeyValue]) -> Scenario
    namespace() -> dict[str, Allowed | Choice]           # every key (here, this module)

A :class:`ScenarioSpec` has ``name``, ``schedule``, ``values`` (every key of its schedule,
typed), ``path``, ``builtin`` and ``sha256``; a built scenario's ``origin.as_json()`` is
what metrics.json records of it. Errors are :class:`ScenarioFileError` /
:class:`~plant_node.config.SettingError` (``ValueError``), one line.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

from dbc.enums import DriveMode
from plant_node.config import Allowed, PlantConfig, SettingError, allowed_values

#: a key's value: a number, a flag or a name (a drive mode)
KeyValue = int | float | bool | str
#: the built-in scenarios' files, in the bench package
DATA = "scenario_data"
BUILTIN_ORDER = (
    "sim1", "sim2-heavy", "sim2-light", "sim3-param", "sim3-noise",
    "bench-accel", "bench-decel", "upshift-2-3", "downshift-5-4",
)
SCHEDULES = ("single", "sweep", "pickup")


class ScenarioFileError(SettingError):
    """A scenario file cannot be used: one line naming the file and the key."""


@dataclass(frozen=True)
class Choice:
    """One of a few names (a drive mode, a schedule), the counterpart of
    :class:`~plant_node.config.Allowed` for a key whose value is a word."""

    choices: tuple[str, ...]
    why: str
    kind: Literal["choice"] = "choice"

    def describe(self) -> str:
        return f"one of {', '.join(self.choices)}"

    def parse(self, text: str) -> str:
        value = text.strip().lower()
        problem = self.problem(value)
        if problem is not None:
            raise ValueError(problem)
        return value

    def problem(self, value: object) -> str | None:
        if not isinstance(value, str):
            return "not a name"
        return None if value in self.choices else "not one of them"


Key = Allowed | Choice


def _plant(name: str) -> Allowed:
    return allowed_values(PlantConfig)[name]


_MODE = Choice(
    tuple(m.name.lower() for m in DriveMode),
    "BENCH_CTRL DriveModeReq: electric only, engine and EM, engine only",
)
#: every key: its table, its allowed values; the order is the --set help's
KEYS: dict[str, tuple[str, Key]] = {
    "start_gear": ("start", _plant("gear")),
    "speed_kmh": ("start", _plant("vehicle_speed_kmh")),
    "engine_on": ("start", _plant("engine_on")),
    "drive_mode": ("start", _MODE),
    "mass_kg": ("vehicle", _plant("mass_kg")),
    "grade_deg": ("vehicle", _plant("grade_deg")),
    "rolling_resistance": ("vehicle", _plant("rolling_resistance")),
    "drag_coefficient": ("vehicle", _plant("drag_coefficient")),
    "extra_load_nm": ("vehicle", Allowed.number(
        -13_107.0, 13_107.0, "Nm",
        "the load motor's extra torque at the gearbox output, positive against the motion "
        "(adds to the road load of eq. 6): LMC_CMD ExtraLoadTorque's range",
    )),
    "torque_demand_nm": ("driver", Allowed.number(
        -2_900.0, 2_900.0, "Nm",
        "the engine's 2300 Nm full load plus the EM's 600 Nm peak at the gearbox input, "
        "either sign (negative: braking); inside BENCH_CTRL DriverTorqueDemand (+-6553 Nm)",
    )),
    "braking": ("driver", Allowed.boolean(
        "the driver brakes: the demand at the gearbox input is the negative of "
        "torque_demand_nm (or of the profile); bench-decel regenerates so"
    )),
    "target_gear": ("shift", _plant("gear")),
    "request_ms": ("shift", Allowed.integer(
        0, 600_000, "when the shift is asked for, ms after the start; under timeout_s"
    )),
    "mode_after": ("shift", _MODE),
    "shift_rpm": ("shift", Allowed.number(
        0.0, 3_500.0, "rpm",
        "the input shaft speed at which the next gear is asked for (up: at or above it, "
        "down: at or below it); the EM's 3500 rpm maximum bounds the shaft",
    )),
    "mode_switch_kmh": ("shift", _plant("vehicle_speed_kmh")),
    "actuator_scale": ("actuator", _plant("actuator_scale")),
    "shift_noise_std_n": ("actuator", _plant("shift_noise_std_n")),
    "seed": ("actuator", _plant("seed")),
    "timeout_s": ("run", Allowed.number(
        1.0, 600.0, "s",
        "past the first shift request (0.5 s into sim1, sim2 and sim3: a shorter cap ends "
        "them before they shift); ten minutes is seven times the longest scenario "
        "(bench-accel, about 87 s; cap 120 s) and about 25 MB of log",
    )),
}
#: file-only keys (not a --set value): the table they sit in
FILE_ONLY = {"schedule": "shift", "demand_profile": "driver"}
TABLES = ("start", "vehicle", "driver", "shift", "actuator", "run")
TOP_LEVEL = ("name", "description")

#: the keys every schedule has, with the value a file may leave out
COMMON_DEFAULTS: dict[str, KeyValue] = {
    "start_gear": 4,
    "speed_kmh": 40.0,
    "engine_on": True,
    "drive_mode": "hybrid",
    "mass_kg": 25_000.0,
    "grade_deg": 0.0,
    "rolling_resistance": 0.004,
    "drag_coefficient": 0.5,
    "extra_load_nm": 0.0,
    "torque_demand_nm": 800.0,
    "braking": False,
    "actuator_scale": 1.0,
    "shift_noise_std_n": 0.0,
    "seed": 0,
    "timeout_s": 30.0,
}
#: each schedule's own keys, with their defaults (``None``: the file must give it)
SCHEDULE_KEYS: dict[str, dict[str, KeyValue | None]] = {
    "single": {"target_gear": None, "request_ms": 500, "mode_after": None},
    "sweep": {"target_gear": None, "shift_rpm": None, "mode_after": None,
              "mode_switch_kmh": 0.0},
    "pickup": {"request_ms": 500},
}


@dataclass(frozen=True)
class ScenarioSpec:
    """A scenario as data: its name, schedule and every key's value, checked.

    :ivar values: every key of the schedule (:func:`keys`), typed: the file's value or
        the default.
    :ivar profile: the driver's demand as (t_s, Nm) points, linear between them and
        held outside (``None``: the constant ``torque_demand_nm``).
    :ivar path: the file it was read from.
    :ivar builtin: the name of the built-in it is (``None``: a user's file).
    :ivar sha256: of the file's bytes.
    """

    name: str
    description: str
    schedule: str
    values: Mapping[str, KeyValue]
    profile: tuple[tuple[float, float], ...] | None = None
    path: Path | None = None
    builtin: str | None = None
    sha256: str = ""
    #: the keys the file itself gives (the others are defaults)
    given: frozenset[str] = field(default_factory=frozenset)

    @property
    def source(self) -> str:
        """Where it came from: ``built-in sim1`` or the file's path."""
        return f"built-in {self.builtin}" if self.builtin else str(self.path)


def number(name: str) -> Allowed:
    """The :class:`Allowed` of a key that is a number or a flag (not a :class:`Choice`).

    :raises TypeError: the key is a choice (a bug of the caller).
    """
    key = KEYS[name][1]
    if not isinstance(key, Allowed):
        raise TypeError(f"{name} is a choice, not a number")
    return key


def keys(spec: ScenarioSpec) -> dict[str, Key]:
    """The keys of ``spec`` that ``--set`` may change (its schedule's), in namespace order."""
    own = set(COMMON_DEFAULTS) | set(SCHEDULE_KEYS[spec.schedule])
    return {name: allowed for name, (_, allowed) in KEYS.items() if name in own}


def namespace() -> dict[str, Key]:
    """Every key of any schedule (the ``--set`` namespace)."""
    return {name: allowed for name, (_, allowed) in KEYS.items()}


def _typed(key: Key, value: object) -> KeyValue:
    """A TOML value as the key's type (an integer given for a real number is its float,
    so a run from a file records 25000.0 as the code's default did)."""
    if isinstance(key, Allowed) and key.kind == "float" and type(value) is int:
        return float(value)
    return value  # type: ignore[return-value]  # checked by key.problem before use


def check_value(label: str, name: str, value: object) -> KeyValue:
    """``value`` as key ``name``, typed, or :class:`ScenarioFileError`
    ``LABEL table.name=VALUE: problem, allowed RANGE``."""
    table, key = KEYS[name]
    typed = _typed(key, value)
    problem = key.problem(typed)
    if problem is not None:
        raise ScenarioFileError(
            f"{label}: {table}.{name}={_show(value)}: {problem}, allowed {key.describe()}"
        )
    return typed


def _show(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _profile(label: str, raw: object) -> tuple[tuple[float, float], ...]:
    where = f"{label}: driver.demand_profile"
    demand = number("torque_demand_nm")
    if not isinstance(raw, list) or not raw:
        raise ScenarioFileError(f"{where}: not a list of [t_s, Nm] points")
    points: list[tuple[float, float]] = []
    for index, point in enumerate(raw):
        if (
            not isinstance(point, list)
            or len(point) != 2
            or any(isinstance(v, bool) or not isinstance(v, int | float) for v in point)
        ):
            raise ScenarioFileError(f"{where}[{index}]: not a [t_s, Nm] pair of numbers")
        t_s, nm = float(point[0]), float(point[1])
        if not math.isfinite(t_s) or t_s < 0.0:
            raise ScenarioFileError(f"{where}[{index}]: t_s={point[0]!r} is not a time >= 0")
        if points and t_s <= points[-1][0]:
            raise ScenarioFileError(
                f"{where}[{index}]: t_s={point[0]!r} is not after the point before "
                f"({points[-1][0]!r}): times must increase"
            )
        problem = demand.problem(nm)
        if problem is not None:
            raise ScenarioFileError(
                f"{where}[{index}]: {point[1]!r} Nm: {problem}, allowed {demand.describe()}"
            )
        points.append((t_s, nm))
    return tuple(points)


def parse(data: Mapping[str, object], label: str, name: str) -> ScenarioSpec:
    """A scenario from a TOML document's tables, checked.

    :param label: how messages name the document (its path).
    :param name: the name when the document gives none (the file's stem).
    :raises ScenarioFileError: one line ``LABEL: table.key...: problem``.
    """
    given: dict[str, object] = {}
    description = ""
    for top, content in data.items():
        if top in TOP_LEVEL:
            if not isinstance(content, str) or not content.strip():
                raise ScenarioFileError(f"{label}: {top}: not a text")
            if top == "name":
                name = content
            else:
                description = content
            continue
        if top not in TABLES:
            home = KEYS.get(top, (FILE_ONLY.get(top),))[0]
            if home is not None:
                raise ScenarioFileError(f"{label}: {top}: belongs in [{home}]")
            raise ScenarioFileError(
                f"{label}: {top}: unknown table; valid: {', '.join(TABLES)} "
                f"(and {', '.join(TOP_LEVEL)} at the top)"
            )
        if not isinstance(content, dict):
            raise ScenarioFileError(f"{label}: {top}: not a table ([{top}])")
        for key, value in content.items():
            home = KEYS[key][0] if key in KEYS else FILE_ONLY.get(key)
            if home is None:
                valid = [k for k, (t, _) in KEYS.items() if t == top]
                valid += [k for k, t in FILE_ONLY.items() if t == top]
                raise ScenarioFileError(
                    f"{label}: {top}.{key}: unknown key; valid in [{top}]: {', '.join(valid)}"
                )
            if home != top:
                raise ScenarioFileError(f"{label}: {top}.{key}: belongs in [{home}]")
            given[key] = value
    schedule = given.pop("schedule", None)
    if schedule is None:
        raise ScenarioFileError(
            f"{label}: shift.schedule: missing; give one of {', '.join(SCHEDULES)}"
        )
    if schedule not in SCHEDULES:
        raise ScenarioFileError(
            f"{label}: shift.schedule={_show(schedule)}: not one of {', '.join(SCHEDULES)}"
        )
    profile = None
    if "demand_profile" in given:
        if "torque_demand_nm" in given:
            raise ScenarioFileError(
                f"{label}: driver.demand_profile: give it or driver.torque_demand_nm, not both"
            )
        profile = _profile(label, given.pop("demand_profile"))
    own = SCHEDULE_KEYS[str(schedule)]
    for key in given:
        if key not in COMMON_DEFAULTS and key not in own:
            raise ScenarioFileError(
                f"{label}: {KEYS[key][0]}.{key}: not a key of schedule {schedule!s} "
                f"(its own: {', '.join(own)})"
            )
    values: dict[str, KeyValue] = {}
    for key, default in {**COMMON_DEFAULTS, **own}.items():
        if key in given:
            values[key] = check_value(label, key, given[key])
        elif default is None:
            raise ScenarioFileError(
                f"{label}: {KEYS[key][0]}.{key}: missing (schedule {schedule!s} needs it)"
            )
        else:
            values[key] = default
    spec = ScenarioSpec(name, description, str(schedule), values, profile,
                        given=frozenset(given))
    check_consistent(spec, label)
    return spec


def check_consistent(spec: ScenarioSpec, label: str) -> None:
    """What no single key's range says: the keys of a spec agree with each other.

    :raises ScenarioFileError: one line naming the keys.
    """
    v = spec.values
    start = v["start_gear"]
    if spec.schedule in ("single", "sweep"):
        target = v["target_gear"]
        if target == start:
            raise ScenarioFileError(
                f"{label}: shift.target_gear={target}: the start gear "
                f"(start.start_gear={start}); a shift needs another gear"
            )
    if spec.schedule == "sweep" and 0 in (start, v["target_gear"]):
        raise ScenarioFileError(
            f"{label}: a sweep shifts between gears 1..8 (start.start_gear={start}, "
            f"shift.target_gear={v['target_gear']}); neutral is the pickup's"
        )
    if spec.schedule == "pickup" and start == 0:
        raise ScenarioFileError(
            f"{label}: start.start_gear=0: a pickup starts in a gear (1..8)"
        )
    if "request_ms" in v:
        request = v["request_ms"]
        timeout = v["timeout_s"]
        if not isinstance(request, int) or not isinstance(timeout, float | int):
            raise ScenarioFileError(f"{label}: request_ms, timeout_s: not numbers")
        if request >= timeout * 1e3:
            raise ScenarioFileError(
                f"{label}: shift.request_ms={request}: not before the time-out "
                f"(run.timeout_s={timeout!r}): the run would end before the request"
            )


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read(path: Path, builtin: str | None = None) -> ScenarioSpec:
    """The scenario in the TOML file ``path``, checked.

    :raises ScenarioFileError: the file cannot be read, is not TOML, or a key is
        unknown, of the wrong type, out of range or inconsistent (one line naming the
        file and the key).
    """
    label = builtin_label(builtin) if builtin else str(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioFileError(f"{label}: cannot read: {exc.strerror}") from None
    try:
        document = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioFileError(f"{label}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioFileError(f"{label}: not TOML: {exc}") from None
    spec = parse(document, label, path.stem)
    return ScenarioSpec(
        spec.name, spec.description, spec.schedule, spec.values, spec.profile,
        path=path, builtin=builtin, sha256=sha256(data), given=spec.given,
    )


def builtin_label(name: str) -> str:
    return f"bench/{DATA}/{name}.toml"


def builtin_path(name: str) -> Path:
    """The shipped file of a built-in scenario (inside the installed package)."""
    return Path(str(resources.files("bench") / DATA / f"{name}.toml"))


def load_builtins() -> dict[str, ScenarioSpec]:
    """Every shipped scenario, by name, in :data:`BUILTIN_ORDER`.

    :raises ScenarioFileError: a shipped file is missing or broken (a packaging bug).
    """
    out: dict[str, ScenarioSpec] = {}
    for name in BUILTIN_ORDER:
        spec = read(builtin_path(name), builtin=name)
        if spec.name != name:
            raise ScenarioFileError(f"{builtin_label(name)}: name={spec.name!r}, not {name!r}")
        out[name] = spec
    return out


def with_values(
    spec: ScenarioSpec, values: Mapping[str, KeyValue], label: str = "--set"
) -> ScenarioSpec:
    """``spec`` with typed values applied (a ``--set torque_demand_nm`` replaces a
    demand profile by that constant), checked as a file is.

    :raises ScenarioFileError: a key the spec's schedule does not have, a value out of
        range, keys that disagree.
    """
    own = keys(spec)
    merged = dict(spec.values)
    for key, value in values.items():
        if key not in own:
            if key in KEYS or key in FILE_ONLY:
                raise ScenarioFileError(
                    f"{label} {key}: {spec.name} ({spec.source}, schedule {spec.schedule}) "
                    f"has no {key}; its keys: {', '.join(own)}"
                )
            raise ScenarioFileError(
                f"{label} {key}: unknown setting; valid: {', '.join(namespace())}"
            )
        merged[key] = check_value(f"{label} ({spec.name})", key, value)
    profile = None if "torque_demand_nm" in values else spec.profile
    out = ScenarioSpec(spec.name, spec.description, spec.schedule, merged, profile,
                       spec.path, spec.builtin, spec.sha256, spec.given)
    check_consistent(out, f"{spec.source} with {label}")
    return out


def parse_sets(items: Sequence[str], table: Mapping[str, Key]) -> dict[str, KeyValue]:
    """``--set KEY=VALUE`` texts as typed values against ``table`` (the message shapes of
    :func:`plant_node.config.read_settings`: unknown, repeated, malformed, out of range).

    :raises SettingError: one line naming the flag.
    """
    out: dict[str, KeyValue] = {}
    texts: dict[str, str] = {}
    for raw in items:
        key, sep, text = raw.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key:
            raise SettingError(f"--set {raw}: needs KEY=VALUE")
        item = f"--set {key}={text}"
        if key in FILE_ONLY:
            raise SettingError(f"{item}: {key} is given in a scenario file only")
        allowed = table.get(key)
        if allowed is None:
            raise SettingError(f"{item}: unknown setting; valid: {', '.join(table)}")
        if key in out:
            raise SettingError(f"{item}: {key} is given twice (also {key}={texts[key]})")
        try:
            out[key] = allowed.parse(text)
        except ValueError as exc:
            raise SettingError(f"{item}: {exc}, allowed {allowed.describe()}") from None
        texts[key] = text
    return out


def demand_at(profile: Sequence[tuple[float, float]], t_ms: int) -> float:
    """The profile's demand at ``t_ms``, Nm: linear between its points, held before the
    first and after the last."""
    t_s = t_ms / 1e3
    if t_s <= profile[0][0]:
        return profile[0][1]
    for (t0, v0), (t1, v1) in itertools.pairwise(profile):
        if t_s <= t1:
            return v0 + (v1 - v0) * (t_s - t0) / (t1 - t0)
    return profile[-1][1]
