"""The exact identification problem: analytic motion, the true rig in the model's structure.

The study ``experiments.studies.identification`` and the sweep's ``source = "exact"`` use it:
the motion is the built-in profile sampled analytically (q, qd, qdd, load at ``rate_hz``),
the noise-free torque is the inverse dynamics of
:func:`ctrl.rig.true_rig.default_true_params` mapped into the fitted structure
(:func:`ident.workflow.identify_run.mapped_truth`, Stribeck excess removed), so the model is
exactly right and only the measured torque varies per seed:
tau_s = (1 + g_s) tau_true + sigma e_s (``docs/identification.md``).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Problem", "make_problem", "noisy_torque", "ls_batch", "mc_least_squares", "Z95"]

Z95 = 1.959963984540054
"""Two-sided 95 % quantile of the standard normal."""


class Problem(NamedTuple):
    """A noise-free identification problem with an exactly right model (host + jax arrays).

    Attributes:
        data: IdentData with the noise-free torque; truth: (r,) true base parameters.
        Ab: (3N, r) scaled base regressor (rows stacked sample-major, screws inner);
        scales: (r,) column scales; names, units: (r,) base parameter names and units;
        report: the identifiability report; nominal, spec: the fit's nominal params, spec.
        tau0: (N, 3) [N m] the torque at zero coordinates (the part not fitted).
    """

    data: object
    truth: np.ndarray
    Ab: jax.Array
    scales: np.ndarray
    names: tuple
    units: tuple
    report: object
    nominal: object
    spec: object
    tau0: jax.Array


@functools.lru_cache(maxsize=8)
def make_problem(cycles: int = 20, rate_hz: float = 1000.0,
                 profile: str = "iso14242-walking") -> Problem:
    """The problem of ``cycles`` cycles of the built-in ``profile`` at ``rate_hz`` [Hz].

    Cached per process (a sweep task builds it once per configuration).

    Raises:
        ValueError: unknown profile, cycles < 1.
        RuntimeError: the regressor does not reproduce the torque (a broken model).
    """
    from ctrl.rig.true_rig import default_true_params
    from ident.fit.data import IdentData
    from ident.fit.driver import identify
    from ident.fit.solvers import LeastSquares
    from ident.model.dynamics import torque
    from ident.model.params import default_params
    from ident.model.profiles import builtin_profile
    from ident.model.regressor import coordinate_scales, default_spec, linear_coords, regressor
    from ident.workflow.identify_run import mapped_truth

    if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
        raise ValueError(f"make_problem: cycles: expected an integer >= 1, got {cycles!r}")
    spec = default_spec()
    nominal = default_params()
    true = mapped_truth(default_true_params(), spec).replace(screw_stribeck=np.zeros(3))
    prof = builtin_profile(profile)
    t = np.arange(int(round(cycles * prof.period * rate_hz))) / rate_hz
    q, qd, qdd, load = (np.asarray(v) for v in prof(jnp.asarray(t)))
    tau = np.asarray(torque(true, q, qd, qdd, load))
    data = IdentData(q, qd, qdd, load, tau)
    rep = identify(data, LeastSquares(), nominal=nominal).report  # base columns of this motion
    Y, tau0 = regressor(nominal, spec, q, qd, qdd, load)
    scales = coordinate_scales(spec, nominal)[list(rep.base)]
    Yb = np.asarray(Y)[:, :, list(rep.base)].reshape(-1, len(rep.base))
    # the torque is linear in the coordinates: Y theta_true = Yb beta_true exactly
    truth = rep.beta_from_theta(np.asarray(linear_coords(spec, true)))
    resid = np.abs(np.asarray(tau0).reshape(-1) + Yb @ truth - tau.reshape(-1)).max()
    if resid > 1e-9 * np.abs(tau).max():
        raise RuntimeError(f"make_problem: regressor does not reproduce the torque ({resid})")
    return Problem(data=data, truth=truth, Ab=jnp.asarray(Yb * scales), scales=scales,
                   names=rep.base_names, units=tuple(rep.units[i] for i in rep.base),
                   report=rep, nominal=nominal, spec=spec, tau0=jnp.asarray(tau0))


def noisy_torque(prob: Problem, sigma: float, seeds, gain_error: float = 0.0) -> jax.Array:
    """(S, N, 3) [N m] measured torques of the seeds (S,).

    Seed s: e_s, g_s from ``jax.random.split(jax.random.fold_in(PRNGKey(0), s))``;
    tau_s = (1 + gain_error g_s) tau + sigma e_s, e_s iid N(0, 1) per sample and screw,
    g_s (3,) iid N(0, 1) per motor.
    """
    return _noisy_torque(jnp.asarray(prob.data.tau), sigma, jnp.asarray(seeds), gain_error)


@jax.jit
def _noisy_torque(tau, sigma, seeds, gain_error):
    """:func:`noisy_torque` as one program (op by op, vmap dispatches each primitive: 13 ms
    a call, about half of an exact point's cost)."""

    def one(s):
        k1, k2 = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(0), s))
        g = gain_error * jax.random.normal(k2, (3,))
        return (1.0 + g) * tau + sigma * jax.random.normal(k1, tau.shape)

    return jax.vmap(one)(seeds)


@jax.jit
def ls_batch(Ab, scales, y):
    """Least squares of many torque vectors on one regressor, vmapped.

    Args:
        Ab: (3N, r) scaled base regressor; scales: (r,) its column scales;
        y: (S, 3N) [N m] measured minus unfitted torque per seed.

    Returns:
        beta (S, r) [SI], std (S, r) Gauss-Newton std with the seed's own residual variance,
        cov_unit (r, r) = (Y_B^T Y_B)^-1.
    """
    Q, R = jnp.linalg.qr(Ab)
    rinv = jax.scipy.linalg.solve_triangular(R, jnp.eye(R.shape[0]), lower=False)
    cov_unit = (rinv @ rinv.T) * jnp.outer(scales, scales)

    def one(ys):
        qty = Q.T @ ys
        beta = jax.scipy.linalg.solve_triangular(R, qty, lower=False) * scales
        rss = jnp.sum((Ab @ (beta / scales) - ys) ** 2)
        s2 = rss / (ys.shape[0] - Ab.shape[1])
        return beta, jnp.sqrt(s2 * jnp.diag(cov_unit))

    beta, std = jax.vmap(one)(y)
    return beta, std, cov_unit


def mc_least_squares(prob: Problem, sigma: float, seeds, gain_error: float = 0.0):
    """Vmapped LS over the seeds: (beta (S, r), std (S, r), crb_std (r,)) [SI].

    crb_std = sigma sqrt(diag (Y_B^T Y_B)^-1), the Cramer-Rao bound with the true sigma.
    """
    tau = noisy_torque(prob, sigma, seeds, gain_error)
    y = (tau - prob.tau0[None]).reshape(tau.shape[0], -1)
    beta, std, cov_unit = ls_batch(prob.Ab, jnp.asarray(prob.scales), y)
    crb = sigma * np.sqrt(np.diag(np.asarray(cov_unit)))
    return np.asarray(beta), np.asarray(std), crb
