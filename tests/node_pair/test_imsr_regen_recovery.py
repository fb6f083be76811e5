"""imsr's recovery after a downshift under regenerative torque (the bench-decel case).

A 5->4 downshift at 31 km/h with -1200 Nm demanded at the gearbox input, engine
running, plant, TCU and bench on the in-process bus. After the engagement the engine
runs up to the new input speed and overshoots it; the EM is at its -600 Nm limit, so
the input-torque band of the MPC would pin the clutch open and leave the slip to the
engine's drag (measured: recovery 744 ms against pid's 410). With the clutch kept the
headroom to pull the engine down, the recovery takes 559 ms.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from bench.run import RunSpec, TcuLaunch, run_one
from bench.scenarios import Settings, SingleShift
from dbc.enums import DriveMode


@cache
def _recovery_ms(strategy: str, tmp: str) -> float:
    scenario = SingleShift(Settings(torque_demand_nm=-1200.0), 5, 4, speed_kmh=31.0,
                           engine_on=True, mode_before=DriveMode.HYBRID,
                           mode_after=DriveMode.HYBRID)
    result = run_one(RunSpec("regen-down", scenario, TcuLaunch(strategy), Path(tmp)))
    (shift,) = result.shifts
    assert shift["completed"] and (shift["from"], shift["to"]) == (5, 4), shift
    value = shift["t3_t4_ms"]
    assert isinstance(value, int)
    return float(value)


def test_regen_downshift_recovery_is_not_left_to_the_engine_drag(tmp_path: Path) -> None:
    imsr, pid = _recovery_ms("imsr", str(tmp_path)), _recovery_ms("pid", str(tmp_path))
    # still slower than pid's ramps (the engine overshoot), but not by the 1.8 times of
    # the engine coasting down on its own
    assert imsr < 1.5 * pid, (imsr, pid)
