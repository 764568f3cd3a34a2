"""Output-error fit of the reversal friction: exact Jacobians vs finite differences, and starts.

    python benchmarks/bench_output_error.py [--cycles 20] [--starts 25] [--seed 0]
        (after pip install -e .)

Data: a ``--cycles`` ISO 14242-1 log of the default simulated rig (stribeck law, default
sensors, run seed ``--seed``), its training cycles (all but the last 2), the 8 parameters of
the ``stribeck`` structure (Coulomb and Stribeck level per screw, Stribeck velocity, smooth
width), everything else at the truth (this isolates the output-error step; the study
``experiments.studies.reversal_friction`` runs the whole chain).

1. Same fit, same start (+20 % on every parameter), in this process, each Jacobian's first
   fit (with its compile) and a second one timed after it: ``jacobian="central"`` (the
   default: central differences of the compiled residual, 2 K residuals per Jacobian, no
   program of its own), ``jacobian="exact"`` (forward mode through the closed-loop scan) and
   ``jacobian="fd"`` (forward differences, K + 1 vmapped rollouts, the MuJoCo sysid / BIRDy
   approach). Prints the times, the ratios to the exact fit, the iterations and the largest
   difference of each estimate and std from the exact fit's.
2. ``--starts`` random starts, every parameter at truth x U(0.5, 1.5) (the default Jacobian):
   how many converge, the Jacobian evaluations, and the spread of the optima in stated std.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ident
from ctrl.rig.generate import generate_log
from ctrl.rig.plant import model_params
from ctrl.rig.sensors import SensorConfig
from ctrl.rig.true_rig import default_plant_config
from ctrl.sysid import output_error as oe
from ctrl.sysid.reversal import model_plant


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--starts", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    plant = default_plant_config()
    log = generate_log(plant, SensorConfig.default(), ident.iso14242_walking(), args.cycles,
                       args.seed)
    train = log.slice_cycles(0, args.cycles - 2)
    info = oe.collector_info(log.meta)
    pm = model_params(plant)
    st = oe.OE_STRUCTURES["stribeck"]
    mp = model_plant(pm, info, "smooth")
    data, _ = oe.oe_data_from_log(train, pm, info)
    truth = np.array([oe.parameter_value(pm, mp, n) for n in st.fitted])
    print(f"{args.cycles}-cycle log, {data.n_windows} windows of <= {data.u.shape[1]} samples, "
          f"{len(st.fitted)} parameters")

    def fit(start, jac):
        return oe.fit_output_error(train, pm, mp, st, info=info, data=data, jacobian=jac,
                                   start=dict(zip(st.fitted, start, strict=True)))

    s20 = truth * 1.2
    res = {}
    for jac in ("central", "exact", "fd"):
        t0 = time.perf_counter()
        fit(s20, jac)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        f = fit(s20, jac)
        res[jac] = (time.perf_counter() - t0, f)
        print(f"{jac:7s}: {res[jac][0]:6.2f} s after compile (first call {first:.1f} s), "
              f"{f.iterations} Jacobians, {f.code.name}, cost {f.cost:.4g}")
    te, fe = res["exact"]
    for jac in ("central", "fd"):
        tj, fj = res[jac]
        print(f"{jac} / exact: time ratio {tj / te:.2f}; estimates differ by at most "
              f"{np.max(np.abs(fe.values - fj.values) / fe.std):.2e} std, std by at most "
              f"{np.max(np.abs(fj.std / fe.std - 1)):.2e} of it")
    rng = np.random.default_rng(args.seed)
    vals, its, codes, times = [], [], [], []
    for _ in range(args.starts):
        start = truth * rng.uniform(0.5, 1.5, truth.size)
        t0 = time.perf_counter()
        f = fit(start, "central")
        times.append(time.perf_counter() - t0)
        vals.append(f.values)
        its.append(f.iterations)
        codes.append(f.code.name)
    vals = np.array(vals)
    fc = res["central"][1]
    spread = (vals.max(axis=0) - vals.min(axis=0)) / fc.std
    print(f"{args.starts} random starts (+-50 %): {codes.count('SUCCESS')} converged; "
          f"Jacobian evaluations {min(its)}-{max(its)}; fit time median "
          f"{np.median(times):.1f} s; spread of the optima (max - min) / std per parameter: "
          + ", ".join(f"{x:.2f}" for x in spread))
    print("error of the optimum from the +20 % start, % of truth: "
          + ", ".join(f"{x:+.2f}" for x in 100 * (fc.values / truth - 1)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
