"""Which parameters are identified, and the torque regressor by autodiff of the dynamics.

An :class:`IdentSpec` is a *selection* of :class:`~ident.model.params.Params` leaves (a mask, not a
second parameter class): ``linear`` entries are leaves in which the motor torque is linear
when the smooth-sign widths and the Stribeck velocity are fixed (inertias, masses, Coulomb,
viscous and Stribeck levels, the eq. 16 friction factors); ``nonlinear`` entries are the
widths and the Stribeck velocity, fitted only by the iterative methods.

Coordinates. The fit works on one coordinate per linear entry, equal to the leaf value, with
two exceptions. The spin-free lever model uses only the mean of the lever's I_xx and I_yy:
when both are selected their coordinates are ``lever_I_t`` = (I_xx + I_yy)/2 (identifiable)
and ``lever_dI`` = (I_xx - I_yy)/2 (no effect on the torque, kept at its nominal value), so a
fitted transverse inertia moves both principal values together and keeps the slender lever's
tight triangle inequality I_xx <= I_yy + I_zz. When both ``hip_mu`` and ``thrust_mu`` are
selected, eq. 16,
r_h mu_h |F_e| + r_t mu_t |F_e + m_m g|, equals c_F F_e + c_0 for F_e >= 0, and the two
coordinates are the identifiable ones:

- ``c_F`` = r_h mu_h + r_t mu_t [m], the load coefficient (in place of ``hip_mu``);
- ``c_0`` = r_t mu_t m_m g [N m], the constant friction moment (in place of ``thrust_mu``).

Mapping back (radii, platform mass and g fixed at the values of the base parameters):
mu_t = c_0 / (r_t m_m g), mu_h = (c_F - c_0 / (m_m g)) / r_h. The map is linear and invertible,
so the torque stays linear in the coordinates; only c_F and c_0 are determined by torque
data, and mu_h, mu_t follow from them *given* the assumed r_h, r_t and m_m.

Regressor. tau(q, qd, qdd, F; theta) = tau0 + Y theta exactly, with Y = d tau / d theta
obtained by reverse-mode autodiff of :func:`ident.model.dynamics.torque` per sample (three
cotangents per sample instead of P tangents; no symbolic derivation) and tau0 the torque with
every linear coordinate zero (the part of the model not selected).

References:
    ``MODEL.md`` "Identifiability from ISO 14242-1 walking data"; paper eq. 16.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from types import MappingProxyType

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.aot import exported_jit
from ident.core.chunks import CHUNK, map_chunks
from ident.model.dynamics import torque
from ident.model.params import FIELD_DOCS, Params

__all__ = [
    "IdentSpec",
    "LINEAR_FIELDS",
    "NONLINEAR_FIELDS",
    "DEFAULT_LINEAR",
    "FULL_LINEAR",
    "TYPICAL_SCALES",
    "default_spec",
    "full_spec",
    "MODELS",
    "model_spec",
    "coordinate_names",
    "coordinate_units",
    "coordinate_scales",
    "linear_coords",
    "with_linear_coords",
    "linear_leaves",
    "nonlinear_values",
    "with_nonlinear_values",
    "regressor",
    "regressor_chunked",
    "predict_torque_chunked",
    "predict_torque",
]

Entry = tuple[str, tuple[int, ...]]

# Leaves in which the torque is linear (widths and Stribeck velocity fixed).
LINEAR_FIELDS = (
    "platform_inertia", "lever_mass", "lever_inertia", "slider_mass", "screw_inertia",
    "hip_mu", "thrust_mu", "spherical_coulomb", "spherical_viscous", "universal_coulomb",
    "universal_viscous", "slider_coulomb", "slider_viscous", "screw_coulomb", "screw_viscous",
    "screw_stribeck",
)
# Leaves that enter nonlinearly and can be fitted by the iterative methods.
NONLINEAR_FIELDS = ("screw_width", "slider_width", "omega_width", "screw_stribeck_velocity")
# Leaves that can never be identified from torque data, with the reason.
_NOT_IDENTIFIABLE = {
    "hip_radius": "enters eq. 16 only in the product r_h mu_h: select hip_mu (c_F) instead",
    "thrust_radius": "enters eq. 16 only in products with mu_t: select thrust_mu (c_0)",
    "platform_mass": (
        "the platform's centre of mass is on its rotation centre, so m_m enters only through the"
        " thrust bearing, c_0 = r_t mu_t m_m g: select thrust_mu (c_0) instead"),
}


def _all_entries(fields) -> tuple[Entry, ...]:
    out = []
    for f in fields:
        shape = FIELD_DOCS[f][1]
        out.extend([(f, ())] if shape == () else [(f, (i,)) for i in range(shape[0])])
    return tuple(out)


# Default selection: the model of MODEL.md (inertia, eq. 16, screw Coulomb + viscous). The
# order is the priority for choosing base parameters (earlier entries become base parameters,
# later dependent ones are lumped into them): lever_mass comes after the slider mass and the
# lever inertia, which it cannot be separated from.
DEFAULT_LINEAR: tuple[Entry, ...] = _all_entries((
    "platform_inertia", "slider_mass", "screw_inertia", "lever_inertia", "lever_mass",
    "hip_mu", "thrust_mu", "screw_coulomb", "screw_viscous",
))
# Every linear leaf, same priority rule (screw friction before the slider friction it is
# nearly or exactly collinear with at the motor).
FULL_LINEAR: tuple[Entry, ...] = DEFAULT_LINEAR + _all_entries((
    "slider_coulomb", "slider_viscous", "spherical_coulomb", "spherical_viscous",
    "universal_coulomb", "universal_viscous", "screw_stribeck",
))

# Column scale of a coordinate whose nominal value is zero (the paper leaves these friction
# terms unquantified): a plausible magnitude for this rig, in the field's SI unit. Scales only
# normalise the regressor columns and the iterative methods' variables; they are never used
# as values.
TYPICAL_SCALES = MappingProxyType({
    "spherical_coulomb": 0.05, "spherical_viscous": 0.05, "universal_coulomb": 0.05,
    "universal_viscous": 0.05, "slider_coulomb": 20.0, "slider_viscous": 50.0,
    "screw_coulomb": 0.1, "screw_viscous": 2e-3, "screw_stribeck": 0.05,
    "hip_mu": 0.05, "thrust_mu": 0.02, "lever_inertia": 0.02, "platform_inertia": 0.2,
    "lever_mass": 1.0, "slider_mass": 1.0, "screw_inertia": 5e-5,
    "screw_width": 0.5, "slider_width": 1e-3, "omega_width": 1e-2,
    "screw_stribeck_velocity": 5.0,
})


def _check_entries(entries, allowed, what) -> tuple[Entry, ...]:
    out = []
    for e in entries:
        if not (isinstance(e, tuple | list) and len(e) == 2):
            raise ValueError(f"IdentSpec.{what}: entry {e!r} is not a (field, index) pair")
        field, index = e[0], tuple(int(i) for i in e[1])
        if field not in FIELD_DOCS:
            raise ValueError(f"IdentSpec.{what}: unknown field {field!r}")
        if field in _NOT_IDENTIFIABLE:
            raise ValueError(
                f"IdentSpec.{what}: {field!r} cannot be identified from torque data: "
                f"{_NOT_IDENTIFIABLE[field]}")
        if field not in allowed:
            kind = "linear" if field in LINEAR_FIELDS else (
                "nonlinear" if field in NONLINEAR_FIELDS else "geometry/constant")
            raise ValueError(
                f"IdentSpec.{what}: field {field!r} is a {kind} field; allowed here: "
                f"{list(allowed)}")
        shape = FIELD_DOCS[field][1]
        if len(index) != len(shape) or any(not 0 <= i < n for i, n in zip(index, shape,
                                                                         strict=True)):
            raise ValueError(
                f"IdentSpec.{what}: index {index} out of range for {field!r} of shape {shape}")
        out.append((field, index))
    if len(set(out)) != len(out):
        raise ValueError(f"IdentSpec.{what}: duplicate entries in {out}")
    return tuple(out)


@dataclass(frozen=True)
class IdentSpec:
    """Which leaves of :class:`~ident.model.params.Params` are identified (static, hashable).

    Attributes:
        linear: (field, index) entries in which the torque is linear, index ``()`` for a
            scalar field and ``(i,)`` for element i of a (3,) field. Their order is the
            priority for choosing base parameters (see :mod:`ident.fit.identifiability`).
        nonlinear: (field, index) entries from :data:`NONLINEAR_FIELDS` (widths, Stribeck
            velocity), fitted only by the iterative methods ("lm", "adam").

    Raises:
        ValueError: unknown field, index out of range, duplicate entry, a field in the wrong
            group, or a field that torque data can never determine (radii, platform mass).

    >>> spec = IdentSpec(linear=(("slider_mass", ()), ("screw_coulomb", (0,))))
    >>> coordinate_names(spec)
    ('slider_mass', 'screw_coulomb[0]')
    """

    linear: tuple[Entry, ...] = DEFAULT_LINEAR
    nonlinear: tuple[Entry, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "linear", _check_entries(self.linear, LINEAR_FIELDS,
                                                          "linear"))
        object.__setattr__(self, "nonlinear", _check_entries(self.nonlinear, NONLINEAR_FIELDS,
                                                             "nonlinear"))
        if not self.linear:
            raise ValueError("IdentSpec.linear: needs at least one entry")

    @property
    def lever_pair(self) -> bool:
        """True when lever_inertia[0] and [1] are selected (coordinates lever_I_t, lever_dI)."""
        return ("lever_inertia", (0,)) in self.linear and ("lever_inertia", (1,)) in self.linear

    @property
    def load_law_pair(self) -> bool:
        """True when both hip_mu and thrust_mu are selected (coordinates c_F, c_0)."""
        fields = [f for f, _ in self.linear]
        return "hip_mu" in fields and "thrust_mu" in fields

    @property
    def n_linear(self) -> int:
        return len(self.linear)

    @property
    def n_nonlinear(self) -> int:
        return len(self.nonlinear)


def default_spec(nonlinear: tuple[Entry, ...] = ()) -> IdentSpec:
    """The MODEL.md selection: inertia, eq. 16 (c_F, c_0), screw Coulomb and viscous."""
    return IdentSpec(linear=DEFAULT_LINEAR, nonlinear=nonlinear)


def full_spec(nonlinear: tuple[Entry, ...] = ()) -> IdentSpec:
    """Every linear leaf (slider, spherical, universal friction and Stribeck levels too)."""
    return IdentSpec(linear=FULL_LINEAR, nonlinear=nonlinear)


MODELS = ("default", "stribeck", "stribeck-nonlinear")
"""Named fitted structures of the inverse model (:func:`model_spec`): ``default`` (MODEL.md:
inertia, eq. 16, screw Coulomb + viscous), ``stribeck`` (the same plus the screw Stribeck
excess at the nominal Stribeck velocity) and ``stribeck-nonlinear`` (``stribeck`` with the
smooth-sign width and the Stribeck velocity fitted too: iterative methods only, meant for
all samples, reversals included; docs/identification.md explains why its estimates are
biased there and what ``ctrl.sysid`` does instead)."""


def model_spec(name: str = "default") -> IdentSpec:
    """The :class:`IdentSpec` of a named structure from :data:`MODELS`.

    Args:
        name: a name from :data:`MODELS`.

    Returns:
        :class:`IdentSpec`.

    Raises:
        ValueError: unknown name (the message lists :data:`MODELS`).
    """
    if name == "default":
        return default_spec()
    if name in ("stribeck", "stribeck-nonlinear"):
        nl = ((("screw_width", ()), ("screw_stribeck_velocity", ()))
              if name == "stribeck-nonlinear" else ())
        return IdentSpec(linear=DEFAULT_LINEAR + tuple(("screw_stribeck", (i,))
                                                       for i in range(3)), nonlinear=nl)
    raise ValueError(f"model: expected one of {MODELS}, got {name!r}")


def _entry_name(field, index) -> str:
    return field if index == () else f"{field}[{index[0]}]"


# Reparametrised pairs: (entry a, entry b) -> (name of coordinate a, name of coordinate b).
_PAIRS = {
    (("hip_mu", ()), ("thrust_mu", ())): ("c_F", "c_0"),
    (("lever_inertia", (0,)), ("lever_inertia", (1,))): ("lever_I_t", "lever_dI"),
}
_PAIR_UNITS = {"c_F": "m", "c_0": "N m", "lever_I_t": "kg m^2", "lever_dI": "kg m^2"}


def _renamed(spec: IdentSpec) -> dict[Entry, str]:
    out = {}
    for (a, b), (na, nb) in _PAIRS.items():
        if a in spec.linear and b in spec.linear:
            out[a], out[b] = na, nb
    return out


def coordinate_names(spec: IdentSpec, which: str = "linear") -> tuple[str, ...]:
    """Names of the coordinates: ``"field"`` / ``"field[i]"``, or a reparametrised pair's.

    Pairs (both entries selected): hip_mu, thrust_mu -> ``c_F``, ``c_0``; lever_inertia[0],
    lever_inertia[1] -> ``lever_I_t`` = (I_xx + I_yy)/2, ``lever_dI`` = (I_xx - I_yy)/2.
    """
    if which == "nonlinear":
        return tuple(_entry_name(f, i) for f, i in spec.nonlinear)
    ren = _renamed(spec)
    return tuple(ren.get((f, i), _entry_name(f, i)) for f, i in spec.linear)


def coordinate_units(spec: IdentSpec, which: str = "linear") -> tuple[str, ...]:
    """SI units of the coordinates (c_F: m, c_0: N m, others the field's unit)."""
    names = coordinate_names(spec, which)
    entries = spec.linear if which == "linear" else spec.nonlinear
    return tuple(_PAIR_UNITS.get(n, FIELD_DOCS[f][0])
                 for n, (f, _) in zip(names, entries, strict=True))


def _get(params, field, index):
    return jnp.asarray(getattr(params, field))[index]


# The coordinate maps below are jitted (spec static): called eagerly they would dispatch one
# small op per entry (about 15 ms per identify call at the default spec); inside traced code
# the jit is inlined.
@partial(jax.jit, static_argnums=0)
def linear_coords(spec: IdentSpec, params: Params) -> jax.Array:
    """The linear coordinates theta (P,) of ``params`` (c_F, c_0 with params' radii, m_m)."""
    ren = _renamed(spec)
    g_m = params.platform_mass * params.gravity
    i_xx, i_yy = params.lever_inertia[0], params.lever_inertia[1]
    pair_value = {
        "c_F": params.hip_radius * params.hip_mu + params.thrust_radius * params.thrust_mu,
        "c_0": params.thrust_radius * params.thrust_mu * g_m,
        "lever_I_t": 0.5 * (i_xx + i_yy), "lever_dI": 0.5 * (i_xx - i_yy)}
    vals = [pair_value[ren[e]] if e in ren else _get(params, *e) for e in spec.linear]
    return jnp.stack([jnp.asarray(v, dtype=jnp.float64) for v in vals])


def _set_entries(params: Params, entries, values) -> Params:
    """Replace selected leaf elements; whole leaves are rebuilt with stack (no scatter)."""
    by_field: dict[str, dict[tuple[int, ...], jax.Array]] = {}
    for k, (f, i) in enumerate(entries):
        by_field.setdefault(f, {})[i] = values[k]
    changes = {}
    for f, sel in by_field.items():
        shape = FIELD_DOCS[f][1]
        if shape == ():
            changes[f] = jnp.asarray(sel[()], dtype=jnp.float64)
        else:
            cur = jnp.asarray(getattr(params, f), dtype=jnp.float64)
            changes[f] = jnp.stack([jnp.asarray(sel[(j,)], dtype=jnp.float64) if (j,) in sel
                                    else cur[j] for j in range(shape[0])])
    return params.replace(**changes)


@partial(jax.jit, static_argnums=1)
def with_linear_coords(params: Params, spec: IdentSpec, theta) -> Params:
    """``params`` with the linear coordinates set to theta (P,) (inverse of linear_coords).

    c_F, c_0 map back with the radii and platform mass of ``params``:
    mu_t = c_0 / (r_t m_m g), mu_h = (c_F - c_0 / (m_m g)) / r_h; the lever pair as
    I_xx = I_t + dI, I_yy = I_t - dI.
    """
    theta = jnp.asarray(theta, dtype=jnp.float64)
    ren = _renamed(spec)
    names = coordinate_names(spec)
    g_m = params.platform_mass * params.gravity

    def c(name):
        return theta[names.index(name)]

    leaf = {
        "c_F": lambda: (c("c_F") - c("c_0") / g_m) / params.hip_radius,
        "c_0": lambda: c("c_0") / (params.thrust_radius * g_m),
        "lever_I_t": lambda: c("lever_I_t") + c("lever_dI"),
        "lever_dI": lambda: c("lever_I_t") - c("lever_dI"),
    }
    values = [leaf[ren[e]]() if e in ren else theta[k] for k, e in enumerate(spec.linear)]
    return _set_entries(params, spec.linear, values)


@partial(jax.jit, static_argnums=0)
def linear_leaves(spec: IdentSpec, params: Params) -> jax.Array:
    """Raw leaf values (P,) of the linear entries (hip_mu, thrust_mu themselves, not c_F, c_0)."""
    return jnp.stack([jnp.asarray(_get(params, f, i), dtype=jnp.float64) for f, i in spec.linear])


def nonlinear_values(spec: IdentSpec, params: Params) -> jax.Array:
    """Values (Q,) of the nonlinear entries of ``params`` (empty (0,) when none)."""
    if not spec.nonlinear:
        return jnp.zeros((0,))
    return jnp.stack([jnp.asarray(_get(params, f, i), dtype=jnp.float64)
                      for f, i in spec.nonlinear])


def with_nonlinear_values(params: Params, spec: IdentSpec, values) -> Params:
    """``params`` with the nonlinear entries set to ``values`` (Q,)."""
    if not spec.nonlinear:
        return params
    return _set_entries(params, spec.nonlinear, jnp.asarray(values, dtype=jnp.float64))


def coordinate_scales(spec: IdentSpec, nominal: Params, which: str = "linear") -> np.ndarray:
    """Column scales (P,) or (Q,): |nominal coordinate|, or :data:`TYPICAL_SCALES` if zero."""
    entries = spec.linear if which == "linear" else spec.nonlinear
    vals = np.abs(np.asarray(linear_coords(spec, nominal) if which == "linear"
                             else nonlinear_values(spec, nominal)))
    out = []
    for v, (f, _i), name in zip(vals, entries, coordinate_names(spec, which), strict=True):
        if v > 0:
            out.append(float(v))
        elif name == "c_F":
            out.append(float(nominal.hip_radius) * TYPICAL_SCALES["hip_mu"]
                       + float(nominal.thrust_radius) * TYPICAL_SCALES["thrust_mu"])
        elif name == "c_0":
            out.append(float(nominal.thrust_radius * nominal.platform_mass * nominal.gravity)
                       * TYPICAL_SCALES["thrust_mu"])
        elif name == "lever_dI":  # zero for a symmetric lever: scale of the inertia itself
            out.append(max(float(np.abs(np.asarray(nominal.lever_inertia[:2])).mean()),
                           TYPICAL_SCALES["lever_inertia"]))
        else:
            out.append(TYPICAL_SCALES[f])
    return np.asarray(out, dtype=np.float64)


@exported_jit(static_argnames=("spec",))
def regressor(params: Params, spec: IdentSpec, q, qd, qdd, load):
    """Torque regressor Y = d tau / d theta and offset tau0, by autodiff of the dynamics.

    tau(params) = tau0 + Y @ linear_coords(spec, params) holds exactly (to rounding) for any
    values of the linear coordinates, with everything else (geometry, nonlinear widths,
    leaves not selected) taken from ``params``.

    Args:
        params: parameters; supplies every value that is not a linear coordinate.
        spec: the selection (static).
        q, qd, qdd: (N, 3) gait angles [rad], rates [rad/s], accelerations [rad/s^2].
        load: (N,) axial load F_e [N].

    Returns:
        ``(Y, tau0)``: Y (N, 3, P) in [N m per coordinate unit], tau0 (N, 3) [N m].
    """
    theta0 = jnp.zeros((spec.n_linear,))

    def one(qs, qds, qdds, fs):
        def f(theta):
            return torque(with_linear_coords(params, spec, theta), qs, qds, qdds, fs)

        # forward mode, linearised once: the kinematics (which do not depend on theta) are
        # computed once per sample and only the theta-dependent part is pushed through the P
        # unit tangents; about 1.8x faster than three reverse-mode rows (vjp), same values to
        # rounding (benchmarks/bench_identify.py measures the regressor)
        tau0, lin = jax.linearize(f, theta0)
        cols = jax.vmap(lin)(jnp.eye(spec.n_linear))  # (P, 3): column k = d tau / d theta_k
        return cols.T, tau0

    return jax.vmap(one)(q, qd, qdd, load)


REGRESSOR_CHUNK = CHUNK
"""Samples per call of :func:`regressor` in :func:`regressor_chunked`
(:data:`ident.core.chunks.CHUNK`)."""


def regressor_chunked(params: Params, spec: IdentSpec, q, qd, qdd, load,
                      chunk: int = REGRESSOR_CHUNK):
    """:func:`regressor` in fixed-size chunks: one compilation serves every N (host call).

    The jitted :func:`regressor` compiles anew for every sample count (2-3 s for the default
    spec), which a cross-validation or a study that fits data sets of many sizes would pay
    each time. Here the samples go through in chunks of ``chunk`` rows, the last one padded
    by repeating its final sample (the padded rows are dropped), so every N uses the same
    compiled program (:func:`ident.core.chunks.map_chunks`). Same values as :func:`regressor` (the
    same per-sample computation).
    Concrete arrays only: inside traced code call :func:`regressor`.

    Returns:
        ``(Y, tau0)`` as :func:`regressor`, as NumPy arrays: (N, 3, P) and (N, 3).
    """
    return map_chunks(lambda *a: regressor(params, spec, *a),
                      *(np.asarray(a, dtype=np.float64) for a in (q, qd, qdd, load)), chunk=chunk)


def predict_torque_chunked(params: Params, q, qd, qdd, load, chunk: int = CHUNK):
    """:func:`predict_torque` in fixed-size chunks (one compilation for every N); (N, 3)."""
    return map_chunks(lambda *a: _torque_jit(params, *a),
                      *(np.asarray(a, dtype=np.float64) for a in (q, qd, qdd, load)), chunk=chunk)


def predict_torque(params: Params, q, qd, qdd, load):
    """Motor torques (N, 3) [N m] of ``params`` (jitted :func:`ident.model.dynamics.torque`)."""
    return _torque_jit(params, q, qd, qdd, load)


_torque_jit = exported_jit(torque)
