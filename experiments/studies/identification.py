"""Identification accuracy study: Monte Carlo over torque-noise seeds against the Cramer-Rao bound.

    python -m experiments.studies.identification --out DIR [--seeds 50] [--cycles 20]
        [--noise-levels 0.005 0.02] [--adam-seeds 5] [--gain-error 0]

Exact ISO motion and an exactly right model, so the study measures the estimator; writes
``results.csv``, ``results.md`` and ``config.json`` into DIR (``docs/identification.md``,
"experiments.studies.identification").
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

SCHEMA = "hipsim.study_identification/1"
Z95 = 1.959963984540054

__all__ = ["Problem", "make_problem", "mc_least_squares", "summarise", "adam_vs_ls", "main"]


class Problem(NamedTuple):
    """A noise-free identification problem with an exactly right model (host + jax arrays).

    Attributes:
        data: IdentData with the noise-free torque; truth: (r,) true base parameters.
        Ab: (3N, r) scaled base regressor (rows stacked sample-major, screws inner);
        scales: (r,) column scales; names, units: (r,) base parameter names and units;
        report: the identifiability report; nominal, spec: the fit's nominal params, spec.
    """

    data: object
    truth: np.ndarray
    Ab: jax.Array
    scales: np.ndarray
    names: tuple
    units: tuple
    report: object
    nominal: object
    spec: object


def make_problem(cycles: int = 20, rate_hz: float = 1000.0) -> Problem:
    """The study's problem: exact ISO motion, true rig in the model structure (docstring)."""
    import ident
    from ctrl.rig.true_rig import default_true_params
    from ident.fit.data import IdentData
    from ident.fit.driver import identify
    from ident.fit.solvers import LeastSquares
    from ident.model.dynamics import torque
    from ident.model.regressor import coordinate_scales, default_spec, linear_coords, regressor
    from ident.workflow.identify_run import mapped_truth

    spec = default_spec()
    nominal = ident.default_params()
    true = mapped_truth(default_true_params(), spec).replace(screw_stribeck=np.zeros(3))
    prof = ident.iso14242_walking()
    t = np.arange(int(round(cycles * prof.period * rate_hz))) / rate_hz
    q, qd, qdd, load = (np.asarray(v) for v in prof(jnp.asarray(t)))
    tau = np.asarray(torque(true, q, qd, qdd, load))
    data = IdentData(q, qd, qdd, load, tau)
    rep = identify(data, LeastSquares(), nominal=nominal).report  # base columns of this motion
    Y, tau0 = regressor(nominal, spec, q, qd, qdd, load)
    scales = coordinate_scales(spec, nominal)[list(rep.base)]
    Yb = np.asarray(Y)[:, :, list(rep.base)].reshape(-1, len(rep.base))
    # the torque is linear in the coordinates: Y theta_true = Yb beta_true exactly
    truth = rep.beta_from_theta(np.asarray(linear_coords(spec, true)))
    resid = np.abs(np.asarray(tau0).reshape(-1) + Yb @ truth - tau.reshape(-1)).max()
    if resid > 1e-9 * np.abs(tau).max():
        raise RuntimeError(f"make_problem: regressor does not reproduce the torque ({resid})")
    return Problem(data=data, truth=truth, Ab=jnp.asarray(Yb * scales), scales=scales,
                   names=rep.base_names, units=tuple(rep.units[i] for i in rep.base),
                   report=rep, nominal=nominal, spec=spec)


def noisy_torque(prob: Problem, sigma: float, seeds, gain_error: float = 0.0) -> jax.Array:
    """(S, N, 3) measured torques of the seeds (module docstring)."""
    tau = jnp.asarray(prob.data.tau)

    def one(s):
        k1, k2 = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(0), s))
        g = gain_error * jax.random.normal(k2, (3,))
        return (1.0 + g) * tau + sigma * jax.random.normal(k1, tau.shape)

    return jax.vmap(one)(jnp.asarray(seeds))


@jax.jit
def _ls_batch(Ab, scales, y):
    """beta (S, r), std (S, r), cov_unit (r, r) = (Y_B^T Y_B)^-1 for y (S, 3N)."""
    Q, R = jnp.linalg.qr(Ab)
    rinv = jax.scipy.linalg.solve_triangular(R, jnp.eye(R.shape[0]), lower=False)
    cov_unit = (rinv @ rinv.T) * jnp.outer(scales, scales)

    def one(ys):
        qty = Q.T @ ys
        beta = jax.scipy.linalg.solve_triangular(R, qty, lower=False) * scales
        rss = jnp.sum((Ab @ (beta / scales) - ys) ** 2)
        s2 = rss / (ys.shape[0] - Ab.shape[1])
        return beta, jnp.sqrt(s2 * jnp.diag(cov_unit))

    beta, std = jax.vmap(one)(y)
    return beta, std, cov_unit


def mc_least_squares(prob: Problem, sigma: float, seeds, gain_error: float = 0.0):
    """Vmapped LS over the seeds: (beta (S, r), std (S, r), crb_std (r,))."""
    tau = noisy_torque(prob, sigma, seeds, gain_error)
    from ident.model.regressor import regressor

    # y = tau - tau0; tau0 is the torque at zero coordinates (the part not fitted)
    d = prob.data
    _, tau0 = regressor(prob.nominal, prob.spec, d.q, d.qd, d.qdd, d.load)
    y = (tau - tau0[None]).reshape(tau.shape[0], -1)
    beta, std, cov_unit = _ls_batch(prob.Ab, jnp.asarray(prob.scales), y)
    crb = sigma * np.sqrt(np.diag(np.asarray(cov_unit)))
    return np.asarray(beta), np.asarray(std), crb


def summarise(prob: Problem, beta, std, crb) -> list[dict]:
    """Per base parameter: bias, spread, CRB, mean predicted std, efficiency, coverage."""
    rows = []
    for k, name in enumerate(prob.names):
        b = beta[:, k]
        tru = float(prob.truth[k])
        spread = float(np.std(b, ddof=1))
        inside = np.abs(b - tru) <= Z95 * std[:, k]
        rows.append({"param": name, "unit": prob.units[k], "truth": tru,
                     "mean": float(b.mean()), "bias": float(b.mean() - tru),
                     "bias_pct": 100 * float(b.mean() - tru) / abs(tru) if tru else np.nan,
                     "bias_over_crb": float(b.mean() - tru) / crb[k],
                     "mc_std": spread, "crb_std": float(crb[k]),
                     "mean_pred_std": float(std[:, k].mean()),
                     "spread_over_crb": spread / float(crb[k]),
                     "coverage95": float(inside.mean()), "n_seeds": int(b.size)})
    return rows


def adam_vs_ls(prob: Problem, sigma: float, seeds, gain_error: float = 0.0,
               method: str = "adam"):
    """``identify(method)`` and ``identify("ls")`` on each seed: dict of (S, r) arrays."""
    from ident.fit.driver import identify
    from ident.fit.solvers import LeastSquares, solver_from_name

    tau = np.asarray(noisy_torque(prob, sigma, seeds, gain_error))
    est, est_std, ls, codes, times = [], [], [], [], []
    for s in range(len(seeds)):
        d = prob.data._replace(tau=tau[s])
        t0 = time.perf_counter()
        f = identify(d, solver_from_name(method), nominal=prob.nominal)
        times.append(time.perf_counter() - t0)
        est.append(f.theta)
        est_std.append(f.std)
        codes.append(f.code.name)
        ls.append(identify(d, LeastSquares(), nominal=prob.nominal).theta)
    return {"est": np.asarray(est), "std": np.asarray(est_std), "ls": np.asarray(ls),
            "codes": codes, "times": np.asarray(times)}


_COLS = ("noise_Nm", "method", "param", "unit", "truth", "mean", "bias", "bias_pct",
         "bias_over_crb", "mc_std", "crb_std", "mean_pred_std", "spread_over_crb",
         "coverage95", "n_seeds")


def _md(rows) -> str:
    out = ["| noise [N m] | method | parameter | truth | bias | bias/CRB | spread/CRB | "
           "pred std/CRB | coverage 95 % | seeds |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['noise_Nm']:g} | {r['method']} | {r['param']} | {r['truth']:.6g} | "
                   f"{r['bias_pct']:+.3f} % | {r['bias_over_crb']:+.2f} | "
                   f"{r['spread_over_crb']:.3f} | {r['mean_pred_std'] / r['crb_std']:.3f} | "
                   f"{100 * r['coverage95']:.1f} % | {r['n_seeds']} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--noise-levels", type=float, nargs="+", default=[0.005, 0.02],
                    help="torque noise std [N m] (default 0.005 = the simulated drives, 0.02)")
    ap.add_argument("--gain-error", type=float, default=0.0,
                    help="per-run, per-motor torque gain error std [1] (drives: 0.01)")
    ap.add_argument("--adam-seeds", type=int, default=5)
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 3 or args.cycles < 1 or args.adam_seeds < 0:
        raise SystemExit("--seeds >= 3, --cycles >= 1, --adam-seeds >= 0 expected")
    if args.out.exists() and not args.force:
        raise SystemExit(f"{args.out} exists; pass --force to replace it")
    t0 = time.perf_counter()
    prob = make_problem(args.cycles)
    timings = {"problem_s": time.perf_counter() - t0}
    seeds = np.arange(args.seeds)
    rows, checks = [], {}
    for sigma in args.noise_levels:
        t0 = time.perf_counter()
        beta, std, crb = mc_least_squares(prob, sigma, seeds, args.gain_error)
        timings[f"ls_vmap_{sigma:g}_s"] = time.perf_counter() - t0
        rows += [{"noise_Nm": sigma, "method": "ls", **r}
                 for r in summarise(prob, beta, std, crb)]
        if args.adam_seeds:
            t0 = time.perf_counter()
            a = adam_vs_ls(prob, sigma, seeds[: args.adam_seeds], args.gain_error)
            timings[f"adam_{sigma:g}_s"] = time.perf_counter() - t0
            # the library's LS on the same seeds must equal the vmapped one
            checks[f"ls_vmap_vs_identify_max_rel_{sigma:g}"] = float(np.max(
                np.abs(a["ls"] - beta[: args.adam_seeds]) / crb))
            rows += [{"noise_Nm": sigma, "method": "adam", **r}
                     for r in summarise(prob, a["est"], a["std"], crb)]
            checks[f"adam_minus_ls_over_crb_max_{sigma:g}"] = float(
                np.max(np.abs(a["est"] - a["ls"]) / crb))
            checks[f"adam_codes_{sigma:g}"] = sorted(set(a["codes"]))
            checks[f"adam_time_per_fit_{sigma:g}_s"] = float(a["times"].mean())
    args.out.mkdir(parents=True, exist_ok=True) if args.force else args.out.mkdir(parents=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=_COLS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r[k] for k in _COLS})
    (args.out / "results.csv").write_text(buf.getvalue(), encoding="utf-8")
    md = ["# Identification accuracy (Monte Carlo)", "",
          f"{args.seeds} seeds (adam: first {args.adam_seeds}), {args.cycles} cycles of ISO "
          f"14242-1 at 1 kHz, model exactly right, gain error {args.gain_error:g}. CRB = sigma "
          "(Y_B^T Y_B)^-1/2 with the true sigma.", "", _md(rows), "## Checks", "",
          "```", json.dumps(checks, indent=2), "```", ""]
    (args.out / "results.md").write_text("\n".join(md), encoding="utf-8")
    cfg = {"schema": SCHEMA, **{k: (str(v) if isinstance(v, Path) else v)
                                for k, v in vars(args).items()},
           "what_varies_per_seed": "torque noise sigma e_s (iid N(0,1) per sample and screw) "
           "and, if gain_error > 0, a per-motor gain (1 + g_s); motion, load and the noise-free "
           "torque are fixed", "timings": timings, "checks": checks,
           "command": "python -m experiments.studies.identification " + " ".join(sys.argv[1:])}
    (args.out / "config.json").write_text(json.dumps(cfg, indent=2) + "\n", encoding="utf-8")
    print(_md(rows))
    print(json.dumps(checks, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
