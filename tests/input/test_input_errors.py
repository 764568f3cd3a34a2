"""Bad input never passes silently and never ends in a traceback (issue 21, crafted cases).

One test (or one parametrised group) per class of the issue; each of them fails on the code
before the fix: the silent cases were accepted, the traceback cases raised a built-in error
(TypeError, OverflowError, UnicodeDecodeError, IsADirectoryError, PermissionError), the vague
ones did not name the file, key, sample or limit. Every case here asserts how it now ends.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from inputlogs import make_log, replace_fields

from ident.core.errors import HipsimInputError, OutputLocationError, check_output_location
from ident.logs.runlog import read_log, sidecar_path, write_log
from ident.logs.validate import LogFormatError

READ_ONLY = "/sys"  # a folder that even root cannot write into (tests run as root in CI)


@pytest.fixture(scope="module")
def log():
    return make_log()


@pytest.fixture
def csv_log(tmp_path, log):
    return write_log(log, tmp_path / "r.csv")


def _kind(path, kind, *words, **kw):
    with pytest.raises(LogFormatError) as ei:
        read_log(path, **kw)
    assert ei.value.kind == kind, str(ei.value)
    for w in words:
        assert w in str(ei.value), str(ei.value)
    return ei.value


def _side(path):
    return json.loads(sidecar_path(path).read_text())


def _write_side(path, meta):
    sidecar_path(path).write_text(json.dumps(meta))


# ------------------------------------------------------------------- silent acceptance


def test_csv_beside_a_parquet_sharing_its_sidecar_is_refused(tmp_path, log):
    write_log(log, tmp_path / "r.parquet")
    stale = replace_fields(log, tau=np.asarray(log.tau) * 1.1)  # a 10 % stale table
    write_log(stale, tmp_path / "other.csv")
    shutil.copy(tmp_path / "other.csv", tmp_path / "r.csv")
    for path in ("r.csv", "r.parquet", "r"):
        _kind(tmp_path / path, "ambiguous_table", "share", "sidecar")


def test_csv_cut_inside_its_last_number_is_refused(csv_log):
    text = csv_log.read_text()
    csv_log.write_text(text.rstrip("\n")[:-3] + "\n")  # three digits of the last value gone
    err = _kind(csv_log, "table_hash", "r.csv", "table_sha256", "truncated")
    assert "accept_edited_table" in str(err)


def test_parquet_with_a_flipped_byte_in_range_is_refused(tmp_path, log):
    path = write_log(log, tmp_path / "r.parquet")
    raw = bytearray(path.read_bytes())
    i = bytes(raw).find(np.float64(log.tau[100, 0]).tobytes())
    assert i > 0  # the value's bytes sit in the (snappy literal) data page
    raw[i] ^= 0x01  # one ulp: the value stays in range, only the hash can see it
    path.write_bytes(bytes(raw))
    _kind(path, "table_hash", "r.parquet")
    got = read_log(path, accept_edited_table=True)  # the explicit option reads it anyway
    assert got.tau[100, 0] != log.tau[100, 0]
    assert got.meta["extra"]["edited_table"]["recorded_table_sha256"] == log.meta["table_sha256"]


def test_an_unedited_log_and_an_old_sidecar_without_a_hash_still_read(csv_log, log):
    assert read_log(csv_log) == log
    meta = _side(csv_log)
    del meta["table_sha256"]  # sidecars written before the hash existed
    _write_side(csv_log, meta)
    assert read_log(csv_log) == log


@pytest.mark.parametrize("rel", [5e-3, 7e-5, -2e-4])
def test_a_sample_rate_off_the_stated_one_is_refused(tmp_path, log, rel):
    """0.5 % (the issue's case, -2 % screw inertia), 70 ppm (1000.07 Hz) and -200 ppm."""
    bad = replace_fields(log, t=np.asarray(log.t) / (1.0 + rel))
    with pytest.raises(LogFormatError) as ei:
        write_log(bad, tmp_path / "r.csv")
    assert ei.value.kind == "sample_rate" and "ppm" in str(ei.value)


def test_a_quartz_clock_drift_inside_the_tolerance_is_accepted(tmp_path, log):
    ok = replace_fields(log, t=np.asarray(log.t) / (1.0 + 2e-5))  # 20 ppm: a real clock
    assert read_log(write_log(ok, tmp_path / "r.csv")).t[-1] == ok.t[-1]


CAUSES = {
    "offset": (lambda th, c: th + np.array([0.0, 0.01 * c, 0.0]), "screw_offset",
               "screw 2 offset by about +10.0 mm"),
    "swap": (lambda th, c: th[:, [0, 2, 1]], "screws_swapped", "screws 2 and 3 swapped"),
    "reversed": (lambda th, c: np.column_stack([1.0 * c - th[:, 0], th[:, 1:]]),
                 "screw_reversed", "screw 1 counted the other way"),
}


@pytest.mark.parametrize("case", sorted(CAUSES))
def test_screw_angles_against_the_attitude_name_the_cause(log, case):
    from ident.model.params import default_params
    from ident.workflow.identify_run import identify_log
    from ident.workflow.prepare import LogConsistencyError, check_attitude

    c = 2 * math.pi / 0.01  # [rad/m]
    fn, cause, words = CAUSES[case]
    bad = replace_fields(log, theta=fn(np.asarray(log.theta), c))
    rep = check_attitude(bad, default_params(), source="crafted.csv")
    assert (not rep.ok, rep.cause) == (True, cause)
    assert words in rep.message
    with pytest.raises(LogConsistencyError, match="likely cause"):
        identify_log(bad)  # refused right after reading, before any fit


def test_a_scaled_attitude_column_is_named(log):
    from ident.model.params import default_params
    from ident.workflow.prepare import check_attitude

    att = np.array(log.attitude)
    att[:, 0, 0] *= 1.25  # fe1 scaled: the FK seed of a quarter of the samples was wrong
    rep = check_attitude(replace_fields(log, attitude=att), default_params())
    assert rep.cause == "attitude_platform1"
    assert "fe1_rad" in rep.message and "best scale 1.25" in rep.message
    assert check_attitude(log, default_params()).ok


@pytest.mark.parametrize("section, key, value, words", [
    ("identify", "torque_calibration_std", 5.0, "0 .. 0.2"),
    ("identify", "cutoff_hz", math.inf, "positive number"),
    ("identify", "min_screw_speed", math.inf, "finite"),
    ("identify", "methods", ["wls", "wls"], "more than once"),
    ("identify", "prior_rel_std", math.inf, "finite"),
    ("generate", "seed", 10**19, "2**63"),
])
def test_out_of_range_settings_in_a_config(tmp_path, section, key, value, words):
    from experiments.cli.config import ConfigError, load_config

    def toml(v):
        return ("inf" if v == math.inf else json.dumps(v)) if not isinstance(v, list) \
            else json.dumps(v)

    f = tmp_path / "c.toml"
    f.write_text(f"[{section}]\n{key} = {toml(value)}\n")
    with pytest.raises(ConfigError) as ei:
        load_config(f)
    assert f"[{section}] {key}" in str(ei.value) and words in str(ei.value), str(ei.value)


# --------------------------------------------------- tracebacks that are not the project's


def test_an_unwritable_output_is_refused_before_the_work(tmp_path):
    with pytest.raises(OutputLocationError, match="--out /sys/x: the folder /sys is not"):
        check_output_location(f"{READ_ONLY}/x", "--out")
    assert isinstance(OutputLocationError("x"), PermissionError)
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputLocationError, match="is a file"):
        check_output_location(tmp_path / "f" / "run", "--out", is_dir=True)
    assert check_output_location(tmp_path / "new" / "deeper", "--out") == \
        tmp_path / "new" / "deeper"


def test_a_folder_where_a_file_is_expected(tmp_path, csv_log):
    from ident.model.params_io import ParamsFileError, load_params

    (tmp_path / "t.csv").mkdir()
    _kind(tmp_path / "t.csv", "not_a_file", "folder")
    side = sidecar_path(csv_log)
    side.unlink()
    side.mkdir()
    _kind(csv_log, "sidecar_invalid", "folder")
    with pytest.raises(ParamsFileError, match="folder"):
        load_params(tmp_path)


@pytest.mark.parametrize("edit, words", [
    (lambda m: m["units"].update(t_s=["s"]), "'units.t_s' must be a string"),
    (lambda m: m["units"].update(tau1_Nm={"u": 1}), "'units.tau1_Nm' must be a string"),
    (lambda m: m.update(sample_rate_hz=10**400), "401 digits"),
    (lambda m: m.update(seed=10**30), "beyond"),
    (lambda m: m["extra"].update(deep=json.loads("[" * 900 + "]" * 900)), "nested more than"),
    (lambda m: m.update(notes=1e308 * 10), "finite"),
])
def test_sidecar_values_of_the_wrong_kind(csv_log, edit, words):
    meta = _side(csv_log)
    edit(meta)
    text = json.dumps(meta, allow_nan=True).replace("Infinity", "1e400")
    sidecar_path(csv_log).write_text(text)
    err = _kind(csv_log, err_kind(words), words)
    assert "r.json" in str(err)


def err_kind(words):
    return "sidecar_units" if "units" in words else "sidecar_invalid"


def test_a_parquet_column_name_that_is_not_utf8(tmp_path, log):
    path = write_log(log, tmp_path / "r.parquet")
    path.write_bytes(path.read_bytes().replace(b"t_s", b"t\xffs"))
    _kind(path, "non_numeric", "not UTF-8")


@pytest.mark.parametrize("doc, words", [
    ({"fields": {"slider_mass": {"value": 10**400, "unit": "kg"}}}, "401 digits"),
    (json.loads("[" * 40 + "0" + "]" * 40), "nested"),
    ({"schema": "hipsim.params/1", "units": ["SI"], "conventions": 1, "fields": 2}, "units"),
])
def test_parameter_files_of_the_wrong_kind(tmp_path, doc, words):
    from ident.model.params_io import ParamsFileError, load_params

    f = tmp_path / "p.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(ParamsFileError) as ei:
        load_params(f)
    assert str(f) in str(ei.value) and words in str(ei.value), str(ei.value)


@pytest.mark.parametrize("key, value", [
    ("sample_rate_hz", "abc"), ("sample_rate_hz", [1000]), ("seed", "1"),
    ("profile", {"name": "x", "period_s": "1"}), ("profile", {"name": 5, "period_s": 1.0}),
    ("torque_timing", 1), ("group", ["Data"]), ("notes", 3),
])
def test_tdms_mapping_fields_of_the_wrong_kind(tmp_path, key, value):
    from ident.logs.tdms import import_tdms

    m = {"group": "Data", "channels": {}, "profile": {"name": "x", "period_s": 1.0},
         "torque_timing": "period", "load_timing": "instant", key: value}
    with pytest.raises(LogFormatError) as ei:
        import_tdms(tmp_path / "none.tdms", m)
    assert ei.value.kind == "mapping" and key in str(ei.value), str(ei.value)


# ---------------------------------------------------------------------- vague messages


@pytest.mark.parametrize("extra, words", [
    ({"plant": {"delay": "one"}}, "extra.plant"),
    ({"sensors": {"no_such_sensor": 1.0}}, "extra.sensors"),
])
def test_bad_simulator_entries_name_the_sidecar_key(log, extra, words):
    from experiments.cli.cmd_identify import _check_simulator_entries

    bad = replace_fields(log, meta={**log.meta, "extra": extra})
    with pytest.raises(LogFormatError, match=words) as ei:
        _check_simulator_entries(bad, "DIR/log.json")
    assert "DIR/log.json" in str(ei.value)


@pytest.mark.slow  # compiles the kinematics on a 1000-sample cycle
def test_a_profile_outside_the_workspace_is_a_workspace_error():
    import dataclasses

    import ident
    from ctrl.rig.generate import check_profile_workspace
    from ident.model.workspace import WorkspaceError

    prof = ident.iso14242_walking()
    big = dataclasses.replace(prof, a=prof.a * 4, b=prof.b * 4)  # angles four times too large
    with pytest.raises(WorkspaceError, match=r"(workspace|margin) at sample \d+"):
        check_profile_workspace(ident.default_params(), big)
    check_profile_workspace(ident.default_params(), prof)


@pytest.mark.slow  # validating a parameter file compiles the home-pose workspace check
def test_compare_params_wrong_schema_non_utf8_and_absurd_mass(tmp_path):
    from ctrl.compare.draws import load_identified
    from ident.model.params import default_params
    from ident.model.params_io import ParamsFileError, params_to_json_dict

    f = tmp_path / "p.json"
    f.write_text(json.dumps({"schema": "hipsim.fit/2", "method": "wls"}))
    with pytest.raises(HipsimInputError, match="expected 'hipsim.fit/1'.*got 'hipsim.fit/2'"):
        load_identified(f)
    f.write_bytes(b'{"schema": "hipsim.fit/1", "method": "w\xffls"}')
    with pytest.raises(HipsimInputError, match=str(f)):
        load_identified(f)
    d = params_to_json_dict(default_params())
    d["fields"]["platform_mass"]["value"] = 1e30
    f.write_text(json.dumps(d))
    with pytest.raises(ParamsFileError, match="platform_mass.*at most 1000 kg"):
        load_identified(f)


def test_a_non_periodic_log_names_the_sidecar_key(tmp_path):
    from ident.workflow.identify_run import identify_log

    path = write_log(make_log(period=None), tmp_path / "np.csv")
    with pytest.raises(LogFormatError, match="profile.period_s is null") as ei:
        identify_log(path)
    assert "pass period=" not in str(ei.value) and "np.csv" in str(ei.value)


@pytest.mark.parametrize("cell", ["\u0661\u0662", "\uff11.5", "\u22120.5"])
def test_non_ascii_digits_in_a_csv_cell_are_located(csv_log, cell):
    lines = csv_log.read_text().splitlines()
    row = lines[5].split(",")
    row[4] = cell
    lines[5] = ",".join(row)
    csv_log.write_text("\n".join(lines) + "\n")
    err = _kind(csv_log, "non_numeric", "tau1_Nm", "CSV line 6")
    assert err.sample == 4


def test_the_sidecar_example_in_the_docs_is_accepted():
    import re
    from pathlib import Path

    from ident.logs.validate import check_meta
    from ident.model.params_io import params_from_json_dict

    text = (Path(__file__).resolve().parents[2] / "docs" / "log-format.md").read_text()
    block = re.search(r"Example \(written by `write_log`\):\n\n```json\n(.*?)```", text, re.S)
    meta = json.loads(block.group(1))
    meta["units"] = {c: u for c, u in meta["units"].items() if c != "..."}
    from ident.logs.validate import UNITS

    meta["units"] = dict(UNITS)  # the example abbreviates the 18 units with "..."
    checked = check_meta(meta, "docs example")
    if checked["true_params"] is not None:  # identify builds the truth from it
        params_from_json_dict(checked["true_params"], "docs example")


def test_forward_kinematics_failures_name_the_log(tmp_path, monkeypatch):
    import ident.workflow.identify_run as run_mod
    from ident.workflow.prepare import PrepConfig
    from ident.workflow.signal import FKError

    def failing(*_a, **_k):
        raise FKError("forward kinematics failed at sample 7 (theta = ...)")

    monkeypatch.setattr(run_mod, "prepare_data", failing)
    path = write_log(make_log(), tmp_path / "fk.csv")
    with pytest.raises(FKError, match=r"fk\.csv: forward kinematics failed at sample 7"):
        run_mod.identify_log(path, prep=PrepConfig(cutoff_hz=50.0, holdout_cycles=0))


def test_the_shipped_example_configs_load_and_the_help_points_at_them(capsys):
    from pathlib import Path

    import experiments
    from experiments.cli.app import build_parser
    from experiments.cli.config import PipelineConfig, load_config

    files = sorted((Path(experiments.__file__).parent / "configs").glob("*.toml"))
    assert [f.name for f in files] == ["default.toml", "precise-reversals.toml", "quick.toml"]
    cfgs = {f.name: load_config(f) for f in files}
    assert cfgs["default.toml"] == PipelineConfig()  # every default written out, unchanged
    assert cfgs["quick.toml"].generate.cycles == 6
    with pytest.raises(SystemExit):
        build_parser().parse_args(["pipeline", "--help"])
    assert "experiments/configs/" in " ".join(capsys.readouterr().out.split())


def test_identify_options_and_the_toml_keys_agree():
    """Each [identify] key is an ``hipsim identify`` option of the same name and default."""
    import dataclasses

    from experiments.cli.app import build_parser
    from experiments.cli.cmd_identify import _guard_s
    from experiments.cli.config import IdentifyConfig

    args = build_parser().parse_args(["identify", "DATA", "--out", "RUN"])
    d = IdentifyConfig()
    for f in dataclasses.fields(IdentifyConfig):
        if f.name == "methods":  # --method; identify runs wls alone by default (its help says why)
            continue
        if f.name == "torque_gains":
            assert (not args.no_torque_gains) == d.torque_gains
        elif f.name == "reversal_guard_s":
            assert _guard_s(args) == d.reversal_guard_s
        else:
            assert getattr(args, f.name) == getattr(d, f.name), f.name
