"""Identification end to end on synthetic data from the model itself.

Truth from mathematics: without noise and with the fitted structure equal to the plant's,
every method must return the truth (to the solver tolerance); with noise, the least-squares
estimates are unbiased with the covariance sigma^2 (Y^T W Y)^-1, which a seeded Monte Carlo
checks (spread and interval coverage); LM and Adam minimise the same weighted sum of squares
as WLS, so they must land on the WLS solution.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from ident.fit import nonlinear as fnl
from ident.fit.data import IdentData
from ident.fit.driver import IdentCode, Prior, identify, residual_stats
from ident.fit.export import export_fit
from ident.fit.identifiability import screw_r_factors
from ident.fit.linear import fit_ols
from ident.fit.solvers import (
    Adam,
    LeastSquares,
    LevenbergMarquardt,
    WeightedLeastSquares,
    solver_from_name,
)
from ident.model.regressor import (
    DEFAULT_LINEAR,
    IdentSpec,
    coordinate_scales,
    linear_coords,
    nonlinear_values,
    predict_torque,
    regressor,
)

NOMINAL = ident.default_params()
# structure = plant: the default selection plus the slider friction the plant has
SPEC_EQ = IdentSpec(linear=DEFAULT_LINEAR + tuple(
    (f, (i,)) for f in ("slider_coulomb", "slider_viscous") for i in range(3)))
# well-conditioned selection for the noisy tests (lever entries fixed at their true values:
# the ISO cycle excites the lever inertia so weakly that a few thousand samples cannot keep
# its estimate positive, which would test the positivity bound rather than the estimator)
SPEC13 = IdentSpec(linear=tuple(e for e in DEFAULT_LINEAR if not e[0].startswith("lever")))
RATE = 200  # [Hz]; smooth ISO signals, 200 Hz resolves every harmonic used


def truth(slider_friction: bool = True):
    p = ident.default_params()
    p = p.replace(
        platform_inertia=np.asarray(p.platform_inertia) * [1.06, 0.95, 1.04], slider_mass=3.2,
        screw_inertia=58e-6, hip_mu=0.08, thrust_mu=0.03, screw_coulomb=[0.12, 0.10, 0.09],
        screw_viscous=[1.8e-3, 1.5e-3, 2.2e-3])
    if slider_friction:
        p = p.replace(lever_mass=1.38, lever_inertia=np.asarray(p.lever_inertia) * 1.05,
                      slider_coulomb=[15.0, 20.0, 25.0], slider_viscous=[40.0, 50.0, 60.0])
    return p


def make_data(params, cycles, noise=(0.0, 0.0, 0.0), seed=0, load=None) -> IdentData:
    prof = ident.iso14242_walking()
    n = int(round(cycles * RATE))
    q, qd, qdd, f = prof(prof.sample(n, cycles))
    if load is not None:
        f = jnp.zeros_like(f) + load
    tau = predict_torque(params, q, qd, qdd, f)
    tau = tau + jnp.asarray(noise) * jax.random.normal(jax.random.PRNGKey(seed), tau.shape)
    return IdentData(*(np.asarray(a) for a in (q, qd, qdd, f, tau)))


def true_base(fit, params) -> np.ndarray:
    """The truth expressed in the fit's base parameters (+ nonlinear values)."""
    th = np.asarray(linear_coords(fit.spec, params))
    return np.concatenate([fit.report.beta_from_theta(th),
                           np.asarray(nonlinear_values(fit.spec, params))])


# --------------------------------------------------------------------------- noise-free


@pytest.fixture(scope="module")
def clean():
    return make_data(truth(), cycles=2)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ls", "wls", "lm"])
def test_round_trip_without_noise(clean, method):
    """Structure = plant, no noise: the base parameters come back to 1e-6 relative."""
    fit = identify(clean, solver_from_name(method), spec=SPEC_EQ, nominal=NOMINAL)
    assert fit.code == IdentCode.SUCCESS, fit.message
    assert fit.report.rank == 17
    err = np.abs(fit.theta - true_base(fit, truth())) / np.abs(true_base(fit, truth()))
    # LS is exact to rounding times the condition number (~1e4 * 1e-16); LM stops when steps
    # are below 1e-8 relative, quadratic convergence puts the error far below that
    assert err.max() < 1e-6, dict(zip(fit.names, err, strict=True))
    tau_fit = predict_torque(fit.params, *(jnp.asarray(a) for a in clean[:4]))
    assert float(jnp.max(jnp.abs(tau_fit - clean.tau))) < 1e-9  # [N m], the Params reproduce
    # dependent coordinates are kept at nominal, never invented
    assert float(fit.params.lever_mass) == float(NOMINAL.lever_mass)
    assert np.array_equal(np.asarray(fit.params.slider_viscous), np.zeros(3))


@pytest.mark.slow
def test_nonlinear_width_and_stribeck_by_lm():
    """LM fits the smooth-sign width and the Stribeck velocity from noise-free data."""
    p = truth(False).replace(screw_width=1.2, screw_stribeck=[0.05, 0.04, 0.03],
                             screw_stribeck_velocity=8.0)
    spec = IdentSpec(linear=SPEC13.linear + tuple(("screw_stribeck", (i,)) for i in range(3)),
                     nonlinear=(("screw_width", ()), ("screw_stribeck_velocity", ())))
    data = make_data(p, cycles=1)
    fit = identify(data, LevenbergMarquardt(), spec=spec, nominal=NOMINAL)
    assert fit.code == IdentCode.SUCCESS, fit.message
    tb = true_base(fit, p)
    assert fit.names[-2:] == ("screw_width", "screw_stribeck_velocity")
    assert np.max(np.abs(fit.theta - tb) / np.abs(tb)) < 1e-6  # as the linear round trip
    with pytest.raises(ValueError, match="nonlinear entries"):
        identify(data, LeastSquares(), spec=spec, nominal=NOMINAL)


@pytest.mark.slow
def test_constant_load_is_reported_not_papered_over():
    """Constant F_e: c_0 cannot be separated from c_F; identify says so and keeps c_0."""
    f = 1500.0
    p = truth(False)
    fit = identify(make_data(p, cycles=2, load=f), LeastSquares(), spec=SPEC13, nominal=NOMINAL)
    assert fit.report.dependent_names == ("c_0",)
    assert "c_0" in fit.message and "not identifiable" in fit.message
    assert "c_0: cannot be separated from c_F" in fit.report.text()
    assert "c_0" not in fit.names
    th = np.asarray(linear_coords(SPEC13, p))
    k = fit.names.index("c_F")
    names = list(fit.report.names)
    c_f, c_0 = th[names.index("c_F")], th[names.index("c_0")]
    assert fit.theta[k] == pytest.approx(c_f + c_0 / f, rel=1e-6)  # the one combination
    # c_0 kept at nominal: thrust_mu back through c_0 / (r_t m_m g), one rounding
    assert float(fit.params.thrust_mu) == pytest.approx(float(NOMINAL.thrust_mu), rel=1e-15)


# --------------------------------------------------------------------------- with noise

SIGMA = (0.015, 0.02, 0.03)  # [N m] per-screw noise, around the brief's default 20 mN m


@pytest.fixture(scope="module")
def noisy():
    return make_data(truth(False), cycles=10, noise=SIGMA, seed=7)


@pytest.fixture(scope="module")
def fits(noisy):
    return {m: identify(noisy, solver_from_name(m), spec=SPEC13, nominal=NOMINAL) for m in
            ("ls", "wls", "lm", "adam")}


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ls", "wls", "lm", "adam"])
def test_noisy_estimates_within_their_intervals(fits, method):
    fit = fits[method]
    assert fit.code == IdentCode.SUCCESS, fit.message
    z = (fit.theta - true_base(fit, truth(False))) / fit.std
    # 4 std: with 13 parameters the chance that any falls outside by chance is < 1e-3
    assert np.max(np.abs(z)) < 4.0, dict(zip(fit.names, z.round(2), strict=True))
    assert np.all(fit.ci95[:, 0] < fit.theta) and np.all(fit.theta < fit.ci95[:, 1])


@pytest.mark.slow
def test_wls_noise_estimates_and_held_out_residuals(fits):
    fit = fits["wls"]
    # sigma_hat has relative sd 1/sqrt(2N) = 1.6 % at N = 2000: 5 % is 3 sd
    np.testing.assert_allclose(fit.residuals.sigma, SIGMA, rtol=0.05)
    held = make_data(truth(False), cycles=2, noise=SIGMA, seed=99)
    rs = residual_stats(fit.params, held)
    # held-out residual = noise + model error; N = 400 -> RMS within 10 % (> 2.8 sd) of sigma
    np.testing.assert_allclose(rs.rms, SIGMA, rtol=0.10)
    assert rs.nrms_total < 0.08  # noise 15-30 mN m against ~0.4 N m torques


@pytest.mark.slow
@pytest.mark.parametrize("method", ["lm", "adam"])
def test_iterative_methods_land_on_the_wls_solution(fits, method):
    """Same weights, same sum of squares: the minimiser is the WLS estimate."""
    fit, ref = fits[method], fits["wls"]
    z = np.abs(fit.theta - ref.theta) / ref.std
    # LM stops at 1e-8 relative steps; Adam stops when its best loss improved by < 1e-12
    # (relative) for 100 steps, with the step halving every 2000: within ~1e-2 std in our
    # runs (N = 2000 and 20000), so 0.05 std leaves margin
    tol = 1e-3 if method == "lm" else 0.05
    assert z.max() < tol, dict(zip(fit.names, z, strict=True))
    np.testing.assert_allclose(fit.std, ref.std, rtol=0.02)  # same Gauss-Newton matrix


@pytest.mark.slow
def test_monte_carlo_spread_and_coverage(noisy):
    """200 seeded noise draws: empirical spread = predicted std, 95 % intervals cover ~95 %.

    Estimates by the library's own OLS (tall-skinny QR, vmapped over the draws). The sample
    std of 200 draws has relative sd 1/sqrt(2*199) = 5 %: the [0.8, 1.25] band is 4-5 sd.
    Coverage of 200 x 13 intervals has binomial sd <= 1.4 % even when the 13 are fully
    correlated: [0.90, 0.98] is the brief's band and > 2 sd on either side.
    """
    m_draws, sigma = 200, 0.02
    p = truth(False)
    q, qd, qdd, f = (jnp.asarray(a) for a in noisy[:4])
    Y, tau0 = regressor(NOMINAL, SPEC13, q, qd, qdd, f)
    y0 = predict_torque(p, q, qd, qdd, f) - tau0
    noise = sigma * jax.random.normal(jax.random.PRNGKey(3), (m_draws,) + y0.shape)
    sc = jnp.asarray(coordinate_scales(SPEC13, NOMINAL))
    Rs = np.asarray(jax.vmap(screw_r_factors, in_axes=(None, 0, None))(Y, y0 + noise, sc))
    base = list(range(13))
    sols = [fit_ols(Rs[k], q.shape[0], base, np.asarray(sc)) for k in range(m_draws)]
    est = np.stack([s.beta for s in sols])
    std_hat = np.stack([np.sqrt(np.diag(s.cov)) for s in sols])
    theta_true = np.asarray(linear_coords(SPEC13, p))
    ratio = est.std(axis=0, ddof=1) / std_hat.mean(axis=0)
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
    inside = np.abs(est - theta_true) <= 1.959963984540054 * std_hat
    assert 0.90 <= inside.mean() <= 0.98, inside.mean()
    assert np.abs((est - theta_true).mean(axis=0) / est.std(axis=0)).max() < 0.35  # unbiased


@pytest.mark.slow
def test_prior_tightens_weak_parameters_only(noisy, fits):
    fit = identify(noisy, WeightedLeastSquares(), spec=SPEC13, nominal=NOMINAL,
                   prior=Prior(rel_std=0.3))
    ref = fits["wls"]
    k0, ks = fit.names.index("c_0"), fit.names.index("slider_mass")
    assert fit.std[k0] < 0.9 * ref.std[k0]  # c_0: weakly excited, the prior matters
    # slider mass: its own prior information (1/(0.3 * 3.7 kg)^2) is 1e-4 of the data's; it
    # moves only through its correlation with the prior-tightened c_0
    assert fit.std[ks] == pytest.approx(ref.std[ks], rel=0.02)
    assert abs(fit.theta[ks] - ref.theta[ks]) < 0.2 * ref.std[ks]


# --------------------------------------------------------------------------- failures


@pytest.mark.slow
def test_diverging_adam_returns_a_code_not_nan(noisy, tmp_path):
    fit = identify(noisy, Adam(learning_rate=1e6), spec=SPEC13, nominal=NOMINAL)
    assert fit.code == IdentCode.DIVERGED
    assert "diverged" in fit.message and "finite iterate" in fit.message
    for name in ident.model.params.FIELD_DOCS:
        assert np.all(np.isfinite(np.asarray(getattr(fit.params, name)))), name
    assert np.all(np.isfinite(fit.theta)) and np.all(np.isfinite(fit.cov))
    path = tmp_path / "fit.json"
    with pytest.raises(ValueError, match="DIVERGED"):
        export_fit(fit, path)
    assert not path.exists() and os.listdir(tmp_path) == []


@pytest.mark.slow
def test_adam_iteration_limit(noisy):
    fit = identify(noisy, Adam(max_steps=50), spec=SPEC13, nominal=NOMINAL)
    assert fit.code == IdentCode.MAX_STEPS and fit.iterations == 50
    assert fit.loss_history.shape == (50,) and np.all(np.isfinite(fit.loss_history))
    assert fit.loss_history[-1] < fit.loss_history[0]  # it was descending when stopped


@pytest.mark.slow
def test_residual_paths_agree(noisy, fits):
    """'regressor', 'direct' and 'compressed' residuals: same values / same sum of squares."""
    fit = fits["wls"]
    arrays = tuple(jnp.asarray(a) for a in noisy)
    Y, tau0 = regressor(NOMINAL, SPEC13, *arrays[:4])
    sc = coordinate_scales(SPEC13, NOMINAL)
    sqrt_w = 1.0 / np.asarray(SIGMA)
    from ident.fit.identifiability import stacked_r

    Rc = stacked_r(screw_r_factors(Y, arrays[4] - tau0, jnp.asarray(sc)), sqrt_w)
    out = {}
    for path in ("regressor", "direct", "compressed"):
        st = fnl.Structure(SPEC13, tuple(range(13)), (), path)
        prob = fnl.make_problem(st, NOMINAL, np.zeros(0), Y, tau0, arrays, sqrt_w,
                                np.zeros((13, 0)), sc, Rc=Rc)
        u = fnl.from_physical(st, fit.params, prob) + 0.1
        out[path] = np.asarray(jax.jit(fnl.residual, static_argnums=0)(st, u, prob))
    # the same float64 torques by two evaluation orders: 1e-12 of the weighted residual
    np.testing.assert_allclose(out["direct"], out["regressor"], atol=1e-10)
    ss = [float(np.sum(v**2)) for v in out.values()]
    assert ss[2] == pytest.approx(ss[0], rel=1e-10)  # orthogonal compression keeps |r|^2


@pytest.mark.slow
def test_bad_inputs_are_named(noisy):
    with pytest.raises(TypeError, match="solver_from_name"):
        identify(noisy, "svd")
    with pytest.raises(ValueError, match="method"):
        solver_from_name("svd")
    bad = noisy._replace(tau=np.where(np.arange(noisy.n_samples)[:, None] == 5, np.nan,
                                      noisy.tau))
    with pytest.raises(ValueError, match=r"IdentData.tau: non-finite value nan at sample 5"):
        identify(bad, LeastSquares())
    with pytest.raises(ValueError, match="LevenbergMarquardt.path"):
        LevenbergMarquardt(path="symbolic")


@pytest.mark.slow
def test_second_call_compiles_nothing(noisy, fits):
    """A second identification of same-shaped data reuses every compiled function."""
    sizes = (regressor._cache_size(), screw_r_factors._cache_size(),
             fnl._lm_jit._cache_size())
    other = noisy._replace(tau=noisy.tau + 1e-3)
    fit = identify(other, LevenbergMarquardt(), spec=SPEC13, nominal=NOMINAL)
    assert fit.code == IdentCode.SUCCESS
    assert (regressor._cache_size(), screw_r_factors._cache_size(),
            fnl._lm_jit._cache_size()) == sizes


@pytest.mark.slow
def test_summary_table_lists_every_quantity(fits):
    text = fits["wls"].summary_table()
    for name in fits["wls"].names:
        assert name in text
    assert "rank 13 of 13" in text and "SUCCESS" in text and "NRMS" in text
