"""Plots of a run folder, in the shapes of the paper's figures.

* ``<run>.png``, one per run (Fig. 18 shape): the whole run: speeds; gear and phase;
  torques; jerk, from the run's bus log; every axis marks each shift's t0 (labelled
  with its gears, 1->2) and t4; the jerk is coloured inside the shifts' jerk windows
  t0..t4+300 ms (the metrics' ``max_jerk``) and grey outside them, the first
  :data:`STARTUP_S` of the filter shaded, and the jerk axis scaled to the windows;
* ``<run>-shifts.png``, one per run with shifts: one column per shift, 300 ms before
  t0 to 500 ms after t4, its phases shaded and named; rows speeds (engine, EM, input
  shaft, output times the target gear's ratio), torques (engine, EM, clutch), clutch
  state, sleeve position, jerk with its window and where ``max_jerk`` and
  ``max_jerk_shift`` come from;
* ``<scenario>-strategies.png`` for sim1, sim2-heavy and sim2-light (Fig. 13-15): the
  strategies side by side, columns none, pid, imsr, rows speeds, torques, jerk, each
  row on one y scale;
* ``<scenario>-angle.png`` for sim3-param and sim3-noise (Fig. 16/17): the pickup
  angle against its expected curve.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt
import numpy as np

from bench import analysis
from bench.logread import RunLog, read_log
from bench.metrics import JERK_PHASES, SETTLE, SETTLE_WINDOW_MS, ShiftMetrics, window
from dbc import database
from tcu.params import GearboxNominal
from tcu.strategies.registry import STRATEGY_NAMES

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
#: what the per-shift figure shows before t0 and after t4 (end if aborted), s
ZOOM_BEFORE_S = 0.3
ZOOM_AFTER_S = 0.5
#: the start of the jerk trace shaded as start-up (the zero-phase filter's edge and
#: the drive-away), s; the metrics never read it (no shift starts there)
STARTUP_S = 0.3
#: the nominal ratios i_AMT of gears 1..8 (the TCU's), for the output shaft's speed
#: referred to the input
RATIOS = GearboxNominal().ratios
#: the scenarios drawn with their strategies side by side (Fig. 13-15)
COMPARED = ("sim1", "sim2-heavy", "sim2-light")
SETTLE_LABEL = f"settle t4..t4+{SETTLE_WINDOW_MS} ms"
WHOLE = f"t0..t4+{SETTLE_WINDOW_MS} ms"  # the window of max_jerk


def log_path_of(out_dir: Path, run: Mapping[str, Any]) -> Path:
    """A run's log in its folder: ``logs/<scenario>-<strategy>.blf``."""
    return out_dir / "logs" / f"{run['scenario']}-{run['strategy']}.blf"


@dataclass(frozen=True)
class _Run:
    """What a run's plots read: its decoded log, DAQ trace, shift windows and metrics."""

    log: RunLog
    trace: analysis.DaqTrace
    windows: list[analysis.ShiftWindow]
    metrics: list[ShiftMetrics]
    reference_nm: float


def _load(log_path: Path) -> _Run:
    contract = database.load()
    log = read_log(log_path, contract, analysis.ANALYSIS_MESSAGES)
    trace = analysis.daq_trace(log)
    windows = analysis.shift_windows(log, trace)
    metrics = analysis.shifts(log, contract, trace) if trace.t_s.size else []
    return _Run(log, trace, windows, metrics, contract.reference_torque_nm())


def _engine_torque_nm(run: _Run) -> tuple[np.ndarray, np.ndarray]:
    """EEC1's actual engine torque in Nm (J1939 percent of the reference torque, on
    arrays; the scalar form is dbc.j1939.percent_torque_nm)."""
    eec1 = run.log.get("EEC1")
    percent = eec1["ActualEngPercentTorque"] + eec1["ActlEngPrcntTorqueHighRes"]
    return eec1.t_s, percent * run.reference_nm / 100


def _in_windows(t_s: np.ndarray, windows: Sequence[analysis.ShiftWindow]) -> np.ndarray:
    """Mask of the samples inside a jerk window t0..t4+300 ms of any shift."""
    inside = np.zeros(t_s.shape, dtype=bool)
    for w in windows:
        inside |= window(t_s, w.marks.t0 / 1e3, w.settle_end_ms / 1e3)
    return inside


def _jerk_limit(runs: Sequence[_Run]) -> float | None:
    """Half height of a jerk axis scaled to the shifts' jerk windows (None: no shift)."""
    peaks = [
        float(np.max(np.abs(r.trace.jerk_m_s3[inside])))
        for r in runs
        if r.trace.t_s.size and (inside := _in_windows(r.trace.t_s, r.windows)).any()
    ]
    return max(1.2 * max(peaks), 0.5) if peaks else None


def _plot_jerk(ax: Any, run: _Run, limit: float | None, legend: bool) -> None:
    """The jerk trace, coloured inside the shifts' jerk windows and grey outside them
    (the filter's start-up and the drive-away among it), with the start-up shaded; the
    y axis scaled to the windows (a grey excursion beyond it is clipped)."""
    trace = run.trace
    if not trace.t_s.size:
        return
    start = float(trace.t_s[0])
    ax.axvspan(start, start + STARTUP_S, color="0.85", lw=0,
               label=f"start-up, first {STARTUP_S * 1e3:.0f} ms" if legend else None)
    inside = _in_windows(trace.t_s, run.windows)
    ax.plot(trace.t_s, np.where(inside, np.nan, trace.jerk_m_s3), lw=0.8, color="0.6",
            label="jerk outside the shifts" if legend else None)
    ax.plot(trace.t_s, np.where(inside, trace.jerk_m_s3, np.nan), lw=1.0, color="tab:blue",
            label=f"jerk, {WHOLE}" if legend else None)
    ax.axhline(0.0, color="0.6", lw=0.5)
    if limit is not None:
        ax.set_ylim(-limit, limit)


def _label_shifts(ax: Any, run: _Run, names: bool) -> None:
    """Each shift's t0 and t4 (end) as thin lines; ``names``: its gears (1->2) above the
    axis at t0, a close neighbour's a line higher."""
    span = float(run.trace.t_s[-1] - run.trace.t_s[0]) if run.trace.t_s.size else 1.0
    last_s, level = -math.inf, 0
    for w in run.windows:
        ax.axvline(w.marks.t0 / 1e3, color="0.3", lw=0.8)
        ax.axvline(w.marks.end / 1e3, color="0.3", lw=0.8, ls="--")
        if not names:
            continue
        at_s = w.marks.t0 / 1e3
        level = (level + 1) % 3 if at_s - last_s < 0.04 * span else 0
        last_s = at_s
        ax.text(at_s, 1.01 + 0.07 * level, f"{w.marks.source_gear}->{w.marks.target_gear}",
                transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7)


def _t0_t4_legend(ax: Any) -> None:
    """The legend entries of :func:`_label_shifts`'s lines."""
    ax.plot([], [], color="0.3", lw=0.8, label="t0")
    ax.plot([], [], color="0.3", lw=0.8, ls="--", label="t4 (end if aborted)")


def _outside_legend(ax: Any) -> None:
    """A legend right of the axis, off the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)


def _save(fig: Any, out: Path, dpi: int = 90) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def _run_figure(run: _Run, title: str, out: Path) -> Path:
    """The whole run: speeds, gear and phase, torques, jerk; each shift's t0 labelled."""
    log, trace = run.log, run.trace
    fig, axes = plt.subplots(4, 1, figsize=(11, 11), sharex=True, layout="constrained")
    eec1, mg1, sens2 = log.get("EEC1"), log.get("MG1_STAT"), log.get("EMT_SENS2")
    ax = axes[0]
    ax.plot(eec1.t_s, eec1["EngSpeed"], label="engine")
    ax.plot(mg1.t_s, mg1["Mg1Speed"], label="EM")
    ax.plot(sens2.t_s, sens2["InputShaftSpeed"], "--", label="input shaft")
    ax.set_ylabel("speed (rpm)")
    ax = axes[1]
    etc2, stat = log.get("ETC2"), log.get("TCU_STAT")
    if len(etc2):
        ax.step(etc2.t_s, etc2["TransCurrentGear"], where="post", label="current gear (ETC2)")
    gear = sens2["EngagedGear"].copy()
    gear[gear > 8] = float("nan")  # not available / between gears
    ax.plot(sens2.t_s, gear, ".", markersize=1, label="engaged gear (EMT)")
    if len(stat):
        ax.step(stat.t_s, stat["TcuPhase"], where="post", label="TCU phase (0 idle .. 5)")
    ax.set_ylabel("gear / phase")
    ax = axes[2]
    ax.plot(*_engine_torque_nm(run), label="engine (EEC1)")
    ax.plot(mg1.t_s, mg1["Mg1TorqueActual"], label="EM")
    if trace.t_s.size:
        ax.plot(trace.t_s, trace.clutch_torque_nm, label="clutch (DAQ)")
    clu = log.get("CLU_STAT")
    if len(clu):
        ax.plot(clu.t_s, clu["CluCapacityActual"], ":", label="clutch capacity")
    ax.set_ylabel("torque (Nm)")
    ax = axes[3]
    _plot_jerk(ax, run, _jerk_limit([run]), legend=True)
    ax.set_ylabel("jerk (m/s^3)")
    ax.set_xlabel("time (s)")
    for i, ax in enumerate(axes):
        _label_shifts(ax, run, names=i == 0)
        _outside_legend(ax)
    _t0_t4_legend(axes[0])
    _outside_legend(axes[0])
    fig.suptitle(title)
    return _save(fig, out)


def _spans(w: analysis.ShiftWindow) -> list[tuple[str, int, int]]:
    """The named spans of a shift, ms: its phases, the phase it aborted in until idle,
    and the settle window."""
    spans = [(name, getattr(w.marks, a), getattr(w.marks, b)) for name, a, b in JERK_PHASES]
    if not w.marks.completed:  # the phase it aborted in (and any safe state) until idle
        name, start = next(
            ((name, getattr(w.marks, a)) for name, a, _ in reversed(JERK_PHASES)
             if getattr(w.marks, a) is not None),
            ("unload", w.marks.t0),
        )
        spans.append((f"{name}{ABORTED}", start, w.marks.end))
    spans.append((SETTLE, w.marks.end, w.settle_end_ms))
    return [(n, a, b) for n, a, b in spans if a is not None and b is not None and b > a]


def _shade_phases(ax: Any, w: analysis.ShiftWindow, names: bool) -> None:
    """The phases and the settle window shaded (in ms from t0); ``names``: each named
    in its band, on one of four levels in turn (the short phases sit side by side)."""
    for i, (name, start, stop) in enumerate(_spans(w)):
        colour = PHASE_COLOURS.get(name, ABORTED_COLOUR)
        ax.axvspan(start - w.marks.t0, stop - w.marks.t0, color=colour,
                   alpha=2 * SHADE_ALPHA if name == SETTLE else SHADE_ALPHA, lw=0)
        if names:  # data x, axes y
            ax.text((start + stop) / 2 - w.marks.t0, 0.86 - 0.24 * (i % 4),
                    name.replace(ABORTED, "\n(aborted)"), ha="center", va="center",
                    fontsize=6.5, transform=ax.get_xaxis_transform())


def _zoom(series_t_s: np.ndarray, w: analysis.ShiftWindow) -> tuple[np.ndarray, np.ndarray]:
    """Mask of the samples in a shift's zoom and their times in ms from t0."""
    shown = window(series_t_s, w.marks.t0 / 1e3 - ZOOM_BEFORE_S, w.marks.end / 1e3 + ZOOM_AFTER_S)
    return shown, (series_t_s[shown] - w.marks.t0 / 1e3) * 1e3


def _shift_figure(run: _Run, title: str, out: Path) -> Path | None:
    """Every shift of a run, one column each (None for a run without shifts): speeds,
    torques, clutch state, sleeve, jerk, from 300 ms before t0 to 500 ms after t4."""
    if not run.windows or not run.trace.t_s.size:
        return None
    columns = len(run.windows)
    fig, axes = plt.subplots(
        len(SHIFT_ROWS), columns, figsize=(2.9 * columns + 2.2, 10.5), squeeze=False,
        sharex="col", layout="constrained",
        gridspec_kw={"height_ratios": [h for _, h in SHIFT_ROWS]},
    )
    jerk_limit = _jerk_limit([run])
    for k, (w, m) in enumerate(zip(run.windows, run.metrics, strict=False)):
        _shift_column(list(axes[:, k]), run, w, m, jerk_limit)
    for row, (label, _) in enumerate(SHIFT_ROWS):
        axes[row, 0].set_ylabel(label, fontsize=8)
        if row:  # the phase strip names its bands
            _outside_legend(axes[row, -1])
    fig.suptitle(title)
    return _save(fig, out)


#: the rows of the per-shift figure: y label and height ratio
SHIFT_ROWS = (
    ("phase", 1.0),
    ("speed (rpm)", 3.0),
    ("torque (Nm)", 3.0),
    ("clutch state", 1.1),
    ("sleeve (mm)", 1.8),
    ("jerk (m/s^3)", 3.0),
)
CLUTCH_STATES = ("open", "slipping", "locked")  # CLU_STAT CluState 0..2 (DBC)


def _shift_column(
    axes: Sequence[Any], run: _Run, w: analysis.ShiftWindow, m: ShiftMetrics,
    jerk_limit: float | None,
) -> None:
    log, trace = run.log, run.trace
    eec1, mg1, sens2 = log.get("EEC1"), log.get("MG1_STAT"), log.get("EMT_SENS2")
    for i, ax in enumerate(axes):
        _shade_phases(ax, w, names=i == 0)
        ax.tick_params(labelsize=7)
    strip, speed, torque, clutch, sleeve, jerk_ax = axes
    strip.set_yticks([])
    strip.set_ylim(0.0, 1.0)
    shown, t_ms = _zoom(eec1.t_s, w)
    speed.plot(t_ms, eec1["EngSpeed"][shown], label="engine")
    torque.plot(t_ms, _engine_torque_nm(run)[1][shown], label="engine (EEC1)")
    shown, t_ms = _zoom(mg1.t_s, w)
    speed.plot(t_ms, mg1["Mg1Speed"][shown], label="EM")
    torque.plot(t_ms, mg1["Mg1TorqueActual"][shown], label="EM")
    shown, t_ms = _zoom(sens2.t_s, w)
    speed.plot(t_ms, sens2["InputShaftSpeed"][shown], "--", label="input shaft")
    if 1 <= w.marks.target_gear <= len(RATIOS):
        speed.plot(t_ms, sens2["OutputShaftSpeed"][shown] * RATIOS[w.marks.target_gear - 1],
                   ":", color="k", label="output x i(target gear)")
    sleeve.plot(t_ms, sens2["SleevePosition"][shown], color="tab:brown", label="sleeve")
    shown, t_ms = _zoom(trace.t_s, w)
    torque.plot(t_ms, trace.clutch_torque_nm[shown], label="clutch (DAQ)")
    clu = log.get("CLU_STAT")
    shown, t_ms = _zoom(clu.t_s, w)
    torque.plot(t_ms, clu["CluCapacityActual"][shown], ":", label="clutch capacity")
    clutch.step(t_ms, clu["CluState"][shown], where="post", color="tab:green", label="clutch")
    clutch.set_ylim(-0.4, 2.4)
    clutch.set_yticks(range(len(CLUTCH_STATES)), CLUTCH_STATES)
    if w is not run.windows[0]:
        clutch.tick_params(labelleft=False)
    # the jerk, its window t0..t4+300 ms bracketed, and where the two maxima come from
    shown, t_ms = _zoom(trace.t_s, w)
    jerk_ax.plot(t_ms, trace.jerk_m_s3[shown], lw=1.0, color="tab:blue", label="jerk")
    jerk_ax.axhline(0.0, color="0.6", lw=0.5)
    for at in (0.0, w.settle_end_ms - w.marks.t0):
        jerk_ax.axvline(at, color="k", lw=1.0, ls="-.",
                        label=f"jerk window {WHOLE}" if at == 0.0 else None)
    t0 = w.marks.t0 / 1e3
    for value, start, stop, style, colour, label in (
        (m.max_jerk, w.marks.t0, w.settle_end_ms, "o", "black", f"max_jerk ({WHOLE})"),
        (m.max_jerk_shift, w.marks.t0, w.marks.end, "x", "tab:red", "max_jerk_shift (t0..t4)"),
    ):
        inside = window(trace.t_s, start / 1e3, stop / 1e3)
        if not inside.any():  # no DAQ sample in the window (the log ended before it)
            continue
        at = trace.t_s[inside][int(np.argmax(np.abs(trace.jerk_m_s3[inside])))]
        jerk_ax.plot((at - t0) * 1e3, value, style, color=colour, ms=7, mew=2, label=label)
    if jerk_limit is not None:
        jerk_ax.set_ylim(-jerk_limit, jerk_limit)
    jerk_ax.set_xlim(-ZOOM_BEFORE_S * 1e3, w.marks.end - w.marks.t0 + ZOOM_AFTER_S * 1e3)
    jerk_ax.set_xlabel("time from t0 (ms)", fontsize=8)
    state = "completed" if m.completed else f"not completed: {m.abort}"
    strip.set_title(
        f"{m.from_gear}->{m.to_gear} ({state})\nmax_jerk {m.max_jerk:.2f}, "
        f"t0..t4 only {m.max_jerk_shift:.2f} m/s^3",
        fontsize=8,
    )


def _strategies_figure(out_dir: Path, runs: list[Mapping[str, Any]], scenario: str) -> Path | None:
    """The strategies side by side (Fig. 13-15): columns none, pid, imsr; rows speeds,
    torques, jerk, each row on one y scale."""
    chosen = [r for r in runs if r["scenario"] == scenario and log_path_of(out_dir, r).exists()]
    if not chosen:
        return None
    order = {name: i for i, name in enumerate(STRATEGY_NAMES)}
    chosen.sort(key=lambda r: order.get(str(r["strategy"]), len(order)))
    loaded = [_load(log_path_of(out_dir, r)) for r in chosen]
    fig, axes = plt.subplots(
        3, len(chosen), figsize=(4.2 * len(chosen) + 1.8, 8.5), squeeze=False,
        sharex=True, sharey="row", layout="constrained",
    )
    limit = _jerk_limit(loaded)
    for k, (run_meta, run) in enumerate(zip(chosen, loaded, strict=True)):
        speed, torque, jerk_ax = axes[:, k]
        eec1, mg1, sens2 = run.log.get("EEC1"), run.log.get("MG1_STAT"), run.log.get("EMT_SENS2")
        speed.plot(eec1.t_s, eec1["EngSpeed"], label="engine")
        speed.plot(mg1.t_s, mg1["Mg1Speed"], label="EM")
        speed.plot(sens2.t_s, sens2["InputShaftSpeed"], "--", label="input shaft")
        target = run.windows[-1].marks.target_gear if run.windows else 0
        if 1 <= target <= len(RATIOS):
            speed.plot(sens2.t_s, sens2["OutputShaftSpeed"] * RATIOS[target - 1], ":",
                       color="k", label=f"output x i{target} (target)")
        torque.plot(*_engine_torque_nm(run), label="engine (EEC1)")
        torque.plot(mg1.t_s, mg1["Mg1TorqueActual"], label="EM")
        if run.trace.t_s.size:
            torque.plot(run.trace.t_s, run.trace.clutch_torque_nm, label="clutch (DAQ)")
        _plot_jerk(jerk_ax, run, limit, legend=True)
        jerk_ax.set_xlabel("time (s)")
        for ax in axes[:, k]:
            _label_shifts(ax, run, names=False)  # the title names the shift
            ax.tick_params(labelsize=8)
        shifts = ", ".join(f"{m.from_gear}->{m.to_gear}: max_jerk {m.max_jerk:.2f} m/s^3"
                           for m in run.metrics)
        speed.set_title(f"{run_meta['strategy']}\n{shifts or 'no shift'}", fontsize=9)
    _t0_t4_legend(axes[0, -1])
    for row, label in enumerate(("speed (rpm)", "torque (Nm)", "jerk (m/s^3)")):
        axes[row, 0].set_ylabel(label)
        _outside_legend(axes[row, -1])
    fig.suptitle(f"{scenario}: the strategies side by side (Fig. 13-15 arrangement)")
    return _save(fig, out_dir / "plots" / f"{scenario}-strategies.png")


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
            loaded = _load(log_path)
            name = f"{run['scenario']}-{run['strategy']}"
            title = f"{name} ({run['transport']}, {run['clock']})"
            out.append(_run_figure(loaded, title, out_dir / "plots" / f"{name}.png"))
            zoom = _shift_figure(
                loaded, f"{title}: each shift", out_dir / "plots" / f"{name}-shifts.png"
            )
            if zoom is not None:
                out.append(zoom)
    for scenario in COMPARED:
        compared = _strategies_figure(out_dir, runs, scenario)
        if compared is not None:
            out.append(compared)
    for scenario in ("sim3-param", "sim3-noise"):
        pickup = _pickup_comparison(out_dir, runs, scenario)
        if pickup is not None:
            out.append(pickup)
    return out
