"""Excitation design: a 5-harmonic design after compile, exact gradients vs finite differences.

    python benchmarks/bench_design.py [--harmonics 5] [--period 2] [--starts 8]

1. Runs ``ident.design.optimise.design_excitation`` (compile timed separately, then the
   optimisation of every start, then the dense-grid check) and prints its wall times.
2. Baseline in the same process: the gradient of the same augmented-Lagrangian objective
   by central finite differences (2n objective evaluations, vmapped and jitted, as the
   FIGAROH / BIRDy trajectory optimisers do) against the exact ``jax.value_and_grad``, both
   at the designed point; prints both times per gradient, their ratio, the agreement, and
   the design time the finite-difference optimiser would need for the same steps.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np


def _best(f, repeat=5):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--harmonics", type=int, default=5)
    ap.add_argument("--period", type=float, default=2.0)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--starts", type=int, default=8)
    ap.add_argument("--criterion", choices=("d", "e", "a"), default="d")
    args = ap.parse_args(argv)

    import ident
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_true_params
    from ident.core.runtime import enable_compile_cache
    from ident.design.constraints import CONSTRAINT_NAMES
    from ident.design.criterion import NoiseModel, make_problem
    from ident.design.limits import RigLimits
    from ident.design.optimise import DesignConfig, design_excitation, objective
    from ident.design.trajectory import to_vector
    from ident.model.regressor import default_spec
    from ident.workflow.identify_run import mapped_truth

    enable_compile_cache()
    print(f"backend {jax.default_backend()}, {jax.device_count()} device(s)")
    p, tp, spec = ident.default_params(), default_true_params(), default_spec()
    lim = RigLimits()
    prob = make_problem(p, spec, mapped_truth(tp, spec), tp, lim,
                        NoiseModel(torque_noise=float(SensorConfig.default().torque_noise)))
    cfg = DesignConfig(n_harmonics=args.harmonics, period=args.period, cycles=args.cycles,
                       starts=args.starts, criterion=args.criterion)
    res = design_excitation(p, tp, prob, lim, cfg)
    tm = res.timings
    steps = cfg.outer * cfg.inner
    print(f"design ({cfg.criterion}): {cfg.n_harmonics} harmonics, {cfg.starts} starts x "
          f"{steps} Adam steps, "
          f"grid {cfg.grid}: compile {tm['compile']:.1f} s, optimise {tm['optimise']:.1f} s, "
          f"dense check {tm['check']:.1f} s; {res.n_feasible}/{cfg.starts} feasible, "
          f"condition number {res.prediction.condition_number:.1f}")

    z = to_vector(res.trajectory)
    n = z.shape[0]
    lam = jnp.zeros((3 * cfg.grid, len(CONSTRAINT_NAMES)))
    per = jnp.asarray(prob.noise.rate_hz * cfg.period * cfg.cycles / cfg.grid)
    mu = jnp.asarray(cfg.mu0)
    pcfg = cfg.__class__(n_harmonics=cfg.n_harmonics, period=cfg.period)

    def value(zz):
        return objective(zz, lam, mu, per, prob, lim, pcfg, res.n_load_harmonics)[0]

    exact = jax.jit(jax.value_and_grad(value))
    h = 1e-6  # central differences: truncation ~h^2, rounding ~1e-16 |f| / h

    @jax.jit
    def fd(zz):
        E = jnp.eye(n) * h
        vals = jax.vmap(value)(jnp.concatenate([zz + E, zz - E]))
        return value(zz), (vals[:n] - vals[n:]) / (2 * h)

    t0 = time.perf_counter()
    ge = jax.block_until_ready(exact(z))
    ce = time.perf_counter() - t0
    t0 = time.perf_counter()
    gf = jax.block_until_ready(fd(z))
    cf = time.perf_counter() - t0
    te, tf = _best(lambda: exact(z)), _best(lambda: fd(z))
    err = float(jnp.max(jnp.abs(ge[1] - gf[1])) / jnp.max(jnp.abs(ge[1])))
    print(f"gradient of the objective ({n} variables): exact {1e3 * te:.1f} ms (compile "
          f"{ce:.0f} s), central differences {1e3 * tf:.1f} ms (compile {cf:.0f} s); "
          f"ratio {tf / te:.1f}x; max difference {err:.1e} of the largest component")
    print(f"the same design with finite-difference gradients: about "
          f"{tm['optimise'] * tf / te:.0f} s of optimisation (exact: {tm['optimise']:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
