"""Campaign files: a sweep's plan as a TOML file (``bench sweep --campaign F``).

A campaign is the plan of a question worth asking again (the paper's robustness
claim, a release's regression sweep), kept with the code rather than in a shell
history. The layout (every table and key optional except ``scenarios``)::

    [campaign]
    description = "what the campaign asks"
    scenarios = ["sim2-heavy"]          # built-in scenario names
    strategies = ["none", "pid", "imsr"]  # default: every strategy
    samples = 300                       # Monte Carlo samples (needs [vary])
    seed = 2026                         # seed of the samples

    [set]                               # settings every row has
    torque_demand_nm = 1500.0

    [grid]                              # every combination of these values
    actuator_scale = [0.9, 1.0, 1.1]

    [vary]                              # uniform over [LO, HI], one draw per sample
    mass_kg = [9000.0, 40000.0]

Keys are ``bench run --set`` settings, checked against their allowed ranges as the
command line's are; an unknown table or key, a value of the wrong type or out of
range is one line naming the file and the key (:class:`~bench.sweep.plan.PlanError`).
Flags given with ``--campaign`` override the file's (``--scenario`` and
``--strategy`` replace its lists; ``--set``, ``--grid`` and ``--vary`` replace or add
single keys; ``--samples`` and ``--seed`` replace).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.scenario_file import KeyValue
from bench.sweep.plan import PlanError, is_file_ref, parse_value
from plant_node.config import format_setting

TABLES = ("campaign", "set", "grid", "vary")
CAMPAIGN_KEYS = ("description", "scenarios", "strategies", "samples", "seed")
#: the campaigns shipped with the bench (``--campaign robustness`` finds this folder's)
SHIPPED = Path(__file__).resolve().parent.parent / "campaigns"


@dataclass(frozen=True)
class Campaign:
    """A campaign file, typed and checked (not yet joined with the command line)."""

    path: Path
    description: str = ""
    scenarios: tuple[str, ...] = ()
    strategies: tuple[str, ...] = ()
    samples: int | None = None
    seed: int | None = None
    fixed: dict[str, KeyValue] = field(default_factory=dict)
    grid: dict[str, tuple[KeyValue, ...]] = field(default_factory=dict)
    vary: dict[str, tuple[KeyValue, KeyValue]] = field(default_factory=dict)


def resolve(name: str) -> Path:
    """``name`` as a path, else a shipped campaign of that name (``robustness``)."""
    path = Path(name)
    if path.exists() or path.suffix:
        return path
    return SHIPPED / f"{name}.toml"


def _names(where: str, value: object) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise PlanError(f"{where}: needs a list of names")
    return tuple(value)


def _count(where: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise PlanError(f"{where}: needs a whole number >= 0")
    return value


def _setting(table: str, key: str, value: object) -> KeyValue:
    """``value`` of ``key`` in ``table`` (``campaign F: [vary]``), typed and checked."""
    if isinstance(value, bool | int | float):
        text = format_setting(value)
    elif isinstance(value, str):
        text = value
    else:
        raise PlanError(f"{table} {key}: needs a number")
    return parse_value(key, text, table)


def load(name: str) -> Campaign:
    """The campaign file ``name`` (a path, or a shipped campaign's name).

    :raises PlanError: one line naming the file and what is wrong.
    """
    path = resolve(name)
    try:
        data: dict[str, Any] = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise PlanError(f"--campaign {name}: cannot read {path}: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PlanError(f"--campaign {path}: not TOML: {exc}") from None
    label = f"campaign {path}"
    for table in data:
        if table not in TABLES:
            raise PlanError(f"{label}: unknown table [{table}]; valid: {', '.join(TABLES)}")
        if not isinstance(data[table], dict):
            raise PlanError(f"{label}: {table} must be a table [{table}]")
    head = data.get("campaign", {})
    for key in head:
        if key not in CAMPAIGN_KEYS:
            raise PlanError(f"{label}: [campaign] {key}: unknown key; valid: "
                            f"{', '.join(CAMPAIGN_KEYS)}")
    description = head.get("description", "")
    if not isinstance(description, str):
        raise PlanError(f"{label}: [campaign] description: needs a text")
    fixed = {k: _setting(f"{label}: [set]", k, v) for k, v in data.get("set", {}).items()}
    grid: dict[str, tuple[KeyValue, ...]] = {}
    for key, values in data.get("grid", {}).items():
        where = f"{label}: [grid] {key}"
        if not isinstance(values, list) or not values:
            raise PlanError(f"{where}: needs a list of values")
        grid[key] = tuple(_setting(f"{label}: [grid]", key, v) for v in values)
    vary: dict[str, tuple[KeyValue, KeyValue]] = {}
    for key, bounds in data.get("vary", {}).items():
        where = f"{label}: [vary] {key}"
        if not isinstance(bounds, list) or len(bounds) != 2:
            raise PlanError(f"{where}: needs [LO, HI]")
        lo, hi = (_setting(f"{label}: [vary]", key, v) for v in bounds)
        if isinstance(lo, str) or isinstance(hi, str):
            raise PlanError(f"{where}: a named setting has no range; use [grid]")
        if lo > hi:
            raise PlanError(f"{where}: LO > HI")
        vary[key] = (lo, hi)
    return Campaign(
        path=path,
        description=description,
        scenarios=tuple(
            # a scenario file's relative path is the campaign file's folder's
            str(path.parent / name) if is_file_ref(name) and not Path(name).is_absolute()
            else name
            for name in _names(f"{label}: [campaign] scenarios", head["scenarios"])
        ) if "scenarios" in head else (),
        strategies=_names(f"{label}: [campaign] strategies", head["strategies"])
        if "strategies" in head else (),
        samples=_count(f"{label}: [campaign] samples", head["samples"])
        if "samples" in head else None,
        seed=_count(f"{label}: [campaign] seed", head["seed"]) if "seed" in head else None,
        fixed=fixed,
        grid=grid,
        vary=vary,
    )
