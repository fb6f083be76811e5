"""Three real processes in lockstep over python-can's udp_multicast.

Run inside ``scripts/isolated-net`` (``.ci/run`` does), so no multicast leaves
the machine; each test uses its own group and port.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.udp

TICKS = 600
#: the stand-in nodes, run by their path (tests/support is no package)
DEMO_NODES = Path(__file__).resolve().parents[1] / "support" / "demo_nodes.py"


def _spawn(role: str, endpoint: tuple[str, int], log: Path, *extra: str) -> subprocess.Popen[str]:
    group, port = endpoint
    return subprocess.Popen(
        [
            sys.executable,
            str(DEMO_NODES),
            "--role",
            role,
            "--ticks",
            str(TICKS),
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


def _inproc_run(folder: Path) -> dict[str, str]:
    import io

    from demo_nodes import ScheduleNode

    from dbc import database
    from dbc.runtime import default_participants, run_inproc

    contract = database.load()
    logs = {role: io.StringIO() for role in ("plant", "tcu", "bench")}
    nodes = [ScheduleNode(contract, role, TICKS, logs[role]) for role in logs]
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
        assert "PLANT aborted the run at tick 200" in bench_out, bench_out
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
