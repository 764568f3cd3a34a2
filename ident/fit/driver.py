"""One driver for every identification method: :func:`identify` -> :class:`FitResult`.

>>> import ident, ident.model.regressor as rg
>>> from ident.fit.data import IdentData
>>> from ident.fit.driver import identify
>>> from ident.fit.solvers import LeastSquares
>>> p = ident.default_params().replace(screw_coulomb=[0.1, 0.1, 0.1],
...                                    screw_viscous=[2e-3, 2e-3, 2e-3])
>>> prof = ident.iso14242_walking()
>>> q, qd, qdd, f = prof(prof.sample(400, cycles=2))
>>> data = IdentData(q, qd, qdd, f, rg.predict_torque(p, q, qd, qdd, f))
>>> fit = identify(data, LeastSquares(), nominal=p)
>>> fit.code.name, fit.report.rank
('SUCCESS', 14)

The solver object (:mod:`ident.fit.solvers`) picks the method and holds its settings;
``docs/identification.md`` ("The driver") describes the steps.
"""

from __future__ import annotations

import time

import numpy as np

from ident.fit.codes import IdentCode
from ident.fit.data import IdentData
from ident.fit.identifiability import (
    identifiability_from_r,
    regressor_r_chunked,
    stacked_r,
    structural_notes,
)
from ident.fit.linear import fit_ols, fit_wls
from ident.fit.result import (
    Z95,
    FitResult,
    Prior,
    ResidualStats,
    content_hash,
    residual_stats,
    stats_of_residuals,
    validated_arrays,
)
from ident.fit.solvers import (
    METHODS,
    Adam,
    IterativeSolver,
    LeastSquares,
    LevenbergMarquardt,
    Solver,
    WeightedLeastSquares,
    check_solver,
)
from ident.model.params import Params, default_params
from ident.model.params_io import ParamsFileError, validate_params
from ident.model.regressor import (
    IdentSpec,
    coordinate_names,
    coordinate_scales,
    coordinate_units,
    default_spec,
    linear_coords,
    linear_leaves,
    nonlinear_values,
    predict_torque_chunked,
    with_linear_coords,
    with_nonlinear_values,
)

# the codes, solvers and result types live in ident.fit.codes / solvers / result and are
# re-exported here
__all__ = [
    "IdentCode",
    "METHODS",
    "Solver",
    "LeastSquares",
    "WeightedLeastSquares",
    "LevenbergMarquardt",
    "Adam",
    "Prior",
    "ResidualStats",
    "FitResult",
    "identify",
    "residual_stats",
    "content_hash",
]


def _physical_violations(spec: IdentSpec, params: Params) -> list[str]:
    leaves = np.asarray(linear_leaves(spec, params))
    names = [f if i == () else f"{f}[{i[0]}]" for f, i in spec.linear]
    bad = [f"{names[k]} = {leaves[k]:.6g}" for k in range(len(names)) if not leaves[k] >= 0]
    nl = np.asarray(nonlinear_values(spec, params))
    bad += [f"{f} = {v:.6g}" for (f, _i), v in zip(spec.nonlinear, nl, strict=True) if not v > 0]
    if not bad:
        try:
            validate_params(params, source="fitted params")
        except ParamsFileError as err:  # e.g. principal inertias violating the triangle rule
            bad.append(str(err))
    return bad


def _at_bound(spec: IdentSpec, theta, scales, base) -> list[str]:
    """Base coordinates that an exp-reparametrised fit drove to ~0 (< 1e-6 of their scale)."""
    names = coordinate_names(spec)
    return [f"{names[k]} = {theta[k]:.3g}" for k in base if theta[k] < 1e-6 * scales[k]]


def identify(data: IdentData, solver: Solver | None = None,
             spec: IdentSpec | None = None, nominal: Params | None = None,
             prior: Prior | None = None, dataset_hash: str | None = None) -> FitResult:
    """Identify the selected parameters from sample-aligned motion, load and torque data.

    Args:
        data: :class:`~ident.fit.data.IdentData` (N samples; validated here).
        solver: :class:`~ident.fit.solvers.LeastSquares`, ``WeightedLeastSquares`` (None:
            its defaults), ``LevenbergMarquardt`` or ``Adam``, with its settings
            (:func:`ident.fit.solvers.solver_from_name` maps a method name onto one).
        spec: which leaves to identify (default :func:`ident.model.regressor.default_spec`).
        nominal: nominal parameters: every value not fitted, the column scales, the start of
            lm/adam, the values of dependent coordinates (default ``default_params()``).
        prior: optional Gaussian prior on the base parameters (ridge rows in ls/wls, extra
            residuals in lm/adam).
        dataset_hash: identifier of the data set recorded in the result (default: the SHA-256
            of the arrays, :func:`content_hash`).

    Returns:
        :class:`FitResult`. Its ``code`` is SUCCESS, MAX_STEPS, DIVERGED (lm/adam: the last
        finite iterate is returned), NONPHYSICAL (a negative mass, inertia or friction
        estimate, named in ``message``) or FAILED; estimates are never NaN.

    Raises:
        TypeError: ``solver`` is not a solver object (e.g. a method name).
        ValueError: nonlinear entries with a least-squares solver; invalid data (naming
            the field and sample); fewer equations than unknowns.
    """
    t_start = time.perf_counter()
    solver = WeightedLeastSquares() if solver is None else check_solver(solver)
    method = solver.method
    spec = default_spec() if spec is None else spec
    nominal = default_params() if nominal is None else nominal
    iterative = isinstance(solver, IterativeSolver)
    if not iterative and spec.nonlinear:
        raise ValueError(
            f"solver {type(solver).__name__} (method {method!r}) fits only linear coordinates; "
            f"the spec's nonlinear entries {[f for f, _ in spec.nonlinear]} need "
            "LevenbergMarquardt ('lm') or Adam ('adam')")
    arrays = validated_arrays(data)
    q, qd, qdd, load, tau = arrays
    n = int(q.shape[0])
    p = spec.n_linear
    names_all = coordinate_names(spec)
    scales_all = coordinate_scales(spec, nominal)
    theta_nom = np.asarray(linear_coords(spec, nominal))
    nl_nom = np.asarray(nonlinear_values(spec, nominal))
    nl_scales = coordinate_scales(spec, nominal, "nonlinear") if spec.nonlinear else np.zeros(0)

    # host arrays from here on: an eager device op compiles anew for every sample count
    # the regressor itself is needed only by lm/adam's uncompressed path; the linear fits and
    # the compressed path work from the R factors
    path = _iterative_path(spec, solver) if iterative else None
    Y, tau0, Rs = regressor_r_chunked(nominal, spec, q, qd, qdd, load, tau, scales_all,
                                      keep_regressor=path == "regressor")
    rep = identifiability_from_r(
        stacked_r(Rs)[:p, :p], names_all, coordinate_units(spec), scales_all, 3 * n,
        solver.rank_rtol, solver.weak_rtol, structural_notes(spec, nominal, load),
        theta_nom)
    base, dep = list(rep.base), list(rep.dependent)
    if 3 * n <= rep.rank + spec.n_nonlinear:
        raise ValueError(f"data: {n} samples give {3 * n} equations for "
                         f"{rep.rank + spec.n_nonlinear} unknowns")
    scales_b = scales_all[base]
    nominal_k = np.concatenate([rep.beta_from_theta(theta_nom), nl_nom])
    prior_b = None
    if prior is not None:
        pm_params = nominal if prior.mean is None else prior.mean
        pm = np.concatenate([rep.beta_from_theta(np.asarray(linear_coords(spec, pm_params))),
                             np.asarray(nonlinear_values(spec, pm_params))])
        pstd = prior.rel_std * np.maximum(np.abs(pm), np.concatenate([scales_b, nl_scales]))
        prior_b = (pm, pstd)
    ols0 = fit_ols(Rs, n, base, scales_b)
    history = None
    code = IdentCode.SUCCESS
    if not iterative:
        if isinstance(solver, LeastSquares):
            sol = ols0 if prior_b is None else fit_ols(Rs, n, base, scales_b, prior_b)
        else:
            sol = fit_wls(Rs, n, base, scales_b, prior_b, sigma=ols0.sigma)
        beta, cov = sol.beta, sol.cov
        theta_full = rep.theta_from_beta(beta, theta_nom)
        nl = nl_nom
        iterations = 0 if isinstance(solver, LeastSquares) else 1
        detail = ""
    else:
        beta, cov, theta_full, nl, iterations, code, detail, history = _fit_iterative(
            solver, spec, nominal, rep, Rs, Y, tau0, arrays, ols0, theta_nom,
            scales_all, nl_scales, prior_b)
    params = with_linear_coords(with_nonlinear_values(nominal, spec, nl), spec, theta_full)
    est = np.concatenate([np.asarray(beta), np.asarray(nl)])
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(cov))):
        raise RuntimeError(f"identify: non-finite estimate {est.tolist()} after code "
                           f"{code.name}; this is a bug (estimates must never be NaN)")
    # the model's torque at the estimate (for a linear spec the same as tau0 + Y theta to
    # rounding, without needing the (N, 3, P) regressor)
    pred = predict_torque_chunked(params, q, qd, qdd, load)
    res = np.asarray(tau) - np.asarray(pred)
    message = code.message + detail
    bad = _physical_violations(spec, params)
    if bad and code == IdentCode.SUCCESS:
        code = IdentCode.NONPHYSICAL
        message = code.message + ": " + ", ".join(bad)
    elif bad:
        message += "; also not physical: " + ", ".join(bad)
    if iterative:
        bound = _at_bound(spec, theta_full, scales_all, base)
        if bound:
            message += ("; at the positivity bound (the data prefer a value <= 0: weakly "
                        "excited or absent; consider a Prior): " + ", ".join(bound))
    if rep.rank_deficient:
        message += (f"; {len(dep)} coordinate(s) not identifiable from these data, kept at "
                    f"nominal: {', '.join(rep.dependent_names)}")
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    nl_names, nl_units = coordinate_names(spec, "nonlinear"), coordinate_units(spec, "nonlinear")
    with np.errstate(divide="ignore"):
        rel = std / np.abs(est)
    return FitResult(
        method=method, params=params, names=rep.base_names + nl_names,
        units=tuple(rep.units[i] for i in base) + nl_units,
        descriptions=rep.base_descriptions + tuple(
            f"{a} [{b}] (nonlinear)" for a, b in zip(nl_names, nl_units, strict=True)),
        theta=est, nominal=nominal_k, cov=np.asarray(cov), std=std,
        ci95=np.stack([est - Z95 * std, est + Z95 * std], axis=1), rel_std=rel,
        residuals=stats_of_residuals(res, tau, len(est)), iterations=int(iterations), code=code,
        message=message, report=rep, spec=spec, solver=solver, prior=prior, n_samples=n,
        dataset_hash=content_hash(data) if dataset_hash is None else str(dataset_hash),
        elapsed_s=time.perf_counter() - t_start, loss_history=history)


def _iterative_path(spec: IdentSpec, solver: IterativeSolver) -> str:
    """The residual path of lm/adam: the setting, or by default "direct" for nonlinear
    entries, else "compressed" (or "regressor" with ``compress=False``)."""
    if solver.path != "auto":
        return solver.path
    return "direct" if spec.nonlinear else "compressed" if solver.compress else "regressor"


def _fit_iterative(solver, spec, nominal, rep, Rs, Y, tau0, arrays, ols0, theta_nom,
                   scales_all, nl_scales, prior_b):
    """LM or Adam (:mod:`ident.fit.nonlinear`) wired to the driver's quantities."""
    from ident.fit import nonlinear as fnl  # optax and optimistix: 0.2 s to import, and
    # a closed-form fit (the default) needs neither
    base, dep = list(rep.base), list(rep.dependent)
    tau = arrays[4]
    # floor: noise-free (synthetic) data have sigma at the rounding level; 1e-9 of the torque
    # RMS keeps the weights finite and the screws comparable
    tau_rms = np.sqrt(np.mean(np.asarray(tau) ** 2, axis=0))
    sigma = np.maximum(ols0.sigma, 1e-9 * np.maximum(tau_rms, 1e-300))
    sqrt_w = 1.0 / sigma if solver.weights == "per_screw" else np.ones(3)
    path = _iterative_path(spec, solver)
    struct = fnl.Structure(spec=spec, base=tuple(base), dependent=tuple(dep), path=path,
                           has_prior=prior_b is not None)
    prob = fnl.make_problem(
        struct, nominal, nl_scales, Y, tau0, arrays, sqrt_w, rep.lumping, scales_all,
        Rc=stacked_r(Rs, sqrt_w) if path == "compressed" else None,
        prior_mean=None if prior_b is None else prior_b[0],
        prior_isd=None if prior_b is None else 1.0 / prior_b[1])
    theta0 = np.array(theta_nom)
    if solver.init == "linear":
        theta0 = rep.theta_from_beta(ols0.beta, theta_nom)
        theta0[base] = np.maximum(theta0[base], 1e-3 * scales_all[base])
    else:
        theta0[base] = np.where(theta0[base] > 0, theta0[base], scales_all[base])
    u0 = fnl.from_physical(struct, with_linear_coords(nominal, spec, theta0), prob)
    history = None
    if isinstance(solver, LevenbergMarquardt):
        it = fnl.fit_lm(struct, u0, prob, solver.rtol, solver.atol, solver.max_steps)
    elif isinstance(solver, Adam):
        it = fnl.fit_adam(struct, u0, prob, solver.learning_rate, solver.max_steps,
                          solver.tol, solver.window, solver.gtol, solver.divergence_factor,
                          solver.half_life)
        history = it.history
    else:  # a new IterativeSolver subclass without a branch here
        raise TypeError(f"solver: no iterative fit for {type(solver).__name__}")
    code = IdentCode(it.code)
    detail = ""
    if code == IdentCode.DIVERGED:
        detail = (f" (stopped after {it.iterations} steps; returned the finite iterate with "
                  f"the lowest loss, mean-square weighted residual {it.loss:.6g})")
    cov, _s2 = fnl.gauss_newton_cov(struct, it.theta, it.nl, prob,
                                    np.concatenate([scales_all[base], nl_scales]))
    beta = rep.beta_from_theta(it.theta)
    return beta, cov, it.theta, it.nl, it.iterations, code, detail, history
