"""The converter traps of issue 15: timing keys, TDMS timing, the import-tdms command, a
missing output folder. Each test fails on the code before the fix (the keys defaulted
silently, wf_start_time was dropped, 1000.07 Hz and mixed rates passed, there was no CLI path
and write_log named a hidden temporary file)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from inputlogs import tdms_mapping, write_tdms
from test_logs import FS, make_run

from ident.logs.runlog import make_meta, read_log, sidecar_path, write_log
from ident.logs.tdms import import_tdms
from ident.logs.validate import LogFormatError


@pytest.fixture(scope="module")
def run():
    return make_run(n_cycles=1)


def _tdms(tmp_path, run, props=None, extra_channels=()):
    from nptdms import ChannelObject, TdmsWriter

    path = tmp_path / "rig.tdms"
    write_tdms(path, run, waveform=True)
    if props or extra_channels:
        with TdmsWriter(path, mode="a") as w:
            w.write_segment([*(ChannelObject("Data", n, d, p) for n, d, p in extra_channels)])
    return path


def test_timing_keys_must_be_stated_by_a_converter(tmp_path, run):
    with pytest.raises(LogFormatError, match="torque_timing.*load_timing") as ei:
        make_meta("walk", 1.0, source="rig")
    assert ei.value.kind == "sidecar_timing"
    assert make_meta("walk", 1.0, source="synthetic")["torque_timing"] == "period"  # simulator
    rig = make_run(n_cycles=1)
    rig = type(rig)(**{f: getattr(rig, f) for f in ("t", "theta", "tau", "load", "attitude",
                                                   "ref_q", "ref_load")},
                    meta={**rig.meta, "source": "rig"})
    path = write_log(rig, tmp_path / "r.csv")
    meta = json.loads(sidecar_path(path).read_text())
    del meta["torque_timing"]
    sidecar_path(path).write_text(json.dumps(meta))
    with pytest.raises(LogFormatError, match="does not state \\['torque_timing'\\]") as ei:
        read_log(path)
    assert ei.value.kind == "sidecar_timing"
    m = tdms_mapping(True)
    del m["load_timing"]
    with pytest.raises(LogFormatError, match="load_timing"):
        import_tdms(tmp_path / "none.tdms", m)


def test_recorded_start_time_and_channel_properties_are_kept(tmp_path, run):
    start = np.datetime64("2026-03-01T10:00:00.250000", "us")
    # wf_start_time and unit strings on every channel
    path = write_tdms(tmp_path / "rig.tdms", run, waveform=True, channel_props=lambda name: {
        "wf_start_time": start, "unit_string": f"u_{name}"})
    m = {**tdms_mapping(True), "time_origin": "as_recorded"}
    log = import_tdms(path, m)
    epoch = (start - np.datetime64("1970-01-01T00:00:00", "us")) / np.timedelta64(1, "s")
    assert log.t[0] == epoch  # was 0.0: wf_start_time was ignored
    info = log.meta["extra"]["tdms"]
    assert info["start_s"] == epoch
    ch = info["channels"]["tau1_Nm"]
    assert ch["channel"] == "Motor1_Torque_Nmm" and ch["unit_string"] == "u_Motor1_Torque_Nmm"
    assert "2026-03-01" in ch["wf_start_time"] and "10:00:00.25" in ch["wf_start_time"]
    assert info["channels"]["ref_fe_rad"]["group"] == "Setpoints"
    m["time_origin"] = "first_sample"
    assert import_tdms(path, m).t[0] == 0.0


def test_a_timestamp_channel_off_the_stated_rate_is_refused(tmp_path, run):
    from nptdms import ChannelObject, TdmsWriter

    path = _tdms(tmp_path, run)
    k = np.arange(run.n_samples)
    stamps = np.datetime64("2026-03-01T10:00:00", "us") + np.round(k * 1e6 / 1000.07).astype(
        np.int64)  # 1000.07 Hz in microsecond ticks
    with TdmsWriter(path, mode="a") as w:
        w.write_segment([ChannelObject("Data", "Timestamp", stamps)])
    m = {**tdms_mapping(True), "sample_rate_hz": 1000.0}
    m["channels"]["t_s"] = {"channel": "Timestamp"}
    with pytest.raises(LogFormatError, match="1000.07") as ei:
        import_tdms(path, m)
    assert ei.value.kind == "sample_rate" and "ppm" in str(ei.value)
    del m["sample_rate_hz"]  # the default, 1 / wf_increment = 1000 Hz, is refused as well
    with pytest.raises(LogFormatError, match="1000.07"):
        import_tdms(path, m)
    m["sample_rate_hz"] = 1000.07  # stated as the stamps say: contradicts the waveform rate
    with pytest.raises(LogFormatError, match="wf_increment"):
        import_tdms(path, m)


def test_channels_at_different_rates_are_refused_by_name(tmp_path, run):
    path = write_tdms(tmp_path / "rig.tdms", run, waveform=True, channel_props=lambda name: {
        "wf_increment": 0.002} if name == "Load_kN" else {})
    with pytest.raises(LogFormatError, match="different rates.*'Load_kN'.*500 Hz") as ei:
        import_tdms(path, tdms_mapping(True))
    assert ei.value.kind == "mixed_rates" and ei.value.column == "load_N"


def test_import_tdms_command_and_identify_of_a_tdms(tmp_path, run, capsys):
    from experiments.cli import main

    path = _tdms(tmp_path, run)
    mp = tmp_path / "map.json"
    mp.write_text(json.dumps(tdms_mapping(True)))
    out = tmp_path / "imported"
    assert main(["import-tdms", str(path), "--map", str(mp), "--out", str(out)]) == 0
    assert read_log(out / "log.csv") == import_tdms(path, mp)
    assert json.loads((out / "import.json").read_text())["schema"] == "hipsim.import-tdms/1"
    assert main(["import-tdms", str(path), "--map", str(mp), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["identify", str(path), "--out", str(tmp_path / "id")]) == 2
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(errors) == 1 and "hipsim import-tdms" in errors[0] and "Traceback" not in err


def test_write_log_into_a_missing_folder_names_the_folder(tmp_path, run):
    with pytest.raises(FileNotFoundError) as ei:
        write_log(run, tmp_path / "no" / "such" / "r.csv")
    assert f"folder {tmp_path / 'no' / 'such'} does not exist" in str(ei.value)
    assert ".tmp" not in str(ei.value)
    assert FS == 1000.0
