"""The JAX parameter filters against filterpy (the host reference) and closed forms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

from ident.track.kalman import (
    ekf_step,
    information_sums,
    kf_init,
    kf_scan,
    kf_step,
)

P, M, N = 8, 3, 300


@pytest.fixture(scope="module")
def problem():
    rng = np.random.default_rng(7)
    H = rng.normal(size=(N, M, P))
    truth = rng.normal(size=P)
    z = np.einsum("nmp,p->nm", H, truth) + 0.1 * rng.normal(size=(N, M))
    mask = rng.random((N, M)) > 0.3  # gated rows, as a screw at rest
    Q = np.diag(rng.uniform(1e-6, 1e-4, P))
    r = np.array([0.01, 0.02, 0.015])
    P0 = np.diag(rng.uniform(0.5, 2.0, P))
    return H, z, mask, Q, r, P0


def _rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max()


@pytest.mark.parametrize("alpha", [1.0, 1.001])
def test_random_walk_filter_agrees_with_filterpy(problem, alpha):
    H, z, mask, Q, r, P0 = problem
    kf = KalmanFilter(dim_x=P, dim_z=M)
    kf.x, kf.P, kf.F, kf.Q, kf.R = np.zeros((P, 1)), P0.copy(), np.eye(P), Q, np.diag(r)
    kf.alpha = alpha  # fading memory: P <- alpha^2 P + Q
    xs, ps = [], []
    for k in range(N):
        m = mask[k].astype(float)
        kf.predict()
        kf.update((z[k] * m)[:, None], H=H[k] * m[:, None])  # the gate: rows zeroed
        xs.append(kf.x[:, 0].copy())
        ps.append(np.diag(kf.P).copy())
    s, (x_j, p_j) = kf_scan(kf_init(np.zeros(P), P0), H, z, mask, Q, r, alpha)
    # the same arithmetic in another order (row by row instead of the joint 3x3 inverse):
    # rounding only, far below 1e-9 of the values for this well-conditioned problem
    assert _rel(x_j, np.array(xs)) < 1e-9
    assert _rel(p_j, np.array(ps)) < 1e-9
    assert _rel(s.P, kf.P) < 1e-9


_step = jax.jit(kf_step)


def test_a_gated_row_carries_no_information(problem):
    H, z, _, Q, r, P0 = problem
    s0 = kf_init(np.ones(P), P0)
    none, _ = _step(s0, H[0], z[0], Q, r, np.zeros(M))
    # every row gated: only the random walk acts (exactly, no rounding in x)
    np.testing.assert_array_equal(np.asarray(none.x), np.ones(P))
    np.testing.assert_allclose(np.asarray(none.P), P0 + Q, rtol=0, atol=1e-15)
    # one gated row = that row removed from the problem
    m = np.array([1.0, 0.0, 1.0])
    a, _ = _step(s0, H[0], z[0], Q, r, m)
    b, _ = _step(s0, H[0][[0, 2]], z[0][[0, 2]], Q, r[[0, 2]])
    np.testing.assert_allclose(np.asarray(a.x), np.asarray(b.x), rtol=1e-12, atol=1e-14)


def test_information_sums_give_least_squares(problem):
    H, z, mask, _, r, _ = problem
    A, b = information_sums(H, z, mask, r)
    w = np.sqrt(mask / r[None, :])
    u_ref = np.linalg.lstsq((H * w[..., None]).reshape(-1, P), (z * w).reshape(-1),
                            rcond=None)[0]
    np.testing.assert_allclose(np.linalg.solve(np.asarray(A), np.asarray(b)), u_ref,
                               rtol=1e-10)  # normal equations vs QR: well conditioned


def _stribeck(x, thd):
    """z = (fc + fs exp(-(v / vs)^2)) tanh(v / 0.5) + b v per screw; x = (fc (3), fs (3),
    b (3), vs): the Stribeck velocity vs enters nonlinearly."""
    fc, fs, b, vs = x[0:3], x[3:6], x[6:9], x[9]
    return (fc + fs * jnp.exp(-((thd / vs) ** 2))) * jnp.tanh(thd / 0.5) + b * thd


_h = jax.jit(_stribeck)
_jac = jax.jit(jax.jacfwd(_stribeck))


@pytest.fixture(scope="module")
def stribeck_data():
    rng = np.random.default_rng(3)
    t = np.arange(2000) * 1e-3
    thd = 30.0 * np.sin(2 * np.pi * t[:, None] + np.array([0.0, 2.1, 4.2]))
    x_true = np.array([0.3, 0.31, 0.29, 0.06, 0.05, 0.07, 1e-3, 1.2e-3, 0.9e-3, 5.0])
    z = np.asarray(jax.vmap(_stribeck, in_axes=(None, 0))(jnp.asarray(x_true), thd))
    return thd, z + 2e-3 * rng.normal(size=z.shape), x_true


def test_ekf_agrees_with_filterpy_and_finds_the_stribeck_velocity(stribeck_data):
    thd, z, x_true = stribeck_data
    n_x = 10
    x0 = np.array([0.25, 0.25, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    P0 = np.diag([0.1, 0.1, 0.1, 0.05, 0.05, 0.05, 1e-5, 1e-5, 1e-5, 4.0])
    Q = np.diag([1e-10] * 9 + [1e-8])
    r = np.full(3, 4e-6)
    ekf = ExtendedKalmanFilter(dim_x=n_x, dim_z=3)
    ekf.x, ekf.P, ekf.F, ekf.Q, ekf.R = x0[:, None].copy(), P0.copy(), np.eye(n_x), Q, np.diag(r)

    @jax.jit
    def run(s, thd, z):
        def body(s, xs):
            v, zz = xs
            return ekf_step(s, lambda x: _stribeck(x, v), zz, Q, r)[0], None

        return jax.lax.scan(body, s, (thd, z))[0]

    n = 300  # enough to compare: the reference runs in Python
    for k in range(n):
        ekf.predict()
        ekf.update(z[k][:, None], lambda x, k=k: np.asarray(_jac(x[:, 0], thd[k])),
                   lambda x, k=k: np.asarray(_h(x[:, 0], thd[k]))[:, None])
    s = run(kf_init(x0, P0), thd[:n], z[:n])
    # same linearisation point, same update algebra: rounding only
    assert _rel(s.x, ekf.x[:, 0]) < 1e-9
    assert _rel(s.P, ekf.P) < 1e-9
    s = run(s, thd[n:], z[n:])
    std = np.sqrt(np.diag(np.asarray(s.P)))
    # the nonlinear parameter is recovered within 4 of its own sigmas (consistency of the
    # linearised covariance; 4 sigma: a failure chance of 6e-5 per run if it is right)
    assert abs(float(s.x[9]) - x_true[9]) < 4 * std[9]
    assert std[9] < 0.5  # and the data do determine it (prior std 2 rad/s)
