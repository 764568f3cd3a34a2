"""Run-log format: exact round trips, content hash, TDMS import, validation errors, atomicity.

The logs here are built from smooth analytic signals (sinusoids at 1 kHz in the rig's ranges)
plus seeded noise, so every float uses all 53 bits and exactness tests mean something.
"""

from __future__ import annotations

import json
import math
import os
import shutil

import numpy as np
import pytest
from inputlogs import tdms_mapping, write_tdms

import ident.logs.runlog as logs
from ident.logs.runlog import COLUMNS, LogFormatError, RunLog, make_meta, read_log, write_log
from ident.logs.tdms import import_tdms

FS = 1000.0
P = 0.01  # [m] screw lead, theta = 2 pi L / p


def make_run(n_cycles=3, period=1.0, t0=0.0, seed=0) -> RunLog:
    """A plausible run: sliders 0.47..0.63 m, torques within 0.6 N m, load 300..3000 N."""
    rng = np.random.default_rng(seed)
    n = int(round(n_cycles * period * FS))
    t = t0 + np.arange(n) / FS
    w = 2 * np.pi * (t - t0) / period
    ph = np.array([0.0, 2.1, 4.2])
    L = 0.55 + 0.08 * np.sin(w[:, None] + ph)  # [m]
    theta = 2 * np.pi * L / P  # ~345 +- 50 rad, peak rate ~315 rad/s
    tau = 0.4 * np.sin(w[:, None] + ph) + 0.1 + 0.01 * rng.standard_normal((n, 3))
    q = np.stack([0.38 * np.sin(w), 0.12 * np.sin(w + 1.0), 0.1 * np.sin(w + 2.0)], axis=1)
    att = np.stack([q + 1e-3 * rng.standard_normal((n, 3)),
                    q + 1e-3 * rng.standard_normal((n, 3))], axis=1)
    ref_load = 1650.0 + 1350.0 * np.sin(w)
    load = ref_load + 5.0 * rng.standard_normal(n)
    meta = make_meta("sine_test", period, source="synthetic", seed=seed,
                     true_params={"screw_coulomb_Nm": [0.05, 0.06, 0.07], "m_m": 20.0},
                     notes="analytic test signal, Ünïcode ok", extra={"k": {"a": [1, 2]}})
    return RunLog(t=t, theta=theta, tau=tau, load=load, attitude=att, ref_q=q,
                  ref_load=ref_load, meta=meta)


@pytest.fixture(scope="module")
def run():
    return make_run()


def assert_same(a: RunLog, b: RunLog):
    for c in COLUMNS:
        x, y = a.column(c), b.column(c)
        assert np.array_equal(x, y), c
        assert np.array_equal(x.view(np.int64), y.view(np.int64)), c  # bit-exact, -0.0 too
    assert a.meta == b.meta
    assert a == b


# ------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_round_trip_exact(tmp_path, run, fmt):
    path = write_log(run, tmp_path / f"run.{fmt}")
    assert path == tmp_path / f"run.{fmt}"
    assert sorted(os.listdir(tmp_path)) == sorted([f"run.{fmt}", "run.json"])
    back = read_log(path)
    assert_same(run, back)
    side = json.loads((tmp_path / "run.json").read_text())
    assert side["schema"] == "hipsim.log/1"
    assert side["columns"] == list(COLUMNS)
    assert side["n_samples"] == run.n_samples == 3000
    assert side["units"]["tau2_Nm"] == "N m" and side["units"]["t_s"] == "s"
    assert side["software"]["name"] == "hipsim"


def test_csv_round_trip_extreme_floats(tmp_path, run):
    """Subnormal-free but awkward values: -0.0, 1/3, values needing all 17 digits."""
    cols = run.to_columns()
    tau = cols["tau1_Nm"].copy()
    tau[:4] = [-0.0, 1 / 3, 0.1 + 0.2, np.nextafter(0.5, 1.0)]
    cols["tau1_Nm"] = tau
    log = RunLog.from_columns(cols, run.meta)
    assert_same(log, read_log(write_log(log, tmp_path / "x.csv")))


def test_content_hash_stable_across_formats(tmp_path, run):
    h = run.content_hash()
    assert len(h) == 64
    a = read_log(write_log(run, tmp_path / "a.csv"))
    b = read_log(write_log(run, tmp_path / "b.parquet"))
    assert a.content_hash() == b.content_hash() == h
    cols = run.to_columns()
    cols["load_N"] = cols["load_N"].copy()
    cols["load_N"][17] = np.nextafter(cols["load_N"][17], np.inf)  # one ulp in one sample
    assert RunLog.from_columns(cols, run.meta).content_hash() != h
    assert RunLog.from_columns(run.to_columns(), {**run.meta, "seed": 1}).content_hash() != h


def test_read_by_name_or_sidecar(tmp_path, run):
    write_log(run, tmp_path / "r", format="parquet")
    assert read_log(tmp_path / "r") == run
    assert read_log(tmp_path / "r.json") == run


# -------------------------------------------------------------------------------- TDMS


def _toml(m: dict) -> str:
    """Tiny TOML writer for the mapping (tomllib reads, the stdlib does not write)."""
    out = [f'schema = "{m["schema"]}"', f'group = "{m["group"]}"', f'notes = "{m["notes"]}"',
           f'torque_timing = "{m["torque_timing"]}"', f'load_timing = "{m["load_timing"]}"',
           "[profile]", f'name = "{m["profile"]["name"]}"',
           f'period_s = {m["profile"]["period_s"]!r}']
    for col, spec in m["channels"].items():
        out.append(f"[channels.{col}]")
        out += [f"{k} = {json.dumps(v)}" for k, v in spec.items()]
    return "\n".join(out) + "\n"


@pytest.mark.parametrize("waveform", [False, True], ids=["time_channel", "wf_increment"])
@pytest.mark.parametrize("kind", ["json", "toml", "dict"])
def test_tdms_import(tmp_path, run, waveform, kind):
    tdms = tmp_path / "rig.tdms"
    write_tdms(tdms, run, waveform)
    m = tdms_mapping(waveform)
    if kind == "json":
        mapping = tmp_path / "map.json"
        mapping.write_text(json.dumps(m))
    elif kind == "toml":
        mapping = tmp_path / "map.toml"
        mapping.write_text(_toml(m))
    else:
        mapping = m
    log = import_tdms(tdms, mapping, out=tmp_path / "rig.parquet")
    assert log.meta["source"] == "tdms"
    assert log.meta["extra"]["tdms"]["file"] == "rig.tdms"
    assert log.meta["extra"]["tdms"]["properties"] == {"operator": "test"}
    assert log.sample_rate == FS
    for c in COLUMNS:
        # deg -> rad and N mm -> N m: two roundings of ~1e-16 relative each; 1e-13 is
        # generous and far below any unit slip
        np.testing.assert_allclose(log.column(c), run.column(c), rtol=1e-13, atol=1e-13,
                                   err_msg=c)
    np.testing.assert_array_equal(log.tau, run.tau * 1e3 * 0.001)
    assert read_log(tmp_path / "rig.parquet") == log


def test_tdms_timestamp_channel_and_waveform_spec(tmp_path, run):
    """t_s from a LabVIEW timestamp channel, or from a named channel's wf_increment."""
    from nptdms import ChannelObject, TdmsWriter

    tdms = tmp_path / "ts.tdms"
    write_tdms(tdms, run, waveform=True)
    stamps = np.datetime64("2026-03-01T10:00:00", "us") + np.arange(run.n_samples) * 1000
    with TdmsWriter(tdms, mode="a") as w:
        w.write_segment([ChannelObject("Data", "Timestamp", stamps)])
    m = tdms_mapping(True)
    m["channels"]["t_s"] = {"channel": "Timestamp"}
    log = import_tdms(tdms, m)
    np.testing.assert_array_equal(log.t, run.t)  # integer-tick differences: exact
    m["channels"]["t_s"] = {"waveform": "Load_kN", "group": "Data"}
    np.testing.assert_array_equal(import_tdms(tdms, m).t, run.t)
    m["channels"]["t_s"] = {"waveform": "Timestamp"}
    with pytest.raises(LogFormatError, match="wf_increment"):
        import_tdms(tdms, m)


def test_tdms_missing_channel_named(tmp_path, run):
    tdms = tmp_path / "rig.tdms"
    write_tdms(tdms, run, waveform=False)
    m = tdms_mapping(False)
    m["channels"]["tau2_Nm"]["channel"] = "Motor2_Torque"
    with pytest.raises(LogFormatError, match="Motor2_Torque") as e:
        import_tdms(tdms, m)
    assert e.value.kind == "missing_channel" and e.value.column == "tau2_Nm"
    assert "Motor2_Torque_Nmm" in str(e.value)  # lists what is there
    m = tdms_mapping(False)
    del m["channels"]["load_N"]
    with pytest.raises(LogFormatError, match="load_N") as e:
        import_tdms(tdms, m)
    assert e.value.kind == "mapping"


def test_tdms_unscaled_degrees_rejected(tmp_path, run):
    """Forgetting the unit in the mapping is caught by the ordinary validation."""
    tdms = tmp_path / "rig.tdms"
    write_tdms(tdms, run, waveform=False)
    m = tdms_mapping(False)
    del m["channels"]["fe2_rad"]["scale"]
    with pytest.raises(LogFormatError, match="degrees") as e:
        import_tdms(tdms, m)
    assert e.value.column == "fe2_rad" and "rig.tdms" in str(e.value)


# -------------------------------------------------------------------------- validation


@pytest.fixture(scope="module")
def good_csv(tmp_path_factory, run):
    return write_log(run, tmp_path_factory.mktemp("good") / "bad.csv")


@pytest.fixture
def csv_path(tmp_path, good_csv):
    """A fresh copy of a valid log, for one test to break."""
    for p in (good_csv, good_csv.with_suffix(".json")):
        shutil.copy(p, tmp_path / p.name)
    return tmp_path / good_csv.name


def edit_csv(path, fn):
    lines = path.read_text().splitlines()
    header, rows = lines[0].split(","), [ln.split(",") for ln in lines[1:]]
    header, rows = fn(header, rows)
    path.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")


def set_cell(path, sample, column, text):
    def fn(header, rows):
        rows[sample][header.index(column)] = text
        return header, rows

    edit_csv(path, fn)


def scale_column(path, column, factor):
    def fn(header, rows):
        j = header.index(column)
        for r in rows:
            r[j] = repr(float(r[j]) * factor)
        return header, rows

    edit_csv(path, fn)


def edit_sidecar(path, fn):
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    fn(meta)
    side.write_text(json.dumps(meta))


def expect(path, kind, column=None, sample=None, match=None):
    with pytest.raises(LogFormatError) as e:
        read_log(path)
    err, msg = e.value, str(e.value)
    assert err.kind == kind, msg
    named = path.with_suffix(".json") if kind.startswith(("sidecar_", "schema")) else path
    if kind == "sidecar_missing" or kind == "sidecar_n_samples":
        named = path  # the table is what is wrong (it lacks a sidecar / has other length)
    assert msg.startswith(str(named)), msg
    if column is not None:
        assert err.column == column and repr(column) in msg, msg
    if sample is not None:
        assert err.sample == sample and f"sample {sample}" in msg, msg
    if match is not None:
        assert match in msg, msg
    return msg


def test_missing_column(csv_path):
    edit_csv(csv_path, lambda h, rows: (h[:5] + h[6:], [r[:5] + r[6:] for r in rows]))
    expect(csv_path, "missing_column", column="tau2_Nm")


def test_extra_column(csv_path):
    edit_csv(csv_path, lambda h, rows: (h + ["temp_C"], [r + ["21.5"] for r in rows]))
    expect(csv_path, "extra_column", column="temp_C")


def test_pandas_index_column_hint(csv_path):
    edit_csv(csv_path, lambda h, rows: ([""] + h, [[str(i)] + r for i, r in enumerate(rows)]))
    expect(csv_path, "extra_column", column="", match="index=False")


def test_non_numeric(csv_path):
    set_cell(csv_path, 123, "load_N", "1.5 kN")
    msg = expect(csv_path, "non_numeric", column="load_N", sample=123, match="'1.5 kN'")
    assert "CSV line 125" in msg


def test_ragged_row(csv_path):
    edit_csv(csv_path, lambda h, rows: (h, rows[:10] + [rows[10][:-1]] + rows[11:]))
    expect(csv_path, "ragged_row", sample=10)


def test_nan(csv_path):
    set_cell(csv_path, 50, "fe2_rad", "nan")
    expect(csv_path, "nan", column="fe2_rad", sample=50)


def test_inf(csv_path):
    set_cell(csv_path, 77, "tau1_Nm", "-inf")
    expect(csv_path, "inf", column="tau1_Nm", sample=77)


def test_non_monotonic_time(csv_path):
    set_cell(csv_path, 200, "t_s", repr(0.198))
    expect(csv_path, "non_monotonic_time", column="t_s", sample=200, match="0.198")


def test_irregular_time(csv_path):
    set_cell(csv_path, 300, "t_s", repr(0.3003))  # 1.3 ms after sample 299: 30 % off
    expect(csv_path, "irregular_time", column="t_s", sample=300, match="30.000%")


def test_small_jitter_accepted(csv_path, run):
    set_cell(csv_path, 300, "t_s", repr(0.300005))  # 5 us = 0.5 %: inside the 1 % tolerance
    # an edited table: the sidecar's table_sha256 no longer matches, so say it on purpose
    assert read_log(csv_path, accept_edited_table=True).t[300] == 0.300005


def test_dropped_samples(csv_path):
    edit_csv(csv_path, lambda h, rows: (h, rows[:400] + rows[403:]))
    edit_sidecar(csv_path, lambda m: m.update(n_samples=m["n_samples"] - 3))
    expect(csv_path, "dropped_samples", column="t_s", sample=399,
           match="3 sample(s) missing after sample 399")


def test_time_in_milliseconds(csv_path):
    scale_column(csv_path, "t_s", 1e3)
    expect(csv_path, "sample_rate", column="t_s", match="milliseconds")


def test_sample_rate_mismatch(csv_path):
    edit_sidecar(csv_path, lambda m: m.update(sample_rate_hz=500.0))
    expect(csv_path, "sample_rate", column="t_s", match="1000 Hz")


def test_angles_in_degrees(csv_path, run):
    scale_column(csv_path, "fe1_rad", 180 / math.pi)
    first = int(np.flatnonzero(np.abs(run.attitude[:, 0, 0] * 180 / math.pi) > 1.5)[0])
    expect(csv_path, "units", column="fe1_rad", sample=first, match="looks like degrees")


def test_reference_angles_in_degrees(csv_path, run):
    scale_column(csv_path, "ref_aa_rad", 180 / math.pi)
    expect(csv_path, "units", column="ref_aa_rad", match="degrees")


def test_screw_angle_in_degrees(csv_path):
    scale_column(csv_path, "theta2_rad", 180 / math.pi)
    expect(csv_path, "units", column="theta2_rad", sample=0, match="degrees")


def test_screw_angle_as_slider_mm(csv_path, run):
    """theta column holding L_1 in mm: detectable once L_1 > 0.66 m (6.6e2 mm > 628 rad)."""
    def fn(h, rows):
        j = h.index("theta3_rad")
        for r in rows:
            L = float(r[j]) * P / (2 * math.pi)
            r[j] = repr(1e3 * (L + 0.2))  # sliders 0.67..0.83 m, written in mm
        return h, rows

    edit_csv(csv_path, fn)
    expect(csv_path, "units", column="theta3_rad", sample=0, match="millimetres")


def test_wrapped_screw_angle(csv_path, run):
    scale_column(csv_path, "theta1_rad", 1.0)
    def fn(h, rows):
        j = h.index("theta1_rad")
        for r in rows:
            r[j] = repr(float(r[j]) % (2 * math.pi))
        return h, rows

    edit_csv(csv_path, fn)
    expect(csv_path, "units", column="theta1_rad", match="np.unwrap")


def test_torque_in_newton_millimetres(csv_path, run):
    scale_column(csv_path, "tau3_Nm", 1e3)
    first = int(np.flatnonzero(np.abs(run.tau[:, 2] * 1e3) > 50)[0])
    expect(csv_path, "units", column="tau3_Nm", sample=first, match="N mm")


def test_load_in_kilonewtons(csv_path):
    scale_column(csv_path, "load_N", 1e-3)
    expect(csv_path, "units", column="load_N", match="kN")


def test_unloaded_run_accepted(tmp_path, run):
    cols = run.to_columns()
    cols["ref_load_N"] = np.zeros(run.n_samples)
    cols["load_N"] = 2.0 * np.sin(np.arange(run.n_samples))  # load-cell noise, not kN
    log = RunLog.from_columns(cols, run.meta)
    assert read_log(write_log(log, tmp_path / "u.csv")) == log


def test_sidecar_missing(csv_path):
    csv_path.with_suffix(".json").unlink()
    expect(csv_path, "sidecar_missing", match="bad.json")


def test_sidecar_unit_mismatch(csv_path):
    edit_sidecar(csv_path, lambda m: m["units"].update(tau1_Nm="N mm"))
    expect(csv_path, "sidecar_units", column="tau1_Nm", match="multiply by 0.001")


def test_sidecar_n_samples_mismatch(csv_path):
    edit_sidecar(csv_path, lambda m: m.update(n_samples=m["n_samples"] + 1))
    expect(csv_path, "sidecar_n_samples", match="3001")


def test_unknown_schema(csv_path):
    edit_sidecar(csv_path, lambda m: m.update(schema="hipsim.log/2"))
    expect(csv_path, "schema", match="hipsim.log/2")


def test_sidecar_unknown_key(csv_path):
    edit_sidecar(csv_path, lambda m: m.update(sample_rate=1000))
    expect(csv_path, "sidecar_invalid", match="sample_rate")


@pytest.mark.parametrize("key", ["torque_timing", "load_timing"])
def test_sidecar_timing_value_checked(csv_path, key):
    edit_sidecar(csv_path, lambda m: m.update({key: "held"}))
    expect(csv_path, "sidecar_invalid", match=f"'{key}' must be one of")


def test_sidecar_column_order(csv_path, run):
    edit_sidecar(csv_path, lambda m: m["columns"].reverse())
    expect(csv_path, "sidecar_columns")
    # any column order is fine when header and sidecar agree; RunLog is canonical again
    edit_csv(csv_path, lambda h, rows: (h[::-1], [r[::-1] for r in rows]))
    assert read_log(csv_path) == run


def test_parquet_errors(tmp_path, run):
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = write_log(run, tmp_path / "p.parquet")
    table = pq.read_table(path)
    vals = table.column("aa2_rad").to_pylist()
    vals[42] = None
    pq.write_table(table.set_column(table.column_names.index("aa2_rad"), "aa2_rad",
                                    pa.array(vals, pa.float64())), path)
    expect(path, "non_numeric", column="aa2_rad", sample=42, match="null")
    strs = [repr(v) for v in table.column("t_s").to_pylist()]
    strs[7] = "n/a"
    pq.write_table(table.set_column(0, "t_s", pa.array(strs)), path)
    expect(path, "non_numeric", column="t_s", sample=7, match="'n/a'")


def test_write_refuses_invalid_log(tmp_path, run):
    cols = run.to_columns()
    cols["tau2_Nm"] = cols["tau2_Nm"].copy()
    cols["tau2_Nm"][5] = np.nan
    with pytest.raises(LogFormatError, match="sample 5"):
        write_log(RunLog.from_columns(cols, run.meta), tmp_path / "x.csv")
    assert os.listdir(tmp_path) == []


def test_runlog_shape_errors(run):
    with pytest.raises(ValueError, match="attitude"):
        RunLog(t=run.t, theta=run.theta, tau=run.tau, load=run.load, attitude=run.ref_q,
               ref_q=run.ref_q, ref_load=run.ref_load, meta=run.meta)
    with pytest.raises(ValueError, match="sample_rate_hz"):
        RunLog(**{f: getattr(run, f) for f in ("t", "theta", "tau", "load", "attitude",
                                                  "ref_q", "ref_load")},
               meta={"profile": {"name": "x", "period_s": 1.0}, "source": "rig"})
    assert not run.tau.flags.writeable


# --------------------------------------------------------------------- overwrite/atomic


def test_overwrite_refused(tmp_path, run):
    path = write_log(run, tmp_path / "o.csv")
    with pytest.raises(FileExistsError, match="o.csv"):
        write_log(run, path)
    (tmp_path / "o.csv").unlink()
    with pytest.raises(FileExistsError, match="o.json"):
        write_log(run, path)
    other = make_run(n_cycles=2, seed=3)
    write_log(other, path, overwrite=True)
    assert read_log(path) == other
    with pytest.raises(FileExistsError, match="o.csv"):  # one table per name
        write_log(run, tmp_path / "o.parquet", overwrite=True)


def _listing(folder):
    return sorted(os.listdir(folder))


def test_atomic_write_failure_leaves_nothing(tmp_path, run, monkeypatch):
    real = logs._write_table

    def half_then_fail(log, path, fmt):
        real(log, path, fmt)
        with open(path, "r+") as f:
            f.truncate(1000)  # half-written temp file
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(logs, "_write_table", half_then_fail)
    with pytest.raises(OSError, match="simulated"):
        write_log(run, tmp_path / "a.csv")
    assert _listing(tmp_path) == []


def test_atomic_write_failure_at_sidecar_rename(tmp_path, run, monkeypatch):
    real = os.replace
    calls = []

    def fail_second(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError("rename failed (simulated)")
        real(src, dst)

    monkeypatch.setattr(logs.os, "replace", fail_second)
    with pytest.raises(OSError, match="simulated"):
        write_log(run, tmp_path / "b.parquet")
    assert _listing(tmp_path) == []


def test_atomic_overwrite_failure_keeps_old_log(tmp_path, run, monkeypatch):
    path = write_log(run, tmp_path / "c.csv")

    def fail(log, p, fmt):
        raise OSError("simulated")

    monkeypatch.setattr(logs, "_write_table", fail)
    with pytest.raises(OSError):
        write_log(make_run(seed=5), path, overwrite=True)
    assert _listing(tmp_path) == ["c.csv", "c.json"]
    assert read_log(path) == run


# ------------------------------------------------------------------------------ cycles


def test_slice_cycles_picks_right_samples():
    log = make_run(n_cycles=5, period=1.0, t0=12.0)
    assert log.n_samples == 5000 and log.duration == 5.0 and log.cycles() == 5
    s = log.slice_cycles(1, 3)
    assert s.n_samples == 2000
    np.testing.assert_array_equal(s.t, log.t[1000:3000])
    np.testing.assert_array_equal(s.attitude, log.attitude[1000:3000])
    assert s.t[0] == 13.0 and s.meta["n_samples"] == 2000
    assert s.meta["extra"]["slice"] == {"start_cycle": 1, "stop_cycle": 3, "period_s": 1.0,
                                        "parent_hash": log.content_hash()}
    assert s.cycles() == 2 and s.slice_cycles(1, 2).t[0] == 14.0
    # a period that is not a whole number of samples: compare with exact integer arithmetic
    T = 0.3337
    k = np.floor(np.arange(5000) / (T * 1000) + 1e-9).astype(int)  # cycle of each sample
    assert log.cycles(T) == 14  # 5 / 0.3337 = 14.98 -> 14 complete
    s = log.slice_cycles(2, 5, period=T)
    np.testing.assert_array_equal(s.t, log.t[(k >= 2) & (k < 5)])
    with pytest.raises(ValueError, match="stop <= 5"):
        log.slice_cycles(4, 6)


def test_cycles_needs_period():
    log = make_run(n_cycles=2)
    meta = {**log.meta, "profile": {"name": "free", "period_s": None}}
    free = RunLog.from_columns(log.to_columns(), meta)
    with pytest.raises(ValueError, match="period"):
        free.cycles()
    assert free.cycles(0.5) == 4
