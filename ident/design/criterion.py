"""The design criterion: information about the base parameters at the rig's noise levels.

For a trajectory sampled on a grid of N points per period, the model's own regressor
(:func:`ident.model.regressor.regressor`) gives Y (N, 3, P); its base columns (those that
:func:`ident.fit.identifiability.identifiability` selects: the structural dependencies are the
same for every trajectory) scaled by :func:`ident.model.regressor.coordinate_scales` form A
(N, 3, r). With white torque noise of std sigma per sample and screw, a rate of f samples/s and
C cycles, the Fisher information of the scaled base parameters is

    F = (f T C / N) / sigma^2 * sum_n w_n A_n^T A_n,

the grid sum standing for the sum over the f T C logged samples (the regressor is a smooth
periodic function of time, so the grid sum converges fast). w_n is a smooth gate
prod_i logistic((|omega_i| - omega_min) / width) that leaves out, as the fit does
(``PrepConfig.min_screw_speed``), the samples where a screw turns slower than omega_min.

Torque gains. ``identify_log`` fits the three drives' relative torque gains with the
parameters (mean kept at 1). They are two nuisance columns tau_i(t) c_i (c a contrast basis,
tau the torque of the reference parameters); the information about the base parameters is
then the Schur complement M = F_bb - F_bg F_gg^-1 F_gb, and the Cramer-Rao covariance is M^-1.
The common torque-calibration factor (the mean gain) cannot be revealed by any trajectory and
is not part of M (docs/excitation.md).

Criteria: ``"d"`` log det M (D-optimal, the default), ``"e"`` log lambda_min(M) (E-optimal),
``"a"`` -log sum_j w_j var_j / beta_j^2 (weighted A-optimal on the relative Cramer-Rao
variances: with unit weights the sum of squared relative stds, so the worst parameters carry
it; weights pick chosen parameters, :func:`relative_weights`).
The condition number is that of the scaled, gated base regressor, sqrt(lambda_max /
lambda_min) of sum_n w_n A_n^T A_n (the number :func:`ident.fit.identifiability.identifiability`
reports, with the gate).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ident.design.trajectory import FourierTrajectory, evaluate
from ident.fit.identifiability import IdentifiabilityReport, identifiability
from ident.model.dynamics import torque
from ident.model.leg_kinematics import kinematics
from ident.model.params import Params
from ident.model.profiles import iso14242_walking
from ident.model.regressor import (
    FULL_LINEAR,
    IdentSpec,
    coordinate_scales,
    linear_coords,
    regressor,
)
from ident.model.transmission import screw_ratio

__all__ = [
    "CRITERIA",
    "NoiseModel",
    "DesignProblem",
    "make_problem",
    "information",
    "information_from_samples",
    "information_from_regressor",
    "criterion_value",
    "parameter_weights",
    "unit_norm_condition_number",
    "weakest_directions",
    "relative_weights",
    "Prediction",
    "predict",
    "reference_base",
]

CRITERIA = ("d", "e", "a")

_CONTRAST = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, -2.0]]).T / np.array([np.sqrt(2), np.sqrt(6)])
# (3, 2) orthonormal contrasts: relative torque gains with their mean fixed


@dataclass(frozen=True)
class NoiseModel:
    """The measurement noise the information is computed for.

    Attributes:
        torque_noise: [N m] std of the measured motor torque per sample and screw
            (``SensorConfig.default().torque_noise`` = 5 mN m).
        rate_hz: [Hz] log sample rate (1 kHz).
        torque_gains: the fit estimates the relative torque gains (``PrepConfig.torque_gains``).
    """

    torque_noise: float = 5e-3
    rate_hz: float = 1000.0
    torque_gains: bool = True

    def __post_init__(self):
        for n in ("torque_noise", "rate_hz"):
            v = getattr(self, n)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise ValueError(f"NoiseModel.{n}: expected a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class DesignProblem:
    """Everything the criterion needs besides the trajectory (a pytree; spec, base static).

    Attributes:
        params: nominal parameters (the regressor's geometry and fixed widths).
        spec: the identified structure (static).
        base: (r,) indices of the base coordinates (static tuple).
        base_names: their names (static).
        scales: (P,) column scales.
        theta_ref: (P,) reference coordinates (the torque of the gain columns, and the
            relative stds).
        beta_ref: (r,) reference base parameter values.
        theta_true: (P',) the true rig's coordinates in ``torque_spec``.
        torque_spec: ``spec`` extended by every other linear leaf (static): the true rig's
            torque is tau0 + Y' theta_true exactly (checked by :func:`make_problem`), so one
            regressor evaluation gives both the information and the torque limit.
        noise: :class:`NoiseModel` (static).
        min_screw_speed, gate_width: [rad/s] the sample gate (static).
    """

    params: Params
    scales: jax.Array
    theta_ref: jax.Array
    beta_ref: jax.Array
    theta_true: jax.Array
    spec: IdentSpec
    torque_spec: IdentSpec
    base: tuple[int, ...]
    base_names: tuple[str, ...]
    noise: NoiseModel
    min_screw_speed: float
    gate_width: float


jax.tree_util.register_dataclass(
    DesignProblem, data_fields=["params", "scales", "theta_ref", "beta_ref", "theta_true"],
    meta_fields=["spec", "torque_spec", "base", "base_names", "noise", "min_screw_speed",
                 "gate_width"])


def reference_base(params: Params, spec: IdentSpec, n: int = 400) -> IdentifiabilityReport:
    """Base parameters of ``spec`` on the ISO 14242-1 walking cycle (the structural base).

    The dependencies of this model are structural (the same for every trajectory that moves
    all three angles and varies the load), so the ISO cycle serves to choose the base
    columns; :func:`predict` checks that a design has the same base.
    """
    prof = iso14242_walking()
    q, qd, qdd, f = prof(prof.sample(n))
    Y, _ = regressor(params, spec, q, qd, qdd, f)
    return identifiability(Y, spec, params, f)


def make_problem(params: Params, spec: IdentSpec, reference: Params, true_params: Params,
                 limits, noise: NoiseModel | None = None) -> DesignProblem:
    """Build a :class:`DesignProblem`.

    Args:
        params: nominal parameters (regressor).
        spec: identified structure.
        reference: parameters whose coordinates give the relative stds (e.g. the true rig
            mapped into ``spec``).
        true_params: the true rig (torque limit and the torque of the gain columns); it
            must share ``params``' geometry and nonlinear widths (only linear leaves differ).
        limits: :class:`ident.design.limits.RigLimits` (the sample gate).
        noise: default :class:`NoiseModel`.

    Raises:
        ValueError: a zero reference base parameter, or a true rig that differs from
            ``params`` outside the linear leaves.
    """
    rep = reference_base(params, spec)
    theta_ref = np.asarray(linear_coords(spec, reference))
    beta_ref = rep.beta_from_theta(theta_ref)
    if np.any(beta_ref == 0):
        zero = [rep.base_names[i] for i in np.flatnonzero(beta_ref == 0)]
        raise ValueError(f"reference: base parameter(s) {zero} are zero; relative stds need a "
                         "non-zero reference value")
    tspec = IdentSpec(linear=spec.linear + tuple(e for e in FULL_LINEAR if e not in spec.linear))
    theta_true = np.asarray(linear_coords(tspec, true_params))
    prof = iso14242_walking()
    q, qd, qdd, f = prof(prof.sample(50))
    Y, tau0 = regressor(params, tspec, q, qd, qdd, f)
    err = float(np.abs(np.asarray(tau0 + Y @ theta_true - torque(true_params, q, qd, qdd, f))
                       ).max())
    if not err < 1e-9:  # exact to rounding (the torque is linear in these leaves)
        raise ValueError(
            f"true_params: differs from params outside the linear leaves (torque mismatch "
            f"{err:.3g} N m); the design needs the same geometry and smooth-sign widths")
    return DesignProblem(
        params=params, scales=jnp.asarray(coordinate_scales(spec, params)),
        theta_ref=jnp.asarray(theta_ref), beta_ref=jnp.asarray(beta_ref),
        theta_true=jnp.asarray(theta_true), spec=spec, torque_spec=tspec,
        base=tuple(rep.base), base_names=rep.base_names,
        noise=NoiseModel() if noise is None else noise,
        min_screw_speed=float(limits.min_screw_speed), gate_width=float(limits.gate_width))


def information_from_regressor(prob: DesignProblem, Y, tau, screw_speed, samples_per_point):
    """Fisher information pieces from a regressor of ``torque_spec`` at N samples.

    Args:
        prob: the problem.
        Y: (N, 3, P') regressor of ``prob.torque_spec``; tau: (N, 3) [N m] measured (true)
            torque; screw_speed: (N, 3) [rad/s].
        samples_per_point: logged samples each point stands for.

    Returns:
        ``(M, G)``: M (r, r) the information about the scaled base parameters (gains
        eliminated when ``noise.torque_gains``) [1]; G (r, r) = sum_n w_n A_n^T A_n the
        gated scaled base Gram matrix [N^2 m^2] (its eigenvalues give the condition number).
    """
    base = jnp.asarray(prob.base)
    A = Y[..., base] * prob.scales[base]  # (N, 3, r); spec's coordinates come first in Y
    om = screw_speed
    gate = jax.nn.sigmoid((jnp.sqrt(om**2 + 1e-12) - prob.min_screw_speed) / prob.gate_width)
    w = jnp.prod(gate, axis=-1) * samples_per_point  # (N,)
    G = jnp.einsum("n,nir,nis->rs", w, A, A)
    inv_s2 = 1.0 / prob.noise.torque_noise**2
    if not prob.noise.torque_gains:
        return G * inv_s2, G
    B = tau[..., None] * jnp.asarray(_CONTRAST)  # (N, 3, 2) gain columns
    Fab = jnp.einsum("n,nir,nis->rs", w, A, B)
    Fbb = jnp.einsum("n,nir,nis->rs", w, B, B)
    M = G - Fab @ jnp.linalg.solve(Fbb, Fab.T)
    return M * inv_s2, G


def information_from_samples(prob: DesignProblem, q, qd, qdd, load, samples_per_point):
    """:func:`information_from_regressor` of N samples (q, qd, qdd (N, 3), load (N,))."""
    Y, tau0 = regressor(prob.params, prob.torque_spec, q, qd, qdd, load)
    k = kinematics(prob.params, q, qd, qdd)
    return information_from_regressor(prob, Y, tau0 + Y @ prob.theta_true,
                                      screw_ratio(prob.params) * k.Ld, samples_per_point)


def information(prob: DesignProblem, traj: FourierTrajectory, n_grid: int, cycles: int):
    """:func:`information_from_samples` on ``n_grid`` points of one period, for C cycles."""
    t = jnp.arange(n_grid) * (traj.period / n_grid)
    q, qd, qdd, f, _ = evaluate(traj, t)
    per = prob.noise.rate_hz * traj.period * cycles / n_grid
    return information_from_samples(prob, q, qd, qdd, f, per)


def criterion_value(M, kind: str = "d", rel=None):
    """The criterion of an information matrix M (r, r): larger is better (traceable).

    ``rel`` (r,) is needed by ``"a"`` only: w_j (s_j / beta_j)^2 of :func:`relative_weights`,
    so that sum_j rel_j (M^-1)_jj is the weighted sum of the relative variances.
    """
    M = 0.5 * (M + M.T)
    if kind == "d":
        L = jnp.linalg.cholesky(M)
        return 2.0 * jnp.sum(jnp.log(jnp.diag(L)))
    if kind == "e":
        return jnp.log(jnp.linalg.eigvalsh(M)[0])
    if kind == "a":
        if rel is None:
            raise ValueError("criterion 'a': needs rel (relative_weights)")
        L = jnp.linalg.cholesky(M)
        Linv = jax.scipy.linalg.solve_triangular(L, jnp.eye(M.shape[0], dtype=M.dtype),
                                                 lower=True)
        return -jnp.log(jnp.sum(rel * jnp.sum(Linv**2, axis=0)))  # diag(M^-1) = col norms
    raise ValueError(f"criterion: expected one of {CRITERIA}, got {kind!r}")


def parameter_weights(names, weights=None) -> np.ndarray:
    """(r,) the weights w of criterion ``"a"`` for base parameters ``names`` (host).

    Args:
        names: (r,) base parameter names.
        weights: None (every base parameter weight 1) or ``((name, w), ...)``: only the named
            base parameters, with weights w > 0.

    Raises:
        ValueError: an unknown or repeated name (the base parameters are listed) or a weight
            that is not a finite number > 0.
    """
    names = tuple(names)
    if weights is None:
        return np.ones(len(names))
    w = np.zeros(len(names))
    for name, v in weights:
        if name not in names:
            raise ValueError(f"weights: {name!r} is not a base parameter of the design; "
                             f"expected one of {', '.join(names)}")
        if w[names.index(name)] > 0:
            raise ValueError(f"weights: {name!r} is given twice")
        if isinstance(v, bool) or not isinstance(v, int | float) or not (np.isfinite(v)
                                                                         and v > 0):
            raise ValueError(f"weights: {name}={v!r}; expected a finite weight > 0")
        w[names.index(name)] = float(v)
    return w


def relative_weights(prob: DesignProblem, weights=None):
    """(r,) w_j (s_j / beta_j)^2 for criterion ``"a"`` (traceable in ``prob``): with it,
    sum_j rel_j (M^-1)_jj = sum_j w_j var_j / beta_j^2 for the scaled information M.

    Raises:
        ValueError: bad ``weights`` (:func:`parameter_weights`).
    """
    w = parameter_weights(prob.base_names, weights)
    sc = prob.scales[jnp.asarray(prob.base)]
    return jnp.asarray(w) * (sc / jnp.abs(prob.beta_ref)) ** 2


@dataclass(frozen=True)
class Prediction:
    """What a design predicts for the identification (host values).

    Attributes:
        names: (r,) base parameter names; reference: (r,) their reference values (SI).
        std: (r,) [SI] Cramer-Rao std from the noise (gains included when fitted).
        rel_std: (r,) [1] std / |reference|.
        log_det: log det M of the scaled information; condition_number: of the gated scaled
            base regressor.
        moving_fraction: share of the samples the gate keeps (weight sum / samples).
        cycles: logged cycles the numbers are for.
        weakest: the two weakest directions of the gated scaled Gram matrix
            (:func:`weakest_directions`).
        unit_norm_condition_number: the condition number with the columns scaled to unit
            norm instead (:func:`unit_norm_condition_number`).
    """

    names: tuple[str, ...]
    reference: np.ndarray
    std: np.ndarray
    rel_std: np.ndarray
    log_det: float
    condition_number: float
    moving_fraction: float
    cycles: int
    weakest: tuple = ()
    unit_norm_condition_number: float = float("nan")

    @property
    def worst(self) -> tuple[str, float]:
        i = int(np.argmax(self.rel_std))
        return self.names[i], float(self.rel_std[i])

    def to_dict(self) -> dict:
        return {"names": list(self.names), "reference": self.reference.tolist(),
                "std": self.std.tolist(), "rel_std": self.rel_std.tolist(),
                "log_det": self.log_det, "condition_number": self.condition_number,
                "moving_fraction": self.moving_fraction, "cycles": self.cycles,
                "weakest": [dict(d) for d in self.weakest],
                "unit_norm_condition_number": self.unit_norm_condition_number}


def unit_norm_condition_number(G) -> float:
    """sqrt(lambda_max / lambda_min) of the Gram matrix G (r, r) with its columns scaled to
    unit norm: within sqrt(r) of the best diagonal scaling (van der Sluis), a measure of
    collinearity alone, blind to how much torque each parameter makes (host)."""
    G = np.asarray(G)
    d = np.sqrt(np.diag(G))
    w = np.linalg.eigvalsh(G / np.outer(d, d))
    return float(np.sqrt(w[-1] / w[0]))


def weakest_directions(names, G, k: int = 2) -> tuple[dict, ...]:
    """The k weakest directions of the gated scaled Gram matrix G (r, r) (host).

    Each: ``ratio`` sqrt(lambda_max / lambda) (the first is the condition number),
    ``components`` the three largest entries of the unit eigenvector as (name, value), and
    ``column_norm`` the column norm of its largest entry relative to the longest column. A
    direction that is one parameter with a short column is a small torque, not a
    collinearity: since sigma_min <= the shortest column norm <= sigma_max, its inverse
    bounds the condition number from below.
    """
    G = np.asarray(G)
    w, V = np.linalg.eigh(0.5 * (G + G.T))
    norms = np.sqrt(np.diag(G))
    out = []
    for j in range(min(k, len(names))):
        v = V[:, j] * (1.0 if V[np.argmax(np.abs(V[:, j])), j] > 0 else -1.0)
        top = np.argsort(-np.abs(v))[:3]
        out.append({"ratio": float(np.sqrt(w[-1] / w[j])),
                    "components": [(names[i], float(v[i])) for i in top],
                    "column_norm": float(norms[top[0]] / norms.max())})
    return tuple(out)


def _predict_from(prob, M, G):
    """(std (r,) [SI], log det M, condition number) of host information pieces."""
    M, G = np.asarray(M), np.asarray(G)
    cov = np.linalg.inv(0.5 * (M + M.T))
    sc = np.asarray(prob.scales)[list(prob.base)]
    std = np.sqrt(np.diag(cov)) * sc
    ev = np.linalg.eigvalsh(0.5 * (G + G.T))
    sign, ld = np.linalg.slogdet(M)
    return std, float(ld if sign > 0 else -np.inf), float(np.sqrt(ev[-1] / ev[0]))


def predict(prob: DesignProblem, q, qd, qdd, load, cycles: int,
            samples_per_point: float) -> Prediction:
    """Predicted stds from samples of one cycle (host call; e.g. a profile's 1 kHz samples).

    Args:
        prob: the problem.
        q, qd, qdd: (N, 3) one period of motion; load: (N,) [N].
        cycles: logged cycles.
        samples_per_point: logged samples each given sample stands for, per cycle.
    """
    M, G = _info_jit(prob, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd),
                     jnp.asarray(load), samples_per_point * cycles)
    std, ld, cond = _predict_from(prob, M, G)
    beta = np.asarray(prob.beta_ref)
    k = kinematics(prob.params, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd))
    om = np.abs(np.asarray(screw_ratio(prob.params) * k.Ld))
    return Prediction(names=prob.base_names, reference=beta, std=std,
                      rel_std=std / np.abs(beta), log_det=ld, condition_number=cond,
                      moving_fraction=float(np.mean(om.min(axis=1) > prob.min_screw_speed)),
                      cycles=int(cycles), weakest=weakest_directions(prob.base_names, G),
                      unit_norm_condition_number=unit_norm_condition_number(G))


_info_jit = jax.jit(information_from_samples)
