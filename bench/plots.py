"""Plots of a run folder, in the shapes of the paper's figures.

* one figure per run (Fig. 13-15, 18 shape): speeds; gear and phase; torques;
  jerk, from the run's bus log; every axis marks each shift's t0 and t4, the jerk
  axis shades the shift window and the settle window the metrics use;
* ``<run>-shifts.png``: the jerk of each shift of the run, zoomed on t0 - 100 ms to
  the end of its settle window, its phases shaded and named, and where ``max_jerk``
  and ``max_jerk_shift`` come from;
* ``sim1-jerk.png``: the jerk of the three strategies on one axis (Fig. 13 a-c).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt
import numpy as np

from bench import analysis
from bench.logread import read_log
from bench.metrics import JERK_PHASES, SETTLE, SETTLE_WINDOW_MS, ShiftMetrics, window
from dbc import database

#: shading of the phases and the settle window (matplotlib's tab10, light)
PHASE_COLOURS = {
    "unload": "tab:blue",
    "pickup": "tab:orange",
    "sync": "tab:green",
    "engage": "tab:red",
    "recovery": "tab:purple",
    SETTLE: "tab:gray",
}
#: the span from the last phase mark of a shift that did not complete to its end: the
#: phase's name with this suffix, in this colour
ABORTED = " until idle (aborted)"
ABORTED_COLOUR = "tab:brown"
SHADE_ALPHA = 0.15
#: margin shown before t0 and after the settle window in the per-shift figure, s
ZOOM_MARGIN_S = 0.1
SETTLE_LABEL = f"settle t4..t4+{SETTLE_WINDOW_MS} ms"
WHOLE = f"t0..t4+{SETTLE_WINDOW_MS} ms"  # the window of max_jerk


def _mark_shifts(ax: Any, windows: Sequence[analysis.ShiftWindow], legend: bool) -> None:
    """Thin vertical lines at each shift's t0 (solid) and t4 or end (dashed)."""
    for i, w in enumerate(windows):
        first = legend and i == 0
        ax.axvline(w.marks.t0 / 1e3, color="0.4", lw=0.7, label="t0" if first else None)
        ax.axvline(
            w.marks.end / 1e3, color="0.4", lw=0.7, ls="--",
            label="t4 (end if aborted)" if first else None,
        )


def _shade_windows(ax: Any, windows: Sequence[analysis.ShiftWindow]) -> None:
    """The shift window [t0, t4] and the settle window after it, labelled once."""
    for i, w in enumerate(windows):
        ax.axvspan(
            w.marks.t0 / 1e3, w.marks.end / 1e3, color=PHASE_COLOURS["unload"],
            alpha=SHADE_ALPHA, lw=0, label="shift t0..t4" if i == 0 else None,
        )
        if w.settle_end_ms > w.marks.end:
            ax.axvspan(
                w.marks.end / 1e3, w.settle_end_ms / 1e3, color=PHASE_COLOURS[SETTLE],
                alpha=2 * SHADE_ALPHA, lw=0, label=SETTLE_LABEL if i == 0 else None,
            )


def log_path_of(out_dir: Path, run: Mapping[str, Any]) -> Path:
    """A run's log in its folder: ``logs/<scenario>-<strategy>.blf``."""
    return out_dir / "logs" / f"{run['scenario']}-{run['strategy']}.blf"


def _run_figure(log_path: Path, title: str, out: Path) -> Path:
    contract = database.load()
    log = read_log(log_path, contract, analysis.ANALYSIS_MESSAGES)
    trace = analysis.daq_trace(log)
    windows = analysis.shift_windows(log, trace)
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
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
    _shade_windows(ax, windows)
    if trace.t_s.size:
        ax.plot(trace.t_s, trace.jerk_m_s3, lw=1.0, label="jerk (10 Hz Butterworth)")
    ax.set_ylabel("jerk (m/s^3)")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right", fontsize=8)
    for i, shaded in enumerate(axes[:3]):
        _mark_shifts(shaded, windows, legend=i == 0)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _shift_figure(log_path: Path, title: str, out: Path) -> Path | None:
    """The jerk of every shift of a run, one panel each (None for a run without shifts)."""
    contract = database.load()
    log = read_log(log_path, contract, analysis.ANALYSIS_MESSAGES)
    trace = analysis.daq_trace(log)
    windows = analysis.shift_windows(log, trace)
    if not windows or not trace.t_s.size:
        return None
    metrics = analysis.shifts(log, contract, trace)
    columns = 1 if len(windows) == 1 else 2
    rows = math.ceil(len(windows) / columns)
    fig, axes = plt.subplots(
        rows, columns, figsize=(7 * columns, 3.2 * rows), squeeze=False
    )
    for ax, w, m in zip(axes.flat, windows, metrics, strict=False):
        _shift_panel(ax, trace, w, m)
    for ax in list(axes.flat)[len(windows):]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.04 if rows > 1 else 0.1, 1.0, 1.0))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _shift_panel(
    ax: Any, trace: analysis.DaqTrace, w: analysis.ShiftWindow, m: ShiftMetrics
) -> None:
    """One shift: phases and settle shaded and named, jerk, and the two maxima."""
    t0 = w.marks.t0 / 1e3
    shown = window(trace.t_s, t0 - ZOOM_MARGIN_S, w.settle_end_ms / 1e3 + ZOOM_MARGIN_S)
    t_ms = (trace.t_s[shown] - t0) * 1e3
    spans = [(name, getattr(w.marks, a), getattr(w.marks, b)) for name, a, b in JERK_PHASES]
    if not w.marks.completed:  # the phase it aborted in (and any safe state) until idle
        name, start = next(
            (name, getattr(w.marks, a)) for name, a, _ in reversed(JERK_PHASES)
            if getattr(w.marks, a) is not None
        )
        spans.append((f"{name}{ABORTED}", start, w.marks.end))
    spans.append((SETTLE, w.marks.end, w.settle_end_ms))
    for name, start, stop in spans:
        if start is None or stop is None or stop <= start:
            continue
        colour = PHASE_COLOURS.get(name, ABORTED_COLOUR)
        ax.axvspan(start - w.marks.t0, stop - w.marks.t0, color=colour,
                   alpha=2 * SHADE_ALPHA if name == SETTLE else SHADE_ALPHA, lw=0)
        # the phase's name at the top of its band (data x, axes y)
        ax.text((start + stop) / 2 - w.marks.t0, 0.97, name, rotation=90, ha="center",
                va="top", fontsize=7, transform=ax.get_xaxis_transform())
    ax.plot(t_ms, trace.jerk_m_s3[shown], lw=1.0, color="tab:blue", label="jerk")
    ax.axhline(0.0, color="0.6", lw=0.5)
    for value, start, stop, style, colour, label in (
        (m.max_jerk, w.marks.t0, w.settle_end_ms, "o", "black", f"max_jerk ({WHOLE})"),
        (m.max_jerk_shift, w.marks.t0, w.marks.end, "x", "tab:red", "max_jerk_shift (t0..t4)"),
    ):
        inside = window(trace.t_s, start / 1e3, stop / 1e3)
        if not inside.any():  # no DAQ sample in the window (the log ended before it)
            continue
        at = trace.t_s[inside][int(np.argmax(np.abs(trace.jerk_m_s3[inside])))]
        ax.plot((at - t0) * 1e3, value, style, color=colour, ms=8, mew=2, label=label)
    ax.set_xlim(-ZOOM_MARGIN_S * 1e3, w.settle_end_ms - w.marks.t0 + ZOOM_MARGIN_S * 1e3)
    state = "completed" if m.completed else f"not completed: {m.abort}"
    ax.set_title(
        f"{m.from_gear}->{m.to_gear} ({state}): max_jerk {m.max_jerk:.2f}, "
        f"shift only {m.max_jerk_shift:.2f} m/s^3",
        fontsize=9,
    )
    ax.set_xlabel("time from t0 (ms)", fontsize=8)
    ax.set_ylabel("jerk (m/s^3)", fontsize=8)
    ax.tick_params(labelsize=8)


def _jerk_comparison(out_dir: Path, runs: list[Mapping[str, Any]]) -> Path | None:
    sim1 = [r for r in runs if r["scenario"] == "sim1"]
    if not sim1:
        return None
    contract = database.load()
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for run in sim1:
        log = read_log(log_path_of(out_dir, run), contract, ["DAQ", "TCU_STAT"])
        trace = analysis.daq_trace(log)
        (line,) = ax.plot(trace.t_s, trace.jerk_m_s3, lw=1.0, label=run["strategy"])
        for w in analysis.shift_windows(log, trace):
            # t0 solid, t4 dashed, the end of the settle window dotted, in the run's colour
            for at_ms, style in ((w.marks.t0, "-"), (w.marks.end, "--"), (w.settle_end_ms, ":")):
                ax.axvline(at_ms / 1e3, color=line.get_color(), ls=style, lw=0.8)
    for style, label in (("-", "t0"), ("--", "t4"), (":", f"t4+{SETTLE_WINDOW_MS} ms")):
        ax.plot([], [], color="0.3", ls=style, lw=0.8, label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("jerk (m/s^3)")
    ax.set_title("sim1: jerk by strategy (Fig. 13 a-c)")
    ax.legend(fontsize=8, ncol=2)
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
            title = f"{name} ({run['transport']}, {run['clock']})"
            out.append(_run_figure(log_path, title, out_dir / "plots" / f"{name}.png"))
            zoom = _shift_figure(
                log_path, f"{title}: jerk of each shift", out_dir / "plots" / f"{name}-shifts.png"
            )
            if zoom is not None:
                out.append(zoom)
    comparison = _jerk_comparison(out_dir, runs)
    if comparison is not None:
        out.append(comparison)
    for scenario in ("sim3-param", "sim3-noise"):
        pickup = _pickup_comparison(out_dir, runs, scenario)
        if pickup is not None:
            out.append(pickup)
    return out
