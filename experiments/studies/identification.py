"""Identification accuracy study: Monte Carlo over torque-noise seeds against the Cramer-Rao bound.

    python -m experiments.studies.identification --out DIR [--seeds 50] [--cycles 20]
        [--noise-levels 0.005 0.02] [--adam-seeds 5] [--gain-error 0]
        [--executor local|ray] [--address ADDR] [--force]

Exact ISO motion and an exactly right model, so the study measures the estimator. The
points run as a sweep (the built-in spec ``experiments/sweep/specs/identification.toml``
with the options above substituted) into ``DIR/sweep`` on either executor, and an
interrupted study resumes; the study then writes ``results.csv``, ``results.md`` and
``config.json`` into DIR from the sweep's table (``docs/identification.md``,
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

import numpy as np

from experiments.sweep.exact import (
    Z95,
    Problem,
    make_problem,
    mc_least_squares,
    noisy_torque,
)

SCHEMA = "hipsim.study_identification/1"

__all__ = ["Problem", "make_problem", "mc_least_squares", "noisy_torque", "summarise",
           "adam_vs_ls", "study_spec", "main"]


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


def study_spec(seeds: int = 50, cycles: int = 20, noise_levels=(0.005, 0.02),
               gain_error: float = 0.0, adam_seeds: int = 5) -> str:
    """TOML text of the study's sweep: the built-in spec with these values.

    With the defaults it is the built-in spec itself (same hash), so ``hipsim sweep
    builtin:identification`` computes the same table.
    """
    import tomllib

    from experiments.sweep.spec import builtin_spec_path, to_toml

    d = tomllib.loads(builtin_spec_path("identification").read_text(encoding="utf-8"))
    ls, adam = d["grid"]
    for g, n in ((ls, seeds), (adam, adam_seeds)):
        g.update(torque_noise=[float(x) for x in noise_levels],
                 torque_gain_error=[float(gain_error)], cycles=[int(cycles)],
                 seed={"range": [0, int(n)]})
    d["grid"] = [ls, adam] if adam_seeds else [ls]
    d["run"]["batch"] = int(seeds)  # all seeds of a noise level in one vmapped LS call
    return to_toml(d)


def _from_table(table, prob: Problem, method: str, sigma: float):
    """(seeds, beta (S, r), std (S, r), crb (r,), codes, times) of one method and noise."""
    from experiments.sweep.tasks import column_name

    cols = {c: table.column(c).to_pylist() for c in table.column_names}
    idx = [i for i in range(table.num_rows)
           if cols["method"][i] == method and cols["torque_noise"][i] == sigma]
    idx.sort(key=lambda i: cols["seed"][i])
    bad = [cols["error"][i] for i in idx if cols["status"][i] != "ok"]
    if bad:
        raise RuntimeError(f"{len(bad)} {method} point(s) at {sigma:g} N m failed: {bad[0]}")

    def mat(prefix):
        return np.array([[cols[column_name(prefix, n)][i] for n in prob.names] for i in idx])

    return ([cols["seed"][i] for i in idx], mat("est"), mat("std"), mat("crb")[0],
            [cols["fit_code"][i] for i in idx],
            np.array([cols.get("time_identify_s", [np.nan] * table.num_rows)[i]
                      for i in idx]))


def main(argv=None) -> int:
    from experiments.sweep.runner import run_sweep
    from experiments.sweep.spec import parse_spec
    from ident.core.atomic import atomic_write_text
    from ident.fit.driver import identify
    from ident.fit.solvers import LeastSquares

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--noise-levels", type=float, nargs="+", default=[0.005, 0.02],
                    help="torque noise std [N m] (default 0.005 = the simulated drives, 0.02)")
    ap.add_argument("--gain-error", type=float, default=0.0,
                    help="per-run, per-motor torque gain error std [1] (drives: 0.01)")
    ap.add_argument("--adam-seeds", type=int, default=5)
    ap.add_argument("--executor", choices=("local", "ray"), default="local")
    ap.add_argument("--address", default=None, help="with --executor ray: an existing cluster")
    ap.add_argument("--force", action="store_true",
                    help="replace a study of other options in --out")
    args = ap.parse_args(argv)
    if args.seeds < 3 or args.cycles < 1 or not 0 <= args.adam_seeds <= args.seeds:
        raise SystemExit("--seeds >= 3, --cycles >= 1, 0 <= --adam-seeds <= --seeds expected")
    _check_out(args.out)
    t0 = time.perf_counter()
    text = study_spec(args.seeds, args.cycles, args.noise_levels, args.gain_error,
                      args.adam_seeds)
    spec = parse_spec(text, "experiments.studies.identification")
    args.out.mkdir(parents=True, exist_ok=True)
    res = run_sweep(spec, args.out / "sweep", executor=args.executor, address=args.address,
                    force=args.force)
    timings = {"sweep_s": time.perf_counter() - t0}
    prob = make_problem(args.cycles)
    rows, checks = [], {}
    for sigma in args.noise_levels:
        _, beta, std, crb, _, _ = _from_table(res.table, prob, "ls", sigma)
        rows += [{"noise_Nm": sigma, "method": "ls", **r}
                 for r in summarise(prob, beta, std, crb)]
        if args.adam_seeds:
            seeds, est, est_std, _, codes, times = _from_table(res.table, prob, "adam", sigma)
            # the library's LS on the same seeds must equal the vmapped one
            tau = np.asarray(noisy_torque(prob, sigma, seeds, args.gain_error))
            ls = np.array([identify(prob.data._replace(tau=tau[k]), LeastSquares(),
                                    nominal=prob.nominal).theta for k in range(len(seeds))])
            checks[f"ls_vmap_vs_identify_max_rel_{sigma:g}"] = float(np.max(
                np.abs(ls - beta[: args.adam_seeds]) / crb))
            rows += [{"noise_Nm": sigma, "method": "adam", **r}
                     for r in summarise(prob, est, est_std, crb)]
            checks[f"adam_minus_ls_over_crb_max_{sigma:g}"] = float(
                np.max(np.abs(est - ls) / crb))
            checks[f"adam_codes_{sigma:g}"] = sorted(set(codes))
            checks[f"adam_time_per_fit_{sigma:g}_s"] = float(times.mean())
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=_COLS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r[k] for k in _COLS})
    atomic_write_text(args.out / "results.csv", buf.getvalue(), overwrite=True)
    md = ["# Identification accuracy (Monte Carlo)", "",
          f"{args.seeds} seeds (adam: first {args.adam_seeds}), {args.cycles} cycles of ISO "
          f"14242-1 at 1 kHz, model exactly right, gain error {args.gain_error:g}. CRB = sigma "
          "(Y_B^T Y_B)^-1/2 with the true sigma.", "", _md(rows), "## Checks", "",
          "```", json.dumps(checks, indent=2), "```", ""]
    atomic_write_text(args.out / "results.md", "\n".join(md), overwrite=True)
    cfg = {"schema": SCHEMA, **{k: (str(v) if isinstance(v, Path) else v)
                                for k, v in vars(args).items()},
           "what_varies_per_seed": "torque noise sigma e_s (iid N(0,1) per sample and screw) "
           "and, if gain_error > 0, a per-motor gain (1 + g_s); motion, load and the noise-free "
           "torque are fixed", "timings": timings, "checks": checks,
           "sweep": {"folder": str(args.out / "sweep"), "spec_hash": spec.hash,
                     "points": res.n_points, "run_now": res.n_run, "wall_s": res.wall_s},
           "command": "python -m experiments.studies.identification "
                      + " ".join(sys.argv[1:] if argv is None else argv)}
    atomic_write_text(args.out / "config.json", json.dumps(cfg, indent=2) + "\n",
                      overwrite=True)
    print(_md(rows))
    print(json.dumps(checks, indent=2))
    return 0


def _check_out(out: Path) -> None:
    """Refuse a folder that is neither new, empty, nor an earlier run of this study."""
    if not out.exists():
        return
    if not out.is_dir():
        raise SystemExit(f"{out} exists and is not a directory")
    if not any(out.iterdir()) or (out / "sweep" / "sweep.json").is_file():
        return
    try:
        ok = json.loads((out / "config.json").read_text(encoding="utf-8"))["schema"] == SCHEMA
    except (OSError, ValueError, KeyError, TypeError):
        ok = False
    if not ok:
        raise SystemExit(f"{out} exists and is not a study_identification folder; choose "
                         "another --out")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
