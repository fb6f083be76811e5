"""``bench run`` end to end: inproc vs three processes, failures, interruption."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench.scenario_file import namespace
from tests.support.signals import sigint_reaches_children

BENCH = [sys.executable, "-m", "bench.cli"]


def _bench(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [*BENCH, *args], capture_output=True, text=True, timeout=timeout
    )


def _runs(folder: Path) -> list[dict[str, object]]:
    return list(json.loads((folder / "metrics.json").read_text())["runs"])


def _comparable(run: dict[str, object]) -> dict[str, object]:
    keep = (
        "scenario",
        "strategy",
        "clock",
        "seed",
        "overrides",
        "sim_time_s",
        "e2e_errors",
        "timeouts",
        "deadline_misses",
        "valid",
        "shifts",
        "actuator",
    )
    return {k: run[k] for k in keep}


@pytest.mark.udp
def test_sim1_over_udp_gives_the_inproc_metrics(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    del udp_endpoint  # only for the route check: bench run picks its own group and port
    inproc = _bench(
        "run",
        "--scenario",
        "sim1",
        "--transport",
        "inproc",
        "--out",
        str(tmp_path / "inproc"),
        "--no-plots",
    )
    assert inproc.returncode == 0, inproc.stderr
    udp = _bench(
        "run",
        "--scenario",
        "sim1",
        "--transport",
        "udp",
        "--lockstep-timeout",  # generous: a loaded 2-core machine can stall a process
        "20",
        "--out",
        str(tmp_path / "udp"),
        "--no-plots",
    )
    assert udp.returncode == 0, udp.stderr
    a, b = _runs(tmp_path / "inproc"), _runs(tmp_path / "udp")
    assert [r["strategy"] for r in a] == [r["strategy"] for r in b] == ["none", "pid", "imsr"]
    for run_inproc, run_udp in zip(a, b, strict=True):
        assert run_udp["transport"] == "udp" and run_inproc["transport"] == "inproc"
        assert _comparable(run_inproc) == _comparable(run_udp)
        assert run_inproc["shifts"], "sim1 has one shift"
        # the udp log holds the same frames plus the TCU's lockstep Join announcements
        assert 0 < int(run_udp["frames"]) - int(run_inproc["frames"]) < 400
    assert (tmp_path / "udp" / "report.md").read_text().count("sim1") >= 1


def _children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(x) for x in text]
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.mark.udp
def test_a_silent_tcu_is_named_not_the_master_that_aborted(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    """A stopped (SIGSTOP) TCU stays alive but sends nothing: the plant, the lockstep
    master, aborts the run; the line names the TCU, whose SIM_ACK was missing."""
    del udp_endpoint
    bench = subprocess.Popen(
        [*BENCH, "run", "--scenario", "bench-accel", "--strategy", "none",
         "--out", str(tmp_path), "--no-plots"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    tcu = None
    try:
        deadline = time.monotonic() + 60
        while tcu is None and time.monotonic() < deadline:
            tcu = next((c for c in _children(bench.pid) if "tcu.cli" in _cmdline(c)), None)
            time.sleep(0.05)
        assert tcu is not None, "bench run started no tcu"
        time.sleep(2.0)  # let the run get going
        os.kill(tcu, signal.SIGSTOP)
        _, err = bench.communicate(timeout=60)
    finally:
        if tcu is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(tcu, signal.SIGCONT)
        if bench.poll() is None:
            bench.kill()
    assert bench.returncode == 1
    (line,) = [
        ln for ln in err.splitlines()
        if ln.startswith("bench run: bench-accel") and " also: " not in ln
    ]
    assert "from TCU" in line and "aborted the run" not in line, line


@pytest.mark.udp
def test_a_killed_tcu_ends_the_run_naming_it(udp_endpoint: tuple[str, int], tmp_path: Path) -> None:
    del udp_endpoint
    bench = subprocess.Popen(
        [
            *BENCH,
            "run",
            "--scenario",
            "bench-accel",
            "--strategy",
            "pid",
            "--out",
            str(tmp_path),
            "--no-plots",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        tcu = None
        deadline = time.monotonic() + 60
        while tcu is None and time.monotonic() < deadline:
            tcu = next((c for c in _children(bench.pid) if "tcu.cli" in _cmdline(c)), None)
            time.sleep(0.05)
        assert tcu is not None, "bench run started no tcu"
        time.sleep(2.0)  # let the run get going
        os.kill(tcu, signal.SIGKILL)
        killed = time.monotonic()
        _, err = bench.communicate(timeout=60)
        elapsed = time.monotonic() - killed
    finally:
        if bench.poll() is None:
            bench.kill()
    assert bench.returncode == 1
    assert "tcu exited with status -9" in err, err
    assert elapsed < 2.0 + 5.0  # the lockstep timeout, plus process clean-up
    # nothing left behind
    assert not [c for c in _children(os.getpid()) if "plant_node.cli" in _cmdline(c)]


@pytest.mark.udp
def test_sigint_leaves_a_readable_log_and_partial_metrics(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    del udp_endpoint
    with sigint_reaches_children():  # stopped by SIGINT below
        bench = subprocess.Popen(
            [
                *BENCH,
                "run",
                "--scenario",
                "bench-accel",
                "--strategy",
                "pid",
                "--lockstep-timeout",
                "20",
                "--out",
                str(tmp_path),
                "--no-plots",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    try:
        log = tmp_path / "logs" / "bench-accel-pid.blf"
        deadline = time.monotonic() + 60
        while not (tmp_path / "logs" / "bench-accel-pid" / "plant-node.log").exists():
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(4.0)
        bench.send_signal(signal.SIGINT)
        _, err = bench.communicate(timeout=60)
    finally:
        if bench.poll() is None:
            bench.kill()
    assert bench.returncode == 130, err
    (run,) = _runs(tmp_path)
    assert run["interrupted"] is True and run["valid"] is False
    assert 0.5 < float(run["sim_time_s"]) < 60.0
    import can

    frames = sum(1 for _ in can.LogReader(str(log)))
    assert frames == run["frames"] and frames > 1000


def test_repeated_strategies_run_in_the_order_given(tmp_path: Path) -> None:
    out = tmp_path / "r"
    done = _bench("run", "--scenario", "sim3-noise", "--strategy", "pid", "--strategy", "none",
                  "--strategy", "pid", "--transport", "inproc", "--no-plots", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert [r["strategy"] for r in _runs(out)] == ["pid", "none"]
    bad = _bench("run", "--strategy", "lqr", "--transport", "inproc", "--out", str(out))
    assert bad.returncode == 2 and "--strategy" in bad.stderr and "lqr" in bad.stderr


#: the ``bench`` console script beside this interpreter (the venv's), as a user calls it
BENCH_SCRIPT = Path(sys.executable).with_name("bench")


@pytest.mark.parametrize(
    ("sets", "key", "problem"),
    [
        (["mass_kg=0"], "mass_kg", "out of range, allowed 1000..60000 kg"),
        (["mass_kg=-1"], "mass_kg", "out of range, allowed 1000..60000 kg"),
        (["mass_kg=nan"], "mass_kg", "not a finite number, allowed 1000..60000 kg"),
        (["mass_kg=inf"], "mass_kg", "not a finite number, allowed 1000..60000 kg"),
        (["mass_kg=1e9"], "mass_kg", "out of range, allowed 1000..60000 kg"),
        (["mass_kg=abc"], "mass_kg", "not a number, allowed 1000..60000 kg"),
        (["grade_deg=90"], "grade_deg", "out of range, allowed -30..30 deg"),
        (["actuator_scale=0"], "actuator_scale", "out of range, allowed 0.5..1.5"),
        (["actuator_scale=-1"], "actuator_scale", "out of range, allowed 0.5..1.5"),
        (["shift_noise_std_n=1e12"], "shift_noise_std_n", "out of range, allowed 0..2000 N"),
        (["timeout_s=-1"], "timeout_s", "out of range, allowed 1..600 s"),
        (["timeout_s=nan"], "timeout_s", "not a finite number, allowed 1..600 s"),
        (["torque_demand_nm=nan"], "torque_demand_nm",
         "not a finite number, allowed -2900..2900 Nm"),
        (["seed=2", "seed=3"], "seed", "seed is given twice (also seed=2)"),
        # the namespace of the scenario files' keys (bench.scenario_file.KEYS)
        (["mass=9200"], "mass", f"unknown setting; valid: {', '.join(namespace())}"),
    ],
)
def test_a_bad_setting_stops_bench_run_before_anything_is_written(
    tmp_path: Path, sets: list[str], key: str, problem: str
) -> None:
    assert BENCH_SCRIPT.exists(), "the package is installed in this interpreter's venv"
    out = tmp_path / "out"
    flags = [arg for item in sets for arg in ("--set", item)]
    done = subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [str(BENCH_SCRIPT), "run", "--transport", "inproc", "--scenario", "sim1",
         "--strategy", "none", *flags, "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr == f"bench run: --set {sets[-1]}: {problem}\n"
    assert f"--set {key}=" in done.stderr and done.stdout == ""
    assert not out.exists()


def test_settings_are_stored_as_typed_values(tmp_path: Path) -> None:
    out = tmp_path / "r"
    done = _bench("run", "--scenario", "sim3-noise", "--strategy", "none", "--transport",
                  "inproc", "--no-plots", "--set", "mass_kg=9200", "--set", "seed=3",
                  "--out", str(out))
    assert done.returncode == 0, done.stderr
    (run,) = _runs(out)
    assert run["overrides"] == {"mass_kg": 9200.0, "seed": 3} and run["seed"] == 3
    assert isinstance(run["overrides"]["mass_kg"], float)  # type: ignore[index]
    assert isinstance(run["overrides"]["seed"], int)  # type: ignore[index]


@pytest.mark.udp
def test_a_realtime_start_requests_no_shift_nobody_meant(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    """On the wall clock the bench waits for the nodes before its scenario starts; until
    then it sends the run stopped and the present gear, so sim1 makes its one shift
    (the first build sent neutral for 250 ms and the TCU pulled 4th out at 40 km/h)."""
    import can

    from dbc import database
    from dbc.codec import Parser

    group, port = udp_endpoint
    result = _bench(
        "run", "--clock", "realtime", "--scenario", "sim1", "--strategy", "none",
        "--transport", "udp", "--channel", group, "--port", str(port),
        "--miss-budget", "1000000",  # a loaded CI machine misses deadlines; not the point
        "--out", str(tmp_path), "--no-plots",
    )
    assert result.returncode in (0, 3), result.stderr
    (run,) = _runs(tmp_path)
    # the one shift the scenario means (on a loaded machine a realtime shift may miss
    # its deadlines, lose feedback and abort: that is the verdict's business, not this
    # test's; the TCU then tries again, from 4th or from neutral, still towards 5th)
    shifts = [(s["from"], s["to"]) for s in run["shifts"]]
    assert shifts and shifts[0] == (4, 5), shifts
    assert all(to == 5 for _, to in shifts), shifts
    # a shift after the first only as a retry of one that did not complete
    assert all(not before["completed"] for before in run["shifts"][:-1]), run["shifts"]
    contract = database.load()
    parser = Parser(contract, ["TC1", "BENCH_CTRL"])
    requests = []
    for msg in can.LogReader(str(tmp_path / "logs" / "sim1-none.blf")):
        frame = parser.parse(msg, 0)
        if frame is not None and frame.name == "TC1":
            requests.append(int(frame.signals["TransRequestedGear"]))
    assert requests and set(requests) <= {4, 5} and requests[0] == 4
