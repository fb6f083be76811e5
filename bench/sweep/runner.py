"""One row of a sweep, run in this process: the seam between a plan and a run.

:func:`run_row` is the one place a row becomes a run (``bench.api.run``: in process,
lockstep, the same code path as ``bench run --transport inproc``), whichever
executor calls it; a worker imports this module once and then runs rows without
starting a process or importing anything. What it returns is small (the figures of
``metrics.json``'s shifts, the verdict), so a result crosses a process or a network
in microseconds.

A row never raises: a run that fails, a setting refused, any exception of the run is
an outcome with its reason, so a sweep keeps every row.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from bench import api, provenance
from bench.sweep.plan import Row

# the run's own imports, done once when a worker loads this module rather than in
# its first row (scipy.signal alone costs about 1.2 s per process)
from bench import analysis as _analysis  # noqa: F401  # isort: skip


@dataclass(frozen=True)
class RowOutcome:
    """What one row measured, as ``shifts.csv`` needs it.

    :param shifts: the run's shifts as ``metrics.json`` has them (its rounding).
    :param invalid_reasons: the verdict's reasons; a row that could not run has
        ``failed: <why>`` (and ``valid`` false).
    :param code_version: the code the row ran on (a worker elsewhere may differ).
    """

    row: Row
    valid: bool
    invalid_reasons: tuple[str, ...]
    shifts: tuple[dict[str, object], ...] = field(default_factory=tuple)
    code_version: str = ""
    #: CPU time of the worker process over the row, s (every thread of it: a worker's
    #: own threads count), and its wall time; for throughput figures, never in shifts.csv
    cpu_s: float = field(default=0.0, compare=False)
    wall_s: float = field(default=0.0, compare=False)

    @classmethod
    def failed(cls, row: Row, why: str) -> RowOutcome:
        """A row that did not give a verdict (its run raised, its worker died)."""
        return cls(row, False, (f"failed: {_one_line(why)}",), (), provenance.code_version())


def _one_line(text: str) -> str:
    return " ".join(text.split()) or "no reason given"


def run_row(row: Row) -> RowOutcome:
    """Run ``row`` in process and return its outcome; never raises for the row.

    The seam: a built-in by name or a scenario file (``scenario_file=``), the run's
    frames kept in memory for its metrics and no BLF written (``keep_log=False``).
    """
    cpu0, wall0 = time.process_time(), time.perf_counter()
    outcome = _run(row)
    return dataclasses.replace(outcome, cpu_s=time.process_time() - cpu0,
                               wall_s=time.perf_counter() - wall0)


def _run(row: Row) -> RowOutcome:
    folder = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        try:
            figures = api.run(
                None if row.is_file else row.scenario,
                scenario_file=row.scenario if row.is_file else None,
                strategy=row.strategy,
                settings=row.settings_dict,
                out_dir=folder,
                transport="inproc",
                clock="lockstep",
                keep_log=False,  # the metrics from the frames in memory; the command
                # reproduces the log if one is wanted
            )
        except api.BenchRunError as exc:
            if exc.figures is None:
                return RowOutcome.failed(row, str(exc))
            figures = exc.figures
        except Exception as exc:  # kept with its reason: a sweep never drops a row
            return RowOutcome.failed(row, f"{type(exc).__name__}: {exc}")
        data = figures.as_json()
        shifts = data.get("shifts")
        return RowOutcome(
            row=row,
            valid=figures.valid,
            invalid_reasons=figures.invalid_reasons,
            shifts=tuple(shifts) if isinstance(shifts, list) else (),
            code_version=str(data.get("code_version", "")),
        )
    finally:  # the row's log is not kept (the command reproduces it)
        shutil.rmtree(folder, ignore_errors=True)


def warm_up() -> None:
    """What a worker process does once before its first row: the imports are done by
    loading this module; the provenance (``git describe``) is cached here."""
    provenance.code_version()
    provenance.dbc_sha256()
