"""Parameter draws for the uncertainty step: from a covariance or an identification export.

:func:`load_identified` reads a parameter set (plain ``hipsim.params/1`` or a fit export with
its covariance); :func:`parameter_draws` turns an export into the stacked draws that
:func:`ctrl.compare.comparison.run_comparison` runs variant (b) with.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ident.model.params import Params

__all__ = ["draws_from_covariance", "draws_from_fit", "load_identified", "parameter_draws"]


def draws_from_covariance(mean: Params, theta, cov, to_params: Callable, n: int,
                          key) -> Params:
    """Gaussian parameter draws, stacked: ``to_params(mean, theta_s)`` for theta_s ~ N(theta, cov).

    Args:
        mean: the point estimate (structure of the draws).
        theta: (K,) estimated coordinates [their units].
        cov: (K, K) their covariance (symmetric positive semi-definite).
        to_params: ``(mean, theta_s (K,)) -> Params``, jnp-traceable (vmapped).
        n: number of draws S >= 1.
        key: PRNG key.

    Returns:
        Params with (S,) + shape leaves.

    Raises:
        ValueError: bad shapes, non-finite values, or a covariance that is not PSD.
    """
    theta = np.asarray(theta, np.float64)
    cov = np.asarray(cov, np.float64)
    k = theta.shape[0] if theta.ndim == 1 else -1
    if k < 1 or cov.shape != (k, k) or not (np.isfinite(theta).all() and np.isfinite(cov).all()):
        raise ValueError(f"draws_from_covariance: expected finite theta (K,) and cov (K, K), "
                         f"got {theta.shape} and {cov.shape}")
    if n < 1:
        raise ValueError(f"draws_from_covariance: n must be >= 1, got {n}")
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    if w.min() < -1e-9 * max(w.max(), 0.0):  # rounding of a PSD matrix stays above this
        raise ValueError(f"draws_from_covariance: cov is not positive semi-definite "
                         f"(smallest eigenvalue {w.min():.3g})")
    root = v * np.sqrt(np.clip(w, 0.0, None))
    z = np.asarray(jax.random.normal(key, (n, k)))
    samples = jnp.asarray(theta + z @ root.T)
    return jax.jit(jax.vmap(to_params, in_axes=(None, 0)))(mean, samples)


def draws_from_fit(params: Params, record, n: int, key) -> Params:
    """Draws of the identified Params from an export's covariance (``ident.fit.export.load_fit``).

    The export's covariance is over its ``identified`` quantities: the base parameters
    beta (combinations b = theta_base + lumping theta_dep of the linear coordinates) then
    the nonlinear entries. A draw sets the base coordinates to beta_s - lumping theta_dep
    with the dependent coordinates kept at their fixed values (as the fit does), maps them
    back with :func:`ident.model.regressor.with_linear_coords` (c_F, c_0 to hip_mu, thrust_mu),
    and sets the nonlinear entries; at the estimate it gives ``params`` back.

    Args:
        params, record: the pair that ``ident.fit.export.load_fit`` returns.
        n: number of draws S >= 1.
        key: PRNG key.

    Returns:
        Params with (S,) + shape leaves.
    """
    from ident.model.regressor import (
        coordinate_names,
        linear_coords,
        with_linear_coords,
        with_nonlinear_values,
    )

    spec, idf = record.spec, record.identifiability
    coord = coordinate_names(spec)
    bi = np.array([coord.index(c) for c in idf["base"]], dtype=int)
    di = np.array([coord.index(c) for c in idf["dependent"]], dtype=int)
    r = len(bi)
    lump = np.asarray(idf["lumping"], np.float64).reshape(r, len(di))
    theta0 = np.asarray(linear_coords(spec, params))
    offset = lump @ theta0[di] if len(di) else np.zeros(r)
    mean = np.array([e["value"] for e in record.identified], np.float64)

    def to_params(p, x):
        p = with_linear_coords(p, spec, jnp.asarray(theta0).at[bi].set(x[:r] - offset))
        return with_nonlinear_values(p, spec, x[r:]) if spec.nonlinear else p

    return draws_from_covariance(params, mean, record.covariance, to_params, n, key)


def load_identified(path):
    """The identified parameters of a params file or an identification export.

    Args:
        path: a ``hipsim.params/1`` JSON file or a fit export (``ident.fit.export``).

    Returns:
        (Params, fit record), the record None for a plain params file.

    Raises:
        ValueError, FileNotFoundError: the file is missing or not a valid file of either kind.
    """
    from ident.fit.export import load_fit
    from ident.model.params_io import SCHEMA, load_params

    try:
        schema = json.loads(Path(path).read_text(encoding="utf-8")).get("schema")
    except (OSError, ValueError, AttributeError):
        schema = None  # load_params gives the precise error
    if schema in (SCHEMA, None):
        return load_params(path), None
    return load_fit(path)


def parameter_draws(record, n: int, seed: int, params: Params | None = None):
    """(draws, "") of the identified Params from an export's covariance, or (None, why).

    Args:
        record: the fit record of :func:`load_identified` (None for a plain params file).
        n: number of draws (0 skips).
        seed: the run's seed (the draws use ``fold_in(PRNGKey(seed), 1)``).
        params: the identified Params that came with ``record`` (needed to draw; without
            it the step is skipped with a message saying so).

    Returns:
        (Params with (n,) + shape leaves, "") or (None, the reason the step is skipped).
    """
    if record is None:
        return None, ("no covariance: --params is a plain hipsim.params/1 file, so the "
                      "uncertainty step is skipped (give an identification export)")
    if n == 0:
        return None, "--uncertainty-samples 0: uncertainty step skipped"
    if params is None:
        return None, ("parameter_draws: params= (the identified Params loaded with the record) "
                      "was not given: uncertainty step skipped")
    return draws_from_fit(params, record, n, jax.random.fold_in(jax.random.PRNGKey(seed), 1)), ""
