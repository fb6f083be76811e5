"""imsr's unload in EV (engine off, the EM alone drives) keeps to the jerk bound: a
1->2 upshift at 13.5 km/h with 600 Nm of EM, 25 t. The bound in 1st is
``j r_w m / (i_g i_fd)`` = 3.07 kNm/s, so 600 Nm take 196 ms; the EM may run up to the
torque band (150 Nm) below its envelope, so the unload lasts at least (600 - 150 -
30) / 3066 s = 137 ms (30 Nm: the sequencer's unload tolerance). Before, the input
torque's reference followed the falling measurement down and the EM left in 109 ms:
-11.9 m/s^3 as the sleeve came out; now under 10, with the friction work unchanged in
kind (the clutch is open in EV: what is left is the target gear's engine start)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bench import cli
from tcu.imsr.torque_mpc import torque_rate_nm_s
from tcu.imsr_params import ImsrParams
from tcu.params import TcuParams

EV_1_2 = ["--set", "start_gear=1", "--set", "drive_mode=ev", "--set", "engine_on=false",
          "--set", "speed_kmh=13.5", "--set", "target_gear=2",
          "--set", "torque_demand_nm=600", "--set", "mode_after=ev"]


def test_an_ev_unload_in_first_keeps_to_the_jerk_bound(tmp_path: Path) -> None:
    assert cli.main(["run", "--scenario", "upshift-2-3", "--strategy", "imsr", "--transport",
                     "inproc", "--no-plots", "--out", str(tmp_path), *EV_1_2]) == 0
    run: dict[str, Any] = json.loads((tmp_path / "metrics.json").read_text())["runs"][0]
    assert run["valid"]
    (shift,) = run["shifts"]
    assert shift["completed"] and (shift["from"], shift["to"]) == (1, 2)
    params, cal = TcuParams(), ImsrParams().torque_mpc
    rate = torque_rate_nm_s(params, cal, 1)
    shortest_ms = 1e3 * (600.0 - cal.torque_band_nm
                         - params.sequencer.unload_torque_tolerance_nm) / rate
    assert shift["t0_t1_ms"] >= shortest_ms
    assert abs(shift["max_jerk"]) < 10.0


EV_5_4_REGEN = ["--set", "drive_mode=ev", "--set", "engine_on=false", "--set", "mode_after=ev"]


def test_a_regenerating_ev_unload_keeps_to_the_jerk_bound_too(tmp_path: Path) -> None:
    """The mirror case: downshift-5-4 in EV, the EM regenerating (-600 Nm at its limit
    for the -1200 Nm asked). The bound in 5th is 11.4 kNm/s, 52 ms for the 600 Nm; the
    EM may run up to the band above its envelope, so at least (600 - 150 - 30) / 11430
    s = 37 ms. Before (the envelope a bound from below only), 21 ms."""
    assert cli.main(["run", "--scenario", "downshift-5-4", "--strategy", "imsr", "--transport",
                     "inproc", "--no-plots", "--out", str(tmp_path), *EV_5_4_REGEN]) == 0
    run: dict[str, Any] = json.loads((tmp_path / "metrics.json").read_text())["runs"][0]
    assert run["valid"]
    (shift,) = run["shifts"]
    assert shift["completed"] and (shift["from"], shift["to"]) == (5, 4)
    params, cal = TcuParams(), ImsrParams().torque_mpc
    rate = torque_rate_nm_s(params, cal, 5)
    shortest_ms = 1e3 * (600.0 - cal.torque_band_nm
                         - params.sequencer.unload_torque_tolerance_nm) / rate
    assert shift["t0_t1_ms"] >= shortest_ms
    assert abs(shift["max_jerk"]) < 10.0
