"""imsr's unload opens the clutch of a coupled engine that drives nothing at t0 (bench
run in process).

downshift-5-4 at 25 t: regenerating at -1200 Nm in 5th with the engine coupled at no
torque (its request 0, its friction dragging the input). The engine carries nothing the
driveline needs, so the unload opens its clutch with its first command and the EM
alone follows the input torque's envelope; the engine goes to its speed governor for
4th's input speed and the recovery's late close locks it near the matched speed. As
built (the clutch held at its reserve until the envelope ended, then released through
its hydraulic lag) this shift took 399 ms with 58 J. Checked on the log: the first
CLU_CMD inside the shift asks for an open clutch; the shift completes under 10 m/s^3,
in less time than pid's and with under a tenth of its friction work (measured 319 ms
and 16 J against pid's 584 ms and 704 J when built).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import api
from bench.analysis import phase_records
from bench.logread import read_log
from bench.metrics import shift_marks
from dbc import database
from dbc.enums import ClutchMode

CONTRACT = database.load()


@pytest.mark.slow
def test_a_torqueless_coupled_engine_is_let_go_at_t0(tmp_path: Path) -> None:
    imsr = api.run("downshift-5-4", strategy="imsr", out_dir=tmp_path / "imsr")
    pid = api.run("downshift-5-4", strategy="pid", out_dir=tmp_path / "pid", keep_log=False)
    assert imsr.valid and pid.valid, (imsr.invalid_reasons, pid.invalid_reasons)
    shift, base = imsr.shift, pid.shift
    assert shift.completed and base.completed
    assert imsr.log is not None
    log = read_log(imsr.log, CONTRACT, ["TCU_STAT", "CLU_CMD"])
    (marks,) = shift_marks(phase_records(log))
    clu = log.get("CLU_CMD")
    first = int((clu.t_s * 1e3 >= marks.t0 - 0.5).argmax())
    assert clu.t_s[first] * 1e3 <= marks.t0 + 10.0  # the TCU's next CLU_CMD after t0
    assert int(clu["CluMode"][first]) == ClutchMode.OPEN, clu["CluCapacityReq"][first]
    assert abs(shift.max_jerk) < 10.0, shift.max_jerk_by_phase
    assert shift.total_ms is not None and base.total_ms is not None
    assert shift.total_ms < base.total_ms
    assert shift.friction_work_j < 0.1 * base.friction_work_j
