"""``bench run`` beside a second sender on its udp bus: the verdict and the log see it.

Each test starts ``bench run`` on a known group and port and, from this process,
puts frames on the same bus as a misconfigured bench would (a spoofed TC1 under the
bench's own address; an EEC1 stream of the wrong length). The run must be called
invalid (exit 3, one line naming node and reason) and the log must hold the frames.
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
from dbc.codec import Packer
from dbc.enums import DisengageRequest, InhibitRequest, LockupDisableRequest
from dbc.j1939 import source_address
from dbc.transport import open_bus, resolve

BENCH = [sys.executable, "-m", "bench.cli"]
CONTRACT = database.load()


class Injector(threading.Thread):
    """Sends ``frames()`` every ``period_s`` on the run's bus until stopped."""

    def __init__(self, endpoint: tuple[str, int], make: object, period_s: float) -> None:
        super().__init__(daemon=True)
        self.config = resolve("udp_multicast", endpoint[0], {"port": endpoint[1]})
        self.make = make
        self.period_s = period_s
        self.halt = threading.Event()
        self.sent: list[can.Message] = []

    def run(self) -> None:
        bus = open_bus(self.config)
        try:
            while not self.halt.is_set():
                msg = self.make()  # type: ignore[operator]
                bus.send(msg)
                self.sent.append(msg)
                time.sleep(self.period_s)
        finally:
            bus.shutdown()


def _run_beside(
    injector: Injector, endpoint: tuple[str, int], out: Path
) -> subprocess.CompletedProcess[str]:
    injector.start()
    try:
        return subprocess.run(  # noqa: PLW1510 - the return code is asserted
            [
                *BENCH, "run", "--scenario", "sim1", "--strategy", "none",
                "--transport", "udp", "--channel", endpoint[0], "--port", str(endpoint[1]),
                "--out", str(out), "--no-plots",
            ],
            capture_output=True, text=True, timeout=300,
        )
    finally:
        injector.halt.set()
        injector.join(timeout=5)


@pytest.mark.udp
def test_a_spoofed_tc1_under_the_benchs_address_is_an_address_conflict_in_the_log(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    spoofer = Packer(CONTRACT, "BENCH")
    neutral = {
        "TransGearShiftInhibitRequest": InhibitRequest.INHIBIT_DISABLED,
        "TransTorqueConverterLockupDisableReq": LockupDisableRequest.DONT_CARE,
        "DisengageDrivelineRequest": DisengageRequest.ALLOW_ENGAGEMENT,
        "TransReverseGearShiftInhibitRequest": InhibitRequest.DONT_CARE,
        "RequestedPercentClutchSlip": 0.0,
        "TransRequestedGear": 0,
    }
    injector = Injector(udp_endpoint, lambda: spoofer.pack("TC1", neutral), 0.05)
    result = _run_beside(injector, udp_endpoint, tmp_path)
    assert result.returncode == 3, result.stderr
    invalid = [line for line in result.stderr.splitlines() if " invalid: " in line]
    assert len(invalid) == 1 and "BENCH (0xF9) saw" in invalid[0], invalid
    assert "address conflict" in invalid[0]
    (run,) = json.loads((tmp_path / "metrics.json").read_text())["runs"]
    assert run["valid"] is False and run["bus"]["BENCH"]["address_conflicts"] > 0
    # the passive tap: the spoofed frames are in the log, as received frames
    spoofed = {bytes(m.data) for m in injector.sent}
    tc1 = CONTRACT.message("TC1").frame_id(CONTRACT.node_address["BENCH"])
    log = tmp_path / "logs" / "sim1-none.blf"
    logged = [m for m in can.LogReader(str(log)) if m.arbitration_id == tc1]
    rx = [m for m in logged if m.is_rx and bytes(m.data) in spoofed]
    assert len(rx) >= run["bus"]["BENCH"]["address_conflicts"] // 2 > 0
    assert all(source_address(m.arbitration_id) == 0xF9 for m in rx)
    # the bench's own frames, marked Tx: it ended the run at once (BENCH_CTRL End) on the
    # conflict, so maybe before its first TC1
    ctrl = CONTRACT.message("BENCH_CTRL").frame_id(CONTRACT.node_address["BENCH"])
    assert any(not m.is_rx for m in can.LogReader(str(log)) if m.arbitration_id == ctrl)
    assert run["sim_time_s"] < 1.0  # ended at once, not after the scenario


@pytest.mark.udp
def test_a_wrong_length_stream_makes_the_run_invalid(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    eec1 = CONTRACT.message("EEC1").frame_id(CONTRACT.node_address["ENG"])

    def short_eec1() -> can.Message:
        return can.Message(arbitration_id=eec1, is_extended_id=True, data=bytes(5))

    result = _run_beside(Injector(udp_endpoint, short_eec1, 0.02), udp_endpoint, tmp_path)
    assert result.returncode == 3, result.stderr
    (line,) = [line for line in result.stderr.splitlines() if " invalid: " in line]
    assert "TCU dropped" in line and "wrong_dlc" in line, line
    (run,) = json.loads((tmp_path / "metrics.json").read_text())["runs"]
    assert run["bus"]["TCU"]["rejected"]["wrong_dlc"] > 0
