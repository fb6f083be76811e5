"""``bench run`` with a forger on its udp bus: a SIM_SYNC Abort of another session is
refused, counted and logged, never obeyed (docs/design.md section 4).

While ``bench run`` runs on a known group and port, this process sniffs a live
SIM_SYNC of the run and sends it back as an Abort, with the sniffed tick and under
the plant's address, but with a session that is not the run's (a second bench on
the group, or a forger that does not copy the session). The run must not be
aborted by it: it goes on to its end, and is invalid (exit 3) with reasons naming
each node that refused the frame (and the plant's address conflict: the frame came
under its address); the forged frame is in the BLF. Why a new session and not only
the state: the session travels in every SIM_SYNC, so a copy that changes only the
state carries the run's session. A forger that copies the
session too is indistinguishable from the master by design (the session travels
in clear: it binds frames to a run, it does not authenticate them);
tests/node_pair/test_lockstep_udp.py shows that case.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import can
import pytest

from dbc import database
from dbc.runtime import SimState
from dbc.runtime.sim_protocol import SimFrames
from dbc.transport import open_bus, resolve

BENCH = [sys.executable, "-m", "bench.cli"]
CONTRACT = database.load()


class Forger(threading.Thread):
    """Sniffs the run's SIM_SYNC(k) (k >= ``after``, state Run) and sends one
    SIM_SYNC(k, Abort) of another session under the same identifier."""

    def __init__(
        self, endpoint: tuple[str, int], after: int = 500, copy_session: bool = False
    ) -> None:
        super().__init__(daemon=True)
        self.copy_session = copy_session
        self.config = resolve("udp_multicast", endpoint[0], {"port": endpoint[1]})
        self.after = after
        self.halt = threading.Event()
        self.sniffed: can.Message | None = None
        self.forged: can.Message | None = None
        self.run_session: int | None = None

    def run(self) -> None:
        reader = SimFrames(CONTRACT, "TCU")
        bus = open_bus(self.config)
        try:
            while not self.halt.is_set():
                msg = bus.recv(timeout=0.5)
                if msg is None or not reader.is_sync(msg):
                    continue
                tick, state, session = reader.read_sync(msg)
                if state is not SimState.RUN or tick < self.after:
                    continue
                as_session = session if self.copy_session else session ^ 0xA5A5
                forged = SimFrames(CONTRACT, "PLANT", as_session).sync(tick, SimState.ABORT)
                assert forged.arbitration_id == msg.arbitration_id  # the same ID, tick, SA
                assert bytes(forged.data[:4]) == bytes(msg.data[:4])
                bus.send(forged)
                self.sniffed, self.forged, self.run_session = msg, forged, session
                return
        finally:
            bus.shutdown()


@pytest.mark.udp
def test_a_forged_abort_of_another_session_is_refused_counted_and_logged(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    forger = Forger(udp_endpoint)
    forger.start()
    try:
        result = subprocess.run(  # noqa: PLW1510 - the return code is asserted
            [
                *BENCH, "run", "--scenario", "sim1", "--strategy", "none",
                "--transport", "udp", "--channel", udp_endpoint[0],
                "--port", str(udp_endpoint[1]), "--out", str(tmp_path), "--no-plots",
            ],
            capture_output=True, text=True, timeout=300,
        )
    finally:
        forger.halt.set()
        forger.join(timeout=5)
    assert forger.forged is not None and forger.sniffed is not None, "no SIM_SYNC sniffed"
    # not aborted (that would be exit 1 with an error line): it ran on, and is invalid
    assert result.returncode == 3, result.stderr
    assert "aborted" not in result.stderr, result.stderr
    (line,) = [ln for ln in result.stderr.splitlines() if " invalid: " in ln]
    for node in ("TCU", "BENCH"):
        assert (
            f"{node} refused 1 SIM frame of another session (a second run on the bus, or forged)"
            in line
        ), line
    (run,) = json.loads((tmp_path / "metrics.json").read_text())["runs"]
    assert run.get("error") is None and not run.get("interrupted")
    for node in ("TCU", "BENCH", "PLANT"):  # the plant heard a second master's SYNC too
        assert run["bus"][node]["sim_refused"] == {"foreign_session": 1}, (node, run["bus"])
    tick = int.from_bytes(forger.sniffed.data[:4], "little")
    assert run["sim_time_s"] > tick / 1000.0  # it went on after the forged Abort,
    assert run["shifts"] and all(s["completed"] for s in run["shifts"])  # to its end
    # under the plant's address, the forged frame is an address conflict for the plant
    assert run["bus"]["PLANT"]["address_conflicts"] == 1
    # the passive tap: the forged frame is in the log, received, byte for byte
    log = list(can.LogReader(str(tmp_path / "logs" / "sim1-none.blf")))
    forged = [
        m for m in log
        if m.arbitration_id == forger.forged.arbitration_id
        and bytes(m.data) == bytes(forger.forged.data)
    ]
    assert len(forged) == 1 and forged[0].is_rx
    # and the run's own SIM_SYNCs carry one session, not 0, the one sniffed
    reader = SimFrames(CONTRACT, "TCU")
    sessions = {reader.read_sync(m)[2] for m in log if reader.is_sync(m)}
    assert sessions == {forger.run_session, forger.run_session ^ 0xA5A5}
    assert forger.run_session != 0


@pytest.mark.udp
def test_a_forged_abort_that_copies_the_session_ends_the_run_and_names_the_conflict(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    """A forger who copies the session is obeyed (the session does not authenticate:
    docs/design.md section 10); the run ends with exit 1, and the bench names the
    cause: the plant saw a SIM_SYNC under its own address that it did not send."""
    forger = Forger(udp_endpoint, copy_session=True)
    forger.start()
    try:
        result = subprocess.run(  # noqa: PLW1510 - the return code is asserted
            [
                *BENCH, "run", "--scenario", "bench-accel", "--strategy", "none",
                "--transport", "udp", "--channel", udp_endpoint[0],
                "--port", str(udp_endpoint[1]), "--out", str(tmp_path), "--no-plots",
            ],
            capture_output=True, text=True, timeout=300,
        )
    finally:
        forger.halt.set()
        forger.join(timeout=5)
    assert forger.forged is not None, "no SIM_SYNC sniffed"
    assert result.returncode == 1, result.stderr
    (also,) = [ln for ln in result.stderr.splitlines() if " also: " in ln]
    assert "PLANT (0x96" in also and "address conflict" in also, also
    (run,) = json.loads((tmp_path / "metrics.json").read_text())["runs"]
    assert run["valid"] is False and run["bus"]["PLANT"]["address_conflicts"] >= 1
