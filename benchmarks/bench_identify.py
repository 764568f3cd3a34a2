"""Identification of all parameters on 1e5 samples: our jitted path vs scipy least_squares.

    python benchmarks/bench_identify.py [--samples 100000] [--repeats 3]   (after pip install -e .)

Data: N samples of the ISO 14242-1 profile (exact motion), torque of the calibrated true rig
in the model structure plus 5 mN m white noise, fitted with the default spec (14 base
parameters). Timed, after one warm-up call each (compilation excluded), in this process:

- ``identify(data, LeastSquares())`` and ``identify(data, LevenbergMarquardt())``: the whole
  driver, regressor by autodiff included (lm iterates on the QR-compressed rows, see
  ``ident.fit.nonlinear``);
- ``scipy.optimize.least_squares`` (method "trf", the default, and "lm") on **the same
  residual function** ``ident.fit.nonlinear.residual`` with path "regressor" (the (3N,) weighted
  torque errors, same exp-parametrised variables, same start as our lm) and its Jacobian, both
  jitted jax functions called from scipy (``np.asarray`` of the results: scipy gets float64
  numpy arrays, exactly what it would get from a hand-written numpy model, but faster). The
  regressor (Y, tau0) it evaluates against is built once and its time added to scipy's total, so
  both sides solve from the raw data. Fairness: scipy gets the analytic Jacobian (not finite
  differences) and the same tolerances scale (ftol = xtol = 1e-8); it is slower because it
  works on the (3N, r) Jacobian every iteration, which is the point of our compression.

Prints times, speed-up ratios, and the agreement of the estimates (max |diff| / std).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

import ident
from ident.fit import nonlinear as fnl
from ident.fit.data import IdentData
from ident.fit.driver import identify
from ident.fit.solvers import LeastSquares, LevenbergMarquardt
from ident.model.regressor import (
    coordinate_scales,
    default_spec,
    linear_coords,
    regressor,
    with_linear_coords,
)


def _data(n: int, seed: int = 0) -> IdentData:
    from ctrl.rig.true_rig import default_true_params
    from ident.model.dynamics import torque
    from ident.workflow.identify_run import mapped_truth

    spec = default_spec()
    true = mapped_truth(default_true_params(), spec).replace(screw_stribeck=np.zeros(3))
    prof = ident.iso14242_walking()
    t = np.arange(n) / 1000.0
    q, qd, qdd, load = (np.asarray(v) for v in prof(jnp.asarray(t)))
    tau = np.asarray(torque(true, q, qd, qdd, load))
    tau = tau + 0.005 * np.random.default_rng(seed).standard_normal(tau.shape)
    return IdentData(q, qd, qdd, load, tau)


def _best(fn, repeats):
    out, best = None, np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def _scipy_problem(data: IdentData, fit_ls):
    """The (3N,) residual of our lm (path "regressor") and its Jacobian, for scipy.

    Built exactly as ``ident.fit.driver._fit_iterative`` builds lm's problem (same weights 1/sigma_i
    from the OLS fit, same exp variables, same start), only with the uncompressed rows.
    """
    nominal = ident.default_params()
    spec = default_spec()
    rep = fit_ls.report
    base = list(rep.base)
    arrays = tuple(jnp.asarray(getattr(data, f)) for f in IdentData._fields)
    Y, tau0 = regressor(nominal, spec, *arrays[:4])
    sigma = np.asarray(fit_ls.residuals.sigma)
    scales_all = coordinate_scales(spec, nominal)
    struct = fnl.Structure(spec=spec, base=tuple(base), dependent=tuple(rep.dependent),
                           path="regressor")
    prob = fnl.make_problem(struct, nominal, np.zeros(0), Y, tau0, arrays, 1.0 / sigma,
                            rep.lumping, scales_all)
    res = jax.jit(lambda u: fnl.residual(struct, u, prob))
    jac = jax.jit(jax.jacfwd(lambda u: fnl.residual(struct, u, prob)))
    theta0 = np.array(linear_coords(spec, nominal))
    theta0[base] = np.where(theta0[base] > 0, theta0[base], scales_all[base])
    u0 = np.asarray(fnl.from_physical(struct, with_linear_coords(nominal, spec, theta0), prob))
    return lambda u: np.asarray(res(u)), lambda u: np.asarray(jac(u)), u0, struct, prob


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    data = _data(args.samples)
    print(f"N = {args.samples} samples, {jax.devices()[0].platform}")
    nominal = ident.default_params()
    ls = identify(data, LeastSquares(), nominal=nominal)  # warm-up (compiles)
    identify(data, LevenbergMarquardt(), nominal=nominal)
    ls, t_ls = _best(lambda: identify(data, LeastSquares(), nominal=nominal), args.repeats)
    lm, t_lm = _best(lambda: identify(data, LevenbergMarquardt(), nominal=nominal),
                     args.repeats)
    print(f"ours  ls : {t_ls:7.3f} s   ({ls.code.name})")
    print(f"ours  lm : {t_lm:7.3f} s   ({lm.code.name}, {lm.iterations} iterations)")
    fun, jac, u0, struct, prob = _scipy_problem(data, ls)
    _, t_reg = _best(lambda: jax.block_until_ready(regressor(
        nominal, default_spec(), *(jnp.asarray(getattr(data, f)) for f in
                                   IdentData._fields[:4]))), args.repeats)
    fun(u0)
    jac(u0)  # compile the residual and Jacobian
    results = {}
    for method in ("trf", "lm"):
        sol, t = _best(lambda m=method: scipy.optimize.least_squares(
            fun, u0, jac=jac, method=m, ftol=1e-8, xtol=1e-8, gtol=1e-8), 1)
        theta, _ = fnl.to_physical(struct, jnp.asarray(sol.x), prob)
        beta = ls.report.beta_from_theta(np.asarray(theta))
        diff = np.max(np.abs(beta - lm.theta) / lm.std)
        results[method] = (t + t_reg, sol.nfev, diff)
        print(f"scipy {method:3s}: {t + t_reg:7.3f} s   (regressor {t_reg:.3f} s + solve "
              f"{t:.3f} s, {sol.nfev} residual evaluations, status {sol.status}; "
              f"max |beta - ours lm| / std = {diff:.2e})")
    best_scipy = min(v[0] for v in results.values())
    print(f"ratio scipy(best) / ours ls = {best_scipy / t_ls:.1f}x, / ours lm = "
          f"{best_scipy / t_lm:.1f}x   (target >= 10x; ours < 2 s: "
          f"{'yes' if max(t_ls, t_lm) < 2 else 'no'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
