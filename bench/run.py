"""Orchestration of one run: the three nodes, the clock, the log, the metrics.

``inproc``: plant, TCU and bench nodes in this process (:func:`dbc.runtime.run_inproc`).
``udp`` / ``socketcan``: ``tcu`` and ``plant-node`` are spawned as child
processes on the run's own bus (a private multicast group and port for udp);
the bench takes part in lockstep from this process. Children never outlive
the run (:class:`bench.processes.ChildSet`); a child that dies or goes silent
ends the run with a one-line reason naming it.

Every frame goes to ``DIR/logs/<scenario>-<strategy>.blf``; the metrics are
computed from that log only, after the run (also after an interrupted one).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import can

from bench import analysis
from bench.logread import read_log
from bench.node import BenchNode
from bench.processes import ChildSet
from bench.recorder import Recorder
from bench.scenarios import Pickup, Scenario
from dbc import database
from dbc.errors import BusLayerError, LockstepError
from dbc.runtime import (
    JOIN_TIMEOUT_S,
    LockstepParticipant,
    RealtimeLoop,
    RuntimeStats,
    StopFlag,
    run_inproc,
)
from dbc.transport import (
    DEFAULT_UDP_GROUP,
    DEFAULT_UDP_PORT,
    open_bus,
    private_udp_endpoint,
    resolve,
)
from plant_node.config import SettingValue
from tcu.node import TcuNode

TRANSPORTS = ("inproc", "udp", "socketcan")
CLOCKS = ("lockstep", "realtime")


class RunError(Exception):
    """A run could not be carried out; the message is one line naming the culprit."""


@dataclass(frozen=True)
class TcuLaunch:
    """How the bench starts the TCU: with a shift strategy, or in its identification
    mode (``tcu --excite POINT``, :mod:`tcu.excitation`).

    :param strategy: ``none``, ``pid`` or ``imsr``.
    :param excite: identification mode at this operating point (``slip``, ``locked``).
    :param excite_seed: seed of the excitation.
    :param excite_duration_s: length of the excitation, s.
    """

    strategy: str = "imsr"
    excite: str | None = None
    excite_seed: int = 0
    excite_duration_s: float = 4.0

    @property
    def label(self) -> str:
        """Name of the run's log and stats: the strategy, or ``excite``."""
        return self.strategy if self.excite is None else "excite"

    def argv(self) -> list[str]:
        """The ``tcu`` flags."""
        out = ["--strategy", self.strategy]
        if self.excite is not None:
            out += ["--excite", self.excite, "--excite-seed", str(self.excite_seed),
                    "--excite-duration", repr(self.excite_duration_s)]
        return out

    def node(self, contract: database.Contract) -> TcuNode:
        """The TCU node for an in-process run."""
        core = None
        if self.excite is not None:
            from tcu.excitation import ExcitationCore

            core = ExcitationCore.at(self.excite, self.excite_duration_s, self.excite_seed)
        return TcuNode(contract, self.strategy, core=core)


@dataclass
class RunResult:
    """Everything ``metrics.json`` says of one run."""

    scenario: str
    strategy: str
    transport: str
    clock: str
    seed: int
    #: the ``--set`` values, typed (numbers, not their texts)
    overrides: dict[str, SettingValue]
    sim_time_s: float
    wall_time_s: float
    frames: int
    e2e_errors: int
    timeouts: int
    deadline_misses: int
    valid: bool
    shifts: list[dict[str, object]] = field(default_factory=list)
    actuator: dict[str, float] | None = None
    log: str = ""
    interrupted: bool = False
    error: str | None = None

    def as_json(self) -> dict[str, object]:
        rtf = self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else None
        out: dict[str, object] = {
            "scenario": self.scenario,
            "strategy": self.strategy,
            "transport": self.transport,
            "clock": self.clock,
            "seed": self.seed,
            "overrides": self.overrides,
            "sim_time_s": round(self.sim_time_s, 3),
            "wall_time_s": round(self.wall_time_s, 3),
            "rtf": round(rtf, 2) if rtf is not None else None,
            "frames": self.frames,
            "e2e_errors": self.e2e_errors,
            "timeouts": self.timeouts,
            "deadline_misses": self.deadline_misses,
            "valid": self.valid,
            "shifts": self.shifts,
            "actuator": self.actuator,
        }
        if self.interrupted:
            out["interrupted"] = True
        if self.error:
            out["error"] = self.error
        return out


def _node_argv(program: str, args: list[str]) -> list[str]:
    module = {"tcu": "tcu.cli", "plant-node": "plant_node.cli"}[program]
    return [sys.executable, "-m", module, *args]


def run_one(
    scenario_name: str,
    scenario: Scenario,
    strategy: str | TcuLaunch,
    transport: str,
    clock: str,
    out_dir: Path,
    overrides: Mapping[str, SettingValue],
    channel: str | None = None,
    stop: StopFlag | None = None,
    on_tick: Callable[[int], None] | None = None,
    lockstep_timeout_s: float = 2.0,
    join_timeout_s: float = JOIN_TIMEOUT_S,
    attach: bool = False,
    port: int | None = None,
    miss_budget: int = 0,
) -> RunResult:
    """Run one scenario with one strategy; write its log; compute its metrics.

    A realtime run whose deadline misses (all nodes) exceed ``miss_budget`` is
    marked invalid. ``strategy`` names the TCU's strategy, or says how to start it
    (:class:`TcuLaunch`).

    :raises RunError: a node died or went silent, or the bus could not be opened.
    """
    from plant_node.config import PlantConfig
    from plant_node.node import PlantNode

    launch = strategy if isinstance(strategy, TcuLaunch) else TcuLaunch(strategy)
    strategy = launch.label
    contract = database.load()
    stop = stop if stop is not None else StopFlag()
    log_path = out_dir / "logs" / f"{scenario_name}-{strategy}.blf"
    recorder = Recorder(log_path, contract, realtime=clock == "realtime")
    bench = BenchNode(contract, scenario, recorder, wait_for_nodes=clock == "realtime")
    plant_settings = scenario.plant_settings()
    wall0 = time.perf_counter()
    error: str | None = None
    stats: RuntimeStats | None = None
    timeouts = deadline_misses = 0
    try:
        if transport == "inproc":
            if attach:
                raise RunError("--attach needs a bus: --transport udp or socketcan")
            if clock != "lockstep":
                raise RunError("the inproc transport runs in lockstep only")
            plant = PlantNode(contract, config=PlantConfig.from_overrides(plant_settings))
            tcu = launch.node(contract)
            all_stats = run_inproc(contract, plant, [(tcu, 1), (bench, bench.period_ms)], stop=stop)
            stats = all_stats["PLANT"]
            timeouts = sum(tcu.parser.health.timeouts.values())
        else:
            stats, timeouts, deadline_misses = _run_processes(
                contract,
                scenario,
                launch,
                transport,
                clock,
                channel,
                out_dir,
                scenario_name,
                bench,
                plant_settings,
                stop,
                on_tick,
                lockstep_timeout_s,
                attach,
                port,
                join_timeout_s,
            )
    except (BusLayerError, LockstepError) as exc:
        error = str(exc)
    finally:
        bench.close()
    wall = time.perf_counter() - wall0
    if error is not None and not log_path.exists():
        raise RunError(error)
    log = read_log(log_path, contract, analysis.ANALYSIS_MESSAGES)
    trace = analysis.daq_trace(log)
    shift_list = [s.as_json() for s in analysis.shifts(log, contract, trace)]
    actuator = None
    if isinstance(scenario, Pickup):
        tracking = analysis.actuator_tracking(log, Pickup.REFERENCE_RATE_RAD_S)
        actuator = tracking.as_json() if tracking is not None else None
    e2e = sum(log.rejected.values())
    sim_time = (stats.ticks if stats else bench.last_tick + 1) / 1000.0
    interrupted = bool(stop) or (stats.interrupted if stats else False)
    result = RunResult(
        scenario=scenario_name,
        strategy=strategy,
        transport=transport,
        clock=clock,
        seed=scenario.settings.seed,
        overrides=dict(overrides),
        sim_time_s=sim_time,
        wall_time_s=wall,
        frames=log.frames,
        e2e_errors=e2e,
        timeouts=timeouts,
        deadline_misses=deadline_misses,
        valid=error is None and not interrupted and deadline_misses <= miss_budget,
        shifts=shift_list,
        actuator=actuator,
        log=str(log_path.relative_to(out_dir)),
        interrupted=interrupted,
        error=error,
    )
    return result


def _run_processes(
    contract: database.Contract,
    scenario: Scenario,
    launch: TcuLaunch,
    transport: str,
    clock: str,
    channel: str | None,
    out_dir: Path,
    scenario_name: str,
    bench: BenchNode,
    plant_settings: Mapping[str, str],
    stop: StopFlag,
    on_tick: Callable[[int], None] | None,
    lockstep_timeout_s: float,
    attach: bool = False,
    port: int | None = None,
    join_timeout_s: float = JOIN_TIMEOUT_S,
) -> tuple[RuntimeStats, int, int]:
    if transport == "udp" and attach:
        group = channel or DEFAULT_UDP_GROUP
        port = port or DEFAULT_UDP_PORT
        bus_args = []
        config = resolve("udp_multicast", group, {"port": port})
    elif transport == "udp":
        group, port = private_udp_endpoint()
        bus_args = ["--interface", "udp_multicast", "--channel", group, "--port", str(port)]
        config = resolve("udp_multicast", group, {"port": port})
    else:
        chan = channel or "vcan0"
        bus_args = ["--interface", "socketcan", "--channel", chan]
        config = resolve("socketcan", chan)
    common = [
        *bus_args,
        "--clock",
        clock,
        "--lockstep-timeout",
        f"{lockstep_timeout_s:g}",
        "--join-timeout",
        f"{join_timeout_s:g}",
    ]
    stats_dir = out_dir / "logs" / f"{scenario_name}-{launch.label}"
    sets = [arg for key, value in plant_settings.items() for arg in ("--set", f"{key}={value}")]
    bus = open_bus(config)  # before the children start: the bench hears everything
    children = ChildSet(stats_dir)
    try:
        if attach:  # the TCU and the plant (or the real bench) are already on the bus
            return _run_attached(contract, bus, bench, clock, stop, on_tick, lockstep_timeout_s)
        children.spawn(
            "tcu",
            _node_argv(
                "tcu",
                [*launch.argv(), *common, "--stats-file", str(stats_dir / "tcu.json")],
            ),
        )
        children.spawn(
            "plant-node",
            _node_argv(
                "plant-node", [*sets, *common, "--stats-file", str(stats_dir / "plant-node.json")]
            ),
        )

        watchdog = children.death_reason
        if clock == "realtime":
            return _run_realtime(contract, bus, bench, children, stop, watchdog, stats_dir)
        participant = LockstepParticipant(
            contract,
            bus,
            bench,
            bench.period_ms,
            timeout_s=lockstep_timeout_s,
            join_timeout_s=join_timeout_s,
            stop=stop,
            on_tick=on_tick,
            watchdog=watchdog,
        )
        try:
            stats = participant.run()
            if stop:  # interrupted: the nodes are told to stop, their exit is no error
                children.stop()
                return stats, 0, 0
        except LockstepError as exc:
            # a node that died says more than the lockstep time-out it caused
            raise LockstepError(children.death_reason() or str(exc)) from None
        if not children.wait(timeout_s=10.0):
            raise RunError("a node did not exit after the end of the run")
        reason = children.death_reason()
        if reason is not None:
            raise LockstepError(reason)
    finally:
        children.stop()
        bus.shutdown()
    return stats, 0, 0


def _run_realtime(
    contract: database.Contract,
    bus: can.BusABC,
    bench: BenchNode,
    children: ChildSet,
    stop: StopFlag,
    watchdog: Callable[[], str | None],
    stats_dir: Path,
) -> tuple[RuntimeStats, int, int]:
    """The bench on the wall clock beside realtime children (HIL-style run)."""

    def check(tick: int) -> None:
        if tick % 100 == 0:
            reason = watchdog()
            if reason is not None:
                raise LockstepError(reason)

    loop = RealtimeLoop(bus, bench, contract, bench.period_ms, stop=stop, on_tick=check)
    stats = loop.run()
    if stop:
        children.stop()
    elif not children.wait(timeout_s=10.0):
        raise RunError("a node did not exit after the end of the run")
    reason = children.death_reason()
    if reason is not None and not stop:
        raise LockstepError(reason)
    misses = stats.deadline_misses
    for name in ("tcu", "plant-node"):
        path = stats_dir / f"{name}.json"
        if path.exists():
            misses += int(json.loads(path.read_text()).get("deadline_misses", 0))
    return stats, 0, misses


def _run_attached(
    contract: database.Contract,
    bus: can.BusABC,
    bench: BenchNode,
    clock: str,
    stop: StopFlag,
    on_tick: Callable[[int], None] | None,
    lockstep_timeout_s: float,
) -> tuple[RuntimeStats, int, int]:
    """The bench alone on a bus where the other nodes already run (``--attach``)."""
    if clock == "realtime":
        stats = RealtimeLoop(bus, bench, contract, bench.period_ms, stop=stop).run()
        return stats, 0, stats.deadline_misses
    participant = LockstepParticipant(
        contract,
        bus,
        bench,
        bench.period_ms,
        timeout_s=lockstep_timeout_s,
        stop=stop,
        on_tick=on_tick,
    )
    return participant.run(), 0, 0
