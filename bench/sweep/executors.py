"""Where a sweep's rows run: this process, a local process pool, or a Dask cluster.

Each executor takes rows and yields their outcomes as they finish (in any order:
the outputs put them back in plan order); each row is :func:`bench.sweep.runner.run_row`,
so the rows are the same whichever executor runs them.

* :class:`SerialExecutor`: one row after another in this process (``--workers 1``).
* :class:`PoolExecutor`: a local process pool (the default; ``--workers N``, default
  the CPU count). Workers are forked from a *forkserver* that imported the bench once
  (``bench.sweep.runner``), so no row starts a process or imports anything, and no
  worker inherits a thread of the parent (the progress bar's).
* :class:`DaskExecutor`: a Dask distributed cluster (``--scheduler tcp://HOST:8786``;
  ``--scheduler local`` starts a LocalCluster of ``--workers`` processes on
  127.0.0.1). Dask and distributed are the optional extra ``[cluster]``. Each worker
  process imports the bench with its first row, once.

A worker that dies (killed, out of memory) does not lose its row: the row is an
outcome ``failed: ...`` with the reason.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import multiprocessing.forkserver
import os
import signal
import uuid
from collections.abc import Iterator, Mapping, Sequence
from types import TracebackType
from typing import Any, Protocol

from bench.sweep.plan import Row
from bench.sweep.runner import RowOutcome, run_row, warm_up


class ExecutorError(Exception):
    """An executor cannot start (no Dask installed, a scheduler out of reach); one line."""


class Executor(Protocol):
    """Runs rows; yields each outcome once its row is done."""

    name: str
    workers: int

    def results(self, rows: Sequence[Row]) -> Iterator[RowOutcome]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Executor: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class _Closing:
    def close(self) -> None:  # pragma: no cover - overridden
        pass

    def __enter__(self) -> Any:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class SerialExecutor(_Closing):
    """Every row in this process, in plan order."""

    name = "serial"
    workers = 1

    def results(self, rows: Sequence[Row]) -> Iterator[RowOutcome]:
        warm_up()
        for row in rows:
            yield run_row(row)


def _pool_worker_init() -> None:
    # Ctrl-C and SIGTERM (to the whole process group: a terminal, `timeout`, a job
    # scheduler) are the parent's: it stops the sweep and ends the workers; a worker
    # that died of them first would turn its row into a failure instead of leaving it
    # undone for --resume (a worker still ends when the parent goes: its queue closes)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    warm_up()


#: The environment the pool's forkserver imports numpy and scipy under: one BLAS and
#: OpenMP thread per worker process (what Dask's nanny sets for its workers,
#: ``distributed.nanny.pre-spawn-environ``). A row's matrices are small (the MPC's
#: 18 variables), so the BLAS threads add nothing to one row, but each worker's idle
#: threads spin beside the other workers' rows: on 2 cores the pool gave 1.72x one
#: worker with them and 1.86x without (scripts/sweep_throughput.py, docs/campaigns.md).
#: A value the user set is kept.
WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environment(defaults: Mapping[str, str]) -> Iterator[None]:
    """``os.environ`` with ``defaults`` for the names it does not hold, restored after."""
    added = [name for name in defaults if name not in os.environ]
    os.environ.update({name: defaults[name] for name in added})
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


class PoolExecutor(_Closing):
    """A local pool of ``workers`` processes (forked from a forkserver that imported
    the bench once, with one BLAS thread: :data:`WORKER_ENVIRONMENT`)."""

    name = "pool"

    def __init__(self, workers: int) -> None:
        self.workers = workers
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["bench.sweep.runner"])
        # the forkserver takes the environment it starts with to every worker; BLAS
        # reads its thread count once, when the forkserver's preload imports numpy
        with _environment(WORKER_ENVIRONMENT):
            multiprocessing.forkserver.ensure_running()
        self._pool = cf.ProcessPoolExecutor(
            max_workers=workers, mp_context=context, initializer=_pool_worker_init
        )

    def results(self, rows: Sequence[Row]) -> Iterator[RowOutcome]:
        futures = {self._pool.submit(run_row, row): row for row in rows}
        for future in cf.as_completed(futures):
            try:
                yield future.result()
            except Exception as exc:  # BrokenProcessPool: a worker died under its row
                yield RowOutcome.failed(futures[future], f"worker: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        """Cancel what has not started; end the workers (a row in flight is not
        written, so ``--resume`` runs it again)."""
        processes = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.kill()  # SIGKILL: the workers ignore SIGTERM
        for process in processes:
            process.join(timeout=5)


#: Dask settings of a LocalCluster's workers (``dask worker`` elsewhere: the same as
#: environment variables, DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False ...)
WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


class DaskExecutor(_Closing):
    """Rows as Dask tasks on a cluster (``address``), or on a LocalCluster of
    ``workers`` processes started here (``address`` ``None``)."""

    name = "dask"

    def __init__(self, address: str | None, workers: int, connect_timeout_s: float = 10.0) -> None:
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise ExecutorError(
                "--scheduler needs Dask: pip install 'hev-amt-bench[cluster]'"
            ) from None
        self._cluster: Any = None
        try:
            if address is None:
                # the workers' own threads take the GIL the rows need: the statistical
                # profiler (every thread's stack each 10 ms) off, the event loop's
                # blocked-loop tick (20 ms) and system monitor (0.5 s) slower (the
                # nanny hands this config to the worker processes)
                dask.config.set(WORKER_CONFIG)
                self._cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,  # rows are CPU-bound Python: one per process
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=40,  # errors only: a sweep's stderr is its progress bar
                )
                self._client = Client(self._cluster)
            else:
                self._client = Client(address, timeout=connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            self.close()
            where = address or "a LocalCluster"
            raise ExecutorError(f"cannot reach the Dask scheduler {where}: {exc}") from None
        info = self._client.scheduler_info()
        self.workers = len(info.get("workers", {})) or workers
        self.address = self._client.scheduler.address

    def results(self, rows: Sequence[Row]) -> Iterator[RowOutcome]:
        from distributed import as_completed

        # pure=False: two equal rows are two runs; the key names the row for the dashboard
        batch = uuid.uuid4().hex[:12]  # keys no other sweep on the cluster has
        futures = [
            self._client.submit(run_row, row, key=f"sweep-{batch}-row-{row.index}", pure=False)
            for row in rows
        ]
        by_key = {future.key: row for future, row in zip(futures, rows, strict=True)}
        for future in as_completed(futures):
            try:
                outcome = future.result()
            except Exception as exc:  # KilledWorker: the row's workers died under it
                outcome = RowOutcome.failed(
                    by_key[future.key], f"dask: {type(exc).__name__}: {exc}"
                )
            future.release()
            yield outcome

    def close(self) -> None:
        client = getattr(self, "_client", None)
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(workers: int | None, scheduler: str | None) -> Executor:
    """The executor of ``--workers`` and ``--scheduler`` (``None``: the CPU count; a
    pool, or this process for one worker).

    :raises ExecutorError: Dask missing or the scheduler out of reach.
    """
    count = workers if workers is not None else (os.cpu_count() or 1)
    if scheduler is not None:
        return DaskExecutor(None if scheduler == "local" else scheduler, count)
    if count == 1:
        return SerialExecutor()
    return PoolExecutor(count)
