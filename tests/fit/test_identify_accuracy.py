"""Fast version of experiments/studies/identification.py: LS efficiency and interval coverage.

The model is exactly right (exact ISO motion, torque of known parameters) and only white
torque noise varies per seed, so least squares is the minimum-variance unbiased estimator:
its Monte Carlo spread must equal the Cramer-Rao bound and its 95 % intervals must cover the
truth 95 % of the time. The vmapped LS is checked against ``ident.fit.driver.identify`` on the same
seed, so the statistics are those of the library's estimator.
"""

import numpy as np
import pytest

from experiments.studies.identification import (
    make_problem,
    mc_least_squares,
    noisy_torque,
    summarise,
)
from ident.fit.driver import identify
from ident.fit.solvers import LeastSquares

SEEDS = 400
SIGMA = 0.005  # [N m] the simulated drives' torque noise


@pytest.fixture(scope="module")
def study():
    prob = make_problem(cycles=1)
    beta, std, crb = mc_least_squares(prob, SIGMA, np.arange(SEEDS))
    return prob, beta, std, crb, summarise(prob, beta, std, crb)


@pytest.mark.slow
def test_vmapped_ls_is_identify_ls(study):
    prob, beta, std, crb, _ = study
    tau = np.asarray(noisy_torque(prob, SIGMA, np.arange(2)))
    for s in range(2):
        fit = identify(prob.data._replace(tau=tau[s]), LeastSquares(), nominal=prob.nominal)
        # same normal equations solved two ways (one QR vs TSQR + R-space solve): rounding
        # differences ~1e-12 of the std; 1e-6 of the CRB is far below any statistical effect
        np.testing.assert_allclose(fit.theta, beta[s], rtol=0, atol=1e-6 * crb.min())
        np.testing.assert_allclose(fit.std, std[s], rtol=1e-6)


@pytest.mark.slow
def test_spread_matches_cramer_rao(study):
    *_, rows = study
    ratio = np.array([r["spread_over_crb"] for r in rows])
    # the sample std of 400 normal draws has relative std 1/sqrt(2 * 399) = 3.5 %; 0.85..1.15
    # is over 4 of those for each of the 14 parameters
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio


@pytest.mark.slow
def test_unbiased(study):
    *_, rows = study
    z = np.array([r["bias_over_crb"] for r in rows]) * np.sqrt(SEEDS)
    # mean of 400 draws: bias / (CRB / sqrt(400)) is standard normal; |z| < 4.5 for all 14
    assert np.all(np.abs(z) < 4.5), z


@pytest.mark.slow
def test_coverage_95(study):
    *_, rows = study
    cov = np.array([r["coverage95"] for r in rows])
    # binomial(400, 0.95): std 1.1 %; 0.90..0.99 is > 4 std each side per parameter
    assert np.all((cov > 0.90) & (cov < 0.99)), cov
    # pooled over the 14 parameters (correlated within a seed, so not 14x the information)
    assert 0.93 < cov.mean() < 0.97


@pytest.mark.slow
def test_predicted_std_matches_crb(study):
    _, _, std, crb, _ = study
    # s^2 = RSS / (3N - r) with 3N ~ 2400 has relative std sqrt(2 / 2400) = 3 % per seed;
    # averaged over 400 seeds the mean predicted std is within 0.5 % of the CRB
    np.testing.assert_allclose(std.mean(axis=0) / crb, 1.0, atol=5e-3)
