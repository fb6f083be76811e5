"""bench.sweep.plan and campaign files: expansion, seeding, checks, commands."""

from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np
import pytest

from bench import cli, scenarios
from bench.sweep import campaign
from bench.sweep.plan import SAMPLE_DIGITS, Plan, PlanError, sample_values


def _plan(**kw: object) -> Plan:
    base: dict[str, object] = {"scenarios": ("sim1",), "strategies": ("none", "pid")}
    base.update(kw)
    return Plan(**base)  # type: ignore[arg-type]


def test_grid_is_every_combination_in_the_order_given() -> None:
    plan = _plan(grid=(("mass_kg", (9200.0, 25000.0)), ("grade_deg", (0.0, 2.0, 4.0))))
    assert len(plan.rows) == 2 * 3 * 2  # mass x grade x strategies
    combos = [(r.settings_dict["mass_kg"], r.settings_dict["grade_deg"]) for r in plan.rows[::2]]
    assert combos == [(m, g) for m in (9200.0, 25000.0) for g in (0.0, 2.0, 4.0)]
    # each condition is run by every strategy, paired by its condition number
    assert [r.strategy for r in plan.rows[:2]] == ["none", "pid"]
    assert plan.rows[0].condition == plan.rows[1].condition == 0
    assert len({r.run_id for r in plan.rows}) == len(plan.rows)
    assert [r.index for r in plan.rows] == list(range(len(plan.rows)))


def test_fixed_settings_are_in_every_row_and_its_command() -> None:
    plan = _plan(fixed=(("torque_demand_nm", 1200.0),), grid=(("mass_kg", (9200.0,)),))
    for row in plan.rows:
        assert row.settings_dict == {"torque_demand_nm": 1200.0, "mass_kg": 9200.0}


def test_the_row_command_is_a_bench_run_of_the_same_settings() -> None:
    plan = _plan(samples=3, vary=(("mass_kg", (9000.0, 40000.0)), ("seed", (0, 99999))),
                 seed=7)
    for row in plan.rows:
        argv = shlex.split(row.command())
        assert argv[:2] == ["bench", "run"]
        args = cli.build_parser().parse_args(argv[1:])
        assert args.transport == "inproc"
        assert args.scenarios == [("name", row.scenario)] and args.strategy == [row.strategy]
        assert scenarios.parse_sets(args.set) == row.settings_dict  # read back exactly


def test_samples_are_seeded_deterministic_and_a_larger_n_extends_them() -> None:
    vary = (("mass_kg", (9000.0, 40000.0)), ("grade_deg", (-8.0, 8.0)), ("seed", (0, 9)))
    a = sample_values(vary, 20, seed=3)
    assert a == sample_values(vary, 20, seed=3)
    assert a != sample_values(vary, 20, seed=4)
    assert sample_values(vary, 50, seed=3)[:20] == a
    assert _plan(samples=20, vary=vary, seed=3).rows == _plan(samples=20, vary=vary, seed=3).rows


def test_samples_are_uniform_over_the_closed_range() -> None:
    n = 4000
    draws = sample_values((("grade_deg", (-8.0, 8.0)), ("seed", (0, 3))), n, seed=11)
    grades = np.array([d["grade_deg"] for d in draws])
    assert grades.min() >= -8.0 and grades.max() <= 8.0
    # uniform on [-8, 8]: mean 0, sd 16/sqrt(12); the mean of n within 4 standard errors
    assert abs(grades.mean()) < 4 * (16 / np.sqrt(12)) / np.sqrt(n)
    assert abs(grades.std() - 16 / np.sqrt(12)) < 0.1
    seeds = [d["seed"] for d in draws]
    assert set(seeds) == {0, 1, 2, 3} and all(isinstance(s, int) for s in seeds)
    counts = np.bincount(seeds)
    assert np.all(np.abs(counts - n / 4) < 4 * np.sqrt(n * 0.25 * 0.75))
    for d in draws[:50]:  # rounded to SAMPLE_DIGITS significant digits
        assert float(f"{d['grade_deg']:.{SAMPLE_DIGITS}g}") == d["grade_deg"]


def test_grid_and_samples_combine() -> None:
    plan = _plan(strategies=("imsr",), grid=(("actuator_scale", (0.9, 1.1)),), samples=3,
                 vary=(("mass_kg", (9000.0, 40000.0)),), seed=1)
    masses = [d["mass_kg"] for d in sample_values(plan.vary, 3, 1)]
    got = [(r.settings_dict["actuator_scale"], r.settings_dict["mass_kg"]) for r in plan.rows]
    assert got == [(a, m) for a in (0.9, 1.1) for m in masses]


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"grid": (("gear", (3,)),)}, "--grid gear: unknown setting"),
        ({"grid": (("mass_kg", (100.0,)),)}, "--grid mass_kg=100.0: out of range, allowed 1000"),
        ({"vary": (("mass_kg", (4e4, 9e3)),), "samples": 2}, "LO > HI"),
        ({"vary": (("mass_kg", (9e3, 4e4)),)}, "--vary needs --samples"),
        ({"samples": 3}, "--samples needs at least one --vary"),
        ({"grid": (("mass_kg", (9e3,)),), "vary": (("mass_kg", (9e3, 4e4)),), "samples": 1},
         "also given by --grid"),
        ({"scenarios": ()}, "no scenario"),
        ({"scenarios": ("sim9",)}, "unknown scenario 'sim9'"),
    ],
)
def test_bad_plans_are_one_line(kw: dict[str, object], message: str) -> None:
    with pytest.raises(PlanError) as info:
        _plan(**kw)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_the_shipped_campaign_asks_the_papers_robustness_question() -> None:
    camp = campaign.load("robustness")
    # at least 300 shifts per strategy: each row of these scenarios is one shift
    assert camp.samples is not None and len(camp.scenarios) * camp.samples >= 300
    assert set(camp.strategies) == {"none", "pid", "imsr"}
    assert camp.vary["mass_kg"] == (9000.0, 40000.0)
    assert camp.vary["grade_deg"] == (-8.0, 8.0)
    assert camp.vary["actuator_scale"] == (0.8, 1.2)
    assert camp.vary["shift_noise_std_n"][1] > 0 and "seed" in camp.vary
    plan = Plan(scenarios=camp.scenarios, strategies=camp.strategies,
                vary=tuple(camp.vary.items()), samples=camp.samples, seed=camp.seed or 0)
    assert len(plan.rows) == 3 * len(camp.scenarios) * camp.samples


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[campaign]\nscenarios = ['sim1']\n[vary]\nmass = [1, 2]\n",
         "[vary] mass: unknown setting"),
        ("[campaign]\nscenarios = 'sim1'\n", "[campaign] scenarios: needs a list"),
        ("[campaign]\nscenario = ['sim1']\n", "[campaign] scenario: unknown key"),
        ("[runs]\nx = 1\n", "unknown table [runs]"),
        ("[vary]\ngrade_deg = [8, -8]\n", "[vary] grade_deg: LO > HI"),
        ("[vary]\ngrade_deg = [-8, 80]\n", "out of range, allowed -30..30 deg"),
        ("[grid]\nseed = [1.5]\n", "[grid] seed=1.5: not an integer"),
        ("[campaign\n", "not TOML"),
    ],
)
def test_bad_campaign_files_are_one_line_naming_the_key(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(PlanError) as info:
        campaign.load(str(path))
    assert message in str(info.value) and "\n" not in str(info.value)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "sim1", "--grid", "gear=3,4"], "--grid gear: unknown setting"),
        (["--scenario", "sim1", "--grid", "mass_kg=9000,70000"], "out of range"),
        (["--scenario", "sim1", "--samples", "3", "--vary", "mass_kg=40000:9000"], "LO > HI"),
        (["--scenario", "sim1", "--samples", "3", "--vary", "mass_kg=9000"], "needs KEY=LO:HI"),
        (["--scenario", "sim1", "--samples", "0", "--vary", "mass_kg=9000:1e4"], "must be >= 1"),
        (["--scenario", "sim1", "--workers", "0"], "--workers 0: must be >= 1"),
        (["--scenario", "sim1", "--workers", "two"], "--workers two: not a whole number"),
        (["--scenario", "sim1", "--seed", "-1", "--samples", "2", "--vary", "seed=0:9"],
         "--seed -1: must be 0 or more"),
        (["--scenario", "sim1", "--scheduler", "not an address"], "not an address"),
        (["--scenario", "sim1", "--scheduler", "tcp://h:8786", "--workers", "2"], "--workers"),
        (["--scenario", "sim1", "--resume"], "--resume needs --out"),
        (["--scenario", "sim1", "--set", "mass_kg=0"], "--set mass_kg=0: out of range"),
        (["--campaign", "no-such-campaign"], "cannot read"),
        ([], "no scenario"),
    ],
)
def test_bad_sweep_arguments_are_one_line_and_exit_2(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    status = cli.main(["sweep", *argv, *([] if "--resume" in argv else ["--out", str(out)])])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("bench sweep: ") and message in err and err.count("\n") == 1
    assert not out.exists()  # checked before anything is written


def test_a_scenario_file_sweeps_over_its_own_keys_and_its_row_command_names_the_file(
    tmp_path: Path,
) -> None:
    shipped = Path(scenarios.load("upshift-2-3").path or "")
    mine = tmp_path / "my-shift.toml"
    mine.write_text(shipped.read_text())
    plan = Plan(
        scenarios=(str(mine),), strategies=("none",),
        grid=(("start_gear", (2, 3)), ("drive_mode", ("hybrid", "engine"))),
        fixed=(("target_gear", 4),),
    )
    assert [r.run_id for r in plan.rows][:2] == ["0000-my-shift-none", "0001-my-shift-none"]
    row = plan.rows[1]
    assert row.settings_dict == {"target_gear": 4, "start_gear": 2, "drive_mode": "engine"}
    argv = shlex.split(row.command())
    assert argv[argv.index("--scenario-file") + 1] == str(mine)
    # the command's --set values read back as the row's (a named value unquoted)
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    assert scenarios.parse_sets(sets, scenarios.load(str(mine))) == row.settings_dict


def test_a_named_setting_has_no_range_and_a_file_key_the_scenario_lacks_is_refused() -> None:
    with pytest.raises(PlanError, match="no range; use --grid"):
        Plan(scenarios=("upshift-2-3",), strategies=("none",),
             vary=(("drive_mode", ("ev", "hybrid")),), samples=2)
    with pytest.raises(PlanError, match="shift_rpm"):  # a single shift has no shift point
        Plan(scenarios=("upshift-2-3",), strategies=("none",), fixed=(("shift_rpm", 1500.0),))


def test_a_campaign_names_scenario_files_relative_to_itself(tmp_path: Path) -> None:
    (tmp_path / "shifts").mkdir()
    shipped = Path(scenarios.load("downshift-5-4").path or "")
    (tmp_path / "shifts" / "down.toml").write_text(shipped.read_text())
    (tmp_path / "camp.toml").write_text(
        '[campaign]\nscenarios = ["shifts/down.toml", "sim1"]\n[grid]\nmass_kg = [9000, 25000]\n')
    camp = campaign.load(str(tmp_path / "camp.toml"))
    assert camp.scenarios == (str(tmp_path / "shifts" / "down.toml"), "sim1")
