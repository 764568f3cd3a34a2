"""Friction laws against their closed forms (ident.friction)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ident.model import friction as fr

# velocities spanning rest, the smoothing widths and the rig's rates (both signs)
V = jnp.asarray(np.concatenate([-np.logspace(-4, 2, 25)[::-1], [0.0], np.logspace(-4, 2, 25)]))


def test_smooth_sign_is_tanh_of_velocity_over_width():
    w = 0.5
    # the definition itself, evaluated by numpy's tanh: identical up to a few ulp
    np.testing.assert_allclose(fr.smooth_sign(V, w), np.tanh(np.asarray(V) / w), rtol=1e-15,
                               atol=1e-16)


def test_coulomb_width_behaviour():
    fc, w = 0.3, 0.5
    assert float(fr.coulomb(0.0, fc, w)) == 0.0  # no force at rest: smooth, odd
    # at v = width the level is tanh(1) = 76.16 % of fc (the documented meaning of width)
    np.testing.assert_allclose(fr.coulomb(w, fc, w), fc * 0.7615941559557649, rtol=1e-15)
    # odd in v exactly (tanh is odd in IEEE arithmetic)
    np.testing.assert_array_equal(fr.coulomb(-V, fc, w), -fr.coulomb(V, fc, w))
    # far above the width it is the Coulomb level: 1 - tanh(40) = 3.6e-35 < float64 ulp
    np.testing.assert_allclose(fr.coulomb(40 * w, fc, w), fc, rtol=1e-16)
    # slope at rest fc / width (the smooth sign is linear through zero)
    slope = jax.grad(fr.coulomb)(0.0, fc, w)
    np.testing.assert_allclose(slope, fc / w, rtol=1e-15)
    # a narrower width is closer to the sign function at every nonzero velocity
    narrow, wide = fr.coulomb(V, fc, 0.01), fr.coulomb(V, fc, w)
    nz = np.asarray(V) != 0
    assert (np.abs(np.asarray(narrow))[nz] >= np.abs(np.asarray(wide))[nz]).all()


def test_coulomb_gradient_wrt_level_is_the_smooth_sign():
    w = 0.5
    g = jax.vmap(jax.grad(fr.coulomb, argnums=1), in_axes=(0, None, None))(V, 0.3, w)
    # d(fc tanh(v/w))/dfc = tanh(v/w): exact, and nonzero at every moving velocity
    np.testing.assert_allclose(g, np.tanh(np.asarray(V) / w), rtol=1e-15, atol=1e-16)
    assert (np.abs(np.asarray(g))[np.asarray(V) != 0] > 0).all()


def test_viscous_is_linear():
    np.testing.assert_array_equal(fr.viscous(V, 2.0), 2.0 * V)


def test_stribeck_without_static_excess_is_coulomb_plus_viscous():
    fc, b, w = 0.3, 0.01, 0.5
    got = fr.stribeck(V, fc, 0.0, 5.0, b, w)
    # fs = 0 removes the exp term exactly: same operations up to one rounding of the sum
    np.testing.assert_allclose(got, fr.coulomb(V, fc, w) + fr.viscous(V, b), rtol=1e-15,
                               atol=1e-17)


def test_stribeck_closed_form_and_limits():
    fc, fs, vs, b, w = 0.3, 0.2, 5.0, 0.01, 1e-3
    v = np.asarray(V)
    want = (fc + fs * np.exp(-((v / vs) ** 2))) * np.tanh(v / w) + b * v
    np.testing.assert_allclose(fr.stribeck(V, fc, fs, vs, b, w), want, rtol=1e-14, atol=1e-17)
    # just above the width: breakaway level fc + fs (exp(-(0.1/5)^2) = 1 - 4e-4)
    np.testing.assert_allclose(fr.stribeck(0.1, fc, fs, vs, 0.0, w), fc + fs, rtol=1e-3)
    # far above vs: the Stribeck bump is gone, Coulomb + viscous remain (exp(-400) ~ 1e-174)
    np.testing.assert_allclose(fr.stribeck(100.0, fc, fs, vs, b, w), fc + 100 * b, rtol=1e-15)


@pytest.mark.slow
def test_smooth_unit_norm_below_one_and_tends_to_one():
    key = jax.random.PRNGKey(3)
    dirs = jax.random.normal(key, (50, 3))
    dirs = dirs / jnp.linalg.norm(dirs, axis=-1, keepdims=True)
    width = 1e-2
    speeds = jnp.logspace(-5, 3, 50)[:, None]
    u = fr.smooth_unit(dirs * speeds, width)
    n = jnp.linalg.norm(u, axis=-1)
    s = np.asarray(speeds[:, 0])
    # closed form |u| = |w| / sqrt(|w|^2 + width^2), a few ulp of the norm
    np.testing.assert_allclose(n, s / np.sqrt(s**2 + width**2), rtol=1e-14)
    assert (np.asarray(n) < 1.0).all()
    # at 1e5 widths the deficit is width^2 / (2 |w|^2) = 5e-11
    assert 1.0 - float(n[-1]) < 1e-10
    # the direction is that of w (cosine 1 to round-off)
    np.testing.assert_allclose(jnp.sum(u * dirs, -1) / n, 1.0, rtol=1e-14)
    np.testing.assert_array_equal(fr.smooth_unit(jnp.zeros(3), width), jnp.zeros(3))


@pytest.mark.parametrize("load", [0.0, 300.0, 3000.0])
def test_load_dependent_moment_magnitude_and_direction(load):
    omega = jnp.asarray([0.3, -1.2, 0.5])  # |omega| = 1.33 rad/s >> width
    r_h, mu_h, r_t, mu_t, m_m, g, width = 0.015, 0.095, 0.064, 0.025, 20.0, 9.8, 1e-2
    m = fr.load_dependent_moment(omega, load, r_h, mu_h, r_t, mu_t, m_m, g, width)
    w = np.asarray(omega)
    nw = np.linalg.norm(w)
    mag = r_h * mu_h * abs(load) + r_t * mu_t * abs(load + m_m * g)  # eq. 16
    # |m| = mag |w| / sqrt(|w|^2 + width^2) exactly (smooth direction), along omega
    np.testing.assert_allclose(np.linalg.norm(m), mag * nw / np.sqrt(nw**2 + width**2),
                               rtol=1e-14)
    np.testing.assert_allclose(np.asarray(m) / np.linalg.norm(m), w / nw, rtol=1e-14)


def _lugre():
    return fr.LuGreParams(sigma0=1e4, sigma1=30.0, fc=0.3, fs=0.5, vs=2.0, b=0.01)


def test_lugre_steady_state_is_the_stribeck_curve():
    p = _lugre()
    v = V[V != 0]
    gv = p.fc + (p.fs - p.fc) * jnp.exp(-((v / p.vs) ** 2))
    z_ss = jnp.sign(v) * gv / p.sigma0  # dz/dt = 0 solved for z
    # the state derivative vanishes there: v - sigma0 |v| z / g cancels to a few roundings
    # of |v| (4 operations, each <= 1.1e-16 relative)
    dz = np.asarray(fr.lugre_state_derivative(z_ss, v, p))
    assert (np.abs(dz) <= 8 * np.finfo(float).eps * np.abs(np.asarray(v))).all()
    # and the force is the Stribeck curve of ident.model.friction.stribeck with the static level
    # fs - fc above Coulomb; width 1e-16 gives |v| / width >= 1e12, so tanh is exactly +-1
    want = fr.stribeck(v, p.fc, p.fs - p.fc, p.vs, p.b, 1e-16)
    # F = sigma0 z + sigma1 dz/dt + b v: the residual dz/dt above enters times sigma1
    err = np.abs(np.asarray(fr.lugre_force(z_ss, v, p)) - np.asarray(want))
    assert (err <= p.sigma1 * 8 * np.finfo(float).eps * np.abs(np.asarray(v)) + 1e-15).all()


def test_lugre_relaxes_to_steady_state():
    p = _lugre()
    v = 0.05
    # dz/dt = v - a z with a = sigma0 |v| / g(v): exact solution from z = 0
    gv = p.fc + (p.fs - p.fc) * np.exp(-((v / p.vs) ** 2))
    a = p.sigma0 * abs(v) / gv
    t = 5.0 / a
    z = v / a * (1 - np.exp(-a * t))
    # the derivative at this z equals v exp(-a t) (the closed form of the linear ODE)
    np.testing.assert_allclose(fr.lugre_state_derivative(z, v, p), v * np.exp(-a * t),
                               rtol=1e-9)  # exp(-5) = 6.7e-3 of v; cancellation of 1e-16 / 7e-3
