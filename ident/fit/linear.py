"""Closed-form least squares on the base parameters: ordinary, weighted, with a Gaussian prior.

The model is y = tau - tau0 = Y_B beta + noise, with Y_B (N, 3, r) the base columns of the
regressor (:mod:`ident.fit.identifiability`) and the noise independent between samples with one
variance sigma_i^2 per screw i.

Compression. One pass over the data computes, for each screw i, the R factor of the
column-scaled [Y_i | y_i] (N, P + 1) by a tall-skinny QR (blocks of 1024 rows, then the
stacked block factors). Because [Y_i | y_i] = Q_i R_i with orthonormal Q_i,
|Y_i,B x - y_i| = |R_i[:, B] x - R_i[:, y]| for every x and every column subset B: OLS, WLS
with any per-screw weights, the residual sums of squares per screw and the covariances all
follow exactly from three (P + 1) x (P + 1) matrices, without touching the data again.

- **OLS**: beta = argmin |y - Y_B beta|^2; covariance sigma^2 (Y_B^T Y_B)^-1 with the pooled
  sigma^2 = RSS / (3N - r).
- **WLS**: per-screw variances sigma_i^2 = RSS_i / (N - r/3) from the OLS residuals (r/3: the
  fitted parameters' degrees of freedom shared evenly over the screws), then one re-weighted
  solve with W = diag(1/sigma_i^2); covariance s^2 (Y_B^T W Y_B)^-1 with
  s^2 = r^T W r / (3N - r) (close to 1 when the variance model holds).
- **Prior**: N(beta0, diag(sigma_p^2)) on the base parameters adds the rows
  (beta - beta0) / sigma_p; the data weights are then absolute (1/sigma_i from an
  unregularised fit) and the covariance is the posterior (Y^T W Y + Sigma_p^-1)^-1.

References:
    M. Gautier, "Dynamic identification of robots with power model", ICRA 1997 (per-joint
    variances from OLS residuals); A. Benson, D. Gleich, J. Demmel, "Direct QR factorizations
    for tall-and-skinny matrices in MapReduce architectures", 2013 (TSQR).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "LinearSolution",
    "solve_base",
    "fit_ols",
    "fit_wls",
    "per_screw_sigma",
]

class LinearSolution(NamedTuple):
    """Result of a closed-form fit on the base parameters.

    Attributes:
        beta: (r,) base parameter estimates [SI, coordinate units].
        cov: (r, r) covariance of beta.
        rss: (3,) [N^2 m^2] residual sum of squares per screw.
        sigma: (3,) [N m] per-screw noise standard deviation, sqrt(rss_i / (N - r/3)).
        s2: variance factor (OLS: pooled sigma^2 [N^2 m^2]; WLS: weighted, ~1).
        dof: 3N - r.
    """

    beta: np.ndarray
    cov: np.ndarray
    rss: np.ndarray
    sigma: np.ndarray
    s2: float
    dof: int


def solve_base(Rs, base, scales_b, sqrt_w, prior_mean=None, prior_std=None):
    """min sum_i w_i |Y_i,B beta - y_i|^2 + |(beta - beta0) / sigma_p|^2 in R-space.

    Args:
        Rs: (3, P + 1, P + 1) per-screw R factors
            (:func:`ident.fit.identifiability.screw_r_factors`).
        base: (r,) column indices of the base coordinates.
        scales_b: (r,) their column scales (as used to build ``Rs``).
        sqrt_w: (3,) square roots of the per-screw weights.
        prior_mean, prior_std: optional (r,) prior on beta.

    Returns:
        ``(beta (r,), cov_unscaled (r, r) = (Y^T W Y + Sigma_p^-1)^-1, rss (3,))``.
    """
    Rs = np.asarray(Rs)
    p = Rs.shape[-1] - 1
    cols = list(base)
    A = (Rs[:, :, cols] * np.asarray(sqrt_w)[:, None, None]).reshape(-1, len(cols))
    b = (Rs[:, :, p] * np.asarray(sqrt_w)[:, None]).reshape(-1)
    if prior_mean is not None:
        isd = 1.0 / np.asarray(prior_std, dtype=np.float64)
        A = np.concatenate([A, np.diag(isd * scales_b)])
        b = np.concatenate([b, isd * np.asarray(prior_mean)])
    Q, R = np.linalg.qr(A)
    x = np.linalg.solve(R, Q.T @ b)
    Rinv = np.linalg.solve(R, np.eye(len(cols)))
    cov = (Rinv @ Rinv.T) * np.outer(scales_b, scales_b)
    rss = np.sum((Rs[:, :, cols] @ x - Rs[:, :, p]) ** 2, axis=1)
    return x * scales_b, cov, rss


def per_screw_sigma(rss, n: int, n_params: int) -> np.ndarray:
    """Per-screw noise std (3,) [N m]: sqrt(RSS_i / (N - r/3)) (see the module docstring)."""
    return np.sqrt(np.asarray(rss) / max(n - n_params / 3.0, 1.0))


def fit_ols(Rs, n: int, base, scales_b, prior=None) -> LinearSolution:
    """Ordinary least squares on the base parameters (see the module docstring).

    Args:
        Rs: (3, P + 1, P + 1) per-screw R factors; n: number of samples N.
        base: (r,) base column indices; scales_b: (r,) their scales.
        prior: optional ``(beta0 (r,), sigma_p (r,))``.

    Returns:
        :class:`LinearSolution`.
    """
    r = len(base)
    dof = 3 * n - r
    beta, cov, rss = solve_base(Rs, base, scales_b, np.ones(3))
    s2 = float(np.sum(rss)) / max(dof, 1)
    cov = cov * s2
    if prior is not None:
        w = np.full(3, 1.0 / np.sqrt(s2))
        beta, cov, rss = solve_base(Rs, base, scales_b, w, prior[0], prior[1])
    return LinearSolution(beta, cov, rss, per_screw_sigma(rss, n, r), s2, dof)


def fit_wls(Rs, n: int, base, scales_b, prior=None, sigma=None) -> LinearSolution:
    """Weighted least squares with per-screw variances from OLS residuals (one re-weighting).

    Args:
        Rs, n, base, scales_b, prior: as :func:`fit_ols`.
        sigma: (3,) [N m] per-screw noise std to weight with; from an OLS fit when omitted.

    Returns:
        :class:`LinearSolution` (``sigma`` re-estimated from the WLS residuals).

    Raises:
        ValueError: a per-screw noise std is zero or not finite (noise-free data cannot be
            weighted; use OLS).
    """
    r = len(base)
    dof = 3 * n - r
    if sigma is None:
        sigma = fit_ols(Rs, n, base, scales_b).sigma
    sigma = np.asarray(sigma, dtype=np.float64)
    if not (np.all(np.isfinite(sigma)) and np.all(sigma > 0)):
        raise ValueError(
            f"WLS: per-screw noise std {sigma.tolist()} N m has a zero or non-finite entry "
            "(noise-free data or a screw with an exact fit): weights 1/sigma^2 are undefined; "
            "use method='ls'")
    pm, ps = (None, None) if prior is None else prior
    beta, cov, rss = solve_base(Rs, base, scales_b, 1.0 / sigma, pm, ps)
    s2 = float(np.sum(rss / sigma**2)) / max(dof, 1)
    cov = cov * (s2 if prior is None else 1.0)
    return LinearSolution(beta, cov, rss, per_screw_sigma(rss, n, r), s2, dof)
