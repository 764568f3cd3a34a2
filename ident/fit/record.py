"""Validation of fit exports (schema ``hipsim.fit/1``): :func:`fit_from_dict`, :class:`FitRecord`.

The layout is documented in :mod:`ident.fit.export`, which writes it and re-exports these names.
Every check names the source (file), the entry and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.core.errors import HipsimInputError
from ident.fit.codes import IdentCode
from ident.model.params import Params
from ident.model.params_io import ParamsFileError, check_keys, numeric_array, params_from_json_dict
from ident.model.regressor import (
    IdentSpec,
    coordinate_names,
    coordinate_units,
    linear_coords,
    nonlinear_values,
)

__all__ = ["FIT_SCHEMA", "FitFileError", "FitRecord", "fit_from_dict"]

FIT_SCHEMA = "hipsim.fit/1"
_CONSISTENCY_RTOL = 1e-9

_TOP = ("schema", "created_utc", "software", "dataset", "method", "result", "spec",
        "identified", "covariance", "not_identified", "identifiability", "load_law",
        "residuals", "params")
_KEYS = {
    "software": ("name", "version"),
    "dataset": ("content_hash", "n_samples"),
    "method": ("name", "settings", "prior"),
    "result": ("code", "code_name", "message", "iterations", "elapsed_s"),
    "spec": ("linear", "nonlinear"),
    "identified": ("name", "unit", "combination", "value", "std", "ci95", "rel_std", "nominal"),
    "covariance": ("names", "matrix"),
    "not_identified": ("name", "unit", "fixed_value", "reason"),
    "identifiability": ("rank", "n_coordinates", "condition_number", "rank_rtol", "weak_rtol",
                        "base", "dependent", "lumping", "singular_values", "weak", "notes"),
    "load_law": ("identifiable", "c_F_m", "c_0_Nm", "fixed", "derived", "note"),
    "load_law.fixed": ("hip_radius_m", "thrust_radius_m", "platform_mass_kg"),
    "load_law.derived": ("hip_mu", "thrust_mu"),
    "residuals": ("rms_Nm", "nrms", "nrms_total", "max_abs_Nm", "sigma_Nm"),
    "prior": ("rel_std", "mean"),
}


class FitFileError(HipsimInputError):
    """A fit export is malformed or inconsistent (the message names file and entry)."""


@dataclass(frozen=True)
class FitRecord:
    """Everything in an export besides the parameter pytree (host types, SI units).

    Attributes mirror the file layout of the module docstring: ``identified`` and
    ``not_identified`` are tuples of dicts, ``covariance`` a (K, K) array in the order of
    ``names``; ``code`` is an :class:`~ident.fit.codes.IdentCode`.
    """

    schema: str
    created_utc: str
    software_version: str
    dataset_hash: str
    n_samples: int
    method: str
    settings: dict
    prior: dict | None
    code: IdentCode
    message: str
    iterations: int
    elapsed_s: float
    spec: IdentSpec
    names: tuple[str, ...]
    units: tuple[str, ...]
    identified: tuple[dict, ...]
    covariance: np.ndarray
    not_identified: tuple[dict, ...]
    identifiability: dict
    load_law: dict | None
    residuals: dict




# --------------------------------------------------------------------------- loading


def _err(src, where, msg) -> FitFileError:
    return FitFileError(f"{src}: {where}: {msg}")


def _keys(src, where, d, required):
    check_keys(src, where, d, required, error=FitFileError)


def _num(src, where, v, shape=()):
    return numeric_array(src, where, v, shape, error=FitFileError)


def _str(src, where, v):
    if not isinstance(v, str):
        raise _err(src, where, f"expected a string, got {type(v).__name__} {v!r}")
    return v


def _spec_from(src, d) -> IdentSpec:
    _keys(src, "spec", d, _KEYS["spec"])
    try:
        return IdentSpec(linear=tuple((e[0], tuple(e[1])) for e in d["linear"]),
                         nonlinear=tuple((e[0], tuple(e[1])) for e in d["nonlinear"]))
    except (ValueError, TypeError, IndexError, KeyError) as err:
        raise _err(src, "spec", str(err)) from None


def fit_from_dict(d, source: str = "<dict>") -> tuple[Params, FitRecord]:
    """Validate an export document and return ``(params, record)`` (see :func:`load_fit`)."""
    src = source
    if isinstance(d, dict) and "schema" in d and d["schema"] != FIT_SCHEMA:  # before the keys
        raise _err(src, "schema", f"expected {FIT_SCHEMA!r} (an identification export), got "
                   f"{d['schema']!r}")
    _keys(src, "top level", d, _TOP)
    if d["schema"] != FIT_SCHEMA:
        raise _err(src, "schema", f"expected {FIT_SCHEMA!r}, got {d['schema']!r}")
    created = _str(src, "created_utc", d["created_utc"])
    for k in ("software", "dataset", "method", "result", "covariance", "identifiability",
              "residuals"):
        _keys(src, k, d[k], _KEYS[k])
    version = _str(src, "software.version", d["software"]["version"])
    dhash = _str(src, "dataset.content_hash", d["dataset"]["content_hash"])
    n = d["dataset"]["n_samples"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise _err(src, "dataset.n_samples", f"expected a positive integer, got {n!r}")
    spec = _spec_from(src, d["spec"])
    res = d["result"]
    try:
        code = IdentCode(res["code"])
    except (ValueError, TypeError):
        raise _err(src, "result.code", f"unknown result code {res['code']!r}; expected one of "
                   f"{[int(c) for c in IdentCode]}") from None
    if res["code_name"] != code.name:
        raise _err(src, "result.code_name", f"{res['code_name']!r} does not match code "
                   f"{int(code)} ({code.name})")
    meth = d["method"]
    if meth["prior"] is not None:
        _keys(src, "method.prior", meth["prior"], _KEYS["prior"])
    if not isinstance(meth["settings"], dict):
        raise _err(src, "method.settings", "expected a mapping")
    try:
        params = params_from_json_dict(d["params"], source=f"{src}: params")
    except ParamsFileError as err:
        raise FitFileError(str(err)) from None

    # identified quantities: names and units must be those the spec defines
    all_names = coordinate_names(spec) + coordinate_names(spec, "nonlinear")
    all_units = dict(zip(all_names, coordinate_units(spec) + coordinate_units(spec, "nonlinear"),
                         strict=True))
    if not isinstance(d["identified"], list) or not d["identified"]:
        raise _err(src, "identified", "expected a non-empty list")
    names, units, ident = [], [], []
    for k, e in enumerate(d["identified"]):
        where = f"identified[{k}]"
        _keys(src, where, e, _KEYS["identified"])
        name = _str(src, f"{where}.name", e["name"])
        if name not in all_units:
            raise _err(src, f"{where}.name", f"{name!r} is not a coordinate of the spec "
                       f"({list(all_names)})")
        where = f"identified[{k}] ({name})"
        if e["unit"] != all_units[name]:
            raise _err(src, f"{where}.unit",
                       f"expected unit {all_units[name]!r} (SI), got {e['unit']!r}")
        entry = {"name": name, "unit": e["unit"],
                 "combination": _str(src, f"{where}.combination", e["combination"])}
        for f in ("value", "std", "nominal"):
            entry[f] = float(_num(src, f"{where}.{f}", e[f]))
        entry["ci95"] = tuple(_num(src, f"{where}.ci95", e["ci95"], (2,)).tolist())
        entry["rel_std"] = None if e["rel_std"] is None else float(
            _num(src, f"{where}.rel_std", e["rel_std"]))
        names.append(name)
        units.append(e["unit"])
        ident.append(entry)
    cov_d = d["covariance"]
    if cov_d["names"] != names:
        raise _err(src, "covariance.names", f"expected the identified names {names}, got "
                   f"{cov_d['names']!r}")
    cov = _num(src, "covariance.matrix", cov_d["matrix"], (len(names), len(names)))
    if not np.array_equal(cov, cov.T):
        raise _err(src, "covariance.matrix", "not symmetric")

    idf = d["identifiability"]
    base_names = list(idf["base"])
    dep_names = list(idf["dependent"])
    if names[: len(base_names)] != base_names:
        raise _err(src, "identifiability.base", f"{base_names} does not match the identified "
                   f"names {names}")
    coord = coordinate_names(spec)
    for nm in base_names + dep_names:
        if nm not in coord:
            raise _err(src, "identifiability", f"{nm!r} is not a linear coordinate of the spec")
    lump = _num(src, "identifiability.lumping", idf["lumping"] if dep_names else [],
                (len(base_names), len(dep_names)) if dep_names else (0,))
    lump = lump.reshape(len(base_names), len(dep_names))
    nid = d["not_identified"]
    if not isinstance(nid, list):
        raise _err(src, "not_identified", "expected a list")
    not_identified = []
    for k, e in enumerate(nid):
        where = f"not_identified[{k}]"
        _keys(src, where, e, _KEYS["not_identified"])
        nm = _str(src, f"{where}.name", e["name"])
        if nm not in coord:
            raise _err(src, f"{where}.name", f"{nm!r} is not a linear coordinate of the spec")
        unit = dict(zip(coord, coordinate_units(spec), strict=True))[nm]
        if e["unit"] != unit:
            raise _err(src, f"{where} ({nm}).unit", f"expected unit {unit!r} (SI), got "
                       f"{e['unit']!r}")
        not_identified.append({"name": nm, "unit": e["unit"], "fixed_value": float(
            _num(src, f"{where}.fixed_value", e["fixed_value"])),
            "reason": _str(src, f"{where}.reason", e["reason"])})
    if [e["name"] for e in not_identified] != dep_names:
        raise _err(src, "not_identified", f"names {[e['name'] for e in not_identified]} do not "
                   f"match identifiability.dependent {dep_names}")

    # integrity: the parameters must reproduce the exported base values
    theta = np.asarray(linear_coords(spec, params))
    bi = [coord.index(nm) for nm in base_names]
    di = [coord.index(nm) for nm in dep_names]
    beta = theta[bi] + (lump @ theta[di] if di else 0.0)
    est = np.concatenate([beta, np.asarray(nonlinear_values(spec, params))])
    vals = np.asarray([e["value"] for e in ident])
    if est.shape != vals.shape:
        raise _err(src, "identified", f"{vals.size} entries, the spec and identifiability "
                   f"define {est.size}")
    tol = _CONSISTENCY_RTOL * np.maximum(np.abs(vals), np.abs(est)) + 1e-300
    bad = np.flatnonzero(np.abs(est - vals) > tol)
    if bad.size:
        k = int(bad[0])
        raise _err(src, f"identified[{k}] ({names[k]}).value",
                   f"{vals[k]!r} is not reproduced by params ({est[k]!r}): the file was edited "
                   "or corrupted")
    for k, e in enumerate(not_identified):
        if e["fixed_value"] != theta[di[k]]:
            raise _err(src, f"not_identified[{k}] ({e['name']}).fixed_value",
                       f"{e['fixed_value']!r} differs from params ({theta[di[k]]!r})")

    rsd = d["residuals"]
    residuals = {k: (_num(src, f"residuals.{k}", rsd[k]).item() if k == "nrms_total" else
                     tuple(_num(src, f"residuals.{k}", rsd[k], (3,)).tolist()))
                 for k in _KEYS["residuals"]}
    load_law = d["load_law"]
    if load_law is not None:
        _keys(src, "load_law", load_law, _KEYS["load_law"])
        _keys(src, "load_law.fixed", load_law["fixed"], _KEYS["load_law.fixed"])
        _keys(src, "load_law.derived", load_law["derived"], _KEYS["load_law.derived"])
    record = FitRecord(
        schema=FIT_SCHEMA, created_utc=created, software_version=version, dataset_hash=dhash,
        n_samples=n, method=_str(src, "method.name", meth["name"]), settings=meth["settings"],
        prior=meth["prior"], code=code, message=_str(src, "result.message", res["message"]),
        iterations=int(_num(src, "result.iterations", res["iterations"])),
        elapsed_s=float(_num(src, "result.elapsed_s", res["elapsed_s"])), spec=spec,
        names=tuple(names), units=tuple(units), identified=tuple(ident), covariance=cov,
        not_identified=tuple(not_identified), identifiability=idf, load_law=load_law,
        residuals=residuals)
    return params, record
