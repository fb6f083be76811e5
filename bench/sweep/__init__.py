"""Campaigns: ``bench sweep`` over grids and seeded Monte Carlo samples of scenario
settings, every strategy, in process, on a local process pool or a Dask cluster
(docs/design.md section 9).

* :mod:`bench.sweep.plan`: the plan and its rows (grid, samples, stable run ids);
* :mod:`bench.sweep.campaign`: campaign files (TOML);
* :mod:`bench.sweep.runner`: one row in this process (the seam to ``bench.api``);
* :mod:`bench.sweep.executors`: serial, local pool, Dask;
* :mod:`bench.sweep.outputs`: ``shifts.csv``, ``summary.json``, ``plan.json``;
* :mod:`bench.sweep.report`: ``report.md`` and its distribution plots;
* :mod:`bench.sweep.cli`: the command line.
"""
