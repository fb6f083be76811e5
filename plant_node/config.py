"""Initial state and scenario settings of the plant, and their ``--set`` overrides.

Every setting is a dataclass field whose metadata holds its :class:`Allowed` values
(:func:`setting`): the type, the range and the physical reason for it, next to the
default. That table is the one check of a settings class: construction
(``__post_init__``), ``plant-node --set`` and ``bench run --set``
(:func:`parse_sets`) all read it; :mod:`bench.scenarios` takes the plant's entries
for the settings it hands to the plant.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

#: the type of a setting's value
SettingValue = int | float | bool
T = TypeVar("T")
#: the key of a field's :class:`Allowed` in its metadata
ALLOWED = "allowed"


class SettingError(ValueError):
    """A setting is unknown, repeated, malformed or out of its range (one-line message
    naming the key, the value and what is allowed)."""


class PlantConfigError(SettingError):
    """A plant setting is unknown or out of range (one-line message)."""


_TRUE = frozenset({"1", "true", "yes", "on"})
_FALSE = frozenset({"0", "false", "no", "off"})


@dataclass(frozen=True)
class Allowed:
    """The values one setting may take: its kind and, for numbers, the closed range
    [lo, hi] with its unit and the physical reason for the bounds."""

    kind: Literal["float", "int", "bool"]
    lo: float
    hi: float
    unit: str
    why: str

    @classmethod
    def number(cls, lo: float, hi: float, unit: str, why: str) -> Allowed:
        """A finite real number in [lo, hi] (an integer is taken as its float)."""
        return cls("float", lo, hi, unit, why)

    @classmethod
    def integer(cls, lo: int, hi: int, why: str) -> Allowed:
        """An integer in [lo, hi]."""
        return cls("int", lo, hi, "", why)

    @classmethod
    def boolean(cls, why: str) -> Allowed:
        """true or false (also 1/0, yes/no, on/off on the command line)."""
        return cls("bool", 0, 1, "", why)

    def describe(self) -> str:
        """What is allowed, for messages: ``1000..60000 kg``, ``integers 0..8``."""
        if self.kind == "bool":
            return "true/false (1/0, yes/no, on/off)"
        if self.kind == "int":
            return f"integers {int(self.lo)}..{int(self.hi)}"
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.lo:g}..{self.hi:g}{unit}"

    def parse(self, text: str) -> SettingValue:
        """The typed value of ``text`` (a ``--set`` value), checked against the range.

        :raises ValueError: the problem, e.g. ``not a number`` or ``out of range``.
        """
        value: SettingValue
        raw = text.strip()
        if self.kind == "bool":
            if raw.lower() in _TRUE:
                return True
            if raw.lower() in _FALSE:
                return False
            raise ValueError("not true or false")
        if self.kind == "int":
            try:
                value = int(raw)
            except ValueError:
                raise ValueError("not an integer") from None
        else:
            try:
                value = float(raw)
            except ValueError:
                raise ValueError("not a number") from None
        problem = self.problem(value)
        if problem is not None:
            raise ValueError(problem)
        return value

    def problem(self, value: object) -> str | None:
        """What is wrong with ``value`` as this setting, or ``None``."""
        if self.kind == "bool":
            return None if isinstance(value, bool) else "not true or false"
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "not an integer" if self.kind == "int" else "not a number"
        if self.kind == "int" and not isinstance(value, int):
            return "not an integer"
        if isinstance(value, float) and not math.isfinite(value):
            return "not a finite number"
        if not self.lo <= value <= self.hi:
            return "out of range"
        return None


def setting(default: T, allowed: Allowed) -> T:
    """A settings field: its default, with its allowed values in the field's metadata."""
    problem = allowed.problem(default)
    if problem is not None:  # a table that contradicts its own default is a bug here
        raise TypeError(f"default {default!r}: {problem}, allowed {allowed.describe()}")
    return dataclasses.field(default=default, metadata={ALLOWED: allowed})


def allowed_values(cls: type) -> dict[str, Allowed]:
    """The table of a settings class: each field's :class:`Allowed`, in field order.

    :raises TypeError: a field without one (every setting must say what it allows).
    """
    out: dict[str, Allowed] = {}
    for f in dataclasses.fields(cls):
        allowed = f.metadata.get(ALLOWED)
        if not isinstance(allowed, Allowed):
            raise TypeError(f"{cls.__name__}.{f.name} has no allowed values")
        out[f.name] = allowed
    return out


def check_fields(instance: Any, label: str, error: type[SettingError]) -> None:
    """Check every field of a settings instance against its table.

    :raises SettingError: (of class ``error``) ``LABEL KEY=VALUE: problem, allowed ...``
        for the first field that fails.
    """
    for name, allowed in allowed_values(type(instance)).items():
        value = getattr(instance, name)
        problem = allowed.problem(value)
        if problem is not None:
            raise error(f"{label} {name}={value!r}: {problem}, allowed {allowed.describe()}")


def read_settings(
    pairs: Iterable[tuple[str, str]],
    table: Mapping[str, Allowed],
    label: str,
    error: type[SettingError] = SettingError,
) -> dict[str, SettingValue]:
    """Typed values of ``(key, text)`` pairs, each checked against ``table``.

    :param label: how the message names an item (``--set``, ``plant setting``).
    :raises SettingError: (of class ``error``), one line ``LABEL KEY=TEXT: problem``:
        an unknown key (the valid ones listed), a key given twice, a text that is not
        of the setting's kind, a value out of its range (the range given).
    """
    out: dict[str, SettingValue] = {}
    texts: dict[str, str] = {}
    for key, text in pairs:
        item = f"{label} {key}={text}"
        allowed = table.get(key)
        if allowed is None:
            raise error(f"{item}: unknown setting; valid: {', '.join(table)}")
        if key in out:
            raise error(f"{item}: {key} is given twice (also {key}={texts[key]})")
        try:
            out[key] = allowed.parse(text)
        except ValueError as exc:
            raise error(f"{item}: {exc}, allowed {allowed.describe()}") from None
        texts[key] = text
    return out


def parse_sets(
    items: Sequence[str], table: Mapping[str, Allowed], error: type[SettingError] = SettingError
) -> dict[str, SettingValue]:
    """``--set KEY=VALUE`` flags as typed values (:func:`read_settings`, in the order
    given; blanks around the key and the value are dropped).

    :raises SettingError: one line naming the flag and what is wrong, e.g.
        ``--set mass_kg=0: out of range, allowed 1000..60000 kg``.
    """
    pairs = []
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise error(f"--set {item}: needs KEY=VALUE")
        pairs.append((key.strip(), text.strip()))
    return read_settings(pairs, table, "--set", error)


def format_setting(value: SettingValue) -> str:
    """The ``--set`` text of a value that :meth:`Allowed.parse` reads back exactly
    (``repr`` of a float is its shortest round-trip form)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """Initial state and scenario settings.

    The vehicle starts in ``gear`` at ``vehicle_speed_kmh`` with the driveline untwisted;
    with ``engine_on`` the engine runs, locked to the input shaft through the clutch if
    the gear is engaged and the input shaft turns at least at idle speed, else at idle
    with the clutch open. Mass, grade and extra load torque are the starting values of
    the load motor; the bench's LMC_CMD changes them through
    :meth:`plant_node.plant.Plant.set_load`. The rolling and air resistance coefficients
    of the road load (eq. 6) replace those of ``PlantParams.vehicle`` for the run.
    """

    #: Engaged gear at the start, 0 = neutral.
    gear: int = setting(4, Allowed.integer(0, 8, "neutral (0) or one of the AMT's 8 gears"))
    #: Vehicle speed at the start, km/h.
    vehicle_speed_kmh: float = setting(40.0, Allowed.number(
        0.0, 150.0, "km/h",
        "standing to well above a truck's governed speed (EU limiter: 90 km/h); the bench "
        "drives forwards only",
    ))
    #: Vehicle mass, kg (Table 2: 25 000; condition 2 light: 9 200).
    mass_kg: float = setting(25_000.0, Allowed.number(
        1_000.0, 60_000.0, "kg",
        "a light chassis to a 60 t road train (EU modular combinations); inside LMC_CMD "
        "VehicleMass (0..65535 kg)",
    ))
    #: Road grade, degrees, positive uphill (condition 2: 5).
    grade_deg: float = setting(0.0, Allowed.number(
        -30.0, 30.0, "deg",
        "30 deg (58 %) is past any road a truck drives (the steepest are about 20 deg); "
        "inside LMC_CMD RoadGrade (+-45 deg)",
    ))
    #: Extra load torque of the load motor at the gearbox output side, Nm.
    extra_load_torque_nm: float = setting(0.0, Allowed.number(
        -20_000.0, 20_000.0, "Nm",
        "holds LMC_CMD ExtraLoadTorque's +-13107 Nm, so every value the bus carries is "
        "taken (Plant.set_load checks it); about the 21.7 kNm engine and EM give at the "
        "output in 1st",
    ))
    #: Scale of the shift motor parameters (1.0 nominal; 0.9 is condition 3's -10 %).
    actuator_scale: float = setting(1.0, Allowed.number(
        0.5, 1.5, "",
        "R_m, L_m, K_emf, K_m, J_m and b_m of the same motor off by up to +-50 % "
        "(condition 3: -10 %); at 0 the motor has no resistance and no torque constant",
    ))
    #: Standard deviation of the white-noise shift resistance force, N (0 = off).
    shift_noise_std_n: float = setting(0.0, Allowed.number(
        0.0, 2_000.0, "N",
        "a standard deviation is not negative; 2000 N is 60 % of the 3.3 kN the stalled "
        "shift motor pushes through the screw (2.9 Nm / 0.88 mm per rad): more stalls it "
        "instead of disturbing it (condition 3: 100 N)",
    ))
    #: Seed of the noise generator.
    seed: int = setting(0, Allowed.integer(
        0, 2**32 - 1, "a seed of numpy's generator: 32 bits, exact in any JSON reader"
    ))
    #: Whether the engine runs at the start.
    engine_on: bool = setting(True, Allowed.boolean("the engine runs at the start, or not"))
    #: Battery state of charge at the start, 0..1.
    battery_soc: float = setting(0.6, Allowed.number(
        0.0, 1.0, "", "a state of charge is a fraction of the capacity"
    ))
    #: Rolling resistance coefficient f of eq. 6 (Table 2: 0.004), in place of
    #: ``VehicleParams.rolling_resistance``.
    rolling_resistance: float = setting(0.004, Allowed.number(
        0.0, 0.05, "",
        "none (a bench check) to 0.05, a loaded truck on gravel; truck tyres on asphalt "
        "are 0.004..0.008",
    ))
    #: Aerodynamic drag coefficient C_D of eq. 6 (Table 2: 0.5), in place of
    #: ``VehicleParams.drag_coefficient``.
    drag_coefficient: float = setting(0.5, Allowed.number(
        0.0, 1.5, "",
        "none (a bench check) to 1.5, past a box trailer without fairings (about 0.8..1.0)",
    ))

    def __post_init__(self) -> None:
        check_fields(self, "plant setting", PlantConfigError)

    @classmethod
    def from_overrides(
        cls, overrides: Mapping[str, str], base: PlantConfig | None = None
    ) -> PlantConfig:
        """Settings from ``KEY=VALUE`` strings (the node's ``--set`` values).

        :param overrides: key to value text, e.g. ``{"mass_kg": "9200"}``.
        :param base: settings to start from (defaults when None).
        :raises PlantConfigError: on an unknown key, a value that does not parse, or a
            value out of range (:func:`read_settings`).
        """
        values = read_settings(
            overrides.items(), allowed_values(cls), "plant setting", PlantConfigError
        )
        return cls.from_values(values, base)

    @classmethod
    def from_values(
        cls, values: Mapping[str, SettingValue], base: PlantConfig | None = None
    ) -> PlantConfig:
        """Settings from typed values (:func:`parse_sets`), checked on construction.

        :raises PlantConfigError: an unknown key (the valid ones listed) or a value
            out of its range.
        """
        table = allowed_values(cls)
        unknown = [key for key in values if key not in table]
        if unknown:
            raise PlantConfigError(
                f"plant setting {unknown[0]}: unknown setting; valid: {', '.join(table)}"
            )
        # typed per field by the table; the check is __post_init__'s
        fields: dict[str, Any] = dict(values)
        return dataclasses.replace(base if base is not None else cls(), **fields)
