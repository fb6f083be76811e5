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


def _ev_unload(out: Path, scenario: str, settings: list[str],
               shift: tuple[int, int]) -> None:
    """Run ``scenario`` with imsr in EV and check its one shift: completed, under 10
    m/s^3, its unload not shorter than the EM's 600 Nm at the jerk bound's rate in the
    source gear less the torque band and the sequencer's unload tolerance."""
    assert cli.main(["run", "--scenario", scenario, "--strategy", "imsr", "--transport",
                     "inproc", "--no-plots", "--out", str(out), *settings]) == 0
    run: dict[str, Any] = json.loads((out / "metrics.json").read_text())["runs"][0]
    assert run["valid"]
    (made,) = run["shifts"]
    assert made["completed"] and (made["from"], made["to"]) == shift
    params, cal = TcuParams(), ImsrParams().torque_mpc
    rate = torque_rate_nm_s(params, cal, shift[0])
    shortest_ms = 1e3 * (600.0 - cal.torque_band_nm
                         - params.sequencer.unload_torque_tolerance_nm) / rate
    assert made["t0_t1_ms"] >= shortest_ms
    assert abs(made["max_jerk"]) < 10.0


def test_an_ev_unload_in_first_keeps_to_the_jerk_bound(tmp_path: Path) -> None:
    _ev_unload(tmp_path, "upshift-2-3", EV_1_2, (1, 2))


EV_5_4_REGEN = ["--set", "drive_mode=ev", "--set", "engine_on=false", "--set", "mode_after=ev"]


def test_a_regenerating_ev_unload_keeps_to_the_jerk_bound_too(tmp_path: Path) -> None:
    """The mirror case: downshift-5-4 in EV, the EM regenerating (-600 Nm at its limit
    for the -1200 Nm asked). The bound in 5th is 11.4 kNm/s, 52 ms for the 600 Nm; the
    EM may run up to the band above its envelope, so at least (600 - 150 - 30) / 11430
    s = 37 ms. Before (the envelope a bound from below only), 21 ms."""
    _ev_unload(tmp_path, "downshift-5-4", EV_5_4_REGEN, (5, 4))
