"""Three real processes in lockstep over python-can's udp_multicast.

Run inside ``scripts/isolated-net`` (``.ci/run`` does), so no multicast leaves
the machine; each test uses its own group and port.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

pytestmark = pytest.mark.udp

TICKS = 600
#: the stand-in nodes, run by their path (tests/support is no package)
DEMO_NODES = Path(__file__).resolve().parents[1] / "support" / "demo_nodes.py"


def _spawn(
    role: str, endpoint: tuple[str, int], log: Path, *extra: str, ticks: int = TICKS
) -> subprocess.Popen[str]:
    group, port = endpoint
    return subprocess.Popen(
        [
            sys.executable,
            str(DEMO_NODES),
            "--role",
            role,
            "--ticks",
            str(ticks),
            "--interface",
            "udp_multicast",
            "--channel",
            group,
            "--port",
            str(port),
            "--tx-log",
            str(log),
            "--join-timeout",
            "20",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _lockstep_run(endpoint: tuple[str, int], folder: Path) -> dict[str, str]:
    folder.mkdir()
    procs = {
        role: _spawn(role, endpoint, folder / f"{role}.txt") for role in ("tcu", "bench", "plant")
    }
    outputs = {}
    try:
        for role, proc in procs.items():
            out, _ = proc.communicate(timeout=120)
            outputs[role] = out
            assert proc.returncode == 0, f"{role} failed: {out}"
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    return {role: (folder / f"{role}.txt").read_text() for role in procs}


def _inproc_run(folder: Path, ticks: int = TICKS) -> dict[str, str]:
    import io

    from demo_nodes import ScheduleNode

    from dbc import database
    from dbc.runtime import default_participants, run_inproc

    contract = database.load()
    logs = {role: io.StringIO() for role in ("plant", "tcu", "bench")}
    nodes = [ScheduleNode(contract, role, ticks, logs[role]) for role in logs]
    periods = default_participants(contract)
    run_inproc(contract, nodes[0], [(n, periods[n.identities[0]]) for n in nodes[1:]])
    del folder
    return {role: log.getvalue() for role, log in logs.items()}


def test_lockstep_frames_identical_across_runs_and_to_inproc(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    first = _lockstep_run(udp_endpoint, tmp_path / "a")
    second = _lockstep_run(udp_endpoint, tmp_path / "b")
    inproc = _inproc_run(tmp_path)
    for role in ("plant", "tcu", "bench"):
        assert first[role], role
        # every frame each node sent, with its tick, byte for byte
        assert first[role] == second[role], f"{role}: two lockstep runs differ"
        assert first[role] == inproc[role], f"{role}: lockstep differs from inproc"
    # the plant sends SAC-driven EMT_SENS1 on every tick: the whole run was covered
    assert sum(1 for ln in first["plant"].splitlines() if ln.split()[1].endswith("92")) >= TICKS


def test_dead_participant_is_named_within_the_timeout(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    timeout = 1.0
    tcu = _spawn("tcu", udp_endpoint, tmp_path / "tcu.txt", "--die-at", "200")
    bench = _spawn("bench", udp_endpoint, tmp_path / "bench.txt")
    plant = _spawn("plant", udp_endpoint, tmp_path / "plant.txt", "--timeout", str(timeout))
    try:
        assert tcu.wait(timeout=60) != 0  # crashed at tick 200
        crashed = time.monotonic()
        out, _ = plant.communicate(timeout=30)
        # the plant gives up one lockstep timeout after the crash (plus start-up slack)
        assert time.monotonic() - crashed < timeout + 3.0
        assert plant.returncode == 2
        assert out.strip().splitlines()[-1] == (
            f"plant: lockstep: no SIM_ACK(200) from TCU within {timeout:g} s: node silent or dead"
        )
        # the bench is told to abort, and says who stopped the run
        bench_out, _ = bench.communicate(timeout=10)
        assert bench.returncode == 2
        # the Abort names the TCU (SimCulprit): the bench says who stopped the run
        assert "no SIM_ACK from TCU in time: PLANT ended the run at tick 200" in bench_out, (
            bench_out
        )
    finally:
        for proc in (tcu, bench, plant):
            if proc.poll() is None:
                proc.kill()


def test_missing_participant_never_joins(udp_endpoint: tuple[str, int], tmp_path: Path) -> None:
    group, port = udp_endpoint
    del tmp_path
    proc = subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [
            sys.executable,
            str(DEMO_NODES),
            "--role",
            "plant",
            "--ticks",
            "10",
            "--interface",
            "udp_multicast",
            "--channel",
            group,
            "--port",
            str(port),
            "--participants",
            "TCU",
            "--join-timeout",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["plant: lockstep: TCU did not join within 1 s"]


def test_a_lost_sim_sync_is_said_again(udp_endpoint: tuple[str, int], tmp_path: Path) -> None:
    """The TCU's socket loses SIM_SYNC(300): the plant says it again after 0.25 s and
    the run's frames are still exactly the in-process ones."""
    folder = tmp_path / "lossy"
    folder.mkdir()
    procs = {
        "tcu": _spawn("tcu", udp_endpoint, folder / "tcu.txt", "--drop-sync", "300"),
        "bench": _spawn("bench", udp_endpoint, folder / "bench.txt"),
        "plant": _spawn("plant", udp_endpoint, folder / "plant.txt"),
    }
    outputs = {}
    try:
        for role, proc in procs.items():
            outputs[role], _ = proc.communicate(timeout=120)
            assert proc.returncode == 0, f"{role} failed: {outputs[role]}"
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    assert "SIM_SYNC resent 1" in outputs["plant"], outputs["plant"]
    inproc = _inproc_run(tmp_path)
    for role in procs:
        assert (folder / f"{role}.txt").read_text() == inproc[role], role


# ---------------------------------------------------------------------------
# the run's session: SIM frames of another session are refused, never obeyed

SESSION = 0x5EED
LONG_TICKS = 4000  # long enough for the forger to hear the run and strike in it


def _forge_abort(endpoint: tuple[str, int], session_of: Callable[[int], int]) -> int:
    """From this process (a second one on the bus): sniff a live SIM_SYNC of the run,
    send it back with the state Abort and the session ``session_of(sniffed)``; the
    sniffed tick."""
    from dbc import database
    from dbc.runtime import SimState
    from dbc.runtime.sim_protocol import SimFrames
    from dbc.transport import open_bus, resolve

    contract = database.load()
    reader = SimFrames(contract, "TCU")
    group, port = endpoint
    bus = open_bus(resolve("udp_multicast", group, {"port": port}))
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            msg = bus.recv(timeout=1.0)
            if msg is None or not reader.is_sync(msg):
                continue
            tick, state, session = reader.read_sync(msg)
            if state is not SimState.RUN or tick < 500:
                continue
            forger = SimFrames(contract, "PLANT", session_of(session))
            forged = forger.sync(tick, SimState.ABORT)
            bus.send(forged)
            return tick
        raise AssertionError("no SIM_SYNC heard")
    finally:
        bus.shutdown()


def _three(endpoint: tuple[str, int], folder: Path) -> dict[str, subprocess.Popen[str]]:
    """TCU, bench and plant stand-ins with the run's session, for LONG_TICKS."""
    folder.mkdir()
    return {
        role: _spawn(
            role, endpoint, folder / f"{role}.txt", "--session", str(SESSION), ticks=LONG_TICKS
        )
        for role in ("tcu", "bench", "plant")
    }


def test_a_forged_abort_of_another_session_does_not_end_the_run(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    """A second process sends SIM_SYNC(k, Abort) with a sniffed tick and a session
    that is not the run's: the TCU and the bench refuse and count it, the run goes on
    to its end, and every node sends exactly the frames of an undisturbed run."""
    procs = _three(udp_endpoint, tmp_path / "forged")
    outputs = {}
    try:
        _forge_abort(udp_endpoint, lambda session: session ^ 0xA5A5)
        for role, proc in procs.items():
            outputs[role], _ = proc.communicate(timeout=120)
            assert proc.returncode == 0, f"{role} failed: {outputs[role]}"
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    for role in ("tcu", "bench", "plant"):  # the plant hears it too: a second master
        assert "SIM refused 1 foreign_session" in outputs[role], (role, outputs[role])
    undisturbed = _inproc_run(tmp_path, LONG_TICKS)
    for role in procs:
        assert (tmp_path / "forged" / f"{role}.txt").read_text() == undisturbed[role], role


def test_a_forged_abort_of_the_run_session_is_obeyed_by_design(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    """The session binds SIM frames to a run; it is no authentication: it travels in
    clear in every SIM frame, so a forger who copies it from a sniffed SIM_SYNC sends
    an Abort no participant can tell from the master's. Both participants stop
    (the plant then goes without their SIM_ACKs). The plant, whose address the forger
    used, counts an address conflict (the bench's verdict: invalid)."""
    procs = _three(udp_endpoint, tmp_path / "forged")
    outputs = {}
    try:
        tick = _forge_abort(udp_endpoint, lambda session: session)
        for role, proc in procs.items():
            outputs[role], _ = proc.communicate(timeout=120)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    for role in ("tcu", "bench"):
        assert procs[role].returncode == 2, (role, outputs[role])
        assert f"PLANT aborted the run at tick {tick}" in outputs[role], outputs[role]
    assert procs["plant"].returncode == 2
