"""Torque-gain calibration, the cross-validated derivative cutoff, shape-stable fitting.

Truth from mathematics: torques of the model itself, scaled by known gains, must give those
gains back (exactly without noise, within their stated std with noise); the chunked regressor
and R factor are the same factorisations as the one-shot ones.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
from test_identify import NOMINAL, SIGMA, SPEC13, make_data, truth

import ident
from ident.fit.driver import identify
from ident.fit.identifiability import (
    _r_update,
    _r_update_valid,
    regressor_r_chunked,
    screw_r_factors,
    screw_r_factors_chunked,
)
from ident.fit.solvers import LeastSquares, solver_from_name
from ident.logs.runlog import read_log
from ident.model.regressor import (
    _torque_jit,
    coordinate_scales,
    default_spec,
    predict_torque,
    predict_torque_chunked,
    regressor,
    regressor_chunked,
)
from ident.workflow.cutoff import select_cutoff
from ident.workflow.prepare import PrepConfig, moving_mask, screw_speed_min
from ident.workflow.torque_gain import apply_torque_gains, estimate_torque_gains

SHIPPED = "datasets/synthetic/iso14242-walking-seed0/log.csv"
# relative scales with mean one, and the gain errors g_i = 1 / s_i - 1 they undo (a mean
# other than one would also scale the unfitted nominal part tau0, which no scale can undo)
S_TRUE = np.array([0.992, 1.005, 1.003])
G = 1 / S_TRUE - 1


@pytest.fixture(scope="module")
def clean():
    return make_data(truth(False), cycles=4)


@pytest.mark.slow
def test_gains_recovered_exactly_without_noise(clean):
    scaled = clean._replace(tau=clean.tau * (1 + G))
    g = estimate_torque_gains(scaled, SPEC13, NOMINAL)
    # noise-free model data: the augmented least squares is exact up to rounding times the
    # condition number (~1e4 * 1e-16)
    np.testing.assert_allclose(g.scale, S_TRUE, rtol=0, atol=1e-9)
    assert g.scale.mean() == pytest.approx(1.0, abs=1e-15)
    assert g.rank == SPEC13.n_linear + 2
    fixed = apply_torque_gains(scaled, g)
    np.testing.assert_array_equal(fixed.tau, scaled.tau * g.scale)
    np.testing.assert_array_equal(fixed.q, scaled.q)


@pytest.mark.slow
def test_gains_within_their_std_with_noise():
    d = make_data(truth(False), cycles=10, noise=SIGMA, seed=11)
    g = estimate_torque_gains(d._replace(tau=d.tau * (1 + G)), SPEC13, NOMINAL)
    assert np.all(g.std > 0)
    # 4 sigma per entry: a false alarm once in ~1e4 runs
    assert np.all(np.abs(g.scale - S_TRUE) < 4 * g.std), (g.scale - S_TRUE) / g.std
    # covariance of mean-one scales: rows sum to zero
    np.testing.assert_allclose(g.cov.sum(axis=1), 0.0, atol=1e-18)


@pytest.mark.slow
def test_gains_fix_the_shared_parameters(clean):
    """Unequal gains bend the shared parameters; after the rescaling they come back."""
    scaled = clean._replace(tau=clean.tau * (1 + G))
    base = identify(clean, LeastSquares(), spec=SPEC13, nominal=NOMINAL)
    bent = identify(scaled, LeastSquares(), spec=SPEC13, nominal=NOMINAL)
    fixed = identify(apply_torque_gains(scaled, estimate_torque_gains(scaled, SPEC13, NOMINAL)),
                     LeastSquares(), spec=SPEC13, nominal=NOMINAL)
    k = bent.names.index("c_0")
    # without the rescaling c_0 is off by more than the 1 % gain spread
    assert abs(bent.theta[k] / base.theta[k] - 1) > 0.01
    # with it, every base parameter is back to rounding (noise-free data, exact scales)
    np.testing.assert_allclose(fixed.theta, base.theta, rtol=1e-8)


@pytest.mark.slow
def test_chunked_regressor_and_r_factor_match_the_one_shot_ones(clean):
    spec = default_spec()
    arrays = [np.asarray(a) for a in clean[:4]]
    Y, t0 = regressor(NOMINAL, spec, *arrays)
    Yc, t0c = regressor_chunked(NOMINAL, spec, *arrays, chunk=256)
    np.testing.assert_allclose(Yc, np.asarray(Y), rtol=0, atol=1e-13)
    np.testing.assert_allclose(t0c, np.asarray(t0), rtol=0, atol=1e-13)
    np.testing.assert_allclose(predict_torque_chunked(NOMINAL, *arrays, chunk=300),
                               np.asarray(predict_torque(NOMINAL, *arrays)), rtol=0, atol=1e-13)
    y = np.asarray(clean.tau) - t0c
    sc = coordinate_scales(spec, NOMINAL)
    R1 = np.asarray(screw_r_factors(Yc, y, sc))
    R2 = screw_r_factors_chunked(Yc, y, sc, chunk=512)
    # R^T R = A^T A for both (R unique up to row signs): agree to rounding
    g1 = np.einsum("kij,kil->kjl", R1, R1)
    g2 = np.einsum("kij,kil->kjl", R2, R2)
    np.testing.assert_allclose(g2, g1, rtol=1e-12, atol=1e-12 * np.abs(g1).max())
    with pytest.raises(ValueError, match="multiple of"):
        screw_r_factors_chunked(Yc, y, sc, chunk=300)


@pytest.mark.slow
def test_fused_regressor_r_pass_equals_the_two_step_one(clean):
    """ident.fit.identifiability.regressor_r_chunked: same Y, tau0 and R^T R as the regressor
    followed by the R factors, with a padded last chunk (N not a multiple of the chunk)."""
    spec = default_spec()
    arrays = [np.asarray(a) for a in clean]
    n = arrays[0].shape[0]
    assert n % 512
    Y, t0 = regressor_chunked(NOMINAL, spec, *arrays[:4])
    sc = coordinate_scales(spec, NOMINAL)
    R1 = screw_r_factors_chunked(Y, arrays[4] - t0, sc)
    Yf, t0f, R2 = regressor_r_chunked(NOMINAL, spec, *arrays, sc, chunk=512)
    # the same per-sample computation: equal to rounding
    np.testing.assert_allclose(Yf, Y, rtol=0, atol=1e-13)
    np.testing.assert_allclose(t0f, t0, rtol=0, atol=1e-13)
    g1 = np.einsum("kij,kil->kjl", R1, R1)
    g2 = np.einsum("kij,kil->kjl", R2, R2)
    # padded rows carry weight zero; a padded row counted would change R^T R by ~1e-3
    np.testing.assert_allclose(g2, g1, rtol=1e-12, atol=1e-12 * np.abs(g1).max())
    Yn, t0n, R3 = regressor_r_chunked(NOMINAL, spec, *arrays, sc, keep_regressor=False,
                                      chunk=512)
    assert Yn is None
    np.testing.assert_array_equal(t0n, t0f)
    np.testing.assert_array_equal(R3, R2)
    with pytest.raises(ValueError, match="multiple of"):
        regressor_r_chunked(NOMINAL, spec, *arrays, sc, chunk=300)


@pytest.mark.slow
def test_identify_of_a_new_sample_count_compiles_nothing(clean):
    jitted = (regressor, _r_update, _r_update_valid, _torque_jit)
    for method in ("wls", "lm"):
        identify(clean, solver_from_name(method), spec=SPEC13, nominal=NOMINAL)
    sizes = [f._cache_size() for f in jitted]
    for n in (777, 1601):
        sub = clean._replace(**{f: np.asarray(getattr(clean, f))[:n] for f in clean._fields})
        for method in ("wls", "lm"):
            identify(sub, solver_from_name(method), spec=SPEC13, nominal=NOMINAL)
    assert [f._cache_size() for f in jitted] == sizes


@pytest.mark.slow
def test_moving_mask_guard_is_a_dilation_of_the_slow_samples(clean):
    slow = screw_speed_min(NOMINAL, clean) <= 10.0
    assert 0 < slow.sum() < slow.size
    np.testing.assert_array_equal(moving_mask(NOMINAL, clean, 10.0), ~slow)
    g = 7
    idx = np.nonzero(slow)[0]
    # brute force: kept iff no slow sample within g either side
    near = np.array([np.any(np.abs(idx - i) <= g) for i in range(slow.size)])
    np.testing.assert_array_equal(moving_mask(NOMINAL, clean, 10.0, g), ~near)
    assert moving_mask(NOMINAL, clean, 0.0, g).all()
    with pytest.raises(ValueError, match="guard"):
        moving_mask(NOMINAL, clean, 10.0, -1)
    with pytest.raises(ValueError, match="min_screw_speed"):
        moving_mask(NOMINAL, clean, float("nan"))


@pytest.fixture(scope="module")
def shipped():
    return read_log(SHIPPED)


@pytest.mark.slow
def test_cross_validation_prefers_the_higher_cutoff_on_closed_loop_data(shipped):
    """On the simulated rig's closed-loop log the reversals put real acceleration content
    far above the gait's harmonics: 20 Hz misses it, 100 Hz does not (ident.cutoff)."""
    c = select_cutoff(shipped, ident.default_params(),
                      PrepConfig(cutoff_candidates=(20.0, 100.0), min_screw_speed=10.0))
    assert c.cutoff_hz == 100.0
    assert c.cv_rms.shape == (2, 3) and c.n_samples.shape == (2,)
    assert c.cv_nrms[1] < 0.7 * c.cv_nrms[0]
    # the scored samples are the same for both (one trim): counts agree closely
    assert abs(int(c.n_samples[0]) - int(c.n_samples[1])) < 0.02 * c.n_samples[0]
    assert "<- chosen" in c.table().splitlines()[2]
    assert c.to_json_dict()["cutoff_hz"] == 100.0


@pytest.mark.slow
def test_cross_validation_input_errors(shipped):
    nom = ident.default_params()
    with pytest.raises(ValueError, match="outside"):
        select_cutoff(shipped, nom, PrepConfig(cutoff_candidates=(100.0, 600.0)))
    with pytest.raises(ValueError, match="at least one"):
        select_cutoff(shipped, nom, PrepConfig(cutoff_candidates=()))
    with pytest.raises(ValueError, match="not longer than one fold block"):
        select_cutoff(shipped, nom, PrepConfig(cutoff_candidates=(100.0,)), fold_s=10.0)
    with pytest.raises(ValueError, match="need at least 100 each"):
        select_cutoff(shipped, nom, PrepConfig(cutoff_candidates=(100.0,),
                                               min_screw_speed=1e4))


def test_regressor_chunked_rejects_empty():
    with pytest.raises(ValueError, match="no samples"):
        regressor_chunked(NOMINAL, SPEC13, *(np.zeros((0, 3)),) * 3, np.zeros(0))
    assert jax.config.jax_enable_x64


@pytest.mark.slow
def test_calibration_uncertainty_is_the_common_scale_direction(clean):
    """A common torque scale 1 + eps moves the estimate by eps J (linear least squares), and
    the added covariance is rel_std^2 J J^T along exactly that direction."""
    from ident.workflow.torque_gain import add_calibration_uncertainty

    fit = identify(clean, LeastSquares(), spec=SPEC13, nominal=NOMINAL)
    out = add_calibration_uncertainty(fit, clean, 0.005, NOMINAL)
    eps = 0.01
    moved = identify(clean._replace(tau=clean.tau * (1 + eps)), LeastSquares(), spec=SPEC13,
                     nominal=NOMINAL).theta - fit.theta
    J = moved / eps
    np.testing.assert_allclose(out.cov - fit.cov, 0.005**2 * np.outer(J, J), rtol=1e-8,
                               atol=1e-30)
    assert np.all(out.std >= fit.std) and "torque-calibration" in out.message
    np.testing.assert_allclose(out.ci95[:, 1] - out.ci95[:, 0], 2 * 1.959963984540054 * out.std)
    with pytest.raises(ValueError, match="rel_std"):
        add_calibration_uncertainty(fit, clean, -0.01, NOMINAL)


@pytest.mark.slow
def test_estimated_gain_uncertainty_is_propagated_through_each_motors_direction(clean):
    """With the estimated relative gains, cov grows by (D/s) cov_s (D/s)^T, column j of D the
    move of the estimate per relative scale of torque j (checked by scaling torque j alone),
    on top of the common term; the partitioned-inverse identity of the joint fit, checked on
    a small linear problem: theta block of the joint inverse = conditional + D cov_z D^T."""
    from ident.workflow.torque_gain import add_calibration_uncertainty, calibration_directions

    rng = np.random.default_rng(5)
    noisy = clean._replace(tau=clean.tau * (1 + G) + SIGMA * rng.standard_normal(
        clean.tau.shape))
    gains = estimate_torque_gains(noisy, SPEC13, NOMINAL)
    data = apply_torque_gains(noisy, gains)
    fit = identify(data, LeastSquares(), spec=SPEC13, nominal=NOMINAL)
    names, D = calibration_directions(data, SPEC13, NOMINAL)
    assert names == fit.names
    eps = 1e-3
    for j in range(3):
        t2 = np.array(data.tau)
        t2[:, j] *= 1 + eps
        moved = identify(data._replace(tau=t2), LeastSquares(), spec=SPEC13, nominal=NOMINAL).theta
        np.testing.assert_allclose((moved - fit.theta) / eps, D[:, j], rtol=1e-7,
                                   atol=1e-9 * np.abs(D).max())
    out = add_calibration_uncertainty(fit, data, 0.004, NOMINAL, (names, D), gains)
    Ds = D / gains.scale
    J = D.sum(axis=1)
    np.testing.assert_allclose(out.cov - fit.cov, 0.004**2 * np.outer(J, J)
                               + Ds @ gains.cov @ Ds.T, rtol=1e-10, atol=1e-30)
    assert "relative torque gains" in out.message
    only = add_calibration_uncertainty(fit, data, 0.0, NOMINAL, (names, D), gains)
    assert "torque-calibration" not in only.message
    assert np.all(only.std > fit.std)
    # the identity behind it (unweighted linear LS, columns A for theta and B for z)
    A, B = rng.standard_normal((200, 4)), rng.standard_normal((200, 2))
    info = np.block([[A.T @ A, A.T @ B], [B.T @ A, B.T @ B]])
    joint = np.linalg.inv(info)
    cond = np.linalg.inv(A.T @ A)
    Dz = -cond @ A.T @ B  # d theta-hat / dz at fixed z
    np.testing.assert_allclose(joint[:4, :4], cond + Dz @ joint[4:, 4:] @ Dz.T, rtol=1e-10)
