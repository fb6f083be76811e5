"""The local pool's workers: one BLAS thread each, the parent's environment untouched."""

from __future__ import annotations

import os

import numpy as np
import pytest

from bench.sweep import executors
from bench.sweep.executors import WORKER_ENVIRONMENT, PoolExecutor


def test_a_pool_worker_runs_without_blas_threads_and_the_parent_keeps_its_environment() -> None:
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    assert set(WORKER_ENVIRONMENT) == set(names)
    before = {name: os.environ.get(name) for name in names}
    with PoolExecutor(1) as pool:
        # OpenBLAS starts its threads with the first product big enough to share out
        matrix = np.ones((300, 300))
        pool._pool.submit(np.dot, matrix, matrix).result(timeout=120)
        threads = pool._pool.submit(os.listdir, "/proc/self/task").result(timeout=60)
        told = pool._pool.submit(os.getenv, "OPENBLAS_NUM_THREADS").result(timeout=60)
    assert {name: os.environ.get(name) for name in names} == before
    if before["OPENBLAS_NUM_THREADS"] is None:
        assert told == "1"
        # the worker's main thread alone (on 2 cores OpenBLAS would add one)
        assert len(threads) == 1, threads


def test_the_worker_environment_keeps_a_value_the_user_set(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    with executors._environment({"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}):
        assert os.environ["OMP_NUM_THREADS"] == "3"
        assert os.environ["MKL_NUM_THREADS"] == "1"
    assert os.environ["OMP_NUM_THREADS"] == "3"
    assert "MKL_NUM_THREADS" not in os.environ
