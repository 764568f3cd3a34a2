"""Fit exports (JSON/YAML), their validation, and the feedforward table.

Truth from round trips: an export read back gives bit-identical parameters, covariance and
intervals; every edit of a value, unit or key is caught with a message naming the entry; the
feedforward CSV holds exactly the torques of the checked inverse dynamics.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import importlib.metadata
import json
import os
from datetime import datetime

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

import ident
from ident.fit.data import IdentData
from ident.fit.driver import IdentCode, Prior, content_hash, identify
from ident.fit.export import (
    FEEDFORWARD_HEADER,
    FitFileError,
    export_fit,
    feedforward_table,
    fit_to_dict,
    load_fit,
)
from ident.fit.solvers import WeightedLeastSquares
from ident.model.dynamics import inverse_dynamics
from ident.model.params import FIELD_DOCS
from ident.model.regressor import predict_torque


def _data(seed=0) -> IdentData:
    p = ident.default_params()
    p = p.replace(slider_mass=3.2, hip_mu=0.08, thrust_mu=0.03,
                  screw_coulomb=[0.12, 0.10, 0.09], screw_viscous=[1.8e-3, 1.5e-3, 2.2e-3])
    prof = ident.iso14242_walking()
    q, qd, qdd, f = prof(prof.sample(400, 2.0))
    tau = predict_torque(p, q, qd, qdd, f)
    tau = tau + 0.02 * jax.random.normal(jax.random.PRNGKey(seed), tau.shape)
    return IdentData(*(np.asarray(a) for a in (q, qd, qdd, f, tau)))


@pytest.fixture(scope="module")
def data():
    return _data()


@pytest.fixture(scope="module")
def fit(data):
    # default selection (with its non-identifiable lever entries and the eq. 16 pair) and a
    # prior, so every section of the file is populated
    f = identify(data, WeightedLeastSquares(), prior=Prior(rel_std=0.5))
    assert f.code == IdentCode.SUCCESS, f.message
    return f


def _same_params(a, b):
    assert a.conv == b.conv
    for name in FIELD_DOCS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert np.array_equal(x.view(np.int64), y.view(np.int64)), name  # bit-exact


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["json", "yaml"])
def test_round_trip_is_exact(fit, data, tmp_path, fmt):
    path = export_fit(fit, tmp_path / f"fit.{fmt}", format=fmt)
    params, rec = load_fit(path)
    _same_params(params, fit.params)
    assert rec.names == fit.names and rec.units == fit.units
    assert np.array_equal(rec.covariance, fit.cov)
    assert [e["value"] for e in rec.identified] == fit.theta.tolist()
    assert [list(e["ci95"]) for e in rec.identified] == fit.ci95.tolist()
    assert rec.code == IdentCode.SUCCESS and rec.method == "wls" and rec.spec == fit.spec
    assert rec.prior == {"rel_std": 0.5, "mean": "nominal"}
    assert rec.settings == fit.solver.to_dict()
    assert rec.dataset_hash == content_hash(data) and rec.n_samples == data.n_samples
    assert rec.software_version == importlib.metadata.version("hipsim")
    assert rec.created_utc.endswith("Z")
    datetime.strptime(rec.created_utc, "%Y-%m-%dT%H:%M:%SZ")
    assert [e["name"] for e in rec.not_identified] == list(fit.report.dependent_names)
    # the controller's view: identical torques from the loaded pytree
    st = tuple(jnp.asarray(a) for a in data[:4])
    assert np.array_equal(np.asarray(predict_torque(params, *st)),
                          np.asarray(predict_torque(fit.params, *st)))


@pytest.mark.slow
def test_load_law_is_recorded_as_identifiable_combinations(fit):
    d = fit_to_dict(fit)
    law = d["load_law"]
    assert law["identifiable"] == ["c_F", "c_0"]
    p = fit.params
    c_f = float(p.hip_radius * p.hip_mu + p.thrust_radius * p.thrust_mu)
    assert law["c_F_m"] == pytest.approx(c_f, rel=1e-15)  # same numbers, one re-association
    assert law["derived"] == {"hip_mu": float(p.hip_mu), "thrust_mu": float(p.thrust_mu)}
    assert law["fixed"]["platform_mass_kg"] == 20.0 and "ASSUMED" in law["note"]
    assert "ASSUMED" in d["params"]["fields"]["platform_mass"]["doc"]


@pytest.mark.slow
def test_refuses_to_overwrite(fit, tmp_path):
    path = export_fit(fit, tmp_path / "fit.json")
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        export_fit(fit, path)
    assert path.read_bytes() == before
    export_fit(fit, path, overwrite=True)
    assert sorted(os.listdir(tmp_path)) == ["fit.json"]  # no temporary file left behind
    with pytest.raises(ValueError, match="format"):
        export_fit(fit, tmp_path / "fit.toml", format="toml")


@pytest.mark.slow
@pytest.mark.parametrize("code", [IdentCode.DIVERGED, IdentCode.FAILED, IdentCode.NONPHYSICAL])
def test_refuses_failed_fits(fit, tmp_path, code):
    bad = dataclasses.replace(fit, code=code, message="test")
    with pytest.raises(ValueError, match=code.name):
        export_fit(bad, tmp_path / "fit.json")
    assert os.listdir(tmp_path) == []


def _first(d, name):
    return next(e for e in d["identified"] if e["name"] == name)


def _tamper_unknown_top(d):
    d["comment"] = "hi"


def _tamper_unknown_entry_key(d):
    d["identified"][0]["confidence"] = 0.9


def _tamper_wrong_unit(d):
    _first(d, "slider_mass")["unit"] = "g"


def _tamper_wrong_param_unit(d):
    d["params"]["fields"]["screw_inertia"]["unit"] = "kg mm^2"


def _tamper_missing_section(d):
    del d["covariance"]


def _tamper_missing_param_field(d):
    del d["params"]["fields"]["screw_viscous"]


def _tamper_missing_entry_field(d):
    del _first(d, "c_F")["std"]


def _tamper_value(d):
    _first(d, "c_0")["value"] *= 1.0 + 1e-6


def _tamper_param_leaf(d):
    d["params"]["fields"]["slider_mass"]["value"] = 3.3


def _tamper_schema(d):
    d["schema"] = "hipsim.fit/0"


def _tamper_covariance(d):
    d["covariance"]["matrix"][0][1] += 1e-9


def _tamper_code(d):
    d["result"]["code_name"] = "DIVERGED"


def _tamper_nan(d):
    _first(d, "screw_inertia")["std"] = float("nan")


def _tamper_huge_int(d):
    _first(d, "screw_inertia")["std"] = 10**400  # valid JSON, no float64


TAMPERS = [
    (_tamper_unknown_top, r"top level: unknown key\(s\) \['comment'\]"),
    (_tamper_unknown_entry_key, r"identified\[0\]: unknown key\(s\) \['confidence'\]"),
    (_tamper_wrong_unit, r"identified\[\d+\] \(slider_mass\)\.unit: expected unit 'kg'"),
    (_tamper_wrong_param_unit, r"field 'screw_inertia': expected unit 'kg m\^2'"),
    (_tamper_missing_section, r"top level: missing key\(s\) \['covariance'\]"),
    (_tamper_missing_param_field, r"fields: missing key\(s\) \['screw_viscous'\]"),
    (_tamper_missing_entry_field, r"identified\[\d+\]: missing key\(s\) \['std'\]"),
    (_tamper_value, r"identified\[\d+\] \(c_0\)\.value: .* not reproduced by params"),
    (_tamper_param_leaf, r"\(slider_mass\)\.value: .* not reproduced by params"),
    (_tamper_schema, r"schema: expected 'hipsim.fit/1'"),
    (_tamper_covariance, r"covariance.matrix: not symmetric"),
    (_tamper_code, r"result.code_name: 'DIVERGED' does not match code 0"),
    (_tamper_nan, r"\(screw_inertia\)\.std: expected finite numbers"),
    (_tamper_huge_int, r"\(screw_inertia\)\.std: expected finite numbers, got an integer beyond"),
]


@pytest.mark.slow
@pytest.mark.parametrize("tamper, match", TAMPERS, ids=[t.__name__[8:] for t, _ in TAMPERS])
def test_tampered_export_is_rejected(fit, tmp_path, tamper, match):
    d = copy.deepcopy(fit_to_dict(fit))
    tamper(d)
    path = tmp_path / "fit.json"
    path.write_text(json.dumps(d))  # allow_nan: the NaN case must reach the validator
    with pytest.raises(FitFileError, match=match) as err:
        load_fit(path)
    assert str(path) in str(err.value)  # the file is named


@pytest.mark.slow
def test_tampered_yaml_is_rejected(fit, tmp_path):
    d = fit_to_dict(fit)
    _first(d, "c_F")["unit"] = "mm"
    path = tmp_path / "fit.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(FitFileError, match=r"\(c_F\)\.unit: expected unit 'm'"):
        load_fit(path)
    path.write_text("schema: [unclosed")
    with pytest.raises(FitFileError, match="not valid yaml"):
        load_fit(path)
    with pytest.raises(FileNotFoundError, match="no such fit file"):
        load_fit(tmp_path / "missing.json")


@pytest.mark.slow
def test_feedforward_table(fit, tmp_path):
    prof = ident.iso14242_walking()
    path = feedforward_table(fit.params, prof, 50, tmp_path / "ff.csv")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == FEEDFORWARD_HEADER
    tab = np.asarray(rows[1:], dtype=np.float64)
    assert tab.shape == (50, 9)
    np.testing.assert_array_equal(tab[:, 0], np.arange(50) / 50)
    q, qd, qdd, f = prof(jnp.asarray(tab[:, 1]))
    # the table's float64 torques against the jitted torque at the read-back times: a few
    # ulp of ~0.5 N m (1e-15), since XLA may vectorise a batch of another size differently
    np.testing.assert_allclose(tab[:, 6:], np.asarray(predict_torque(fit.params, q, qd, qdd, f)),
                               rtol=0, atol=1e-15)
    # and they are the checked inverse dynamics' (a separately compiled program: XLA may
    # re-associate sums, a few ulp of ~0.5 N m)
    tau = np.asarray(inverse_dynamics(fit.params, q, qd, qdd, f).tau)
    np.testing.assert_allclose(tab[:, 6:], tau, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(tab[:, 2:5], np.asarray(q))
    np.testing.assert_array_equal(tab[:, 5], np.asarray(f))
    with pytest.raises(FileExistsError):
        feedforward_table(fit.params, prof, 50, path)
    with pytest.raises(ValueError, match="n_phase"):
        feedforward_table(fit.params, prof, 1, tmp_path / "x.csv")


@pytest.mark.slow
def test_feedforward_from_a_loaded_export_is_identical(fit, tmp_path):
    params, _ = load_fit(export_fit(fit, tmp_path / "fit.json"))
    prof = ident.iso14242_walking()
    a = feedforward_table(fit.params, prof, 50, tmp_path / "a.csv")
    b = feedforward_table(params, prof, 50, tmp_path / "b.csv")
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.slow
def test_content_hash_sees_one_ulp(data):
    h = content_hash(data)
    assert h == content_hash(IdentData(*(np.array(a) for a in data)))
    tau = np.array(data.tau)
    tau[7, 2] = np.nextafter(tau[7, 2], np.inf)
    assert content_hash(data._replace(tau=tau)) != h
