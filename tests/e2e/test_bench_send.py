"""Driving a realtime TCU and plant from outside the bench, over udp_multicast.

The first test is the "any tool" case of docs/e2e.md: python-can and a CRC-8
written here from the document alone (not the project's codec) send BENCH_CTRL
running and TC1 gear 5 at their cycle times; cantools decodes ETC2 and TCU_STAT
from the DBC until the TCU reports 5th. The second does the same with ``bench
shift 5``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import pytest

pytestmark = [pytest.mark.udp, pytest.mark.slow]

PY = sys.executable
DBC = Path(__file__).resolve().parents[2] / "dbc" / "hev_amt.dbc"
BENCH_SA = 0xF9


# ---------------------------------------------------------- docs/e2e.md, by hand
def crc8_j1850(data: bytes) -> int:
    """docs/e2e.md: polynomial 0x1D, init 0xFF, MSB first, no reflection, xor-out 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def sealed(pgn: int, payload: bytes) -> bytes:
    """The payload (CRC byte left out, it is the last) with its CRC appended: over the
    data ID (the PGN, 3 bytes little-endian) and the payload."""
    return payload + bytes([crc8_j1850(pgn.to_bytes(3, "little") + payload)])


def tc1(gear: int, counter: int) -> can.Message:
    """TC1, PGN 256 (PDU1 to the TCU 0x03), priority 3, from 0xF9, 8 bytes."""
    payload = bytes([0xCC, 0x00, gear + 125, 0xFF, 0xFF, 0xFF, (counter << 4) | 0x0F])
    return can.Message(
        arbitration_id=(3 << 26) | (256 << 8) | (0x03 << 8) | BENCH_SA,
        is_extended_id=True,
        data=sealed(256, payload),
    )


def bench_ctrl(run_state: int, mode: int, demand_nm: float, counter: int) -> can.Message:
    """BENCH_CTRL, PGN 0xFF70, priority 3, from 0xF9, 6 bytes."""
    demand = round(demand_nm * 10) & 0x1FFFF  # 17-bit two's complement, 0.1 Nm
    raw = run_state | (mode << 2) | (0xF << 4)  # bits 4-7 unused: 1
    raw |= 0 << 8  # pedal 0 %, 10 bits
    raw |= demand << 18
    raw |= 1 << 35  # unused
    raw |= counter << 36
    payload = raw.to_bytes(5, "little")
    return can.Message(
        arbitration_id=(3 << 26) | (0xFF70 << 8) | BENCH_SA,
        is_extended_id=True,
        data=sealed(0xFF70, payload),
    )


# ------------------------------------------------------------------- the nodes
def _start_nodes(group: str, port: int) -> list[subprocess.Popen[str]]:
    bus = ["--interface", "udp_multicast", "--channel", group, "--port", str(port),
           "--clock", "realtime"]
    return [
        subprocess.Popen(
            [PY, "-m", "plant_node.cli", *bus, "--duration", "120"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        ),
        subprocess.Popen(
            [PY, "-m", "tcu.cli", "--strategy", "none", *bus],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        ),
    ]


def _stop(nodes: list[subprocess.Popen[str]]) -> None:
    for node in nodes:
        if node.poll() is None:
            node.terminate()
    for node in nodes:
        try:
            node.wait(timeout=10)
        except subprocess.TimeoutExpired:
            node.kill()


def _wait_for_nodes(bus: can.BusABC, db: cantools.database.Database, timeout_s: float) -> int:
    """Until ETC2 (the TCU) and LMC_STAT (the plant) are heard: the present gear."""
    etc2, lmc = db.get_message_by_name("ETC2"), db.get_message_by_name("LMC_STAT")
    gear, plant = None, False
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and (gear is None or not plant):
        msg = bus.recv(timeout=0.1)
        if msg is None:
            continue
        if msg.arbitration_id == etc2.frame_id:
            gear = etc2.decode(msg.data)["TransCurrentGear"]
        plant = plant or msg.arbitration_id == lmc.frame_id
    assert gear is not None and plant, "the realtime TCU and plant were not heard"
    return int(gear)


def test_python_can_and_the_documented_crc_make_a_realtime_tcu_shift(
    udp_endpoint: tuple[str, int],
) -> None:
    group, port = udp_endpoint
    db = cantools.database.load_file(str(DBC))
    etc2, stat = db.get_message_by_name("ETC2"), db.get_message_by_name("TCU_STAT")
    nodes = _start_nodes(group, port)
    bus = can.Bus(interface="udp_multicast", channel=group, port=port, fd=False)
    try:
        assert _wait_for_nodes(bus, db, 30.0) == 4  # realtime default: 4th at 40 km/h
        gears: list[int] = [4]
        phases: set[int] = set()
        t0 = time.monotonic()
        k = 0
        reached = None
        # 45 s: on a loaded host a realtime shift can lose feedback and abort to the safe
        # state; the TCU then waits for valid feedback and shifts again from neutral (the
        # request still stands), which takes longer than one shift
        while time.monotonic() - t0 < 45.0:
            if k % 2 == 0:  # 100 ms, and first: TC1 is taken only while running
                bus.send(bench_ctrl(run_state=1, mode=1, demand_nm=800.0, counter=(k // 2) % 16))
            bus.send(tc1(gear=5, counter=k % 16))  # 50 ms
            k += 1
            while (left := t0 + k * 0.05 - time.monotonic()) > 0:
                msg = bus.recv(timeout=left)
                if msg is None:
                    continue
                if msg.arbitration_id == etc2.frame_id:
                    gear = int(etc2.decode(msg.data)["TransCurrentGear"])
                    if not gears or gears[-1] != gear:
                        gears.append(gear)
                elif msg.arbitration_id == stat.frame_id:
                    signals = stat.decode(msg.data, decode_choices=False)
                    phases.add(int(signals["TcuPhase"]))
                    if gears and gears[-1] == 5 and signals["TcuPhase"] == 0:
                        reached = reached or time.monotonic() - t0
            if reached is not None and time.monotonic() - t0 > reached + 0.5:
                break
        assert reached is not None, f"gears {gears}, phases {sorted(phases)}"
        assert [g for g in gears if g != 0] == [4, 5], gears  # neutral in between
        assert {1, 2, 3, 4, 5} <= phases, phases  # a real shift, phase by phase
        bus.send(bench_ctrl(run_state=2, mode=1, demand_nm=800.0, counter=(k // 2 + 1) % 16))
        for node in nodes:  # both exit on BENCH_CTRL End
            assert node.wait(timeout=10) == 0, node.stderr.read() if node.stderr else ""
    finally:
        bus.shutdown()
        _stop(nodes)


def test_bench_shift_makes_a_realtime_tcu_shift(udp_endpoint: tuple[str, int]) -> None:
    group, port = udp_endpoint
    db = cantools.database.load_file(str(DBC))
    nodes = _start_nodes(group, port)
    try:
        bus = can.Bus(interface="udp_multicast", channel=group, port=port, fd=False)
        try:
            assert _wait_for_nodes(bus, db, 30.0) == 4
        finally:
            bus.shutdown()
        shift = subprocess.run(  # noqa: PLW1510 - the return code is asserted
            [PY, "-m", "bench.cli", "shift", "5", "--interface", "udp", "--channel", group,
             "--port", str(port), "--duration", "20", "--end"],  # time to retry under load
            capture_output=True, text=True, timeout=60,
        )
        assert shift.returncode == 0, shift.stderr
        assert shift.stdout.startswith("gear 5 after "), shift.stdout
        for node in nodes:
            assert node.wait(timeout=10) == 0, node.stderr.read() if node.stderr else ""
    finally:
        _stop(nodes)


def test_bench_send_refuses_a_silent_bus_in_one_line(udp_endpoint: tuple[str, int]) -> None:
    """Without --gear it learns the present gear from ETC2; no TCU: exit 1, one line."""
    group, port = udp_endpoint
    send = subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [PY, "-m", "bench.cli", "send", "--mode", "hybrid", "--demand", "800",
         "--channel", group, "--port", str(port), "--duration", "1"],
        capture_output=True, text=True, timeout=60,
    )
    assert send.returncode == 1, send.stderr
    assert send.stderr.strip().splitlines() == [
        "bench send: no ETC2 heard in 1.5 s to learn the present gear: is a realtime TCU on "
        "this bus? (or give --gear N)"
    ]


def test_api_starts_nodes_and_runs_a_realtime_scenario_attached(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    """bench.api.start_nodes puts a realtime TCU and plant on the bus; bench.api.run
    drives them attached, as ``bench run --attach --clock realtime`` does."""
    from bench import api

    group, port = udp_endpoint
    with api.start_nodes(
        "none", channel=group, port=port, clock="realtime", scenario="sim1"
    ) as nodes:
        figures = api.run(
            "sim1", strategy="none", transport="udp", clock="realtime", attach=True,
            channel=group, port=port, miss_budget=10**6, out_dir=tmp_path,
        )
        # the attached run drove the scenario's shift (whether a realtime shift on a
        # loaded machine completes is the verdict's business: it may lose feedback, abort
        # to neutral and shift again from there, 0->5)
        shifts = [(s.from_gear, s.to_gear) for s in figures.shifts]
        assert shifts[0] == (4, 5), (shifts, figures.invalid_reasons)
        assert all(s.to_gear == 5 for s in figures.shifts), shifts
        # a shift after the first only as a retry of one that did not complete
        assert all(not before.completed for before in figures.shifts[:-1]), shifts
        if not all(s.completed for s in figures.shifts):
            assert not figures.valid and figures.invalid_reasons
        codes = {name: p.wait(timeout=10) for name, p in nodes.processes.items()}
        assert codes == {"plant-node": 0, "tcu": 0}, codes  # both exit on BENCH_CTRL End
