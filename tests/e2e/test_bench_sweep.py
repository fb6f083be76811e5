"""``bench sweep`` end to end: the local pool and a Dask LocalCluster give the same
rows, a row is the ``bench run`` it names, ``--resume`` runs only what is missing."""

from __future__ import annotations

import csv
import io
import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = [sys.executable, "-m", "bench.cli"]
#: a handful of short rows: the sim3-noise pickup (about 1.3 s simulated) over two
#: masses, with none and pid
SMALL = ["--scenario", "sim3-noise", "--strategy", "none", "--strategy", "pid",
         "--grid", "mass_kg=9200,25000"]

pytestmark = pytest.mark.slow


def _bench(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [*BENCH, *args], capture_output=True, text=True, timeout=timeout
    )


def _lines(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pool")
    done = _bench("sweep", *SMALL, "--workers", "2", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


def test_the_pool_and_a_dask_local_cluster_give_identical_rows(
    pool_sweep: Path, tmp_path: Path
) -> None:
    dask = _bench("sweep", *SMALL, "--scheduler", "local", "--workers", "2", "--out",
                  str(tmp_path))
    assert dask.returncode == 0, dask.stderr
    assert "dask, 2 workers" in dask.stderr
    pool_csv = (pool_sweep / "shifts.csv").read_text()
    assert (tmp_path / "shifts.csv").read_text() == pool_csv
    lines = _lines(pool_sweep / "shifts.csv")
    assert [x["run_id"] for x in lines] == [
        "0000-sim3-noise-none", "0000-sim3-noise-pid",
        "0001-sim3-noise-none", "0001-sim3-noise-pid",
    ]
    assert {x["mass_kg"] for x in lines} == {"9200.0", "25000.0"}
    summary = json.loads((pool_sweep / "summary.json").read_text())
    assert summary["strategies"]["pid"]["count"] == 2
    assert summary["rows_done"] == summary["rows"] == 4


def test_a_row_is_the_bench_run_it_names(pool_sweep: Path, tmp_path: Path) -> None:
    line = _lines(pool_sweep / "shifts.csv")[-1]  # pid at 25 t: a worker's second row
    argv = shlex.split(line["command"])
    assert argv[:2] == ["bench", "run"]
    done = _bench(*argv[1:], "--out", str(tmp_path), "--no-plots")
    assert done.returncode == 0, done.stderr
    (run,) = json.loads((tmp_path / "metrics.json").read_text())["runs"]
    assert run["settings"]["mass_kg"] == 25000.0 and run["strategy"] == "pid"
    (shift,) = run["shifts"]
    for key in ("from", "to", "total_ms", "max_jerk", "max_jerk_shift", "friction_work_j",
                "t0_t1_ms", "t3_t4_ms"):
        # a pickup has no t3: an empty cell where metrics.json has null
        assert line[key] == ("" if shift[key] is None else str(shift[key])), key
    assert line["completed"] == ("true" if shift["completed"] else "false")
    assert line["valid"] == ("true" if run["valid"] else "false")


def test_resume_runs_only_the_rows_not_written(pool_sweep: Path, tmp_path: Path) -> None:
    whole = (pool_sweep / "shifts.csv").read_text()
    for name in ("plan.json",):
        (tmp_path / name).write_text((pool_sweep / name).read_text())
    # a sweep killed in its third row's write: two rows and half a line
    header, first, second, third, _ = whole.split("\n", 4)
    (tmp_path / "shifts.csv").write_text("\n".join([header, first, second, third[:20]]))
    done = _bench("sweep", *SMALL, "--workers", "2", "--out", str(tmp_path), "--resume")
    assert done.returncode == 0, done.stderr
    assert "4 rows (2 to run, 2 kept)" in done.stderr
    assert (tmp_path / "shifts.csv").read_text() == whole
    again = _bench("sweep", *SMALL, "--workers", "2", "--out", str(tmp_path), "--resume")
    assert again.returncode == 0, again.stderr
    assert "4 rows (0 to run, 4 kept)" in again.stderr
    assert (tmp_path / "shifts.csv").read_text() == whole


def test_a_folder_with_a_sweep_is_not_overwritten_and_another_plan_not_resumed(
    pool_sweep: Path,
) -> None:
    before = (pool_sweep / "shifts.csv").read_text()
    fresh = _bench("sweep", *SMALL, "--out", str(pool_sweep))
    assert fresh.returncode == 2 and "holds a sweep: --resume" in fresh.stderr
    other = _bench("sweep", *SMALL, "--grid", "grade_deg=1,2", "--out", str(pool_sweep),
                   "--resume")
    assert other.returncode == 2 and "holds another plan (grid differ)" in other.stderr
    assert fresh.stderr.count("\n") == other.stderr.count("\n") == 1
    assert (pool_sweep / "shifts.csv").read_text() == before
