"""bench's command dispatch: unknown options refused, Ctrl-C is one line and exit 130."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import cli, identify


def _interrupted(rest: list[str]) -> int:
    raise KeyboardInterrupt


@pytest.mark.parametrize("command", ["identify", "tune"])
def test_ctrl_c_in_a_long_command_is_one_line_and_130(
    command: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    if command == "identify":
        monkeypatch.setattr(identify, "main", _interrupted)
    else:
        monkeypatch.setattr(cli, "_cmd_tune", _interrupted)
    assert cli.main([command, "--check"]) == 130
    err = capsys.readouterr().err
    assert err.splitlines() == [f"bench {command}: interrupted; what had finished is kept"]


def test_an_unknown_option_of_run_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["run", "--scenario", "sim1", "--no-such-option"])
    assert exit_info.value.code == 2
    assert "unrecognized arguments: --no-such-option" in capsys.readouterr().err


def test_options_of_identify_and_tune_go_to_their_own_parsers(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen: list[list[str]] = []

    def record(rest: list[str]) -> int:
        seen.append(rest)
        return 0

    monkeypatch.setattr(identify, "main", record)
    monkeypatch.setattr(cli, "_cmd_tune", record)
    assert cli.main(["identify", "--out", "x.npz", "--check"]) == 0
    assert cli.main(["tune", "eso", "--check"]) == 0
    assert seen == [["--out", "x.npz", "--check"], ["eso", "--check"]]


@pytest.mark.parametrize(
    "option", [["--shuffle-damping", "1"], ["--gear-scheduled"], ["--predictor", "p.npz"]]
)
def test_an_imsr_option_without_an_imsr_run_is_refused_before_anything_is_written(
    option: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    code = cli.main(["run", "--scenario", "sim1", "--strategy", "pid", "--strategy", "none",
                     "--transport", "inproc", "--no-plots", "--out", str(out), *option])
    assert code == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"bench run: {option[0]} is for the imsr strategy, "
                   "and no --strategy imsr (or all) is chosen"]
    assert not out.exists()
