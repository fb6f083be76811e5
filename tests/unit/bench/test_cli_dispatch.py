"""bench's command dispatch: unknown options refused, Ctrl-C is one line and exit 130."""

from __future__ import annotations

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
