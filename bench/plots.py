"""Plots of a run folder, in the shapes of the paper's figures.

* one figure per run (Fig. 13-15, 18 shape): speeds; gear and phase; torques;
  jerk, from the run's bus log;
* ``sim1-jerk.png``: the jerk of the three strategies on one axis (Fig. 13 a-c).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt

from bench import analysis
from bench.logread import read_log
from dbc import database


def log_path_of(out_dir: Path, run: Mapping[str, Any]) -> Path:
    """A run's log in its folder: ``logs/<scenario>-<strategy>.blf``."""
    return out_dir / "logs" / f"{run['scenario']}-{run['strategy']}.blf"


def _run_figure(log_path: Path, title: str, out: Path) -> Path:
    contract = database.load()
    log = read_log(log_path, contract, analysis.ANALYSIS_MESSAGES)
    trace = analysis.daq_trace(log)
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    eec1, mg1, sens2 = log.get("EEC1"), log.get("MG1_STAT"), log.get("EMT_SENS2")
    ax = axes[0]
    ax.plot(eec1.t_s, eec1["EngSpeed"], label="engine")
    ax.plot(mg1.t_s, mg1["Mg1Speed"], label="EM")
    ax.plot(sens2.t_s, sens2["InputShaftSpeed"], "--", label="input shaft")
    ax.set_ylabel("speed (rpm)")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1]
    etc2, stat = log.get("ETC2"), log.get("TCU_STAT")
    if len(etc2):
        ax.step(etc2.t_s, etc2["TransCurrentGear"], where="post", label="current gear")
    gear = sens2["EngagedGear"].copy()
    gear[gear > 8] = float("nan")
    ax.plot(sens2.t_s, gear, ".", markersize=1, label="engaged (EMT)")
    if len(stat):
        ax.step(stat.t_s, stat["TcuPhase"], where="post", label="TCU phase")
    ax.set_ylabel("gear / phase")
    ax.legend(loc="best", fontsize=8)
    ax = axes[2]
    clu = log.get("CLU_STAT")
    ref = contract.reference_torque_nm()
    # J1939 percent torque on arrays (the scalar form is dbc.j1939.percent_torque_nm)
    engine_nm = (eec1["ActualEngPercentTorque"] + eec1["ActlEngPrcntTorqueHighRes"]) * ref / 100
    ax.plot(eec1.t_s, engine_nm, label="engine (EEC1)")
    ax.plot(mg1.t_s, mg1["Mg1TorqueActual"], label="EM")
    if trace.t_s.size:
        ax.plot(trace.t_s, trace.clutch_torque_nm, label="clutch (DAQ)")
    if len(clu):
        ax.plot(clu.t_s, clu["CluCapacityActual"], ":", label="clutch capacity")
    ax.set_ylabel("torque (Nm)")
    ax.legend(loc="best", fontsize=8)
    ax = axes[3]
    if trace.t_s.size:
        ax.plot(trace.t_s, trace.jerk_m_s3, label="jerk (10 Hz Butterworth)")
    ax.set_ylabel("jerk (m/s^3)")
    ax.set_xlabel("time (s)")
    ax.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _jerk_comparison(out_dir: Path, runs: list[Mapping[str, Any]]) -> Path | None:
    sim1 = [r for r in runs if r["scenario"] == "sim1"]
    if not sim1:
        return None
    contract = database.load()
    fig, ax = plt.subplots(figsize=(9, 4))
    for run in sim1:
        log = read_log(log_path_of(out_dir, run), contract, ["DAQ"])
        trace = analysis.daq_trace(log)
        ax.plot(trace.t_s, trace.jerk_m_s3, label=run["strategy"])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("jerk (m/s^3)")
    ax.set_title("sim1: jerk by strategy (Fig. 13 a-c)")
    ax.legend()
    fig.tight_layout()
    out = out_dir / "plots" / "sim1-jerk.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _pickup_comparison(out_dir: Path, runs: list[Mapping[str, Any]], scenario: str) -> Path | None:
    from bench.scenarios import Pickup

    chosen = [r for r in runs if r["scenario"] == scenario]
    if not chosen:
        return None
    contract = database.load()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=False)
    for run in chosen:
        log = read_log(log_path_of(out_dir, run), contract, ["TCU_STAT", "EMT_SENS1"])
        trace = analysis.pickup_trace(log, Pickup.REFERENCE_RATE_RAD_S)
        if trace is None:
            continue
        t_ms = (trace.t_s - trace.t_s[0]) * 1e3
        top.plot(t_ms, trace.angle_rad, label=run["strategy"])
        bottom.plot(t_ms, trace.angle_rad - trace.reference_rad, label=run["strategy"])
        reference = (t_ms, trace.reference_rad)
    if chosen:
        top.plot(*reference, "k--", label="expected curve")
    top.set_ylabel("motor angle (rad)")
    top.legend(fontsize=8)
    bottom.set_ylabel("angle error (rad)")
    bottom.set_xlabel("time from t1 (ms)")
    bottom.legend(fontsize=8)
    fig.suptitle(f"{scenario}: pickup angle tracking (Fig. 16/17)")
    fig.tight_layout()
    out = out_dir / "plots" / f"{scenario}-angle.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def make_plots(out_dir: Path, metrics: Mapping[str, Any]) -> list[Path]:
    """Every plot of the run folder; returns their paths."""
    runs = list(metrics["runs"])
    out: list[Path] = []
    for run in runs:
        log_path = log_path_of(out_dir, run)
        if log_path.exists():
            name = f"{run['scenario']}-{run['strategy']}"
            out.append(
                _run_figure(
                    log_path,
                    f"{name} ({run['transport']}, {run['clock']})",
                    out_dir / "plots" / f"{name}.png",
                )
            )
    comparison = _jerk_comparison(out_dir, runs)
    if comparison is not None:
        out.append(comparison)
    for scenario in ("sim3-param", "sim3-noise"):
        pickup = _pickup_comparison(out_dir, runs, scenario)
        if pickup is not None:
            out.append(pickup)
    return out
