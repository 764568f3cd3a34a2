"""Export of a fit (JSON or YAML, schema ``hipsim.fit/1``) and a feedforward torque table (CSV).

File layout (SI units throughout; every number is written with Python's shortest round-trip
representation, so loading gives back bit-identical values)::

    schema: hipsim.fit/1
    created_utc: 2026-01-01T12:00:00Z
    software: {name: hipsim, version: 0.1.0}
    dataset: {content_hash: "sha256:...", n_samples: 20000}
    method: {name: wls, settings: {...the solver's fields...}, prior: null | {rel_std: 0.5,
             mean: nominal | custom}}
    result: {code: 0, code_name: SUCCESS, message: ..., iterations: 1, elapsed_s: 0.8}
    spec: {linear: [[platform_inertia, [0]], ...], nonlinear: [[screw_width, []], ...]}
    identified:              # the base parameters (identifiable combinations), then widths
      - {name: c_F, unit: m, combination: "c_F [m] (...)", value: ..., std: ...,
         ci95: [lo, hi], rel_std: ..., nominal: ...}
    covariance: {names: [...], matrix: [[...]]}   # entry (i, j) in unit_i * unit_j
    not_identified:          # coordinates the data cannot separate: kept at nominal
      - {name: lever_mass, unit: kg, fixed_value: 1.43, reason: "..."}
    identifiability: {rank, n_coordinates, condition_number, rank_rtol, weak_rtol,
                      base: [...], dependent: [...], lumping: [[...]],
                      singular_values: [...], weak: [...], notes: [...]}
    load_law: null | {identifiable: [c_F, c_0], c_F_m: ..., c_0_Nm: ...,
                      fixed: {hip_radius_m, thrust_radius_m, platform_mass_kg (ASSUMED)},
                      derived: {hip_mu, thrust_mu}, note: ...}
    residuals: {rms_Nm: [3], nrms: [3], nrms_total, max_abs_Nm: [3], sigma_Nm: [3]}
    params: {...the hipsim.params/1 document of ident.params_io...}

The eq. 16 friction is exported as what the data determine, c_F and c_0 (``identified``,
``load_law``); ``params`` holds the hip_mu and thrust_mu computed from them with the fixed
radii and the ASSUMED platform mass, so that the parameter pytree reproduces the fitted
torques exactly.

Loading (:func:`load_fit`) rejects, with a message naming the file and the entry: unknown or
missing keys at any level, a wrong schema, a unit that differs from the expected SI unit, wrong
shapes, non-finite numbers, a covariance that is not symmetric, and ``params`` whose base
parameters do not reproduce the ``identified`` values (a tampered value).
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import yaml

from ident.core.atomic import atomic_write_text
from ident.core.errors import input_boundary
from ident.core.version import software_info
from ident.fit.codes import IdentCode
from ident.fit.feedforward import FEEDFORWARD_HEADER, feedforward_table
from ident.fit.record import (
    FIT_SCHEMA,
    FitFileError,
    FitRecord,
    fit_from_dict,
)
from ident.fit.result import FitResult
from ident.model.params import Params
from ident.model.params_io import params_to_json_dict
from ident.model.regressor import coordinate_names, linear_coords

__all__ = [
    "FIT_SCHEMA",
    "FitFileError",
    "FitRecord",
    "export_fit",
    "fit_to_dict",
    "load_fit",
    "fit_from_dict",
    "feedforward_table",
    "FEEDFORWARD_HEADER",
]


def _f(x) -> float:
    return float(x)


def _fl(a) -> list:
    return np.asarray(a, dtype=np.float64).tolist()


def fit_to_dict(fit: FitResult, dataset_hash: str | None = None,
                created_utc: str | None = None) -> dict:
    """The export document of ``fit`` (plain Python types; see the module docstring).

    Raises:
        ParamsFileError: ``fit.params`` is not physical (for example a NONPHYSICAL fit).
    """
    rep = fit.report
    spec = fit.spec
    identified = []
    for k, name in enumerate(fit.names):
        identified.append({
            "name": name, "unit": fit.units[k], "combination": fit.descriptions[k],
            "value": _f(fit.theta[k]), "std": _f(fit.std[k]), "ci95": _fl(fit.ci95[k]),
            "rel_std": _f(fit.rel_std[k]) if np.isfinite(fit.rel_std[k]) else None,
            "nominal": _f(fit.nominal[k])})
    theta_fixed = np.asarray(linear_coords(spec, fit.params))
    not_identified = [
        {"name": rep.names[d], "unit": rep.units[d], "fixed_value": _f(theta_fixed[d]),
         "reason": rep.null_descriptions[m]} for m, d in enumerate(rep.dependent)]
    load_law = None
    if spec.load_law_pair:
        p = fit.params
        names = coordinate_names(spec)
        load_law = {
            "identifiable": ["c_F", "c_0"],
            "c_F_m": _f(theta_fixed[names.index("c_F")]),
            "c_0_Nm": _f(theta_fixed[names.index("c_0")]),
            "fixed": {"hip_radius_m": _f(p.hip_radius), "thrust_radius_m": _f(p.thrust_radius),
                      "platform_mass_kg": _f(p.platform_mass)},
            "derived": {"hip_mu": _f(p.hip_mu), "thrust_mu": _f(p.thrust_mu)},
            "note": ("only c_F = r_h mu_h + r_t mu_t and c_0 = r_t mu_t m_m g are identified;"
                     " hip_mu and thrust_mu follow from them with the fixed radii and the "
                     "ASSUMED platform mass (eq. 16, F_e >= 0)")}
    rs = fit.residuals
    prior = None
    if fit.prior is not None:
        prior = {"rel_std": _f(fit.prior.rel_std),
                 "mean": "nominal" if fit.prior.mean is None else "custom"}
    return {
        "schema": FIT_SCHEMA,
        "created_utc": created_utc or datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "software": software_info(),
        "dataset": {"content_hash": str(dataset_hash or fit.dataset_hash),
                    "n_samples": int(fit.n_samples)},
        "method": {"name": fit.method, "settings": fit.solver.to_dict(), "prior": prior},
        "result": {"code": int(fit.code), "code_name": fit.code.name, "message": fit.message,
                   "iterations": int(fit.iterations), "elapsed_s": _f(fit.elapsed_s)},
        "spec": {"linear": [[f, list(i)] for f, i in spec.linear],
                 "nonlinear": [[f, list(i)] for f, i in spec.nonlinear]},
        "identified": identified,
        "covariance": {"names": list(fit.names), "matrix": _fl(fit.cov)},
        "not_identified": not_identified,
        "identifiability": {
            "rank": int(rep.rank), "n_coordinates": len(rep.names),
            "condition_number": _f(rep.condition_number), "rank_rtol": _f(rep.rtol),
            "weak_rtol": _f(rep.weak_rtol), "base": list(rep.base_names),
            "dependent": list(rep.dependent_names),
            "lumping": _fl(rep.lumping.reshape(len(rep.base), len(rep.dependent))),
            "singular_values": _fl(rep.singular_values), "weak": list(rep.weak),
            "notes": list(rep.notes)},
        "load_law": load_law,
        "residuals": {"rms_Nm": _fl(rs.rms), "nrms": _fl(rs.nrms),
                      "nrms_total": _f(rs.nrms_total), "max_abs_Nm": _fl(rs.max_abs),
                      "sigma_Nm": _fl(rs.sigma)},
        "params": params_to_json_dict(fit.params, description=f"hipsim fit ({fit.method})"),
    }


def export_fit(fit: FitResult, path, format: str = "json", overwrite: bool = False,
               dataset_hash: str | None = None, allow_failed: bool = False) -> Path:
    """Write ``fit`` to a JSON or YAML file atomically (schema ``hipsim.fit/1``).

    Args:
        fit: the result of :func:`ident.fit.driver.identify`.
        path: target file; its folder must exist.
        format: "json" or "yaml".
        overwrite: replace an existing file (otherwise an existing file is an error).
        dataset_hash: recorded data set identifier (default ``fit.dataset_hash``).
        allow_failed: also write DIVERGED / FAILED fits (their parameters are finite, but
            not a converged estimate); refused by default.

    Returns:
        The path written.

    Raises:
        ValueError: unknown format; a NONPHYSICAL fit; a DIVERGED / FAILED fit without
            ``allow_failed`` (nothing is written).
        FileExistsError: ``path`` exists and ``overwrite`` is False.
        ParamsFileError: the fitted parameters fail :func:`ident.model.params_io.validate_params`.
    """
    if format not in ("json", "yaml"):
        raise ValueError(f"format: expected 'json' or 'yaml', got {format!r}")
    if fit.code in (IdentCode.DIVERGED, IdentCode.FAILED) and not allow_failed:
        raise ValueError(f"export_fit: refusing to write a {fit.code.name} fit ({fit.message});"
                         " pass allow_failed=True to write it anyway")
    if fit.code == IdentCode.NONPHYSICAL:
        raise ValueError(
            f"export_fit: the fit is NONPHYSICAL ({fit.message}); its parameter pytree is not a "
            "valid parameter set. Use a prior (Prior), method 'lm' or 'adam' (positive by "
            "construction), or data that excite the weak parameters")
    d = fit_to_dict(fit, dataset_hash)
    if format == "json":
        text = json.dumps(d, indent=2, allow_nan=False) + "\n"
    else:
        text = yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=100)
    return atomic_write_text(path, text, overwrite=overwrite)


def load_fit(path) -> tuple[Params, FitRecord]:
    """Read and validate a fit export (JSON, or YAML for ``.yaml`` / ``.yml``).

    Returns:
        ``(params, record)``: the parameter pytree (bit-identical to the fit's) and the rest.

    Raises:
        FileNotFoundError: no such file.
        FitFileError: malformed or inconsistent file (names the file and the entry).
    """
    path = Path(path)
    with input_boundary(lambda detail: FitFileError(f"{path}: fit file {detail}")):
        return _load_fit(path)


def _load_fit(path: Path) -> tuple[Params, FitRecord]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such fit file") from None
    try:
        if path.suffix.lower() in (".yaml", ".yml"):
            d = yaml.safe_load(text)
        else:
            d = json.loads(text)
    except (json.JSONDecodeError, yaml.YAMLError) as err:
        raise FitFileError(f"{path}: not valid {path.suffix.lstrip('.') or 'JSON'} ({err})"
                           ) from None
    return fit_from_dict(d, source=str(path))
