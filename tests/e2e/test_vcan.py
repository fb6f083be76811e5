"""Real SocketCAN: the runtime's lockstep exchange between processes on ``vcan0``.

Where the SocketCAN side runs (the ``socketcan`` fixture):

- on this host, if it has a ``vcan0`` that is up (a Linux machine with SocketCAN);
- else inside ``scripts/vcan-vm`` (a small VM with SocketCAN and ``vcan0``, on
  the host's file system, so this checkout's venv runs unchanged inside), if
  ``scripts/vcan-vm --check`` finds its tooling (``scripts/vcan-vm-setup``);
- else the tests are skipped with the reason, or fail if ``HEVAMT_REQUIRE_VCAN=1``.

``HEVAMT_VCAN=host`` or ``vm`` forces one of the two; ``HEVAMT_VCAN_VM`` points
at another ``vcan-vm`` (a path that does not exist simulates a machine without
the tooling). ``pytest -m "not vcan"`` leaves these tests out.

A test here is one function: processes to start (in order, then all awaited)
on the SocketCAN side, then checks on what they wrote into ``tmp_path``, which
the VM shares read-write. Another inner command is one more such function::

    def test_bench_run_over_vcan(socketcan: SocketCan, tmp_path: Path) -> None:
        bench = str(Path(sys.executable).with_name("bench"))
        socketcan.run([Proc("bench", [bench, "run", "--scenario", "sim1",
            "--strategy", "imsr", "--transport", "socketcan", "--channel", CHANNEL,
            "--lockstep-timeout", "10", "--out", str(tmp_path / "run")])], tmp_path).check()
        ...  # checks on tmp_path / "run"

Each ``run`` in the VM boots one VM (15-22 s of software emulation here, then
about 10 s of Python start-up per process over 9p).
"""

from __future__ import annotations

import errno
import io
import json
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

from dbc import database
from dbc.j1939 import pgn

pytestmark = [pytest.mark.vcan, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
#: the stand-in nodes of the runtime tests, run by their path (in the VM too: same files)
DEMO_NODES = ROOT / "tests" / "support" / "demo_nodes.py"
CHANNEL = "vcan0"
#: one simulated second: every message of the DBC, the 100 ms ones ten times
TICKS = 1000
#: wall-time limit of one run (VM boot included)
RUN_TIMEOUT_S = 600
#: Run the processes on one CPU (a 1-vCPU VM; on the host, pinned to one core).
#: SocketCAN delivers a frame to its receivers' sockets one after another, in
#: the softirq of the CPU that sent it; a receiver on another CPU can wake on
#: SIM_SYNC(k) and send its own frames of tick k, which then reach a third
#: node's socket before SIM_SYNC(k) does. The runtime copes (a participant holds
#: another participant's frames until that one's SIM_ACK and applies them only
#: after its own step: dbc.runtime.LockstepParticipant), so 2 vCPUs are the
#: default; HEVAMT_VCAN_ONE_CPU=1 takes one CPU (slower, a total order).
ONE_CPU = os.environ.get("HEVAMT_VCAN_ONE_CPU", "0") == "1"


def _vcan_vm() -> Path:
    return Path(os.environ.get("HEVAMT_VCAN_VM", str(ROOT / "scripts" / "vcan-vm")))


@dataclass(frozen=True)
class Proc:
    """One process of a run: a name (for its log files) and its command line."""

    name: str
    argv: Sequence[str]


@dataclass
class RunResult:
    """What one run on the SocketCAN side left behind."""

    where: str
    returncode: int
    output: str  # the runner's own output (vcan-vm's messages and times)
    logs: dict[str, str] = field(default_factory=dict)  # stdout+stderr per process
    codes: dict[str, int | None] = field(default_factory=dict)
    wall_s: float = 0.0
    inner_s: float | None = None  # from the first process started to the last one's end

    def describe(self) -> str:
        inner = f", processes {self.inner_s:.1f} s" if self.inner_s is not None else ""
        return f"{self.where}: wall {self.wall_s:.1f} s{inner}"

    def check(self) -> RunResult:
        """Assert that the run and every process in it exited 0."""
        bad = {name: code for name, code in self.codes.items() if code != 0}
        if self.returncode != 0 or bad or not self.codes:
            details = "\n".join(
                f"--- {name} (exit {self.codes.get(name)}):\n{log[-3000:]}"
                for name, log in self.logs.items()
            )
            pytest.fail(
                f"run on {self.where} failed (exit {self.returncode}, processes {self.codes}):\n"
                f"{self.output[-3000:]}\n{details}",
                pytrace=False,
            )
        return self


class SocketCan:
    """Runs processes where a SocketCAN ``vcan0`` exists: this host, or the VM."""

    def __init__(self, mode: str, detail: str) -> None:
        self.mode = mode  # "host" or "vm"
        self.detail = detail
        self.channel = CHANNEL

    def run(
        self,
        procs: Sequence[Proc],
        folder: Path,
        timeout_s: float = RUN_TIMEOUT_S,
        extra_channels: Sequence[str] = (),
    ) -> RunResult:
        """Start ``procs`` in order on the SocketCAN side, wait for all of them.

        Each writes its output to ``folder/NAME.log`` and its exit status to
        ``folder/NAME.rc``; ``folder`` is writable in the VM, the rest of the
        host's files read-only. ``extra_channels`` are vcan interfaces wanted beside
        ``vcan0`` (the VM creates them; on the host they must be up, else a skip).
        """
        if self.mode == "host":
            for name in extra_channels:
                problem = _host_vcan_problem(name)
                if problem is not None:
                    pytest.skip(f"this host has no {name}: {problem}")
        folder.mkdir(parents=True, exist_ok=True)
        script = folder / "run.sh"
        script.write_text(_runner_script(procs, folder))
        if self.mode == "host":
            cmd = ["bash", str(script)]
            where = f"host {self.channel}"
            if ONE_CPU:
                cpu = min(os.sched_getaffinity(0))
                cmd = ["taskset", "-c", str(cpu), *cmd]  # util-linux
                where += f", CPU {cpu}"
        else:
            cmd = [
                str(_vcan_vm()),
                "--times",
                "--timeout",
                str(int(timeout_s)),
                "--cpus",
                "1" if ONE_CPU else "2",
                "--ro-cwd",
                "--rwdir",
                str(folder),
                *(arg for name in (CHANNEL, *extra_channels) for arg in ("--vcan", name)),
                "--",
                "bash",
                str(script),
            ]
            where = f"scripts/vcan-vm, {1 if ONE_CPU else 2} vCPU"
        start = time.monotonic()
        proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # so a time-out stops the whole group
        )
        try:
            output, _ = proc.communicate(timeout=timeout_s + 60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            output, _ = proc.communicate()
            output += f"\n(test: killed after {timeout_s + 60:.0f} s)"
        wall = time.monotonic() - start
        result = RunResult(where, proc.returncode, output, wall_s=wall)
        for p in procs:
            log = folder / f"{p.name}.log"
            rc = folder / f"{p.name}.rc"
            result.logs[p.name] = log.read_text() if log.exists() else "(no log)"
            result.codes[p.name] = int(rc.read_text()) if rc.exists() else None
        times = folder / "times"
        if times.exists():
            t0, t1 = (float(x) for x in times.read_text().split())
            result.inner_s = t1 - t0
        last = {name: (log.strip().splitlines() or [""])[-1] for name, log in result.logs.items()}
        print(result.describe(), output.strip(), *last.values(), sep="\n")
        return result


def _runner_script(procs: Sequence[Proc], folder: Path) -> str:
    """A bash script (the same on the host and in the VM) that runs ``procs``."""
    q = shlex.quote
    lines = [
        "#!/bin/bash",
        "# written by tests/e2e/test_vcan.py",
        f"cd {q(str(ROOT))} || exit 125",
        "t0=$(date +%s.%N)",
    ]
    for i, p in enumerate(procs):
        argv = " ".join(q(a) for a in p.argv)
        lines.append(f"{argv} >{q(str(folder / (p.name + '.log')))} 2>&1 </dev/null & pid{i}=$!")
    lines.append("status=0")
    for i, p in enumerate(procs):
        lines.append(f"wait $pid{i}; rc=$?; echo $rc >{q(str(folder / (p.name + '.rc')))}")
        lines.append("[[ $rc -eq 0 ]] || status=1")
    lines.append(f'echo "$t0 $(date +%s.%N)" >{q(str(folder / "times"))}')
    lines.append("exit $status")
    return "\n".join(lines) + "\n"


def _host_vcan_problem(channel: str) -> str | None:
    """Why this host's ``channel`` cannot be used, or None if it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN"
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind((channel,))
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            return "this host's kernel has no SocketCAN (AF_CAN)"
        return f"no {channel} on this host ({exc.strerror or exc})"
    try:
        flags = int(Path(f"/sys/class/net/{channel}/flags").read_text(), 16)
    except (OSError, ValueError):
        flags = 1
    if not flags & 1:  # IFF_UP
        return f"{channel} on this host is down (ip link set up {channel})"
    return None


def _vm_problem() -> str | None:
    """Why ``scripts/vcan-vm`` cannot run, or None if its tooling is there."""
    vm = _vcan_vm()
    if not os.access(vm, os.X_OK):
        return f"no VM tooling: {vm} is missing"
    try:
        proc = subprocess.run(
            [str(vm), "--check"], capture_output=True, text=True, timeout=60, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"no VM tooling: {vm} --check: {exc}"
    if proc.returncode != 0:
        lines = (proc.stderr or proc.stdout).strip().splitlines() or [f"exit {proc.returncode}"]
        return f"no VM tooling: {lines[-1]}"
    return None


@pytest.fixture(scope="module")
def socketcan() -> SocketCan:
    """Where SocketCAN runs, or a skip (a failure with ``HEVAMT_REQUIRE_VCAN=1``)."""
    forced = os.environ.get("HEVAMT_VCAN", "auto")
    if forced not in ("auto", "host", "vm"):
        pytest.fail(f"HEVAMT_VCAN must be auto, host or vm, not {forced!r}")
    host = _host_vcan_problem(CHANNEL) if forced != "vm" else "HEVAMT_VCAN=vm"
    if host is None:
        return SocketCan("host", f"this host's {CHANNEL}")
    vm = _vm_problem() if forced != "host" else "HEVAMT_VCAN=host"
    if vm is None:
        return SocketCan("vm", "scripts/vcan-vm")
    reason = f"no SocketCAN {CHANNEL}: {host}; {vm}"
    if "vcan-vm-setup" not in reason:
        reason += " (scripts/vcan-vm-setup installs it)"
    if os.environ.get("HEVAMT_REQUIRE_VCAN") == "1":
        pytest.fail(reason, pytrace=False)
    pytest.skip(reason)


# --- the runtime's lockstep exchange, as tests/node_pair/test_lockstep_udp.py over udp


def _demo(role: str, folder: Path) -> Proc:
    return Proc(
        role,
        [
            sys.executable,
            str(DEMO_NODES),
            "--role",
            role,
            "--ticks",
            str(TICKS),
            "--interface",
            "socketcan",
            "--channel",
            CHANNEL,
            "--tx-log",
            str(folder / f"{role}.txt"),
            # imports take 10-30 s under software emulation; neither limit
            # changes a frame, only how long a broken run takes to fail
            "--join-timeout",
            "180",
            "--timeout",
            "10",
        ],
    )


def _inproc_logs(ticks: int) -> dict[str, str]:
    from demo_nodes import ScheduleNode

    from dbc import database
    from dbc.runtime import default_participants, run_inproc

    contract = database.load()
    logs = {role: io.StringIO() for role in ("plant", "tcu", "bench")}
    nodes = [ScheduleNode(contract, role, ticks, logs[role]) for role in logs]
    periods = default_participants(contract)
    run_inproc(contract, nodes[0], [(n, periods[n.identities[0]]) for n in nodes[1:]])
    return {role: log.getvalue() for role, log in logs.items()}


def test_lockstep_over_socketcan_matches_inproc(
    socketcan: SocketCan, tmp_path: Path, record_property: Callable[[str, object], None]
) -> None:
    result = socketcan.run([_demo(role, tmp_path) for role in ("tcu", "bench", "plant")], tmp_path)
    record_property("vcan_where", result.where)
    record_property("vcan_wall_s", round(result.wall_s, 1))
    result.check()
    inproc = _inproc_logs(TICKS)
    for role in ("plant", "tcu", "bench"):
        sent = (tmp_path / f"{role}.txt").read_text()
        assert sent, role
        # every frame each node sent, with its tick, byte for byte
        assert sent == inproc[role], f"{role}: lockstep over {CHANNEL} differs from inproc"
    plant = (tmp_path / "plant.txt").read_text().splitlines()
    # the plant sends SAC-driven EMT_SENS1 on every tick: the whole run was covered
    assert sum(1 for ln in plant if ln.split()[1].endswith("92")) >= TICKS
    # each role ran the whole exchange and received frames over SocketCAN
    for role, log in result.logs.items():
        found = re.search(rf"lockstep {TICKS} ticks in .* received (\d+)", log)
        assert found and int(found.group(1)) > 0, f"{role}: {log}"


# --- bench run over SocketCAN: the whole bench, three processes on vcan0


def test_sim1_imsr_over_socketcan_gives_the_inproc_metrics(
    socketcan: SocketCan, tmp_path: Path, record_property: Callable[[str, object], None]
) -> None:
    """``bench run --scenario sim1 --strategy imsr --transport socketcan`` in lockstep:
    the metrics (all but wall time and the frame count, which holds the start-up
    Join frames) equal those of the same run in process."""
    out = tmp_path / "run"
    bench = Proc(
        "bench",
        [
            sys.executable,
            "-m",
            "bench.cli",
            "run",
            "--scenario",
            "sim1",
            "--strategy",
            "imsr",
            "--transport",
            "socketcan",
            "--channel",
            CHANNEL,
            "--out",
            str(out),
            "--no-plots",
            # slow start-up and scheduling under software emulation; no frame depends on them
            "--join-timeout",
            "180",
            "--lockstep-timeout",
            "20",
        ],
    )
    result = socketcan.run([bench], tmp_path)
    record_property("vcan_bench_wall_s", round(result.wall_s, 1))
    result.check()
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["transport"] == "socketcan" and run["valid"], run

    from bench import scenarios
    from bench.run import RunSpec, TcuLaunch, run_one

    inproc = run_one(
        RunSpec("sim1", scenarios.build("sim1", {}), TcuLaunch("imsr"), tmp_path / "inproc")
    ).as_json()
    keep = (
        "sim_time_s",
        "e2e_errors",
        "timeouts",
        "deadline_misses",
        "valid",
        "shifts",
        "actuator",
    )
    assert {k: run[k] for k in keep} == {k: inproc[k] for k in keep}
    assert run["shifts"] and run["shifts"][0]["completed"]


def test_sim1_with_the_daq_stream_on_vcan1_gives_the_one_channel_figures(
    socketcan: SocketCan, tmp_path: Path
) -> None:
    """``bench run --transport socketcan --channel vcan0 --daq-channel vcan1``: the DAQ
    stream on its own SocketCAN interface, stamped by its own SIM_SYNC copies, gives
    the shift figures of the same run in process; the log holds DAQ on channel 1 only."""
    out = tmp_path / "run"
    bench = Proc(
        "bench",
        [
            sys.executable, "-m", "bench.cli", "run", "--scenario", "sim1",
            "--strategy", "imsr", "--transport", "socketcan", "--channel", CHANNEL,
            "--daq-channel", "vcan1", "--out", str(out), "--no-plots",
            "--join-timeout", "180", "--lockstep-timeout", "20",
        ],
    )
    socketcan.run([bench], tmp_path, extra_channels=("vcan1",)).check()
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["valid"], run["invalid_reasons"]

    from bench import scenarios
    from bench.run import RunSpec, TcuLaunch, run_one

    inproc = run_one(
        RunSpec("sim1", scenarios.build("sim1", {}), TcuLaunch("imsr"), tmp_path / "inproc")
    ).as_json()
    assert run["shifts"] == inproc["shifts"] and run["sim_time_s"] == inproc["sim_time_s"]

    daq_pgn = database.load().message("DAQ").pgn
    channels: dict[int, set[int]] = {}
    with can.LogReader(str(out / "logs" / "sim1-imsr.blf")) as reader:
        for msg in reader:
            channels.setdefault(msg.channel, set()).add(pgn(msg.arbitration_id))
    assert set(channels) == {0, 1}
    assert daq_pgn in channels[1] and daq_pgn not in channels[0]
