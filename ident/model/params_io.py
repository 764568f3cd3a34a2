"""Saving and loading the :class:`~ident.model.params.Params` pytree as JSON, with checks.

Schema ``hipsim.params/1``, every value in SI with its unit; loading validates everything
(:class:`ParamsFileError`), saving is atomic. The file format is described in docs/model.md,
section "ident.model.params_io".
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ident.core.atomic import atomic_write_text
from ident.core.errors import HipsimInputError, input_boundary
from ident.core.jsonfile import read_json
from ident.model.params import ASSUMED_FIELDS, FIELD_DOCS, Conventions, Params
from ident.model.workspace import check_workspace

__all__ = [
    "SCHEMA",
    "ParamsFileError",
    "params_to_json_dict",
    "params_from_json_dict",
    "save_params",
    "load_params",
    "validate_params",
]

SCHEMA = "hipsim.params/1"
_TOP_REQUIRED = ("schema", "units", "conventions", "fields")
_TOP_OPTIONAL = ("description",)
_ENTRY_REQUIRED = ("value", "unit")
_ENTRY_OPTIONAL = ("doc",)

# Physical-range rules, by field. "positive": > 0; "nonneg": >= 0.
_POSITIVE = (
    "lever_length", "platform_radius", "base_radius", "heights", "screw_lead",
    "omega_width", "slider_width", "screw_width", "screw_stribeck_velocity",
)
_NONNEG = (
    "gravity", "lever_mass", "lever_inertia", "slider_mass", "screw_inertia",
    "platform_inertia", "platform_mass", "hip_radius", "hip_mu", "thrust_radius", "thrust_mu",
    "spherical_coulomb", "spherical_viscous", "universal_coulomb", "universal_viscous",
    "slider_coulomb", "slider_viscous", "screw_coulomb", "screw_viscous", "screw_stribeck",
)
_PRINCIPAL_INERTIAS = ("lever_inertia", "platform_inertia")

# Plausibility ceilings by unit: orders of magnitude above anything on a hip simulator (its
# heaviest part is the 20 kg platform, its frame about 1 m, its torques below 5 N m), so they
# never bind a real rig, yet they stop a slip such as 1e30 kg before it overflows the
# dynamics or empties the workspace search of a comparison.
_CEILING_BY_UNIT = {
    "m": (10.0, "the machine is about 1 m across"),
    "kg": (1.0e3, "its heaviest part, the platform, is 20 kg"),
    "kg m^2": (1.0e2, "its largest inertia is 0.4 kg m^2"),
    "m/s^2": (100.0, "gravity is 9.8 m/s^2"),
    "1": (10.0, "friction coefficients are below 1"),
    "rad/s": (1.0e4, "the screws turn at most ~600 rad/s"),
    "N m": (1.0e3, "motor torques are below 5 N m"),
    "N m s/rad": (1.0e3, "viscous torques are below 5 N m at 600 rad/s"),
    "N": (1.0e5, "axial loads are below 3000 N"),
    "N s/m": (1.0e6, "slider speeds are about 1 m/s"),
    "m/s": (100.0, "slider speeds are about 1 m/s"),
}
assert set(_POSITIVE) | set(_NONNEG) == set(FIELD_DOCS), "every field needs a range rule"


class ParamsFileError(HipsimInputError):
    """A parameter file or object is malformed or non-physical.

    The message names the source (file path, ``"<dict>"`` or ``"<Params>"``), the field and
    what was expected.
    """


def _err(source, where, msg) -> ParamsFileError:
    return ParamsFileError(f"{source}: {where}: {msg}")


# --------------------------------------------------------------------------- writing


def _conventions_to_json(conv: Conventions) -> dict:
    out = {}
    for f in dataclasses.fields(Conventions):
        v = getattr(conv, f.name)
        out[f.name] = [float(x) for x in v] if isinstance(v, tuple) else v
    return out


def params_to_json_dict(params: Params, description: str | None = None) -> dict:
    """The JSON-ready dict of ``params`` (schema ``hipsim.params/1``, SI units).

    Args:
        params: the parameters; validated first (:func:`validate_params`).
        description: optional free text stored under ``"description"``.

    Returns:
        A dict of plain Python lists, floats and strings (format: docs/model.md).

    Raises:
        ParamsFileError: ``params`` fails :func:`validate_params`.
    """
    validate_params(params)
    fields = {}
    for name, (unit, _shape, doc) in FIELD_DOCS.items():
        value = np.asarray(getattr(params, name), dtype=np.float64).tolist()
        if name in ASSUMED_FIELDS and "ASSUMED" not in doc:
            doc = f"ASSUMED: {doc}"
        fields[name] = {"value": value, "unit": unit, "doc": doc}
    d = {
        "schema": SCHEMA,
        "units": "SI",
        "conventions": _conventions_to_json(params.conv),
        "fields": fields,
    }
    if description is not None:
        d["description"] = str(description)
    return d


def save_params(params: Params, path, overwrite: bool = False,
                description: str | None = None) -> Path:
    """Write ``params`` to a JSON file atomically.

    Args:
        params: the parameters (validated before anything is written).
        path: target file (``.json`` by convention); its folder must exist.
        overwrite: replace an existing file; otherwise an existing file is an error.
        description: optional free text stored in the file.

    Returns:
        The path written.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is False.
        ParamsFileError: ``params`` fails :func:`validate_params`.
    """
    text = json.dumps(params_to_json_dict(params, description), indent=2, allow_nan=False)
    return atomic_write_text(path, text + "\n", overwrite=overwrite)


# --------------------------------------------------------------------------- reading


def check_keys(source, where, d, required, optional=(), error=ParamsFileError):
    """Raise ``error("{source}: {where}: ...")`` unless ``d`` is a mapping with exactly the
    ``required`` keys plus any of the ``optional`` ones (shared by the fit-file loader)."""
    if not isinstance(d, dict):
        raise error(f"{source}: {where}: expected a mapping (JSON object), got "
                    f"{type(d).__name__}")
    unknown = sorted(set(d) - set(required) - set(optional))
    if unknown:
        raise error(f"{source}: {where}: unknown key(s) {unknown}; expected {list(required)}"
                    + (f" (optional {list(optional)})" if optional else ""))
    missing = [k for k in required if k not in d]
    if missing:
        raise error(f"{source}: {where}: missing key(s) {missing}")


def numeric_array(source, where, value, shape=(), error=ParamsFileError):
    """Nested lists of numbers -> float64 array of the expected shape, or
    ``error("{source}: {where}: ...")`` (shared by the fit-file loader)."""

    def fail(msg):
        return error(f"{source}: {where}: {msg}")

    def walk(v):
        if isinstance(v, bool) or not isinstance(v, (int, float, list)):
            raise fail(f"expected a number or a list of numbers, got {type(v).__name__} {v!r}")
        if isinstance(v, list):
            for x in v:
                walk(x)

    walk(value)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except OverflowError:
        raise fail(f"expected finite numbers, got an integer beyond float64 in {value!r}") from None
    except ValueError:
        raise fail(f"expected shape {shape}, got a ragged list {value!r}") from None
    if arr.shape != tuple(shape):
        raise fail(f"expected shape {tuple(shape)}, got {arr.shape} ({value!r})")
    if not np.isfinite(arr).all():
        raise fail(f"expected finite numbers, got {value!r}")
    return arr


def _conventions_from_json(source, d) -> Conventions:
    names = [f.name for f in dataclasses.fields(Conventions)]
    check_keys(source, "conventions", d, names)
    kwargs = {}
    for f in dataclasses.fields(Conventions):
        v = d[f.name]
        where = f"conventions.{f.name}"
        if isinstance(f.default, tuple):
            arr = numeric_array(source, where, v, (len(f.default),))
            kwargs[f.name] = tuple(float(x) for x in arr)
        elif isinstance(f.default, str):
            if not isinstance(v, str):
                raise _err(source, where, f"expected a string, got {v!r}")
            kwargs[f.name] = v
        else:
            kwargs[f.name] = float(numeric_array(source, where, v, ()))
    signs = kwargs["gait_signs"]
    if any(s not in (-1.0, 1.0) for s in signs):
        raise _err(source, "conventions.gait_signs", f"expected entries +1 or -1, got {signs}")
    ang = np.mod(np.asarray(kwargs["joint_angles_deg"]), 360.0)
    if len(set(np.round(ang, 9))) != 3:
        raise _err(source, "conventions.joint_angles_deg",
                   f"expected three distinct angles, got {kwargs['joint_angles_deg']}")
    try:
        return Conventions(**kwargs)
    except ValueError as err:
        raise _err(source, "conventions", str(err)) from None


def params_from_json_dict(d, source: str = "<dict>") -> Params:
    """Build and validate :class:`Params` from a dict in the ``hipsim.params/1`` format.

    Args:
        d: the parsed JSON (format: docs/model.md).
        source: name used in error messages (the file path when called by
            :func:`load_params`).

    Returns:
        The parameters (float64 leaves).

    Raises:
        ParamsFileError: naming ``source``, the field and what was expected.
    """
    with input_boundary(lambda detail: ParamsFileError(f"{source}: {detail}")):
        return _params_from_json_dict(d, source)


def _params_from_json_dict(d, source) -> Params:
    if isinstance(d, dict) and "schema" in d and d["schema"] != SCHEMA:
        hint = (" (an identification export, hipsim.fit/1: pass it where a fit is expected, "
                "e.g. hipsim compare --params)" if d["schema"] == "hipsim.fit/1" else "")
        raise _err(source, "schema", f"expected {SCHEMA!r} (a parameter file), got "
                   f"{d['schema']!r}{hint}")
    check_keys(source, "top level", d, _TOP_REQUIRED, _TOP_OPTIONAL)
    if d["schema"] != SCHEMA:
        raise _err(source, "schema", f"expected {SCHEMA!r}, got {d['schema']!r}")
    if d["units"] != "SI":
        raise _err(source, "units", f"expected 'SI', got {d['units']!r}")
    if "description" in d and not isinstance(d["description"], str):
        raise _err(source, "description", f"expected a string, got {d['description']!r}")
    conv = _conventions_from_json(source, d["conventions"])
    fields = d["fields"]
    check_keys(source, "fields", fields, tuple(FIELD_DOCS))
    leaves = {}
    for name, (unit, shape, _doc) in FIELD_DOCS.items():
        entry = fields[name]
        where = f"field {name!r}"
        check_keys(source, where, entry, _ENTRY_REQUIRED, _ENTRY_OPTIONAL)
        if entry["unit"] != unit:
            raise _err(source, where, f"expected unit {unit!r} (SI), got {entry['unit']!r}")
        leaves[name] = numeric_array(source, where, entry["value"], shape)
    params = Params(**{k: jnp.asarray(v, dtype=jnp.float64) for k, v in leaves.items()},
                    conv=conv)
    validate_params(params, source=source)
    return params


def load_params(path) -> Params:
    """Read and validate a ``hipsim.params/1`` JSON file.

    Args:
        path: the file.

    Returns:
        The parameters.

    Raises:
        FileNotFoundError: no such file.
        ParamsFileError: not JSON, or any check of :func:`params_from_json_dict` fails (the
            message names the file and the field).
    """
    path = Path(path)
    d = read_json(path, "parameter file", lambda detail: ParamsFileError(f"{path}: {detail}"),
                  allow_nan=True)  # a non-finite value is named by its field below
    return params_from_json_dict(d, source=str(path))


# --------------------------------------------------------------------------- validation


def validate_params(params: Params, source: str = "<Params>") -> None:
    """Check shapes, finiteness and physical ranges of concrete parameters.

    Rules: every field has the shape in ``FIELD_DOCS`` and finite values; lengths, the
    screw lead, the heights and the smoothing widths are > 0; masses, inertias, gravity,
    joint radii and friction coefficients are >= 0; principal inertias satisfy the triangle
    inequality (I_a + I_b >= I_c, any rigid body does); the upper platform centre is above
    the lower one (h1 > h2); the lever reaches the joint circles, l > |E - e|; and the home
    pose q = 0 is inside the workspace with the default singularity margins of
    :func:`ident.check_workspace` (reported under ``lever_length`` when a lever cannot reach
    or lies nearly horizontal, and under ``conventions.home_offset_deg`` when the home pose
    is the J_b singularity).

    Args:
        params: the parameters (concrete values, not traced).
        source: name used in error messages.

    Raises:
        ParamsFileError: naming ``source``, the field and what was expected.
    """
    vals = {}
    for name, (unit, shape, _doc) in FIELD_DOCS.items():
        where = f"field {name!r}"
        v = np.asarray(getattr(params, name), dtype=np.float64)
        if v.shape != tuple(shape):
            raise _err(source, where, f"expected shape {tuple(shape)}, got {v.shape}")
        if not np.isfinite(v).all():
            raise _err(source, where, f"expected finite values [{unit}], got {v.tolist()}")
        if name in _POSITIVE and not (v > 0).all():
            raise _err(source, where, f"expected > 0 [{unit}], got {v.tolist()}")
        if name in _NONNEG and not (v >= 0).all():
            raise _err(source, where, f"expected >= 0 [{unit}] (non-physical), got {v.tolist()}")
        ceiling, why = _CEILING_BY_UNIT[unit]
        if not (np.abs(v) <= ceiling).all():
            raise _err(source, where, f"expected at most {ceiling:g} {unit} (implausible for "
                       f"this rig: {why}), got {v.tolist()}")
        vals[name] = v
    for name in _PRINCIPAL_INERTIAS:
        i = vals[name]
        tol = 1e-9 * max(float(i.sum()), 1e-300)  # round-off of the sum, nothing physical
        for k in range(3):
            if i[k] > i[(k + 1) % 3] + i[(k + 2) % 3] + tol:
                raise _err(source, f"field {name!r}",
                           f"principal inertias {i.tolist()} violate the triangle inequality "
                           f"(I_{'xyz'[k]} > sum of the other two): not a rigid body")
    h = vals["heights"]
    if not h[0] > h[1]:
        raise _err(source, "field 'heights'",
                   f"expected upper height h1 > lower height h2, got {h.tolist()} m")
    lev, e, E = (float(vals[k]) for k in ("lever_length", "platform_radius", "base_radius"))
    if not lev > abs(E - e):
        raise _err(source, "field 'lever_length'",
                   f"lever too short: l = {lev} m must exceed |E - e| = {abs(E - e)} m "
                   f"(base_radius E = {E} m, platform_radius e = {e} m) to reach the joints")
    rep = check_workspace(params, np.zeros(3), what="home pose q = 0")
    if not rep.ok:
        if "J_b" in rep.message:
            raise _err(source, "conventions.home_offset_deg",
                       f"{rep.message}; the home pose must not be singular "
                       f"(home_offset_deg = {params.conv.home_offset_deg})")
        raise _err(source, "field 'lever_length'",
                   f"{rep.message}; lever length l = {lev} m with E = {E} m, e = {e} m does not "
                   "place the home pose inside the workspace")
