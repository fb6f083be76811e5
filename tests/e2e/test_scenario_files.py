"""Scenario files end to end, in process: a run from a file is the run of the built-in it
copies (the same frames, the SIM session aside), a --set on a file key reaches the run,
and the two single shifts shipped for campaigns are valid with every strategy."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import can
import pytest

from bench import api, cli, scenario_file
from tcu.strategies.registry import STRATEGY_NAMES

pytestmark = pytest.mark.slow

SHIPPED = Path(scenario_file.__file__).parent / "scenario_data"
#: the SIM frames' PGNs and the bytes of their SimSession (chosen at random per run)
_SESSION_BYTES = {0x18FFF096 >> 8: (5, 6), 0x18FFF103 >> 8: (6, 7)}


def _frames(log: Path) -> list[tuple[float, int, bytes]]:
    """Every frame of a log: time from the first frame, id, data with the session zeroed."""
    out: list[tuple[float, int, bytes]] = []
    with can.LogReader(str(log)) as reader:
        t0: float | None = None
        for msg in reader:
            t0 = msg.timestamp if t0 is None else t0
            data = bytearray(msg.data)
            for index in _SESSION_BYTES.get(msg.arbitration_id >> 8, ()):
                data[index] = 0
            out.append((round(msg.timestamp - t0, 6), msg.arbitration_id, bytes(data)))
    return out


def test_the_session_bytes_masked_are_those_of_the_sim_frames() -> None:
    from dbc import database

    contract = database.load()
    for name, signal_bytes in (("SIM_SYNC", (5, 6)), ("SIM_ACK", (6, 7))):
        message = contract.message(name).message
        session = message.get_signal_by_name("SimSession")
        assert (session.start // 8, (session.start + session.length - 1) // 8) == signal_bytes
        assert _SESSION_BYTES[message.frame_id >> 8] == signal_bytes


def test_a_run_from_a_file_equals_the_run_of_the_built_in_name(tmp_path: Path) -> None:
    copy = tmp_path / "files" / "sim1.toml"
    copy.parent.mkdir()
    shutil.copy(SHIPPED / "sim1.toml", copy)
    named = api.run("sim1", strategy="pid", out_dir=tmp_path / "named", check=True)
    filed = api.run(scenario_file=copy, strategy="pid", out_dir=tmp_path / "file", check=True)
    assert filed.scenario == "sim1" and filed.shift.completed
    a, b = named.as_json(), filed.as_json()
    for key in ("shifts", "frames", "sim_time_s", "settings", "overrides", "seed"):
        assert a[key] == b[key], key
    a_file, b_file = a["scenario_file"], b["scenario_file"]
    assert isinstance(a_file, dict) and isinstance(b_file, dict)
    assert (a_file["builtin"], b_file["builtin"]) == ("sim1", None)
    assert b_file["path"] == str(copy)
    assert a_file["sha256"] == b_file["sha256"] and a_file["values"] == b_file["values"]
    frames = _frames(named.log)
    assert len(frames) == named.frames and frames == _frames(filed.log)


def test_a_set_on_a_file_key_reaches_the_run(tmp_path: Path) -> None:
    copy = tmp_path / "mine.toml"
    shutil.copy(SHIPPED / "sim2-heavy.toml", copy)
    status = cli.main(
        ["run", "--scenario-file", str(copy), "--strategy", "none", "--transport", "inproc",
         "--set", "start_gear=5", "--set", "target_gear=6", "--set", "speed_kmh=50",
         "--out", str(tmp_path / "out"), "--no-plots"]
    )
    (run,) = json.loads((tmp_path / "out" / "metrics.json").read_text())["runs"]
    assert status == 0, run["invalid_reasons"]
    assert run["scenario"] == "mine"
    assert [(s["from"], s["to"], s["completed"]) for s in run["shifts"]] == [(5, 6, True)]
    assert run["overrides"] == {"start_gear": 5, "target_gear": 6, "speed_kmh": 50.0}
    values = run["scenario_file"]["values"]
    assert (values["start_gear"], values["target_gear"], values["grade_deg"]) == (5, 6, 5.0)
    assert run["scenario_file"]["sha256"] == scenario_file.sha256(copy.read_bytes())


@pytest.mark.parametrize("strategy", STRATEGY_NAMES)
@pytest.mark.parametrize(("name", "shift"), [("upshift-2-3", (2, 3)), ("downshift-5-4", (5, 4))])
def test_the_campaign_shifts_are_valid_with_every_strategy(
    name: str, shift: tuple[int, int], strategy: str, tmp_path: Path
) -> None:
    figures = api.run(name, strategy=strategy, out_dir=tmp_path)
    assert figures.valid, figures.invalid_reasons
    assert (figures.shift.from_gear, figures.shift.to_gear) == shift
    assert figures.shift.completed
