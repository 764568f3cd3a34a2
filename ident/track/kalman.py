"""Kalman filters over parameters: a random walk (RLS with forgetting) and an extended filter.

The parameters u (P,) follow a random walk u_k = u_(k-1) + w_k, w ~ N(0, Q), optionally with
fading memory (the prior covariance multiplied by alpha^2 >= 1 before Q is added: RLS with
forgetting factor lambda = 1 / alpha^2). Each sample measures z = H u + v, v ~ N(0, R), with
H (M, P) a regressor row block (the torque regressor of three screws: M = 3). The arithmetic
is that of filterpy's ``KalmanFilter`` / ``ExtendedKalmanFilter`` (predict, then update with
the Joseph form P = (I - K H) P (I - K H)^T + K R K^T), so the host reference and this JAX
version agree to rounding (tests/track). R is diagonal (independent screws), so the update
is done row by row (:func:`_sequential`), which is the same update and much faster on CPU.

Excitation gating: ``mask`` (M,) marks the measurement rows that carry information (e.g. a
screw that turns). A masked row has its H row and its innovation set to zero; with R
diagonal its Kalman gain column is then exactly zero, so the update ignores it. With every
row masked the update leaves u and P unchanged (the random walk still widens P).

Everything is pure JAX (jit, vmap, lax.scan) on float64; units are those of u, z and H.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["KFState", "kf_init", "kf_predict", "kf_update", "kf_step", "kf_scan",
           "ekf_update", "ekf_step", "information_sums"]


class KFState(NamedTuple):
    """State of a parameter Kalman filter.

    Attributes:
        x: (P,) parameter estimate (the caller's units, usually scaled coordinates).
        P: (P, P) its covariance.
    """

    x: jax.Array
    P: jax.Array


def kf_init(x0, P0) -> KFState:
    """A :class:`KFState` from x0 (P,) and P0 (P, P) or its diagonal (P,)."""
    x0 = jnp.asarray(x0, dtype=jnp.float64)
    P0 = jnp.asarray(P0, dtype=jnp.float64)
    if P0.ndim == 1:
        P0 = jnp.diag(P0)
    if x0.ndim != 1 or P0.shape != (x0.shape[0],) * 2:
        raise ValueError(f"kf_init: expected x0 (P,) and P0 (P, P) or (P,), got {x0.shape}, "
                         f"{P0.shape}")
    return KFState(x=x0, P=P0)


def kf_predict(state: KFState, Q, alpha=1.0) -> KFState:
    """Random-walk prediction: x unchanged, P <- alpha^2 P + Q (Q (P, P))."""
    return KFState(x=state.x, P=(alpha * alpha) * state.P + Q)


def _sequential(state: KFState, H, y0, r, mask):
    """The update as M scalar updates (R = diag(r) diagonal, so they equal the joint one).

    Row i: s = h P h^T + r_i, k = P h^T / s, x += k (y0_i - h (x - x_prior)) and
    P -= (P h^T)(P h^T)^T / s, which is the Joseph form (I - k h) P (I - k h)^T + r_i k k^T
    expanded for the optimal gain. A few fused element-wise loops per sample instead of small
    matrix products (XLA:CPU runs each of those as a kernel of its own: 35 us a sample for
    the joint 8 x 3 update against under 3 us like this, benchmarks/bench_track.py).
    """
    x0 = state.x
    x, P = state.x, state.P
    m = jnp.ones(H.shape[0]) if mask is None else jnp.asarray(mask, dtype=jnp.float64)
    for i in range(H.shape[0]):
        h = H[i] * m[i]
        ph = jnp.sum(P * h[None, :], axis=1)
        s = jnp.sum(h * ph) + r[i]
        innov = m[i] * y0[i] - jnp.sum(h * (x - x0))
        x = x + ph * (innov / s)
        P = P - ph[:, None] * ph[None, :] / s
    return KFState(x=x, P=P)


def kf_update(state: KFState, H, z, r, mask=None) -> tuple[KFState, jax.Array]:
    """Measurement update with z (M,) = H (M, P) x + noise of variances r (M,) (diagonal R);
    ``mask`` (M,) bool/0-1: rows used (None: all).

    Returns:
        (posterior state, innovation z - H x (M,) of the prior, masked rows zero).
    """
    H = jnp.asarray(H, dtype=jnp.float64)
    y = jnp.asarray(z, dtype=jnp.float64) - jnp.sum(H * state.x[None, :], axis=1)
    if mask is not None:
        y = y * jnp.asarray(mask, dtype=jnp.float64)
    return _sequential(state, H, y, jnp.asarray(r, dtype=jnp.float64), mask), y


def kf_step(state: KFState, H, z, Q, r, mask=None, alpha=1.0) -> tuple[KFState, jax.Array]:
    """:func:`kf_predict` then :func:`kf_update` (filterpy's order); returns (state, innovation)."""
    return kf_update(kf_predict(state, Q, alpha), H, z, r, mask)


@jax.jit
def kf_scan(state: KFState, Hs, zs, masks, Q, r, alpha=1.0):
    """:func:`kf_step` over N samples in one ``lax.scan``.

    Args:
        state: the filter before the first sample.
        Hs: (N, M, P); zs: (N, M); masks: (N, M) (1 = row used).
        Q: (P, P) per-sample random-walk covariance; r: (M,) noise variances; alpha: fading
            memory.

    Returns:
        (final state, (x (N, P), P diagonal (N, P)) after each sample).
    """

    def body(s, xs):
        H, z, m = xs
        s, _ = kf_step(s, H, z, Q, r, m, alpha)
        return s, (s.x, jnp.diagonal(s.P))

    return lax.scan(body, state, (Hs, zs, masks))


def ekf_update(state: KFState, h_fn, z, r, mask=None) -> tuple[KFState, jax.Array]:
    """Extended Kalman update: z (M,) = h_fn(x) + noise of variances r (M,), H = d h_fn / d x
    at the prior x (forward-mode autodiff), then the update of :func:`kf_update` on the
    linearisation (filterpy's ``ExtendedKalmanFilter.update`` with ``HJacobian`` = that
    Jacobian and ``Hx`` = h_fn)."""
    hx, H = h_fn(state.x), jax.jacfwd(h_fn)(state.x)
    y = jnp.asarray(z, dtype=jnp.float64) - hx
    if mask is not None:
        y = y * jnp.asarray(mask, dtype=jnp.float64)
    return _sequential(state, H, y, jnp.asarray(r, dtype=jnp.float64), mask), y


def ekf_step(state: KFState, h_fn, z, Q, r, mask=None) -> tuple[KFState, jax.Array]:
    """Random-walk prediction (alpha = 1, filterpy's EKF has none) then :func:`ekf_update`."""
    return ekf_update(kf_predict(state, Q), h_fn, z, r, mask)


def information_sums(Hs, zs, masks, r_diag):
    """Batch least-squares information of N samples with diagonal noise r_diag (M,):
    A = sum H^T R^-1 H (P, P) and b = sum H^T R^-1 z (P,) over the rows used. The estimate
    A^-1 b is the minimum-variance unbiased estimate and A^-1 its covariance (the
    Cramer-Rao bound for Gaussian noise of that variance)."""
    w = jnp.asarray(masks, dtype=jnp.float64) / jnp.asarray(r_diag)[None, :]
    A = jnp.einsum("nmp,nm,nmq->pq", Hs, w, Hs)
    b = jnp.einsum("nmp,nm,nm->p", Hs, w, zs)
    return A, b
