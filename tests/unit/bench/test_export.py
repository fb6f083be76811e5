"""``bench log-export``: a short real run's BLF as ASAM MDF 4 bus logging (read back
through asammdf's ``extract_bus_logging`` with our DBC) and as decoded signals (CSV
per message and MF4), against :mod:`bench.logread`, the parser of the metrics."""

from __future__ import annotations

import csv
from pathlib import Path

import can
import numpy as np
import pytest

from bench import cli
from bench.export import FORMATS, export
from bench.logread import read_log
from dbc.database import DBC_PATH, load

asammdf = pytest.importorskip("asammdf")


@pytest.fixture(scope="module")
def blf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    args = ["run", "--scenario", "sim1", "--strategy", "none", "--transport", "inproc"]
    assert cli.main([*args, "--out", str(out), "--no-plots"]) == 0
    return out / "logs" / "sim1-none.blf"


@pytest.fixture(scope="module")
def exported(blf: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export")
    argv = ["log-export", str(blf), "--out", str(out), "--mf4", "--decoded"]
    assert cli.main(argv) == 0
    return out


def test_cli_writes_every_format(exported: Path) -> None:
    names = {p.name for p in exported.iterdir()}
    assert {"sim1-none.log", "sim1-none.asc", "sim1-none.mf4", "sim1-none_decoded.mf4"} <= names
    csvs = {p.stem for p in (exported / "sim1-none_decoded").glob("*.csv")}
    assert {"EEC1", "DAQ", "TC1", "TCU_STAT", "ETC2"} <= csvs


def test_mf4_bus_log_decodes_with_asammdf_like_the_metrics(blf: Path, exported: Path) -> None:
    mdf = asammdf.MDF(exported / "sim1-none.mf4")
    try:
        extracted = mdf.extract_bus_logging({"CAN": [(str(DBC_PATH), 0)]})
        speed = extracted.get("EngSpeed")
        # the long J1939 name (SystemSignalLongSymbol), found by PGN whatever the sender
        lockup = extracted.get("TransTorqueConverterLockupDisableReq")
        assert len(lockup.samples) > 0
    finally:
        mdf.close()
    eec1 = read_log(blf, load(), ["EEC1"]).get("EEC1")
    assert len(eec1) > 100
    np.testing.assert_array_equal(speed.timestamps, eec1.t_s)
    np.testing.assert_array_equal(speed.samples, eec1["EngSpeed"])


def test_mf4_bus_log_holds_every_frame(blf: Path, exported: Path) -> None:
    """python-can's own MF4 reader gets the frames of the BLF back, byte for byte."""
    original = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(blf))]
    mf4 = [
        (m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(exported / "sim1-none.mf4"))
    ]
    assert mf4 == original


def test_decoded_csv_equals_logread(blf: Path, exported: Path) -> None:
    daq = read_log(blf, load(), ["DAQ"]).get("DAQ")
    with (exported / "sim1-none_decoded" / "DAQ.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(daq) > 1000
    assert list(rows[0]) == ["t_s", *daq.signals]
    np.testing.assert_array_equal([float(r["t_s"]) for r in rows], daq.t_s)
    for signal, values in daq.signals.items():
        np.testing.assert_array_equal([float(r[signal]) for r in rows], values)


def test_decoded_mf4_has_a_channel_group_per_message(blf: Path, exported: Path) -> None:
    log = read_log(blf, load(), ["DAQ", "EEC1"])
    mdf = asammdf.MDF(exported / "sim1-none_decoded.mf4")
    try:
        groups = [g.channel_group.acq_name for g in mdf.groups]
        assert {"DAQ", "EEC1", "TC1", "TCU_STAT"} <= set(groups)
        assert len(groups) == len(set(groups))
        accel = mdf.get("VehicleAccel")
        assert accel.unit == "m/s^2"
        np.testing.assert_array_equal(accel.samples, log.get("DAQ")["VehicleAccel"])
        np.testing.assert_array_equal(accel.timestamps, log.get("DAQ").t_s)
    finally:
        mdf.close()


def test_bad_format_is_one_line(
    blf: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["log-export", str(blf), "--out", str(tmp_path), "--format", "xlsx"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "'xlsx'" in err and ", ".join(FORMATS) in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_export_api_refuses_before_writing(blf: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown export format 'pdf'"):
        export(blf, tmp_path, ["mf4", "pdf"])
    assert list(tmp_path.iterdir()) == []


def test_old_suffix_names_still_work(blf: Path, tmp_path: Path) -> None:
    paths = export(blf, tmp_path, [".log"])
    assert [p.name for p in paths] == ["sim1-none.log"]
