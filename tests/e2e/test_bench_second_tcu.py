"""``bench run`` beside a second TCU process on its udp bus: two controllers under
0x03 (J1939-81 address conflict, no address claim).

The second ``tcu`` joins the run's lockstep as the real one does (same bus, same
session: a misconfigured second bench host, a TCU left running). The real TCU must
go to its safe state, the bench must end the run at once (exit 3, one line naming
the TCU and 0x03), and the log must hold both TCUs' frames and the safe state.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from dbc import database
from dbc.enums import Phase
from dbc.j1939 import source_address
from dbc.transport import open_bus, resolve

BENCH = [sys.executable, "-m", "bench.cli"]
TCU = [sys.executable, "-m", "tcu.cli"]
CONTRACT = database.load()
SESSION = "4660"  # the run's lockstep session, given to both (bench run and the intruder)


def _wait_for_the_run(bus: can.BusABC, timeout_s: float) -> None:
    """Until the run's first SIM_SYNC: the master ticks, so the real TCU has joined."""
    sync = CONTRACT.message("SIM_SYNC")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = bus.recv(timeout=0.5)
        if msg is not None and CONTRACT.lookup(msg.arbitration_id) is sync:
            return
    raise AssertionError(f"no SIM_SYNC within {timeout_s} s: the run did not start")


@pytest.mark.udp
@pytest.mark.slow
def test_a_second_tcu_on_the_bus_ends_the_run_with_the_tcu_in_its_safe_state(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    group, port = udp_endpoint
    env = {**os.environ, "HEVAMT_SESSION": SESSION}
    out = tmp_path / "run"
    intruder_stats = tmp_path / "second-tcu.json"
    listener = open_bus(resolve("udp_multicast", group, {"port": port}))
    run = subprocess.Popen(
        [*BENCH, "run", "--scenario", "bench-accel", "--strategy", "none",
         "--transport", "udp", "--channel", group, "--port", str(port),
         "--out", str(out), "--no-plots"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    intruder: subprocess.Popen[str] | None = None
    try:
        _wait_for_the_run(listener, 60.0)
        listener.shutdown()
        # the second TCU joins the running lockstep, as a TCU left running would
        intruder = subprocess.Popen(
            [*TCU, "--strategy", "none", "--interface", "udp_multicast", "--channel", group,
             "--port", str(port), "--clock", "lockstep", "--stats-file", str(intruder_stats)],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        _, stderr = run.communicate(timeout=300)
        intruder_out, intruder_err = intruder.communicate(timeout=30)  # it follows END
    finally:
        listener.shutdown()
        for process in (run, intruder):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait(timeout=10)
    assert run.returncode == 3, stderr
    invalid = [line for line in stderr.splitlines() if " invalid: " in line]
    assert len(invalid) == 1, stderr
    assert "TCU (0x03) saw" in invalid[0] and "address conflict" in invalid[0], invalid[0]
    (result,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert result["valid"] is False and result["bus"]["TCU"]["address_conflicts"] > 0
    assert result["sim_time_s"] < 80.0  # ended early, not after the scenario's 87 s
    # the log: the real TCU's safe state, and the run's end soon after the conflict
    log = out / "logs" / "bench-accel-none.blf"
    frames = list(can.LogReader(str(log)))
    stat = CONTRACT.message("TCU_STAT")
    stat_id = stat.frame_id(CONTRACT.node_address["TCU"])
    statuses = []
    for msg in frames:
        if msg.arbitration_id == stat_id:
            decoded = stat.message.decode(bytes(msg.data), decode_choices=False)
            assert isinstance(decoded, dict)
            statuses.append((msg.timestamp, decoded))
    assert any(s["TcuPhase"] == Phase.SAFE_STATE or s["TcuFltSafeState"] for _, s in statuses)
    first_conflict = min(t for t, s in statuses if s["TcuFltAddressConflict"])
    assert frames[-1].timestamp - first_conflict < 0.3, "the run went on after the conflict"
    # both TCUs' frames are in the log: more under 0x03 than the real TCU sent
    real = json.loads((out / "logs" / "bench-accel-none" / "tcu.json").read_text())
    second = json.loads(intruder_stats.read_text())
    assert second["steps"] > 0 and second["bus"]["address_conflicts"] > 0, intruder_err
    under_0x03 = sum(1 for m in frames if source_address(m.arbitration_id) == 0x03)
    # (the bench holds a peer's frames until its SIM_ACK: the last few of the second
    # TCU, after the END, never reach the log)
    assert under_0x03 > real["frames_sent"], intruder_out
