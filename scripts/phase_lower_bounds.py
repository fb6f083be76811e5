"""The paper's IMSR phase times beside ours and beside the model's lower bound.

Run: ``.venv/bin/python scripts/phase_lower_bounds.py [--metrics FILE]``. For the
paper's simulation conditions 1 and 2 (the built-in scenarios sim1, sim2-heavy,
sim2-light), prints a Markdown table per condition. Each phase row (``t0~t1`` ..
total) has the paper's figure, ours, and the lower bound of :mod:`bench.phase_bounds`
with the limit that sets it. A paper figure under the bound is marked **out of reach**
on our plant. Ours come from ``--metrics`` (a ``metrics.json`` with the imsr runs of
those scenarios), or else from in-process imsr runs made here (a few seconds each,
nothing written but a temporary folder). The bounds are computed, not measured; the
module's docstring gives every assumption.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from bench import api
from bench.paper import ROW_LABELS, SIM2, TABLE3
from bench.phase_bounds import PhaseBoundModel, ShiftCondition
from bench.scenario_file import load_builtins

SCENARIOS = ("sim1", "sim2-heavy", "sim2-light")
ROWS = ("t0_t1_ms", "t1_t2_ms", "t2_t3_ms", "t3_t4_ms", "total_ms")


def _paper(scenario: str) -> dict[str, float]:
    return dict(TABLE3["imsr"]) if scenario == "sim1" else dict(SIM2[scenario])


def _ours_from(metrics: Path) -> dict[str, dict[str, float]]:
    runs = json.loads(metrics.read_text())["runs"]
    out = {}
    for run in runs:
        if run["strategy"] == "imsr" and run["scenario"] in SCENARIOS and run["shifts"]:
            out[run["scenario"]] = run["shifts"][0]
    return out


def _ours_run(scenario: str) -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="phase-bounds-") as tmp:
        figures = api.run(scenario, strategy="imsr", out_dir=tmp, keep_log=False)
    (shift,) = figures.shifts
    return {row: getattr(shift, row) for row in ROWS}


def table(scenario: str, ours: dict[str, float], model: PhaseBoundModel) -> str:
    """The Markdown table of one condition."""
    condition = ShiftCondition.from_scenario(load_builtins()[scenario].values)
    bounds = model.bounds(condition).as_rows()
    paper = _paper(scenario)
    lines = [
        f"**{scenario}** ({condition.from_gear}->{condition.to_gear}, "
        f"{condition.mass_kg / 1000:g} t, {condition.input_torque_nm:g} Nm asked)",
        "",
        "| phase | paper, imsr | ours, imsr | model lower bound | set by |",
        "|---|---|---|---|---|",
    ]
    for row in ROWS:
        bound = bounds[row]
        figure = paper.get(row)
        shown = "" if figure is None else f"{figure:g}"
        if figure is not None and figure < bound.ms:
            shown += " (**out of reach**)"
        value = ours.get(row)
        lines.append(
            f"| {ROW_LABELS[row]} | {shown or '-'} | "
            f"{'-' if value is None else f'{value:g}'} | {bound.ms:.0f} | {bound.limit} |"
        )
    phases = sum(bounds[row].ms for row in ROWS[:-1])
    if bounds["total_ms"].ms > phases:  # the match's bound: the same without the match
        figure = paper.get("total_ms")
        reach = "" if figure is None or figure >= phases else " (**out of reach**)"
        lines.append(
            f"| total, the clutch closing with slip (no match) | "
            f"{'-' if figure is None else f'{figure:g}'}{reach} | - | {phases:.0f} | "
            "sum of the phases |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--metrics", type=Path, default=None,
                    help="metrics.json with the imsr runs of sim1, sim2-heavy, sim2-light "
                    "(default: run them here, in process)")
    args = ap.parse_args(argv)
    model = PhaseBoundModel()
    try:
        ours = _ours_from(args.metrics) if args.metrics else {}
    except (OSError, ValueError, KeyError) as exc:
        sys.stderr.write(f"phase_lower_bounds: --metrics {args.metrics}: not a readable "
                         f"metrics.json ({exc.__class__.__name__}: {exc})\n")
        return 2
    for scenario in SCENARIOS:
        figures = ours.get(scenario) or _ours_run(scenario)
        sys.stdout.write(table(scenario, figures, model) + "\n\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
