"""``bench.api``: run a bench scenario from Python and get its figures, typed.

A thin layer over :func:`bench.run.run_one` (what ``bench run`` does for one scenario
and one strategy): the same run, the same log, the same figures as ``metrics.json``,
returned as frozen dataclasses instead of written to a file. Settings are those of
``bench run --set``: any key of the scenario's file (``mass_kg``, ``grade_deg``,
``actuator_scale``, ``shift_noise_std_n``, ``seed``, ``torque_demand_nm``,
``timeout_s``, ``start_gear``, ``target_gear``, ``speed_kmh``, ...;
:func:`bench.scenarios.keys`), checked against the same table before anything starts.
``run(scenario_file="my.toml")`` runs a scenario file in place of a built-in.

Errors are one hierarchy, each with a one-line message:

- :class:`BenchError`: the base;
- :class:`SettingsError` (also a :class:`ValueError`): an unknown scenario, strategy or
  setting, a value out of range, a bad bus option; nothing was started or written;
- :class:`BenchRunError`: the run could not be carried out (a node died or went silent,
  the bus could not be opened, the log could not be written);
- :class:`InvalidRunError` (a :class:`BenchRunError`), only with ``check=True``: the run ran
  but its verdict is invalid (``exc.figures`` holds what it measured).

In pytest::

    from bench import api

    def test_imsr_is_faster_than_pid_on_sim1(tmp_path):
        imsr = api.run("sim1", strategy="imsr", out_dir=tmp_path / "imsr", check=True)
        pid = api.run("sim1", strategy="pid", out_dir=tmp_path / "pid", check=True)
        assert imsr.shift.total_ms < pid.shift.total_ms

    def test_a_light_truck(tmp_path):
        figures = api.run("sim1", strategy="imsr", settings={"mass_kg": 9200},
                          out_dir=tmp_path)
        assert figures.valid, figures.invalid_reasons
        assert figures.shift.completed

In a notebook::

    from bench import api

    for mass in (9_200, 15_000, 25_000, 40_000):
        f = api.run("sim1", strategy="imsr", settings={"mass_kg": mass})
        print(mass, f.shift.total_ms, f.shift.max_jerk, f.valid)
    f.shift                 # Shift(from_gear=4, to_gear=5, completed=True, ...)
    f.log                   # the run's BLF, for can.LogReader

By default a run is in process (``transport="inproc"``, deterministic, no network);
``transport="udp"`` with ``clock="realtime"`` or ``"lockstep"`` starts ``tcu`` and
``plant-node`` as processes as ``bench run`` does, and ``attach=True`` drives nodes
already on the bus (:func:`start_nodes` starts a pair there).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from bench import scenarios
from bench.metrics import ShiftMetrics
from bench.run import RunError, RunResult, RunSpec, TcuLaunch, Transport, run_one
from bench.scenarios import ScenarioSpec
from dbc import database
from dbc.cli_common import Clock
from dbc.errors import BusLayerError
from dbc.runtime import StopFlag, parse_session
from tcu.strategies.registry import STRATEGY_NAMES

__all__ = [
    "BenchError",
    "BenchRunError",
    "InvalidRunError",
    "Nodes",
    "RunFigures",
    "SettingsError",
    "Shift",
    "run",
    "scenario_names",
    "start_nodes",
]

SettingValue = float | int | bool | str


class BenchError(Exception):
    """Base of every error :mod:`bench.api` raises; the message is one line."""


class SettingsError(BenchError, ValueError):
    """A bad scenario, strategy, setting or option: nothing was started or written."""


class BenchRunError(BenchError):
    """The run could not be carried out (a node died or went silent, the bus could not
    be opened, the log could not be written).

    :ivar figures: what the run measured before it failed, if it wrote a log.
    """

    def __init__(self, message: str, figures: RunFigures | None = None) -> None:
        super().__init__(message)
        self.figures = figures


class InvalidRunError(BenchRunError):
    """The run ran but its verdict is invalid (raised only with ``check=True``)."""


#: one shift's figures, as ``metrics.json`` has them (docs/metrics.schema.json)
Shift = ShiftMetrics


@dataclass(frozen=True)
class RunFigures:
    """What one run measured: its verdict, its shifts, its bus counters.

    :ivar result: the full :class:`bench.run.RunResult` (``result.as_json()`` is the
        run's entry in ``metrics.json``).
    """

    scenario: str
    strategy: str
    valid: bool
    invalid_reasons: tuple[str, ...]
    shifts: tuple[Shift, ...]
    seed: int
    settings: Mapping[str, object]
    sim_time_s: float
    wall_time_s: float
    frames: int
    e2e_errors: int
    timeouts: int
    deadline_misses: int
    #: the run's BLF log (every frame), for ``can.LogReader``; ``None`` with ``keep_log=False``
    log: Path | None
    result: RunResult = field(repr=False, compare=False)

    @property
    def shift(self) -> Shift:
        """The run's one shift (sim1, sim2-*, sim3-*).

        :raises BenchError: the run has no shift, or more than one (use :attr:`shifts`).
        """
        if len(self.shifts) != 1:
            raise BenchError(f"{self.scenario} made {len(self.shifts)} shifts: use .shifts")
        return self.shifts[0]

    def as_json(self) -> dict[str, object]:
        """The run's entry in ``metrics.json``."""
        return self.result.as_json()

    @classmethod
    def of(cls, result: RunResult, out_dir: Path) -> RunFigures:
        data = result.as_json()  # the rounding of metrics.json
        return cls(
            scenario=result.scenario,
            strategy=result.strategy,
            valid=result.valid,
            invalid_reasons=tuple(result.invalid_reasons),
            shifts=tuple(Shift.from_json(s) for s in result.shifts),
            seed=result.seed,
            settings=dict(result.settings),
            sim_time_s=float(data["sim_time_s"]),  # type: ignore[arg-type]
            wall_time_s=float(data["wall_time_s"]),  # type: ignore[arg-type]
            frames=result.frames,
            e2e_errors=result.e2e_errors,
            timeouts=result.timeouts,
            deadline_misses=result.deadline_misses,
            log=out_dir / result.log if result.log else None,
            result=result,
        )


def scenario_names() -> tuple[str, ...]:
    """The built-in scenarios :func:`run` takes."""
    return tuple(scenarios.SCENARIOS)


def _scenario_spec(scenario: str | None, scenario_file: str | Path | None) -> ScenarioSpec:
    """The scenario a :func:`run` names: a built-in or a file, exactly one of them."""
    if (scenario is None) == (scenario_file is None):
        raise SettingsError("give a scenario or a scenario_file (one of them)")
    if scenario is not None and scenario not in scenarios.SCENARIOS:
        raise SettingsError(
            f"unknown scenario {scenario!r}; valid: {', '.join(scenarios.SCENARIOS)}"
        )
    try:
        if scenario is not None:
            return scenarios.SCENARIOS[scenario]
        return scenarios.load(Path(str(scenario_file)))
    except ValueError as exc:  # ScenarioFileError is a SettingError, a ValueError
        raise SettingsError(str(exc)) from None


def _spec(
    scenario: ScenarioSpec,
    strategy: str,
    settings: Mapping[str, SettingValue] | None,
    out_dir: Path,
    transport: str,
    clock: str,
    channel: str | None,
    port: int | None,
    attach: bool,
    session: int | None,
    predictor: str | None,
    miss_budget: int,
) -> RunSpec:
    if strategy not in STRATEGY_NAMES:
        raise SettingsError(f"unknown strategy {strategy!r}; valid: {', '.join(STRATEGY_NAMES)}")
    items = [f"{key}={_text(value)}" for key, value in (settings or {}).items()]
    try:
        overrides = scenarios.parse_sets(items)
        built = scenarios.build(scenario, overrides)
        chosen_session = None
        if session is not None:
            chosen_session = parse_session(str(session), database.load())
        return RunSpec(
            scenario_name=scenario.name,
            scenario=built,
            tcu=TcuLaunch(strategy, predictor=predictor),
            out_dir=out_dir,
            transport=Transport(transport),
            clock=Clock(clock),
            channel=channel,
            port=port,
            attach=attach,
            overrides=overrides,
            miss_budget=miss_budget,
            session=chosen_session,
        ).with_endpoint()
    except (ValueError, RunError, BusLayerError) as exc:  # SettingError is a ValueError
        raise SettingsError(str(exc)) from None


def _text(value: SettingValue) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def run(
    scenario: str | None = None,
    strategy: str = "imsr",
    settings: Mapping[str, SettingValue] | None = None,
    *,
    scenario_file: str | Path | None = None,
    out_dir: str | Path | None = None,
    transport: str = "inproc",
    clock: str = "lockstep",
    channel: str | None = None,
    port: int | None = None,
    attach: bool = False,
    session: int | None = None,
    predictor: str | None = None,
    miss_budget: int = 0,
    check: bool = False,
    keep_log: bool = True,
) -> RunFigures:
    """Run one scenario with one strategy, as ``bench run`` does.

    :param scenario: a built-in scenario (:func:`scenario_names`), e.g. ``"sim1"``.
    :param strategy: ``none``, ``pid`` or ``imsr``.
    :param settings: ``bench run --set`` values by key, e.g. ``{"mass_kg": 9200}``: any
        key of the scenario (:func:`bench.scenarios.keys`; a drive mode as its name).
    :param scenario_file: a scenario file (TOML, docs/design.md section 7) in place of
        ``scenario``; exactly one of the two.
    :param out_dir: where the log goes (``logs/<scenario>-<strategy>.blf``); default a
        new temporary folder (kept: :attr:`RunFigures.log` points into it).
    :param transport: ``inproc`` (default), ``udp`` or ``socketcan``.
    :param clock: ``lockstep`` (default, deterministic) or ``realtime``.
    :param channel: udp group or SocketCAN channel (default: a private udp group).
    :param port: udp port.
    :param attach: start no nodes: drive the TCU and plant already on the bus.
    :param session: lockstep session (needed with ``attach`` in lockstep).
    :param predictor: imsr's predictor file (default the shipped one).
    :param miss_budget: realtime deadline misses a valid run may have.
    :param check: raise :class:`InvalidRunError` when the verdict is invalid.
    :param keep_log: write the run's BLF (default); ``False``: the metrics come from the
        frames in memory, the same figures, nothing written under ``logs/``
        (:attr:`RunFigures.log` is then ``None``; a sweep's rows).
    :raises SettingsError: before anything starts or is written.
    :raises BenchRunError: the run could not be carried out.
    """
    folder = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="bench-api-"))
    chosen = _scenario_spec(scenario, scenario_file)
    spec = dataclasses.replace(
        _spec(chosen, strategy, settings, folder, transport, clock, channel, port,
              attach, session, predictor, miss_budget),
        keep_log=keep_log,
    )
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BenchRunError(f"cannot make {folder}: {exc.strerror}") from None
    try:
        result = run_one(spec, stop=StopFlag())
    except RunError as exc:
        raise BenchRunError(f"{spec.label}: {exc}") from None
    figures = RunFigures.of(result, folder)
    if result.error:
        raise BenchRunError(f"{spec.label}: {result.error}", figures)
    if check and not result.valid:
        reasons = "; ".join(result.invalid_reasons)
        raise InvalidRunError(f"{spec.label} invalid: {reasons}", figures)
    return figures


@dataclass
class Nodes:
    """``tcu`` and ``plant-node`` processes on one bus (:func:`start_nodes`)."""

    interface: str
    channel: str
    port: int | None
    clock: str
    processes: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    #: each process's stderr (a file: a pipe nobody reads would block a chatty node)
    stderr: dict[str, IO[bytes]] = field(default_factory=dict)

    def bus_kwargs(self) -> dict[str, object]:
        """python-can ``can.Bus`` keyword arguments of the nodes' bus."""
        out: dict[str, object] = {"interface": self.interface, "channel": self.channel}
        if self.port is not None:
            out.update(port=self.port, fd=False)
        return out

    def alive(self) -> bool:
        return all(p.poll() is None for p in self.processes.values())

    def stop(self, timeout_s: float = 10.0) -> dict[str, int]:
        """Terminate what still runs; the exit status of each."""
        for process in self.processes.values():
            if process.poll() is None:
                process.terminate()
        codes: dict[str, int] = {}
        for name, process in self.processes.items():
            try:
                codes[name] = process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                process.kill()
                codes[name] = process.wait()
        return codes

    def last_line(self, name: str) -> str:
        """The last line ``name`` wrote on stderr."""
        err = self.stderr[name]
        err.seek(0)
        lines = err.read().decode(errors="replace").strip().splitlines()
        return lines[-1] if lines else "no output"


@contextmanager
def start_nodes(
    strategy: str = "imsr",
    *,
    channel: str,
    port: int | None = None,
    interface: str = "udp_multicast",
    clock: str = "realtime",
    session: int | None = None,
    scenario: str | None = None,
    plant_settings: Mapping[str, SettingValue] | None = None,
    settle_s: float = 1.0,
) -> Iterator[Nodes]:
    """Start ``tcu --strategy STRATEGY`` and ``plant-node`` on a bus, stop them after.

    For ``run(..., transport="udp", attach=True, channel=..., port=...)`` (in lockstep
    give both the same ``session``), ``bench send``/``bench shift``, or a python-can
    script of your own (``can.Bus(**nodes.bus_kwargs())``). The plant's settings are
    ``plant-node --set`` ones (``gear``, ``vehicle_speed_kmh``, ``engine_on``, ...), on
    top of those of ``scenario`` (the plant ``bench run`` would start for it; default
    none: the plant's defaults, 4th at 40 km/h with the engine on).

    :param settle_s: wait this long after starting (the processes import and open the bus).
    :raises SettingsError: an unknown strategy or clock.
    :raises BenchRunError: a node exited at start (its last line).
    """
    if strategy not in STRATEGY_NAMES:
        raise SettingsError(f"unknown strategy {strategy!r}; valid: {', '.join(STRATEGY_NAMES)}")
    if clock not in {c.value for c in Clock}:
        raise SettingsError(f"unknown clock {clock!r}; valid: lockstep, realtime")
    common = ["--interface", interface, "--channel", channel, "--clock", clock]
    if port is not None:
        common += ["--port", str(port)]
    if session is not None:
        common += ["--session", str(session)]
    chosen: dict[str, str] = {}
    if scenario is not None:
        if scenario not in scenarios.SCENARIOS:
            raise SettingsError(
                f"unknown scenario {scenario!r}; valid: {', '.join(scenarios.SCENARIOS)}"
            )
        chosen.update(scenarios.build(scenario, {}).plant_settings())
    chosen.update({k: _text(v) for k, v in (plant_settings or {}).items()})
    sets = [a for k, v in chosen.items() for a in ("--set", f"{k}={v}")]
    nodes = Nodes(interface, channel, port, clock)
    argv = {
        "plant-node": [sys.executable, "-m", "plant_node.cli", *sets, *common],
        "tcu": [sys.executable, "-m", "tcu.cli", "--strategy", strategy, *common],
    }
    try:
        for name, args in argv.items():
            nodes.stderr[name] = tempfile.TemporaryFile()
            nodes.processes[name] = subprocess.Popen(
                args, stdout=subprocess.DEVNULL, stderr=nodes.stderr[name]
            )
        time.sleep(settle_s)
        for name, process in nodes.processes.items():
            if process.poll() is not None:
                raise BenchRunError(
                    f"{name} exited with status {process.returncode}: {nodes.last_line(name)}"
                )
        yield nodes
    finally:
        nodes.stop()
        for err in nodes.stderr.values():
            err.close()

