"""Initial state and scenario settings of the plant, and their ``--set`` overrides."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any


class PlantConfigError(ValueError):
    """A plant setting is unknown or out of range (one-line message)."""


_TRUE = frozenset({"1", "true", "yes", "on"})
_FALSE = frozenset({"0", "false", "no", "off"})


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _parse_bool(text: str) -> bool:
    value = text.strip().lower()
    if value in _TRUE:
        return True
    if value in _FALSE:
        return False
    raise ValueError(f"not a boolean: {text!r}")


def _parse_int(text: str) -> int:
    return int(text.strip())


def _parse_float(text: str) -> float:
    value = float(text.strip())
    if not math.isfinite(value):
        raise ValueError(f"not a finite number: {text!r}")
    return value


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """Initial state and scenario settings.

    The vehicle starts in ``gear`` at ``vehicle_speed_kmh`` with the driveline untwisted;
    with ``engine_on`` the engine runs, locked to the input shaft through the clutch if
    the gear is engaged and the input shaft turns at least at idle speed, else at idle
    with the clutch open. Mass, grade and extra load torque are the starting values of
    the load motor; the bench's LMC_CMD changes them through
    :meth:`plant_node.plant.Plant.set_load`.
    """

    #: Engaged gear at the start, 0 = neutral.
    gear: int = 4
    #: Vehicle speed at the start, km/h.
    vehicle_speed_kmh: float = 40.0
    #: Vehicle mass, kg (Table 2: 25 000; condition 2 light: 9 200).
    mass_kg: float = 25_000.0
    #: Road grade, degrees, positive uphill (condition 2: 5).
    grade_deg: float = 0.0
    #: Extra load torque of the load motor at the gearbox output side, Nm.
    extra_load_torque_nm: float = 0.0
    #: Scale of the shift motor parameters (1.0 nominal; 0.9 is condition 3's -10 %).
    actuator_scale: float = 1.0
    #: Standard deviation of the white-noise shift resistance force, N (0 = off).
    shift_noise_std_n: float = 0.0
    #: Seed of the noise generator.
    seed: int = 0
    #: Whether the engine runs at the start.
    engine_on: bool = True
    #: Battery state of charge at the start, 0..1.
    battery_soc: float = 0.6

    def __post_init__(self) -> None:
        problems = [
            f"{name}={getattr(self, name)!r} ({rule})"
            for name, (check, rule) in _RULES.items()
            if not _passes(check, getattr(self, name))
        ]
        if problems:
            raise PlantConfigError(
                "bad plant setting " + ", ".join(problems) + "; valid keys: " + _valid_keys()
            )

    @classmethod
    def from_overrides(
        cls, overrides: Mapping[str, str], base: PlantConfig | None = None
    ) -> PlantConfig:
        """Settings from ``KEY=VALUE`` strings (the node's ``--set`` flags).

        :param overrides: key to value text, e.g. ``{"mass_kg": "9200"}``.
        :param base: settings to start from (defaults when None).
        :raises PlantConfigError: on an unknown key, a value that does not parse, or a
            value out of range; the one-line message lists the valid keys.
        """
        start = base if base is not None else cls()
        values: dict[str, Any] = {}
        for key, text in overrides.items():
            parser = _PARSERS.get(key)
            if parser is None:
                raise PlantConfigError(
                    f"unknown plant setting {key!r}; valid keys: {_valid_keys()}"
                )
            try:
                values[key] = parser(text)
            except ValueError:
                raise PlantConfigError(
                    f"bad value {text!r} for plant setting {key!r} ({_RULES[key][1]}); "
                    f"valid keys: {_valid_keys()}"
                ) from None
        return dataclasses.replace(start, **values)


_PARSERS: dict[str, Callable[[str], Any]] = {
    "gear": _parse_int,
    "vehicle_speed_kmh": _parse_float,
    "mass_kg": _parse_float,
    "grade_deg": _parse_float,
    "extra_load_torque_nm": _parse_float,
    "actuator_scale": _parse_float,
    "shift_noise_std_n": _parse_float,
    "seed": _parse_int,
    "engine_on": _parse_bool,
    "battery_soc": _parse_float,
}

_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "gear": (lambda v: _is_int(v) and 0 <= v <= 8, "integer 0..8"),
    "vehicle_speed_kmh": (lambda v: 0.0 <= v <= 150.0, "0..150 km/h"),
    "mass_kg": (lambda v: 1_000.0 <= v <= 60_000.0, "1000..60000 kg"),
    "grade_deg": (lambda v: -30.0 <= v <= 30.0, "-30..30 deg"),
    "extra_load_torque_nm": (lambda v: -20_000.0 <= v <= 20_000.0, "-20000..20000 Nm"),
    "actuator_scale": (lambda v: 0.5 <= v <= 1.5, "0.5..1.5"),
    "shift_noise_std_n": (lambda v: 0.0 <= v <= 2_000.0, "0..2000 N"),
    "seed": (lambda v: _is_int(v) and v >= 0, "integer >= 0"),
    "engine_on": (lambda v: isinstance(v, bool), "true/false"),
    "battery_soc": (lambda v: 0.0 <= v <= 1.0, "0..1"),
}


def _passes(check: Callable[[Any], bool], value: Any) -> bool:
    try:
        return bool(check(value))
    except TypeError:
        return False


def _valid_keys() -> str:
    return ", ".join(f"{key} ({rule})" for key, (_, rule) in _RULES.items())
