"""``bench run`` over udp with a replay of a recorded run on its bus (docs/design.md 10).

A clean ``bench run --transport inproc`` of sim1 is recorded first; its TSC1, TC1 and
SAC_CMD frames are then sent, at their original pace and from this process, onto a
live udp run of the same scenario (the pattern of tests/e2e/test_bench_integrity.py:
a second sender on the run's group and port). The stale counters interleave with the
live ones under the same senders: the receivers' streams must go INVALID, the run must
be called invalid (exit 3) with the streams named, and the log must hold the replayed
frames.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from dbc import database
from dbc.transport import open_bus, resolve

BENCH = [sys.executable, "-m", "bench.cli"]
CONTRACT = database.load()
REPLAYED = ("TSC1", "TC1", "SAC_CMD")
#: the stream each replayed message is consumed as: (node that consumes it, message)
CONSUMED_BY = {"TSC1": "PLANT", "SAC_CMD": "PLANT", "TC1": "TCU"}


def _frame_id(name: str) -> int:
    spec = CONTRACT.message(name)
    return spec.frame_id(spec.default_source)


class Replayer(threading.Thread):
    """Waits for the live run's first TSC1 on the bus, then sends ``frames`` (time
    from the recording's start, frame) at their recorded pace until done or stopped."""

    def __init__(self, endpoint: tuple[str, int], frames: list[tuple[float, can.Message]]):
        super().__init__(daemon=True)
        self.config = resolve("udp_multicast", endpoint[0], {"port": endpoint[1]})
        self.frames = frames
        self.halt = threading.Event()
        self.started_live = threading.Event()
        self.sent: list[can.Message] = []

    def run(self) -> None:
        bus = open_bus(self.config)
        tsc1 = _frame_id("TSC1")
        try:
            while not self.halt.is_set():  # the live run has started when the TCU sends
                msg = bus.recv(timeout=0.1)
                if msg is not None and msg.arbitration_id == tsc1:
                    break
            self.started_live.set()
            t0 = time.perf_counter()
            for offset, msg in self.frames:
                if self.halt.is_set():
                    break
                delay = t0 + offset - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                bus.send(msg)
                self.sent.append(msg)
        finally:
            bus.shutdown()


def _bench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [*BENCH, "run", "--scenario", "sim1", "--strategy", "none", "--no-plots", *args],
        capture_output=True, text=True, timeout=300,
    )


def _recorded(log: Path) -> list[tuple[float, can.Message]]:
    """The log's frames of the replayed messages, with their time from the log's start."""
    ids = {_frame_id(name) for name in REPLAYED}
    frames = [m for m in can.LogReader(str(log)) if m.arbitration_id in ids]
    t0 = frames[0].timestamp
    return [
        (
            m.timestamp - t0,
            can.Message(arbitration_id=m.arbitration_id, is_extended_id=True, data=m.data),
        )
        for m in frames
    ]


@pytest.mark.udp
@pytest.mark.slow
def test_a_replayed_run_makes_the_streams_invalid_and_the_run_invalid(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    clean = _bench("--transport", "inproc", "--out", str(tmp_path / "clean"))
    assert clean.returncode == 0, clean.stderr
    frames = _recorded(tmp_path / "clean" / "logs" / "sim1-none.blf")
    assert {m.arbitration_id for _, m in frames} == {_frame_id(n) for n in REPLAYED}

    replayer = Replayer(udp_endpoint, frames)
    replayer.start()
    out = tmp_path / "replayed"
    try:
        result = _bench(
            "--transport", "udp", "--clock", "realtime",
            "--channel", udp_endpoint[0], "--port", str(udp_endpoint[1]), "--out", str(out),
        )
    finally:
        replayer.halt.set()
        replayer.join(timeout=5)
    assert replayer.started_live.is_set() and replayer.sent
    assert result.returncode == 3, result.stderr
    (line,) = [line for line in result.stderr.splitlines() if " invalid: " in line]
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["valid"] is False
    print(line)  # shown with pytest -s: what the run was called
    # the replayed streams are named: at least one went invalid (on a quiet host the 1 ms
    # SAC_CMD, interleaved every frame, and TSC1; on a loaded one the replayer's sleep
    # and the live sender's jitter decide which stream first collects enough counter
    # errors, so which one is not asserted), only replayed streams, each in the
    # reasons and the one line
    invalid = {
        (node, message)
        for node, account in run["bus"].items()
        for message in account["streams_invalid"]
    }
    assert invalid, run["bus"]
    assert invalid <= {(CONSUMED_BY[n], n) for n in REPLAYED}, invalid
    for node, message in invalid:
        reason = next(r for r in run["invalid_reasons"] if r.startswith(f"{node}: {message} "))
        assert "stream invalid" in reason and "(counter/checksum errors)" in reason
        assert f"{node}: {message} stream invalid" in line, line
    # and the second sender is named as an address conflict
    assert "address conflict: a second sender" in line, line
    # the passive tap: the replayed frames are in the log, as received frames
    log = out / "logs" / "sim1-none.blf"
    replayed = {(m.arbitration_id, bytes(m.data)) for m in replayer.sent}
    logged = [
        m for m in can.LogReader(str(log)) if (m.arbitration_id, bytes(m.data)) in replayed
    ]
    rx = [m for m in logged if m.is_rx]  # a live TC1 may equal a replayed one: Tx
    by_message = {n: sum(m.arbitration_id == _frame_id(n) for m in rx) for n in REPLAYED}
    assert all(by_message.values()), by_message
