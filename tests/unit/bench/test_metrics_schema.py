"""metrics.json against its JSON Schema (docs/metrics.schema.json, docs/design.md section 8).

A real in-process run of sim1 (three strategies, every phase of a shift) and
sim3-param (the ``actuator`` object, a shift to neutral with null phases) is
validated; mutated copies show the schema rejects a missing required field and a
wrong type, so a change of the file's shape fails here.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from bench import cli, scenario_file
from plant_node.config import Allowed

SCHEMA_PATH = Path(__file__).resolve().parents[3] / "docs" / "metrics.schema.json"

Metrics = dict[str, Any]


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = json.loads(SCHEMA_PATH.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)  # a valid 2020-12 schema itself
    return jsonschema.Draft202012Validator(schema)


@pytest.fixture(scope="module")
def metrics(tmp_path_factory: pytest.TempPathFactory) -> Metrics:
    out = tmp_path_factory.mktemp("schema-run")
    status = cli.main(
        [
            "run",
            "--scenario", "sim1",
            "--scenario", "sim3-param",
            "--strategy", "all",
            "--transport", "inproc",
            "--set", "seed=3",
            "--out", str(out),
            "--no-plots",
        ]
    )
    assert status == 0
    data: Metrics = json.loads((out / "metrics.json").read_text())
    return data


def _errors(validator: jsonschema.Draft202012Validator, data: Metrics) -> list[str]:
    return [error.message for error in validator.iter_errors(data)]


@pytest.mark.slow
def test_a_real_run_is_valid(validator: jsonschema.Draft202012Validator, metrics: Metrics) -> None:
    assert _errors(validator, metrics) == []
    runs = metrics["runs"]
    assert [(r["scenario"], r["strategy"]) for r in runs] == [
        (scenario, strategy)
        for scenario in ("sim1", "sim3-param")
        for strategy in ("none", "pid", "imsr")
    ]
    # both shapes the schema allows were exercised: a full shift and the actuator object
    assert set(runs[0]["shifts"][0]["max_jerk_by_phase"]) == {
        "unload", "pickup", "sync", "engage", "recovery", "settle"
    }
    assert runs[0]["actuator"] is None and runs[0]["overrides"] == {"seed": 3}
    # the scenario's file: the shipped one, its SHA-256, every key with the --set applied
    source = runs[0]["scenario_file"]
    shipped = Path(scenario_file.__file__).parent / "scenario_data" / "sim1.toml"
    assert (source["path"], source["builtin"]) == ("bench/scenario_data/sim1.toml", "sim1")
    assert source["sha256"] == scenario_file.sha256(shipped.read_bytes())
    assert source["values"]["seed"] == 3 and source["values"]["drive_mode"] == "ev"
    assert set(runs[3]["actuator"]) == {"rmse_rad", "max_abs_error_rad", "overshoot_rad"}
    assert runs[3]["shifts"][0]["to"] == 0 and runs[3]["shifts"][0]["t2_t3_ms"] is None
    assert set(runs[0]["bus"]) == {"TCU", "PLANT", "BENCH"}
    # the E2E stream figures, in every node's account; a clean run lost and
    # invalidated nothing
    for run in runs:
        for account in run["bus"].values():
            assert account["frames_lost"] == {} and account["streams_invalid"] == {}
    assert runs[2]["predictor_sha256"] is not None and runs[0]["predictor_sha256"] is None
    # the TCU's estimate at t0 against the run's truth (sim1: 25 t, flat)
    for run in runs:
        estimate = run["shifts"][0]["vehicle_estimate"]
        assert estimate is not None
        assert estimate["mass_error_kg"] == pytest.approx(estimate["mass_kg"] - 25_000, abs=0.2)
        assert estimate["grade_error_deg"] == pytest.approx(estimate["grade_deg"], abs=2e-3)


def _drop_run_field(data: Metrics) -> None:
    del data["runs"][0]["valid"]


def _drop_shift_field(data: Metrics) -> None:
    del data["runs"][0]["shifts"][0]["max_jerk"]


def _drop_actuator_field(data: Metrics) -> None:
    del data["runs"][3]["actuator"]["rmse_rad"]


def _drop_bus_counts(data: Metrics) -> None:
    del data["runs"][0]["bus"]["TCU"]["rejected"]


def _drop_streams_invalid(data: Metrics) -> None:
    del data["runs"][0]["bus"]["PLANT"]["streams_invalid"]


def _zero_frames_lost(data: Metrics) -> None:
    data["runs"][0]["bus"]["PLANT"]["frames_lost"] = {"SAC_CMD": 0}  # non-zero only


def _string_streams_invalid(data: Metrics) -> None:
    data["runs"][0]["bus"]["TCU"]["streams_invalid"] = {"EMT_SENS2": "1"}


def _string_duration(data: Metrics) -> None:
    data["runs"][0]["shifts"][0]["total_ms"] = "709"


def _string_frames(data: Metrics) -> None:
    data["runs"][0]["frames"] = "11502"


def _string_override(data: Metrics) -> None:
    data["runs"][0]["overrides"] = {"seed": "3"}


def _unknown_drive_mode(data: Metrics) -> None:
    data["runs"][0]["overrides"] = {"drive_mode": "fast"}


def _unknown_scenario_key(data: Metrics) -> None:
    data["runs"][0]["scenario_file"]["values"]["gear"] = 4


def _short_scenario_sha(data: Metrics) -> None:
    data["runs"][0]["scenario_file"]["sha256"] = "abc"


def _null_valid(data: Metrics) -> None:
    data["runs"][0]["valid"] = None


def _unknown_strategy(data: Metrics) -> None:
    data["runs"][0]["strategy"] = "mpc"


def _unknown_node(data: Metrics) -> None:
    data["runs"][0]["bus"]["ECU9"] = data["runs"][0]["bus"]["TCU"]


def _drop_estimate_error(data: Metrics) -> None:
    del data["runs"][0]["shifts"][0]["vehicle_estimate"]["mass_error_kg"]


def _string_estimate(data: Metrics) -> None:
    data["runs"][0]["shifts"][0]["vehicle_estimate"]["converged"] = "yes"


def _extra_field(data: Metrics) -> None:
    data["runs"][0]["shifts"][0]["jerk"] = 1.0


@pytest.mark.slow
@pytest.mark.parametrize(
    "mutate",
    [
        _drop_run_field,
        _drop_shift_field,
        _drop_actuator_field,
        _drop_bus_counts,
        _drop_streams_invalid,
        _zero_frames_lost,
        _string_streams_invalid,
        _string_duration,
        _string_frames,
        _string_override,
        _unknown_drive_mode,
        _unknown_scenario_key,
        _short_scenario_sha,
        _null_valid,
        _unknown_strategy,
        _unknown_node,
        _extra_field,
        _drop_estimate_error,
        _string_estimate,
    ],
)
def test_the_schema_rejects(
    validator: jsonschema.Draft202012Validator,
    metrics: Metrics,
    mutate: Callable[[Metrics], None],
) -> None:
    bad = copy.deepcopy(metrics)
    mutate(bad)
    assert _errors(validator, bad), f"{mutate.__name__} was accepted"
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(bad)


@pytest.mark.slow
def test_the_stream_figures_of_a_replayed_run_are_valid(
    validator: jsonschema.Draft202012Validator, metrics: Metrics
) -> None:
    replayed = copy.deepcopy(metrics)
    bus = replayed["runs"][0]["bus"]
    bus["PLANT"]["frames_lost"] = {"SAC_CMD": 12, "TSC1": 1}
    bus["PLANT"]["streams_invalid"] = {"SAC_CMD": 2}
    bus["TCU"]["streams_invalid"] = {"TC1": 1}
    assert _errors(validator, replayed) == []


def test_the_schemas_scenario_keys_are_the_namespace_with_its_types() -> None:
    schema = json.loads(SCHEMA_PATH.read_text())["$defs"]["scenario_values"]
    assert list(schema["properties"]) == list(scenario_file.namespace())
    kinds = {"float": "number", "int": "integer", "bool": "boolean"}
    for name, key in scenario_file.namespace().items():
        expected = (
            {"type": kinds[key.kind]} if isinstance(key, Allowed) else {"enum": list(key.choices)}
        )
        assert schema["properties"][name] == expected, name
    assert schema["additionalProperties"] is False
