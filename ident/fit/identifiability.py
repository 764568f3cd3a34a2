"""Base (identifiable) parameters of the torque regressor, and what cannot be separated.

Given the regressor Y (N, 3, P) of :func:`ident.model.regressor.regressor`, with columns scaled by
the coordinates' nominal magnitudes (``coordinate_scales``) and stacked to (3N, P):

1. one QR factorisation, A = Q R, reduces everything to the P x P factor R (||A x|| = ||R x||
   for every x, and R has A's singular values);
2. the numerical rank is the number of singular values above ``rtol * s_max``;
3. base columns are chosen greedily in the spec's priority order: a column is a base column
   when its residual after projection onto the base columns chosen before it exceeds the same
   absolute threshold ``rtol * s_max``, otherwise it is *dependent*;
4. each dependent column is expressed in the base columns, y_d = sum_k L_kd y_k, so the data
   determine only the base parameters beta_k = theta_k + sum_d L_kd theta_d.

Tolerance. ``rtol = 1e-8`` (about sqrt(eps)) by default. Exact structural dependencies of this
model (lever spin inertia, lever_dI = (I_xx - I_yy)/2, lever mass, slider vs screw viscous)
appear at s / s_max ~ 1e-17, the rounding level of the autodiff columns; every direction the
ISO cycle excites at all sits above 1e-5. A direction at 1e-8 would need a parameter change
of 1e8 times its nominal value to move the torque as much as the strongest direction does at
nominal, which no torque measurement can resolve, so the threshold separates "no effect" from
"some effect" with many decades to spare on either side. Directions above the threshold but
below ``weak_rtol`` (1e-3) are kept and reported as *weakly excited*: their intervals will be wide,
which is the honest answer (a better excitation trajectory is the cure).

The report also carries structural facts that no regressor shows by itself: the two platforms
move identically (shared parameters appear only as sums), eq. 16 is reparametrised as c_F and
c_0 (valid for F_e >= 0, checked on the data), and the platform mass enters only through c_0.

References:
    M. Gautier, W. Khalil, "Direct calculation of minimum set of inertial parameters of serial
    robots", IEEE TRA 6(3), 1990 (base parameters by QR). ``MODEL.md`` "Identifiability".
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ident.core.aot import exported_jit
from ident.core.chunks import padded_chunks
from ident.model.params import Params
from ident.model.regressor import (
    REGRESSOR_CHUNK,
    IdentSpec,
    coordinate_names,
    coordinate_scales,
    coordinate_units,
    linear_coords,
    regressor,
)

__all__ = [
    "IdentifiabilityReport",
    "identifiability",
    "identifiability_from_r",
    "scaled_r_factor",
    "screw_r_factors",
    "screw_r_factors_chunked",
    "regressor_r_chunked",
    "stacked_r",
    "TSQR_BLOCK",
    "R_CHUNK",
    "structural_notes",
    "DEFAULT_RANK_RTOL",
    "DEFAULT_WEAK_RTOL",
]

TSQR_BLOCK = 256  # rows per block of the tall-skinny QR: 40 % faster than 1024 at 1e5 samples
# (the blocks stay in cache; benchmarks/bench_identify.py)
DEFAULT_RANK_RTOL = 1e-8
DEFAULT_WEAK_RTOL = 1e-3
# A lumping coefficient (scaled) below this is shown as absent from a combination: the
# dependent columns are exact combinations of the base ones up to ~1e-12 here.
_COEF_SHOW = 1e-6

_MEANING = {
    "c_F": "c_F = hip_radius*hip_mu + thrust_radius*thrust_mu (eq. 16 load coefficient)",
    "c_0": "c_0 = thrust_radius*thrust_mu*platform_mass*g (eq. 16 constant moment)",
    "lever_I_t": "lever_I_t = (I_xx + I_yy)/2 of the lever (transverse inertia about its centre)",
}
# Why a dependent coordinate cannot be separated, by field (structural reasons).
_WHY = {
    "lever_inertia": (
        "the spin-free lever model uses only the transverse inertia (I_xx + I_yy)/2 and no"
        " spin inertia I_zz"),
    "lever_dI": (
        "the spin-free lever model uses only the transverse inertia (I_xx + I_yy)/2, not the"
        " difference (I_xx - I_yy)/2"),
    "lever_mass": (
        "a lever with its centre of mass at mid-length moves like half its mass on the slider"
        " plus half on the platform joint (whose gravity cancels over the three joints at 120"
        " deg) plus the transverse inertia m l^2/4 of the two halves, so its mass is a"
        " combination of the slider mass, the lever inertia and the platform inertia"),
    "slider_viscous": (
        "at the motor the slider viscous law (p/2pi)^2 b_s theta-dot is the screw viscous law"
        " b theta-dot"),
    "slider_coulomb": (
        "at the motor the slider Coulomb law differs from the screw's only through the smooth-"
        "sign width"),
}


@dataclass(frozen=True)
class IdentifiabilityReport:
    """Base parameters of one data set (see the module docstring).

    Attributes:
        names, units: (P,) linear coordinate names and SI units, spec order.
        scales: (P,) column scales (nominal magnitudes) [coordinate unit].
        column_rms: (P,) RMS over the 3N rows of each scaled column [N m].
        singular_values: (P,) singular values of the scaled stacked regressor, descending.
        rtol, weak_rtol: rank and weak-excitation tolerances, relative to s_max.
        rank: number of base parameters r.
        svd_rank: number of singular values above ``rtol * s_max`` (equals ``rank`` unless a
            column sits at the threshold; then ``notes`` says so).
        condition_number: s_max / s_min of the scaled base columns.
        base: (r,) indices (into ``names``) of the base coordinates.
        dependent: (P - r,) indices of the dependent coordinates.
        lumping: (r, P - r) L with beta = theta[base] + L @ theta[dependent] (SI).
        dependent_residual: (P - r,) relative residual |y_d - Y_B L_d| / |y_d| (0: exact; 0
            also for a column that is identically zero).
        base_descriptions: (r,) each base parameter in words.
        null_descriptions: (P - r,) each dependent coordinate: what it cannot be separated
            from, and why when the reason is structural.
        weak: descriptions of weakly excited directions (s / s_max < weak_rtol).
        notes: structural facts (platform symmetry, eq. 16 reparametrisation, checks).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    scales: np.ndarray
    column_rms: np.ndarray
    singular_values: np.ndarray
    rtol: float
    weak_rtol: float
    rank: int
    svd_rank: int
    condition_number: float
    base: tuple[int, ...]
    dependent: tuple[int, ...]
    lumping: np.ndarray
    dependent_residual: np.ndarray
    base_descriptions: tuple[str, ...]
    null_descriptions: tuple[str, ...]
    weak: tuple[str, ...]
    notes: tuple[str, ...]

    @property
    def base_names(self) -> tuple[str, ...]:
        return tuple(self.names[i] for i in self.base)

    @property
    def dependent_names(self) -> tuple[str, ...]:
        return tuple(self.names[i] for i in self.dependent)

    @property
    def rank_deficient(self) -> bool:
        return len(self.dependent) > 0

    def beta_from_theta(self, theta) -> np.ndarray:
        """Base parameter values (r,) of full coordinates theta (P,)."""
        theta = np.asarray(theta, dtype=np.float64)
        return theta[list(self.base)] + self.lumping @ theta[list(self.dependent)]

    def theta_from_beta(self, beta, theta_fixed) -> np.ndarray:
        """Full coordinates (P,): dependent ones from ``theta_fixed`` (P,), base ones solved."""
        theta = np.array(theta_fixed, dtype=np.float64)
        dep = theta[list(self.dependent)]
        theta[list(self.base)] = np.asarray(beta, dtype=np.float64) - self.lumping @ dep
        return theta

    def text(self) -> str:
        """The report in words (multi-line)."""
        s = self.singular_values
        lines = [
            f"Regressor: {len(self.names)} linear coordinates, rank {self.rank}"
            f" (tolerance {self.rtol:.1e} * s_max); condition number of the scaled base"
            f" regressor {self.condition_number:.3g}.",
            "Base parameters (identifiable combinations):",
        ]
        lines += [f"  {d}" for d in self.base_descriptions]
        if self.null_descriptions:
            lines.append("Not identifiable from these data (fixed at their nominal values):")
            lines += [f"  {d}" for d in self.null_descriptions]
        if self.weak:
            lines.append(f"Weakly excited directions (s/s_max < {self.weak_rtol:.0e}):")
            lines += [f"  {d}" for d in self.weak]
        if self.notes:
            lines.append("Notes:")
            lines += [f"  {d}" for d in self.notes]
        lines.append("Singular values / s_max: " + " ".join(f"{x / s[0]:.2e}" for x in s))
        return "\n".join(lines)


@exported_jit(static_argnames=("block",))
def screw_r_factors(Y, y, scales, block: int = TSQR_BLOCK):
    """Per-screw R factors (3, P + 1, P + 1) of [Y_i * scales | y_i] by tall-skinny QR.

    Args:
        Y: (N, 3, P) regressor [N m per coordinate unit].
        y: (N, 3) [N m] target tau - tau0.
        scales: (P,) column scales.
        block: rows per block.

    Returns:
        R (3, P + 1, P + 1), upper triangular per screw (row signs arbitrary).
    """
    p = Y.shape[-1]
    Rb = jnp.linalg.qr(_tsqr_blocks(Y, y, scales, block), mode="r")  # (3, nb, m', P + 1)
    nb, k = Rb.shape[1], Rb.shape[-2]
    return jnp.linalg.qr(Rb.reshape(3, nb * k, p + 1), mode="r")[:, : p + 1, :]


@exported_jit(static_argnames=("block",))
def _tsqr_blocks(Y, y, scales, block):
    """[Y_i * scales | y_i] as (3, nb, block, P + 1) zero-padded row blocks, in one pass."""
    n, _, p = Y.shape
    A = jnp.concatenate([Y * scales, y[..., None]], axis=-1)  # (N, 3, P + 1)
    A = jnp.swapaxes(A, 0, 1)  # (3, N, P + 1)
    nb = -(-n // block)
    A = jnp.pad(A, ((0, 0), (0, nb * block - n), (0, 0)))
    return A.reshape(3, nb, block, p + 1)


R_CHUNK = 4096
"""Rows per step of :func:`screw_r_factors_chunked` (16 blocks of :data:`TSQR_BLOCK`)."""


def screw_r_factors_chunked(Y, y, scales, chunk: int = R_CHUNK) -> np.ndarray:
    """:func:`screw_r_factors` chunk by chunk: one compilation serves every N (host call).

    Each step folds ``chunk`` rows into the running R factors, R <- R([R; blocks' R]), in
    a jitted update of fixed shapes; the last chunk is padded with zero rows, which leave
    an R factor unchanged. The same factorisation as :func:`screw_r_factors` up to row signs
    and rounding (both are QR factorisations of the same matrix, so R^T R agrees to about
    1e-15 relative).

    Returns:
        R (3, P + 1, P + 1) as a NumPy array.
    """
    Y = np.asarray(Y, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n, _, p = Y.shape
    if n == 0:
        raise ValueError("screw_r_factors_chunked: no samples")
    if chunk % TSQR_BLOCK:
        raise ValueError(f"chunk: expected a multiple of {TSQR_BLOCK}, got {chunk}")
    scales = jnp.asarray(scales, dtype=jnp.float64)
    R = jnp.zeros((3, p + 1, p + 1))
    for s0 in range(0, n, chunk):
        Yc, yc = Y[s0:s0 + chunk], y[s0:s0 + chunk]
        m = Yc.shape[0]
        if m < chunk:
            Yc = np.concatenate([Yc, np.zeros((chunk - m, 3, p))])
            yc = np.concatenate([yc, np.zeros((chunk - m, 3))])
        R = _r_update(R, Yc, yc, scales)
    return np.asarray(R)


def regressor_r_chunked(params: Params, spec, q, qd, qdd, load, tau, scales,
                        keep_regressor: bool = True, chunk: int = REGRESSOR_CHUNK):
    """Regressor, offset and per-screw R factors in one chunked pass (host call).

    The same values as :func:`ident.model.regressor.regressor_chunked` followed by
    :func:`screw_r_factors_chunked` on ``tau - tau0``, but each chunk's regressor is folded
    into the running R factors where it was computed, in one jitted step: the rows are not
    copied to the host and back. With ``keep_regressor=False`` the (N, 3, P) regressor is
    never assembled on the host at all (the linear fits need only R and tau0).

    Args:
        params, spec: as :func:`ident.model.regressor.regressor`.
        q, qd, qdd: (N, 3) [rad, rad/s, rad/s^2]; load: (N,) [N]; tau: (N, 3) [N m].
        scales: (P,) column scales.
        keep_regressor: also return Y.
        chunk: rows per step, a multiple of :data:`TSQR_BLOCK`.

    Returns:
        ``(Y or None, tau0, R)``: (N, 3, P), (N, 3) NumPy arrays and R (3, P + 1, P + 1).
    """
    arrays = [np.asarray(a, dtype=np.float64) for a in (q, qd, qdd, load, tau)]
    n = int(arrays[0].shape[0])
    if n == 0:
        raise ValueError("regressor_r_chunked: no samples")
    if chunk % TSQR_BLOCK:
        raise ValueError(f"chunk: expected a multiple of {TSQR_BLOCK}, got {chunk}")
    p = spec.n_linear
    scales = jnp.asarray(scales, dtype=jnp.float64)
    R = jnp.zeros((3, p + 1, p + 1))
    Y = np.empty((n, 3, p)) if keep_regressor else None
    tau0 = np.empty((n, 3))
    for s0, m, part in padded_chunks(arrays, chunk):
        valid = (np.arange(chunk) < m).astype(np.float64)  # padded rows get weight 0
        Yc, t0c, R = _regressor_r_update(params, spec, R, *part, valid, scales)
        tau0[s0:s0 + m] = np.asarray(t0c)[:m]
        if keep_regressor:
            Y[s0:s0 + m] = np.asarray(Yc)[:m]
    return Y, tau0, np.asarray(R)


def _regressor_r_update(params, spec, R, q, qd, qdd, load, tau, valid, scales):
    # two device calls, not one fused program: XLA schedules the fused one worse (measured
    # 0.83 against 0.48 + 0.19 us per sample)
    Y, tau0 = regressor(params, spec, q, qd, qdd, load)
    return Y, tau0, _r_update_valid(R, Y, tau, tau0, valid, scales)


@exported_jit
def _r_update_valid(R, Y, tau, tau0, valid, scales):
    v = valid[:, None]
    return _r_update(R, Y * v[..., None], (tau - tau0) * v, scales)


@exported_jit
def _r_update(R, Yc, yc, scales):
    p1 = R.shape[-1]
    Rb = jnp.linalg.qr(_tsqr_blocks(Yc, yc, scales, TSQR_BLOCK), mode="r")  # (3, nb, p1, p1)
    stack = jnp.concatenate([R, Rb.reshape(3, -1, p1)], axis=1)
    return jnp.linalg.qr(stack, mode="r")[:, :p1, :]


def stacked_r(Rs, weights=None) -> np.ndarray:
    """R factor (P + 1, P + 1) of the stacked (optionally per-screw weighted) system."""
    Rs = np.asarray(Rs)
    w = np.ones(3) if weights is None else np.asarray(weights, dtype=np.float64)
    return np.linalg.qr((Rs * w[:, None, None]).reshape(-1, Rs.shape[-1]), mode="r")


def scaled_r_factor(Y, scales) -> np.ndarray:
    """R factor (P, P) of the stacked (3N, P), column-scaled regressor (tall-skinny QR).

    Args:
        Y: (N, 3, P) regressor [N m per coordinate unit].
        scales: (P,) column scales.
    """
    p = np.shape(Y)[-1]
    y0 = jnp.zeros(np.shape(Y)[:2])
    return stacked_r(screw_r_factors(Y, y0, jnp.asarray(scales)))[:p, :p]


def _fmt_combo(head: str, terms) -> str:
    out = head
    for c, name in terms:
        out += f" {'-' if c < 0 else '+'} {abs(c):.6g}*{name}"
    return out


def identifiability_from_r(R, names, units, scales, n_rows: int, rtol=DEFAULT_RANK_RTOL,
                           weak_rtol=DEFAULT_WEAK_RTOL, notes=(),
                           nominal_theta=None) -> IdentifiabilityReport:
    """Base parameters from the R factor of the scaled stacked regressor.

    Args:
        R: (P, P) upper-triangular factor (:func:`scaled_r_factor`).
        names, units, scales: (P,) coordinate names, units and column scales.
        n_rows: 3N, the number of stacked rows (for the column RMS).
        rtol: rank tolerance relative to s_max (see the module docstring).
        weak_rtol: weak-excitation threshold relative to s_max.
        notes: extra structural notes to carry.
        nominal_theta: (P,) nominal coordinates, quoted for the fixed (dependent) ones.

    Returns:
        :class:`IdentifiabilityReport`.

    Raises:
        ValueError: if R is not (P, P) for P names, or the regressor is identically zero.
    """
    R = np.asarray(R, dtype=np.float64)
    P = len(names)
    if R.shape != (P, P):
        raise ValueError(f"R: expected shape ({P}, {P}), got {R.shape}")
    scales = np.asarray(scales, dtype=np.float64)
    s = np.linalg.svd(R, compute_uv=False)
    if not s[0] > 0:
        raise ValueError("regressor is identically zero: no coordinate affects the torque")
    thresh = rtol * s[0]
    svd_rank = int(np.sum(s > thresh))
    col_norm = np.linalg.norm(R, axis=0)
    base: list[int] = []
    dep: list[int] = []
    for j in range(P):
        if base:
            x, *_ = np.linalg.lstsq(R[:, base], R[:, j], rcond=None)
            res = np.linalg.norm(R[:, j] - R[:, base] @ x)
        else:
            res = col_norm[j]
        (base if res > thresh else dep).append(j)
    Rb = R[:, base]
    kappa = np.linalg.lstsq(Rb, R[:, dep], rcond=None)[0] if dep else np.zeros((len(base), 0))
    # exact dependencies give O(1) coefficients and rounding noise (~1e-12) elsewhere: drop
    # the noise so that the words, the values and the export agree
    kappa = np.where(np.abs(kappa) > _COEF_SHOW, kappa, 0.0)
    L = kappa * scales[base][:, None] / scales[dep][None, :] if dep else kappa
    dres = np.zeros(len(dep))
    for m, d in enumerate(dep):
        if col_norm[d] > 0:
            dres[m] = np.linalg.norm(R[:, d] - Rb @ kappa[:, m]) / col_norm[d]
    sb = np.linalg.svd(Rb, compute_uv=False)
    cond = float(sb[0] / sb[-1])

    base_desc = []
    for k, b in enumerate(base):
        terms = [(L[k, m], names[d]) for m, d in enumerate(dep) if abs(kappa[k, m]) > _COEF_SHOW]
        head = _fmt_combo(names[b], terms)
        meaning = _MEANING.get(names[b])
        base_desc.append(f"{head} [{units[b]}]" + (f"   ({meaning})" if meaning else ""))
    null_desc = []
    for m, d in enumerate(dep):
        nom = "" if nominal_theta is None else f"; fixed at nominal {nominal_theta[d]:.6g}"
        field = names[d].split("[")[0]
        if col_norm[d] == 0:
            text = f"{names[d]}: has no effect on the torque"
        else:
            partners = [names[base[k]] for k in range(len(base))
                        if abs(kappa[k, m]) > _COEF_SHOW]
            text = (f"{names[d]}: cannot be separated from {', '.join(partners)}"
                    f" (only the base combinations containing it are identified)")
            if dres[m] > 1e-6:
                text += f"; lumping residual {dres[m]:.1e} (near, not exact, dependency)"
        why = _WHY.get(field)
        if names[d] == "c_0" or names[d] == "c_F":
            why = ("the data see only c_F F_e + c_0, and c_F F_e and c_0 are proportional"
                   " when the load does not vary")
        null_desc.append(text + (f" [{why}]" if why else "") + nom)

    weak = []
    if len(base) > 1:
        _, sv, vt = np.linalg.svd(Rb, full_matrices=False)
        for k in range(len(sv)):
            if sv[k] < weak_rtol * s[0]:
                v = vt[k] / np.max(np.abs(vt[k]))
                terms = [(v[i], names[base[i]]) for i in np.argsort(-np.abs(v)) if abs(v[i]) > 0.1]
                txt = " ".join(f"{'-' if c < 0 else '+'} {abs(c):.2f}*{n}" for c, n in terms)
                weak.append(f"s/s_max = {sv[k] / s[0]:.1e}: {txt.lstrip('+ ')} (scaled units)")
    notes = list(notes)
    if svd_rank != len(base):
        notes.append(f"the SVD counts {svd_rank} singular values above the tolerance but the "
                     f"greedy selection found {len(base)} base columns: a column sits at the "
                     "threshold; treat the rank as uncertain")
    return IdentifiabilityReport(
        names=tuple(names), units=tuple(units), scales=scales,
        column_rms=col_norm / np.sqrt(n_rows), singular_values=s, rtol=float(rtol),
        weak_rtol=float(weak_rtol), rank=len(base), svd_rank=svd_rank, condition_number=cond,
        base=tuple(base), dependent=tuple(dep), lumping=np.asarray(L),
        dependent_residual=dres, base_descriptions=tuple(base_desc),
        null_descriptions=tuple(null_desc), weak=tuple(weak), notes=tuple(notes))


def structural_notes(spec: IdentSpec, nominal: Params, load=None) -> tuple[str, ...]:
    """Structural facts about the selection that the regressor alone does not show."""
    names = coordinate_names(spec)
    notes = []
    if any(n.startswith("platform_inertia") for n in names) or spec.load_law_pair:
        notes.append(
            "the two platforms move identically (they share the rotation R), so each shared"
            " parameter (platform inertia, hip-joint and thrust-bearing friction) appears only"
            " as the sum over both platforms: the fitted value is the two platforms' mean")
    if spec.load_law_pair:
        r_h, r_t = float(nominal.hip_radius), float(nominal.thrust_radius)
        m_m = float(nominal.platform_mass)
        notes.append(
            "eq. 16 r_h mu_h |F_e| + r_t mu_t |F_e + m_m g| = c_F F_e + c_0 for F_e >= 0: only"
            " c_F and c_0 are identifiable; hip_mu and thrust_mu are computed from them with"
            f" the fixed r_h = {r_h:g} m, r_t = {r_t:g} m and the ASSUMED platform mass"
            f" m_m = {m_m:g} kg (the platform mass enters only through the thrust bearing,"
            " c_0 = r_t mu_t m_m g)")
        if load is not None:
            ld = np.asarray(load, dtype=np.float64)
            neg = int(np.sum(ld < 0))
            if neg:
                notes.append(
                    f"WARNING: F_e < 0 at {neg} of {ld.size} samples (min {ld.min():.6g} N): "
                    "there eq. 16 is not c_F F_e + c_0; the fit stays exact in hip_mu and "
                    "thrust_mu but c_F, c_0 lose their simple meaning")
            else:
                notes.append(f"checked: F_e >= 0 at all {ld.size} samples (min {ld.min():.6g} N,"
                             f" max {ld.max():.6g} N)")
            if ld.size and np.ptp(ld) <= 1e-9 * max(1.0, float(np.abs(ld).max())):
                notes.append(f"the load is constant ({ld.mean():.6g} N): c_F and c_0 cannot"
                             " be separated")
    return tuple(notes)


def identifiability(Y, spec: IdentSpec, nominal: Params, load=None, rtol=DEFAULT_RANK_RTOL,
                    weak_rtol=DEFAULT_WEAK_RTOL) -> IdentifiabilityReport:
    """Base parameters and identifiability report of a regressor.

    Args:
        Y: (N, 3, P) regressor of ``spec`` (:func:`ident.model.regressor.regressor`).
        spec: the selection.
        nominal: nominal parameters (column scales, fixed values, structural notes).
        load: (N,) axial load [N] of the data, for the F_e >= 0 check (optional).
        rtol, weak_rtol: see the module docstring.

    Returns:
        :class:`IdentifiabilityReport`.

    >>> import ident, ident.model.regressor as rg
    >>> spec = rg.default_spec()
    >>> prof = ident.iso14242_walking()
    >>> q, qd, qdd, f = prof(prof.sample(200))
    >>> Y, _ = rg.regressor(ident.default_params(), spec, q, qd, qdd, f)
    >>> rep = identifiability(Y, spec, ident.default_params(), f)
    >>> rep.rank, rep.dependent_names
    (14, ('lever_dI', 'lever_inertia[2]', 'lever_mass'))
    """
    scales = coordinate_scales(spec, nominal)
    R = scaled_r_factor(Y, scales)
    return identifiability_from_r(
        R, coordinate_names(spec), coordinate_units(spec), scales, int(np.prod(np.shape(Y)[:2])),
        rtol, weak_rtol, structural_notes(spec, nominal, load),
        np.asarray(linear_coords(spec, nominal)))
