"""A sweep's plan: scenarios x strategies x conditions, expanded into rows.

A *condition* is one set of scenario settings (``bench run --set`` keys): a point of
the grid (every combination of the ``--grid KEY=V1,V2`` values, in the order given)
joined with one Monte Carlo sample (``--samples N``, each ``--vary KEY=LO:HI`` drawn
uniformly from its closed range), on top of the plan's fixed settings. Every
condition is run for every scenario and every strategy, so strategies are compared
on the same conditions (paired rows: the same condition number).

Samples come from ``numpy.random.default_rng(seed)`` as one ``N x K`` block of
uniforms (K varied keys, in the order given), so a plan gives the same rows on any
machine, in any executor, and the first N samples of a larger N are the same ones.
A sampled real is rounded to :data:`SAMPLE_DIGITS` significant digits, so the value
in ``shifts.csv`` and in the row's ``bench run`` command is the value that ran.

Everything is checked here, before anything starts: an unknown key, a value out of
the setting's allowed range, ``LO > HI``, a key both on the grid and varied, a grid
value given twice (:class:`PlanError`, one line).
"""

from __future__ import annotations

import itertools
import math
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench import scenario_file, scenarios
from bench.scenario_file import Key, KeyValue
from bench.scenarios import GearSweep, Scenario
from plant_node.config import SettingError, format_setting
from tcu.strategies.registry import STRATEGY_NAMES

#: significant digits of a sampled real setting (mass 23456.7 kg, grade -3.14159 deg)
SAMPLE_DIGITS = 6
#: more rows than this is a typing error, not a campaign (about a week on 2 cores)
MAX_ROWS = 1_000_000


class PlanError(ValueError):
    """A bad sweep argument; the message is one line naming it."""


@dataclass(frozen=True)
class Row:
    """One run of a sweep: a scenario, a strategy, the settings of one condition.

    :param index: the row's place in the plan (the order of ``shifts.csv``).
    :param condition: the condition's number, shared by every scenario and strategy
        that runs it.
    :param settings: every setting the row gives (fixed ones, then varied ones), typed.
    """

    index: int
    condition: int
    scenario: str  # a built-in's name, or a scenario file's path (is_file_ref)
    strategy: str
    settings: tuple[tuple[str, KeyValue], ...]

    @property
    def is_file(self) -> bool:
        """The scenario is a file (``bench run --scenario-file``), not a built-in."""
        return is_file_ref(self.scenario)

    @property
    def scenario_name(self) -> str:
        """The scenario's name: a built-in's, or a file's stem (the log's name)."""
        return Path(self.scenario).stem if self.is_file else self.scenario

    @property
    def run_id(self) -> str:
        """Stable id: condition, scenario and strategy (``0007-sim2-heavy-imsr``)."""
        return f"{self.condition:04d}-{self.scenario_name}-{self.strategy}"

    @property
    def settings_dict(self) -> dict[str, KeyValue]:
        return dict(self.settings)

    def command(self) -> str:
        """The ``bench run`` command that reproduces this row (in process, lockstep)."""
        where = "--scenario-file" if self.is_file else "--scenario"
        argv = ["bench", "run", "--transport", "inproc", where, self.scenario,
                "--strategy", self.strategy]
        for key, value in self.settings:
            argv += ["--set", f"{key}={setting_text(value)}"]
        return shlex.join(argv)


@dataclass(frozen=True)
class Plan:
    """What a sweep runs (checked on construction: :class:`PlanError`).

    :param scenarios: built-in scenario names (a composite such as ``bench`` expanded).
    :param strategies: ``none``, ``pid``, ``imsr``, in the order given.
    :param fixed: settings every row has (a campaign's ``[set]``).
    :param grid: values of each grid key, in the order given.
    :param vary: closed range ``(lo, hi)`` of each sampled key.
    :param samples: Monte Carlo samples (0: none; needs ``vary``).
    :param seed: seed of the samples.
    """

    scenarios: tuple[str, ...]
    strategies: tuple[str, ...]
    fixed: tuple[tuple[str, KeyValue], ...] = ()
    grid: tuple[tuple[str, tuple[KeyValue, ...]], ...] = ()
    vary: tuple[tuple[str, tuple[KeyValue, KeyValue]], ...] = ()
    samples: int = 0
    seed: int = 0
    _rows: tuple[Row, ...] = field(default=(), init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._check()
        object.__setattr__(self, "_rows", tuple(self._expand()))

    @property
    def varied(self) -> tuple[str, ...]:
        """The keys that change from row to row: the grid's, then the sampled ones."""
        return tuple(k for k, _ in self.grid) + tuple(k for k, _ in self.vary)

    @property
    def rows(self) -> tuple[Row, ...]:
        return self._rows

    def conditions(self) -> list[dict[str, KeyValue]]:
        """Every condition's varied settings: each grid point with each sample."""
        points = [dict(zip([k for k, _ in self.grid], values, strict=True))
                  for values in itertools.product(*[v for _, v in self.grid])]
        draws = sample_values(self.vary, self.samples, self.seed) if self.samples else [{}]
        return [{**point, **draw} for point in points for draw in draws]

    def as_json(self) -> dict[str, object]:
        """The plan as ``plan.json`` and ``summary.json`` record it (and ``--resume``
        compares)."""
        return {
            "scenarios": list(self.scenarios),
            "strategies": list(self.strategies),
            "set": dict(self.fixed),
            "grid": {k: list(v) for k, v in self.grid},
            "vary": {k: list(v) for k, v in self.vary},
            "samples": self.samples,
            "seed": self.seed,
        }

    def command(self) -> str:
        """The ``bench sweep`` command of this plan (what a campaign file amounts to)."""
        argv = ["bench", "sweep"]
        for name in self.scenarios:
            argv += ["--scenario-file" if is_file_ref(name) else "--scenario", name]
        for strategy in self.strategies:
            argv += ["--strategy", strategy]
        for key, value in self.fixed:
            argv += ["--set", f"{key}={setting_text(value)}"]
        for key, values in self.grid:
            argv += ["--grid", f"{key}={','.join(setting_text(v) for v in values)}"]
        if self.samples:
            argv += ["--samples", str(self.samples)]
        for key, (lo, hi) in self.vary:
            argv += ["--vary", f"{key}={setting_text(lo)}:{setting_text(hi)}"]
        if self.samples:
            argv += ["--seed", str(self.seed)]
        return shlex.join(argv)

    def _check(self) -> None:
        table = scenario_file.namespace()
        if not self.scenarios:
            raise PlanError(
                "no scenario: give --scenario NAME, --scenario-file F or --campaign FILE")
        for name in self.scenarios:
            try:
                scenarios.load(name)
            except ValueError as exc:  # an unknown name, a file that fails its checks
                raise PlanError(str(exc)) from None
        for strategy in self.strategies:
            if strategy not in STRATEGY_NAMES:
                raise PlanError(
                    f"unknown strategy {strategy!r}; valid: {', '.join(STRATEGY_NAMES)}"
                )
        if not self.strategies:
            raise PlanError("no strategy")
        seen: dict[str, str] = {}
        for source, keys in (("--set", [k for k, _ in self.fixed]),
                             ("--grid", [k for k, _ in self.grid]),
                             ("--vary", [k for k, _ in self.vary])):
            for key in keys:
                if key not in table:
                    raise PlanError(f"{source} {key}: unknown setting; valid: {', '.join(table)}")
                if key in seen:
                    raise PlanError(f"{source} {key}: {key} is also given by {seen[key]}")
                seen[key] = source
        for key, value in self.fixed:
            _check_value(f"--set {key}={setting_text(value)}", table[key], value)
        for key, values in self.grid:
            if not values:
                raise PlanError(f"--grid {key}: no values")
            for value in values:
                _check_value(f"--grid {key}={setting_text(value)}", table[key], value)
            if len(set(values)) != len(values):
                raise PlanError(f"--grid {key}: a value is given twice")
        for key, (lo, hi) in self.vary:
            item = f"--vary {key}={setting_text(lo)}:{setting_text(hi)}"
            if table[key].kind in ("bool", "choice"):
                raise PlanError(f"{item}: a true/false or named setting has no range; use --grid")
            _check_value(item, table[key], lo)
            _check_value(item, table[key], hi)
            if lo > hi:  # type: ignore[operator]  # numbers: bool and choice refused above
                raise PlanError(f"{item}: LO > HI")
        if self.vary and self.samples < 1:
            raise PlanError("--vary needs --samples N (N >= 1)")
        if self.samples and not self.vary:
            raise PlanError("--samples needs at least one --vary KEY=LO:HI")
        if self.samples < 0:
            raise PlanError(f"--samples {self.samples}: must be >= 1")
        n_rows = len(self.scenarios) * len(self.strategies) * max(self.samples, 1)
        for _, values in self.grid:
            n_rows *= len(values)
        if n_rows > MAX_ROWS:
            raise PlanError(f"{n_rows} rows: more than {MAX_ROWS}")

    def _expand(self) -> list[Row]:
        rows: list[Row] = []
        for number, varied in enumerate(self.conditions()):
            settings = (*self.fixed, *varied.items())
            for name in self.scenarios:
                try:  # the plant's ranges too: every row is one the plant takes
                    scenarios.build(name, dict(settings))
                except (SettingError, ValueError) as exc:
                    raise PlanError(f"{name} condition {number}: {exc}") from None
                for strategy in self.strategies:
                    rows.append(Row(len(rows), number, name, strategy, tuple(settings)))
        return rows


def is_file_ref(ref: str) -> bool:
    """``ref`` names a scenario file, not a built-in (as :func:`bench.scenarios.load`
    tells them apart: a ``.toml`` name or a path with a ``/``)."""
    return ref.endswith(".toml") or "/" in ref


def setting_text(value: KeyValue) -> str:
    """The ``--set`` text of a value that reads back exactly (a named value as is)."""
    return value if isinstance(value, str) else format_setting(value)


def _check_value(item: str, allowed: Key, value: KeyValue) -> None:
    problem = allowed.problem(value)
    if problem is not None:
        raise PlanError(f"{item}: {problem}, allowed {allowed.describe()}")


def sample_values(
    vary: Sequence[tuple[str, tuple[KeyValue, KeyValue]]], samples: int, seed: int
) -> list[dict[str, KeyValue]]:
    """``samples`` draws of every varied key, uniform over its closed range, seeded.

    A real is ``lo + u (hi - lo)`` rounded to :data:`SAMPLE_DIGITS` significant
    digits (kept inside the range); an integer is uniform over ``lo..hi``.
    """
    table = scenario_file.namespace()
    block = np.random.default_rng(seed).random((samples, len(vary)))
    out: list[dict[str, KeyValue]] = []
    for draws in block:
        values: dict[str, KeyValue] = {}
        for (key, (lo, hi)), u in zip(vary, draws, strict=True):
            lo_f, hi_f = float(lo), float(hi)
            if table[key].kind == "int":
                lo_i, hi_i = int(lo), int(hi)
                values[key] = min(lo_i + math.floor(u * (hi_i - lo_i + 1)), hi_i)
            else:
                raw = lo_f + float(u) * (hi_f - lo_f)
                values[key] = min(max(float(f"{raw:.{SAMPLE_DIGITS}g}"), lo_f), hi_f)
        out.append(values)
    return out


def parse_value(key: str, text: str, flag: str) -> KeyValue:
    """A ``--grid``/``--vary`` value typed by the setting's table.

    :raises PlanError: an unknown key, a text not of the setting's kind, out of range.
    """
    table = scenario_file.namespace()
    allowed = table.get(key)
    if allowed is None:
        raise PlanError(f"{flag} {key}: unknown setting; valid: {', '.join(table)}")
    try:
        return allowed.parse(text)
    except ValueError as exc:
        raise PlanError(f"{flag} {key}={text}: {exc}, allowed {allowed.describe()}") from None


def parse_grid(items: Sequence[str]) -> list[tuple[str, tuple[KeyValue, ...]]]:
    """``--grid KEY=V1,V2,...`` flags, typed and checked.

    :raises PlanError: one line naming the flag.
    """
    out: list[tuple[str, tuple[KeyValue, ...]]] = []
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or not text.strip():
            raise PlanError(f"--grid {item}: needs KEY=V1,V2,...")
        if key in [k for k, _ in out]:
            raise PlanError(f"--grid {key}: given twice")
        values = tuple(parse_value(key, part, "--grid") for part in text.split(","))
        out.append((key, values))
    return out


def parse_vary(items: Sequence[str]) -> list[tuple[str, tuple[KeyValue, KeyValue]]]:
    """``--vary KEY=LO:HI`` flags, typed and checked (``LO > HI`` refused).

    :raises PlanError: one line naming the flag.
    """
    out: list[tuple[str, tuple[KeyValue, KeyValue]]] = []
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        lo_text, colon, hi_text = text.partition(":")
        if not sep or not key or not colon or not lo_text.strip() or not hi_text.strip():
            raise PlanError(f"--vary {item}: needs KEY=LO:HI")
        if key in [k for k, _ in out]:
            raise PlanError(f"--vary {key}: given twice")
        lo = parse_value(key, lo_text, "--vary")
        hi = parse_value(key, hi_text, "--vary")
        if isinstance(lo, str) or isinstance(hi, str):
            raise PlanError(f"--vary {item}: a named setting has no range; use --grid")
        if lo > hi:
            raise PlanError(f"--vary {item}: LO > HI")
        out.append((key, (lo, hi)))
    return out


def expected_shifts(scenario: Scenario) -> int:
    """Shifts a scenario is built to make, for the progress bar (a gear sweep one per
    gear step, every other scenario one)."""
    if isinstance(scenario, GearSweep):
        return abs(scenario.last_gear - scenario.requested)
    return 1


def expected_shift_counts(plan: Plan) -> Mapping[str, int]:
    """Expected shifts per scenario name of ``plan`` (with its first row's settings)."""
    counts: dict[str, int] = {}
    for row in plan.rows:
        if row.scenario not in counts:
            counts[row.scenario] = expected_shifts(scenarios.build(row.scenario, row.settings_dict))
    return counts
