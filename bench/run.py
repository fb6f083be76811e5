"""Orchestration of one run: the three nodes, the clock, the log, the metrics.

``inproc``: plant, TCU and bench nodes in this process (:func:`dbc.runtime.run_inproc`).
``udp`` / ``socketcan``: ``tcu`` and ``plant-node`` are spawned as child
processes on the run's own bus (a private multicast group and port for udp);
the bench takes part in lockstep from this process. Children never outlive
the run (:class:`bench.processes.ChildSet`); a child that dies or goes silent
ends the run with a one-line reason naming it.

Every frame goes to ``DIR/logs/<scenario>-<strategy>.blf`` (unless the run's
``keep_log`` is off: a sweep's row); the metrics are computed from those frames only,
after the run (also after an interrupted one), read by the same reader as a log file
(:func:`bench.logread.read_log` over the recorder's frames, kept in memory).
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import can

from bench import analysis, provenance
from bench.files import OutputError, write_atomic
from bench.logread import read_log
from bench.node import BenchNode
from bench.processes import ChildSet
from bench.recorder import ChannelTap, Recorder
from bench.scenarios import Pickup, Scenario
from bench.verdict import RunFacts, invalid_reasons
from dbc import database
from dbc.cli_common import Clock
from dbc.errors import BusLayerError, LockstepError, TransportError
from dbc.node_main import stats_json
from dbc.runtime import (
    JOIN_TIMEOUT_S,
    LOCKSTEP_TIMEOUT_S,
    MASTER_NODE,
    BusReport,
    LockstepParticipant,
    RealtimeLoop,
    RuntimeStats,
    StopFlag,
    new_session,
    run_inproc,
)
from dbc.transport import (
    DEFAULT_SOCKETCAN_CHANNEL,
    DEFAULT_UDP_GROUP,
    DEFAULT_UDP_PORT,
    BusConfig,
    daq_config,
    open_bus,
    private_udp_endpoint,
    resolve,
)
from plant_node.config import PlantConfig
from plant_node.node import PlantNode
from tcu.excitation import ExcitationCore
from tcu.imsr_params import ShuffleDampingCalibration
from tcu.node import TcuNode
from tcu.predictor import PredictorError, load_predictors


class Transport(enum.StrEnum):
    """Where the run's nodes meet."""

    INPROC = "inproc"  # the three nodes in this process, frames handed over directly
    UDP = "udp"  # tcu and plant-node as child processes on python-can's udp_multicast
    SOCKETCAN = "socketcan"  # child processes on a SocketCAN channel (vcan0, can0)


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
    :param excite_gear: gear of the excitation (``None``: the point's own).
    :param gear_scheduled: imsr: the operating points whose predictors are the
        driveline's gear's (``tcu --gear-scheduled POINTS``; empty: 5th's).
    :param predictor: imsr's predictor file (``None``: the shipped one).
    :param shuffle_damping: imsr: the damping ratio the EM adds to the driveline
        shuffle (``tcu --shuffle-damping ZETA``, 0 off; ``None``: the calibration's).
    """

    def __post_init__(self) -> None:
        if self.predictor is not None and self.strategy != "imsr":
            raise RunError("--predictor is for the imsr strategy")
        if self.gear_scheduled and self.strategy != "imsr":
            raise RunError("--gear-scheduled is for the imsr strategy")
        if self.shuffle_damping is not None:
            if self.strategy != "imsr":
                raise RunError("--shuffle-damping is for the imsr strategy")
            if not (math.isfinite(self.shuffle_damping) and self.shuffle_damping >= 0.0):
                raise RunError(
                    f"--shuffle-damping must be a ratio >= 0, not {self.shuffle_damping:g}")

    @property
    def uses_predictor(self) -> bool:
        return self.strategy == "imsr" and self.excite is None

    def predictor_sha256(self) -> str | None:
        """The checked predictor file's SHA-256 (imsr), ``None`` for the others.

        :raises RunError: the file is missing or fails the TCU's checks (one line).
        """
        if not self.uses_predictor:
            return None
        try:
            return str(load_predictors(self.predictor).meta["sha256"])
        except (OSError, PredictorError) as exc:
            raise RunError(f"cannot use the predictor: {exc}") from None

    strategy: str = "imsr"
    excite: str | None = None
    excite_seed: int = 0
    excite_duration_s: float = 4.0
    predictor: str | None = None
    excite_gear: int | None = None
    gear_scheduled: tuple[str, ...] = ()
    shuffle_damping: float | None = None

    def effective_shuffle_damping(self) -> float | None:
        """The damping ratio the TCU runs with (imsr; 0: off), ``None`` for the others."""
        if not self.uses_predictor:
            return None
        if self.shuffle_damping is not None:
            return self.shuffle_damping
        default = ShuffleDampingCalibration()
        return default.damping_ratio if default.enabled else 0.0

    @property
    def label(self) -> str:
        """Name of the run's log and stats: the strategy, or ``excite``."""
        return self.strategy if self.excite is None else "excite"

    def argv(self) -> list[str]:
        """The ``tcu`` flags."""
        out = ["--strategy", self.strategy]
        if self.predictor is not None:
            out += ["--predictor", self.predictor]
        if self.gear_scheduled:
            out += ["--gear-scheduled", ",".join(self.gear_scheduled)]
        if self.shuffle_damping is not None:
            out += ["--shuffle-damping", repr(self.shuffle_damping)]
        if self.excite is not None:
            out += ["--excite", self.excite, "--excite-seed", str(self.excite_seed),
                    "--excite-duration", repr(self.excite_duration_s)]
            if self.excite_gear is not None:
                out += ["--excite-gear", str(self.excite_gear)]
        return out

    def node(self, contract: database.Contract) -> TcuNode:
        """The TCU node for an in-process run."""
        core = None
        if self.excite is not None:
            core = ExcitationCore.at(self.excite, self.excite_duration_s, self.excite_seed,
                                     gear=self.excite_gear)
        return TcuNode(contract, self.strategy, core=core, predictor=self.predictor,
                       gear_scheduled=self.gear_scheduled,
                       shuffle_damping=self.shuffle_damping)


@dataclass(frozen=True)
class RunSpec:
    """One run: a scenario with one TCU launch, on one transport and clock.

    Checked once here; :func:`run_one` carries it out.

    :param scenario_name: the name the log, the stats and metrics.json use.
    :param scenario: the built scenario (settings applied).
    :param tcu: the TCU's strategy or identification mode.
    :param out_dir: the run folder (``logs/`` goes under it).
    :param transport: where the nodes meet.
    :param clock: lockstep (deterministic) or realtime (wall clock).
    :param channel: udp multicast group or SocketCAN channel (``None``: the default).
    :param port: udp_multicast port.
    :param attach: spawn nothing; the TCU and the plant already run on the bus.
    :param overrides: the scenario settings given by the user, as recorded in the run.
    :param lockstep_timeout_s: wall time a lockstep node may stay silent, s.
    :param join_timeout_s: wall time for every node to start and join, s.
    :param miss_budget: realtime deadline misses (all nodes) a valid run may have.
    :param session: the lockstep session of the run's SIM frames (``None``: a new
        random one per run, chosen when it starts; ``--attach`` needs the one the
        nodes were started with, docs/design.md section 4).
    :param daq_channel: a second bus for the plant's DAQ stream (``--daq-channel``:
        a udp multicast group or a SocketCAN channel; ``None``: DAQ on the control
        bus); recorded into the same log as channel 1 (docs/design.md section 3).
    :param daq_port: its udp_multicast port (``None``: the control port + 1).
    :param keep_log: write the run's BLF log (``bench run`` always does); ``False``:
        the frames stay in memory for the metrics only (the same metrics, nothing
        written under ``logs/``; a sweep's rows).
    """

    scenario_name: str
    scenario: Scenario
    tcu: TcuLaunch
    out_dir: Path
    transport: Transport = Transport.INPROC
    clock: Clock = Clock.LOCKSTEP
    channel: str | None = None
    port: int | None = None
    attach: bool = False
    overrides: Mapping[str, object] = field(default_factory=dict)
    lockstep_timeout_s: float = LOCKSTEP_TIMEOUT_S
    join_timeout_s: float = JOIN_TIMEOUT_S
    miss_budget: int = 0
    session: int | None = None
    daq_channel: str | None = None
    daq_port: int | None = None
    keep_log: bool = True

    def __post_init__(self) -> None:
        self.tcu.predictor_sha256()  # a bad file stops here, before anything starts
        if self.daq_port is not None and self.daq_channel is None:
            raise RunError("--daq-port needs --daq-channel")
        if self.daq_channel is not None and self.transport is Transport.INPROC:
            raise RunError(
                "--daq-channel needs a bus: --transport udp or socketcan (inproc hands "
                "frames over in one process and has no bus load)"
            )
        if self.attach and self.clock is Clock.LOCKSTEP and self.session is None:
            raise RunError(
                "--attach in lockstep needs the session the nodes were started with: "
                "--session N or HEVAMT_SESSION (1..65535, the same for every node)"
            )
        if self.transport is Transport.INPROC:
            if self.attach:
                raise RunError("--attach needs a bus: --transport udp or socketcan")
            if self.clock is not Clock.LOCKSTEP:
                raise RunError("the inproc transport runs in lockstep only")

    def with_endpoint(self) -> RunSpec:
        """This run with its bus endpoint chosen (:func:`choose_endpoint`); the same
        run when it has one.

        :raises RunError: ``--channel``/``--port`` given where there is no bus.
        """
        channel, port = choose_endpoint(self.transport, self.channel, self.port, self.attach)
        if (channel, port) == (self.channel, self.port):
            return self
        return dataclasses.replace(self, channel=channel, port=port)

    @property
    def label(self) -> str:
        """``<scenario>-<strategy>``: the name of the run's log and stats folder."""
        return f"{self.scenario_name}-{self.tcu.label}"

    @property
    def log_path(self) -> Path:
        return self.out_dir / "logs" / f"{self.label}.blf"

    @property
    def channels(self) -> int:
        """Buses the run's log records: 2 with a DAQ channel, else 1."""
        return 1 if self.daq_channel is None else 2


@dataclass(frozen=True)
class DriverOutcome:
    """What the clock driver reports of a finished run.

    :param stats: the bench's (over processes) or the plant's (inproc) driver figures.
    :param deadline_misses: realtime deadline misses of every node.
    """

    stats: RuntimeStats
    deadline_misses: int = 0
    #: in process: the TCU's and the plant's own accounts of the bus
    bus: Mapping[str, BusReport] = field(default_factory=dict)


@dataclass
class RunResult:
    """Everything ``metrics.json`` says of one run."""

    scenario: str
    strategy: str
    transport: str
    clock: str
    seed: int
    overrides: dict[str, object]
    sim_time_s: float
    wall_time_s: float
    frames: int
    e2e_errors: int
    deadline_misses: int
    #: each node's own account of the bus, by DBC node name (those that reported)
    bus: dict[str, BusReport]
    invalid_reasons: list[str]
    shifts: list[dict[str, object]] = field(default_factory=list)
    actuator: dict[str, float] | None = None
    settings: dict[str, object] = field(default_factory=dict)
    #: the scenario's file, its SHA-256 and every key's value (``None``: built in code)
    scenario_file: dict[str, object] | None = None
    code_version: str = ""
    dbc_sha256: str = ""
    predictor_sha256: str | None = None
    #: imsr: the operating points whose predictors were the driveline's gear's
    #: (``--gear-scheduled``; empty: 5th's in every gear), ``None`` for the others
    predictor_gear_scheduled: list[str] | None = None
    #: imsr: the damping ratio the EM added to the shuffle (0: off), ``None`` for the
    #: other strategies
    shuffle_damping: float | None = None
    date: str = ""
    #: the run's log, relative to the run folder ("" when it was not kept)
    log: str = ""
    interrupted: bool = False
    error: str | None = None

    @property
    def valid(self) -> bool:
        return not self.invalid_reasons

    @property
    def timeouts(self) -> int:
        """Message time-outs over every node that reported."""
        return sum(sum(report.timeouts.values()) for report in self.bus.values())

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
            "invalid_reasons": self.invalid_reasons,
            "bus": {node: report.as_json() for node, report in sorted(self.bus.items())},
            "shifts": self.shifts,
            "actuator": self.actuator,
            "settings": self.settings,
            "scenario_file": self.scenario_file,
            "code_version": self.code_version,
            "dbc_sha256": self.dbc_sha256,
            "predictor_sha256": self.predictor_sha256,
            "predictor_gear_scheduled": self.predictor_gear_scheduled,
            "date": self.date,
        }
        if self.shuffle_damping is not None:
            out["shuffle_damping"] = self.shuffle_damping
        if self.interrupted:
            out["interrupted"] = True
        if self.error:
            out["error"] = self.error
        return out


def _node_argv(program: str, args: list[str]) -> list[str]:
    module = {"tcu": "tcu.cli", "plant-node": "plant_node.cli"}[program]
    return [sys.executable, "-m", module, *args]


def run_one(
    spec: RunSpec,
    stop: StopFlag | None = None,
    on_tick: Callable[[int], None] | None = None,
) -> RunResult:
    """Carry out ``spec``: the nodes on its transport and clock, its log, its metrics.

    A realtime run whose deadline misses (all nodes) exceed ``spec.miss_budget`` is
    marked invalid.

    :param stop: set by SIGINT/SIGTERM: the run ends early, its log and metrics kept.
    :param on_tick: progress: called with the tick reached (ms simulated), about every
        100 ticks (inproc), at every bench step (lockstep, realtime); not per tick.
    :raises RunError: a node died or went silent, or the bus could not be opened.
    """
    spec = spec.with_endpoint()
    contract = database.load()
    if spec.session is None:  # one per run: its SIM frames are refused by any other run
        spec = dataclasses.replace(spec, session=new_session(contract))
    stop = stop if stop is not None else StopFlag()
    log_path = spec.log_path
    realtime = spec.clock is Clock.REALTIME
    try:
        recorder = Recorder(
            log_path, contract, realtime=realtime, channels=spec.channels,
            keep_log=spec.keep_log,
        )
    except OutputError as exc:
        raise RunError(str(exc)) from None
    bench = BenchNode(contract, spec.scenario, recorder, wait_for_nodes=realtime)
    wall0 = time.perf_counter()
    date = provenance.utc_now()
    error: str | None = None
    outcome: DriverOutcome | None = None
    try:
        try:
            if spec.transport is Transport.INPROC:
                outcome = _run_inproc(contract, spec, bench, stop, on_tick)
            else:
                outcome = _run_processes(contract, spec, bench, stop, on_tick)
        except (BusLayerError, LockstepError) as exc:
            error = str(exc)
        finally:
            bench.close()
    except OutputError as exc:  # the log cannot be written: no metrics from half a log
        raise RunError(str(exc)) from None
    wall = time.perf_counter() - wall0
    if error is not None and spec.keep_log and not log_path.exists():
        raise RunError(error)
    # the frames the log holds, from memory: the same reader as for the file
    log = read_log(recorder.frame_table(), contract, analysis.ANALYSIS_MESSAGES)
    trace = analysis.daq_trace(log)
    settings = spec.scenario.settings
    truth = (settings.mass_kg, settings.grade_deg)  # what the plant runs with
    shift_list = [s.as_json() for s in analysis.shifts(log, contract, trace, truth)]
    actuator = None
    if isinstance(spec.scenario, Pickup):
        tracking = analysis.actuator_tracking(log, Pickup.REFERENCE_RATE_RAD_S)
        actuator = tracking.as_json() if tracking is not None else None
    stats = outcome.stats if outcome is not None else None
    sim_time = (stats.ticks if stats else bench.last_tick + 1) / 1000.0
    interrupted = bool(stop) or (stats.interrupted if stats else False)
    deadline_misses = outcome.deadline_misses if outcome is not None else 0
    bus = {"BENCH": bench.bus_report()}
    if outcome is not None:
        bus.update(outcome.bus)
    if spec.transport is not Transport.INPROC and not spec.attach:
        bus.update(_reports_from_stats(spec.out_dir / "logs" / spec.label))
    facts = RunFacts(
        bus=bus,
        shifts=shift_list,
        realtime=realtime,
        deadline_misses=deadline_misses,
        miss_budget=spec.miss_budget,
        error=error,
        interrupted=interrupted,
        # an attached TCU and plant run elsewhere: their counters are not ours to read
        expected_nodes=("BENCH",) if spec.attach else ("TCU", "PLANT", "BENCH"),
        # an interrupted or failed run says so already
        unfinished=(spec.scenario.unfinished() if error is None and not interrupted
                    else None),
    )
    return RunResult(
        scenario=spec.scenario_name,
        strategy=spec.tcu.label,
        transport=spec.transport.value,
        clock=spec.clock.value,
        seed=spec.scenario.settings.seed,
        overrides=dict(spec.overrides),
        sim_time_s=sim_time,
        wall_time_s=wall,
        frames=log.frames,
        e2e_errors=sum(log.rejected.values()),
        deadline_misses=deadline_misses,
        bus=bus,
        invalid_reasons=invalid_reasons(facts),
        shifts=shift_list,
        actuator=actuator,
        settings=dataclasses.asdict(spec.scenario.settings),
        scenario_file=origin.as_json() if (origin := spec.scenario.origin) else None,
        code_version=provenance.code_version(),
        dbc_sha256=provenance.dbc_sha256(),
        predictor_sha256=spec.tcu.predictor_sha256(),
        predictor_gear_scheduled=(list(spec.tcu.gear_scheduled) if spec.tcu.uses_predictor
                                  else None),
        shuffle_damping=spec.tcu.effective_shuffle_damping(),
        date=date,
        log=str(log_path.relative_to(spec.out_dir)) if spec.keep_log else "",
        interrupted=interrupted,
        error=error,
    )


def _run_inproc(
    contract: database.Contract,
    spec: RunSpec,
    bench: BenchNode,
    stop: StopFlag,
    on_tick: Callable[[int], None] | None = None,
) -> DriverOutcome:
    """Plant, TCU and bench in this process, in lockstep order."""
    plant = PlantNode(contract, config=PlantConfig.from_overrides(spec.scenario.plant_settings()))
    tcu = spec.tcu.node(contract)
    all_stats = run_inproc(
        contract,
        plant,
        [(tcu, 1), (bench, bench.period_ms)],
        stop=stop,
        session=_session(spec),
        on_tick=on_tick,
    )
    if spec.keep_log:  # without its log a run writes nothing under logs/ (a sweep's row)
        # the TCU's stats file, where a run over processes has it (its step CPU time)
        stats_dir = spec.out_dir / "logs" / spec.label
        try:
            stats_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create {stats_dir}: {exc.strerror or exc}") from None
        write_atomic(stats_dir / "tcu.json", json.dumps(stats_json(all_stats["TCU"], tcu)))
    return DriverOutcome(
        all_stats["PLANT"], bus={"TCU": tcu.bus_report(), "PLANT": plant.bus_report()}
    )


#: the DBC node each child process sends as, by its stats file
_CHILD_NODES = {"tcu": "TCU", "plant-node": "PLANT"}


def _session(spec: RunSpec) -> int:
    """The run's session (:func:`run_one` chose it if the user did not)."""
    if spec.session is None:
        raise RunError("internal: a run without its session")
    return spec.session


def _abort_reason(exc: LockstepError, children: ChildSet) -> str:
    """Why a lockstep run stopped, naming the culprit: the node the master's Abort
    names (SimCulprit; how it died, if it is a child that did), else, as a fallback
    (a master that died or aborted without naming anyone), the first child that exited
    with its last line."""
    culprit = exc.silent_nodes[0] if exc.silent_nodes else None
    if culprit is not None and culprit != MASTER_NODE:
        for child in children.children:
            if _CHILD_NODES.get(child.name) == culprit and child.returncode() not in (None, 0):
                return f"{child.name} exited with status {child.returncode()}: " + (
                    child.last_error_line()
                )
        return str(exc)
    return children.death_reason_within(3.0) or str(exc)


def _reports_from_stats(stats_dir: Path) -> dict[str, BusReport]:
    """The children's own accounts of the bus, from the stats files they wrote on exit
    (a child that died before writing one has none: the verdict says so)."""
    reports: dict[str, BusReport] = {}
    for program, node in _CHILD_NODES.items():
        path = stats_dir / f"{program}.json"
        try:
            data = json.loads(path.read_text())
            reports[node] = BusReport.from_json(data["bus"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return reports


def choose_endpoint(
    transport: Transport, channel: str | None, port: int | None, attach: bool
) -> tuple[str | None, int | None]:
    """The bus endpoint of a ``bench run``: what the user gave, else a private udp group
    and port (so parallel runs never hear each other; ``--attach`` joins python-can's
    default group instead, where the nodes already run), else the transport's default.

    :raises RunError: ``--channel``/``--port`` given where there is no bus (inproc).
    """
    if transport is Transport.INPROC:
        if channel is not None or port is not None:
            raise RunError("--channel and --port need a bus: --transport udp or socketcan")
        return None, None
    if transport is Transport.SOCKETCAN:
        if port is not None:
            raise RunError("--port is for --transport udp; socketcan takes --channel only")
        return channel or DEFAULT_SOCKETCAN_CHANNEL, None
    if channel is None and port is None and not attach:
        return private_udp_endpoint()
    return channel or DEFAULT_UDP_GROUP, port or DEFAULT_UDP_PORT


def bus_config(spec: RunSpec) -> BusConfig:
    """The python-can configuration of the run's bus.

    :raises RunError: the run is in process (it has no bus).
    """
    if spec.transport is Transport.INPROC:
        raise RunError("an inproc run has no bus")
    if spec.transport is Transport.UDP:
        group = spec.channel or DEFAULT_UDP_GROUP
        return resolve("udp_multicast", group, {"port": spec.port or DEFAULT_UDP_PORT})
    return resolve("socketcan", spec.channel or DEFAULT_SOCKETCAN_CHANNEL)


def daq_bus_config(spec: RunSpec) -> BusConfig | None:
    """The python-can configuration of the run's DAQ channel (``None``: DAQ on the
    control bus; :func:`dbc.transport.daq_config`).

    :raises RunError: the DAQ channel is the control bus, or its port (one line).
    """
    if spec.daq_channel is None:
        return None
    try:
        return daq_config(bus_config(spec), spec.daq_channel, spec.daq_port)
    except TransportError as exc:
        raise RunError(str(exc)) from None


def probe_bus(spec: RunSpec) -> None:
    """Open the run's bus and close it again, sending nothing: a bus that cannot be
    opened stops ``bench run`` before any file is written.

    :raises TransportError: one line with the reason and the fix.
    """
    if spec.transport is not Transport.INPROC:
        open_bus(bus_config(spec)).shutdown()
        daq = daq_bus_config(spec)
        if daq is not None:
            open_bus(daq).shutdown()


def _bus_flags(config: BusConfig) -> list[str]:
    """The children's ``--interface/--channel/--port`` for the run's bus."""
    flags = ["--interface", config.interface, "--channel", config.channel]
    if "port" in config.options:
        flags += ["--port", str(config.options["port"])]
    return flags


def _daq_flags(config: BusConfig | None) -> list[str]:
    """plant-node's ``--daq-channel/--daq-port`` for the run's DAQ channel."""
    if config is None:
        return []
    flags = ["--daq-channel", config.channel]
    if "port" in config.options:
        flags += ["--daq-port", str(config.options["port"])]
    return flags


def _run_processes(
    contract: database.Contract,
    spec: RunSpec,
    bench: BenchNode,
    stop: StopFlag,
    on_tick: Callable[[int], None] | None,
) -> DriverOutcome:
    """``tcu`` and ``plant-node`` as child processes (or already running, ``attach``);
    the bench takes part from this process."""
    config = bus_config(spec)
    common = [
        *_bus_flags(config),
        "--clock",
        spec.clock.value,
        "--lockstep-timeout",
        f"{spec.lockstep_timeout_s:g}",
        "--join-timeout",
        f"{spec.join_timeout_s:g}",
        "--session",
        str(_session(spec)),
    ]
    stats_dir = spec.out_dir / "logs" / spec.label
    plant_settings = spec.scenario.plant_settings()
    sets = [arg for key, value in plant_settings.items() for arg in ("--set", f"{key}={value}")]
    daq = daq_bus_config(spec)
    bus = open_bus(config)  # before the children start: the bench hears everything
    children = ChildSet(stats_dir)
    tap: ChannelTap | None = None
    try:
        if daq is not None:  # the DAQ channel, recorded into the same log (channel 1)
            tap = _start_tap(contract, daq, bench, spec)
            if spec.clock is Clock.REALTIME:  # its stamps on the bench's wall-clock ticks
                on_tick = _aligning(tap, on_tick)
        if spec.attach:  # the TCU and the plant (or the real bench) are already on the bus
            outcome = _run_attached(contract, bus, bench, spec, stop, on_tick)
            _stop_tap(tap)
            return outcome
        tcu_stats = ["--stats-file", str(stats_dir / "tcu.json")]
        children.spawn("tcu", _node_argv("tcu", [*spec.tcu.argv(), *common, *tcu_stats]))
        plant_stats = ["--stats-file", str(stats_dir / "plant-node.json")]
        plant_argv = [*sets, *common, *_daq_flags(daq), *plant_stats]
        children.spawn("plant-node", _node_argv("plant-node", plant_argv))

        watchdog = children.death_reason
        if spec.clock is Clock.REALTIME:
            outcome = _run_realtime(
                contract, bus, bench, children, stop, watchdog, stats_dir, on_tick
            )
            _stop_tap(tap)
            return outcome
        participant = LockstepParticipant(
            contract,
            bus,
            bench,
            bench.period_ms,
            timeout_s=spec.lockstep_timeout_s,
            join_timeout_s=spec.join_timeout_s,
            stop=stop,
            on_tick=on_tick,
            watchdog=watchdog,
            session=_session(spec),
        )
        try:
            stats = participant.run()
            if stop:  # interrupted: the nodes are told to stop, their exit is no error
                children.stop()
                return DriverOutcome(stats)
        except LockstepError as exc:
            # the node that died, or the master that aborted the run and said why on
            # its way out, names the culprit better than the abort we saw
            raise LockstepError(_abort_reason(exc, children)) from None
        if not children.wait(timeout_s=10.0):
            raise RunError("a node did not exit after the end of the run")
        reason = children.death_reason()
        if reason is not None:
            raise LockstepError(reason)
        _stop_tap(tap)
    finally:
        children.stop()
        bus.shutdown()
        if tap is not None:
            tap.close()
    return DriverOutcome(stats)


def _start_tap(
    contract: database.Contract, config: BusConfig, bench: BenchNode, spec: RunSpec
) -> ChannelTap:
    """Open the DAQ channel and record it from a thread (:class:`ChannelTap`)."""
    if bench.recorder is None:
        raise RunError("internal: a DAQ channel without a recorder")
    return ChannelTap(
        open_bus(config),
        bench.recorder,
        contract,
        _session(spec),
        realtime=spec.clock is Clock.REALTIME,
    ).start()


def _aligning(
    tap: ChannelTap, on_tick: Callable[[int], None] | None
) -> Callable[[int], None]:
    """``on_tick`` that first gives the tap the bench's realtime tick."""

    def hook(tick: int) -> None:
        tap.align(tick)
        if on_tick is not None:
            on_tick(tick)

    return hook


def _stop_tap(tap: ChannelTap | None) -> None:
    """The DAQ channel's last frames in, after the run's end (its End copy)."""
    if tap is not None:
        try:
            tap.stop()
        except OutputError as exc:
            raise RunError(str(exc)) from None


def _run_realtime(
    contract: database.Contract,
    bus: can.BusABC,
    bench: BenchNode,
    children: ChildSet,
    stop: StopFlag,
    watchdog: Callable[[], str | None],
    stats_dir: Path,
    on_tick: Callable[[int], None] | None = None,
) -> DriverOutcome:
    """The bench on the wall clock beside realtime children (HIL-style run)."""

    def check(tick: int) -> None:
        if on_tick is not None:
            on_tick(tick)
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
    return DriverOutcome(stats, deadline_misses=misses)


def _run_attached(
    contract: database.Contract,
    bus: can.BusABC,
    bench: BenchNode,
    spec: RunSpec,
    stop: StopFlag,
    on_tick: Callable[[int], None] | None,
) -> DriverOutcome:
    """The bench alone on a bus where the other nodes already run (``--attach``)."""
    if spec.clock is Clock.REALTIME:
        loop = RealtimeLoop(bus, bench, contract, bench.period_ms, stop=stop, on_tick=on_tick)
        stats = loop.run()
        return DriverOutcome(stats, deadline_misses=stats.deadline_misses)
    participant = LockstepParticipant(
        contract,
        bus,
        bench,
        bench.period_ms,
        timeout_s=spec.lockstep_timeout_s,
        stop=stop,
        on_tick=on_tick,
        session=_session(spec),
    )
    return DriverOutcome(participant.run())
