"""Speed of the whole controller comparison with an uncertainty batch of parameter draws.

Times the first (compile + run) and second (run only) call of ``ctrl.compare.run_comparison``
per stage against one-by-one closed-loop runs, after checking that both agree; the
parameters come from ``--params`` (a fit export) or a stand-in with a diagonal covariance.

    python benchmarks/bench_compare.py [--cycles 3] [--samples 100] [--params FILE]
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import ctrl.compare as X
import ident
from ctrl.compare.variants import IDENTIFIED, PLATFORM
from ctrl.control.gains import design_gains
from ctrl.rig.closed_loop import n_steps_of, simulate
from ctrl.rig.sensors import SensorConfig
from ctrl.rig.true_rig import default_plant_config, default_true_params

STAND_IN_REL_STD = {"screw_coulomb": 0.01, "slider_mass": 0.01, "screw_inertia": 0.02,
                    "screw_viscous": 0.05, "slider_coulomb": 0.05, "slider_viscous": 0.05}
TARGET_S = 30.0


def stand_in(n: int, seed: int):
    """(identified Params, (n,)-stacked draws) of the stand-in (module docstring)."""
    p = default_true_params().replace(screw_stribeck=jnp.zeros(3))
    fields = list(STAND_IN_REL_STD)
    mean = np.concatenate([np.ravel(getattr(p, f)) for f in fields])
    std = np.concatenate([STAND_IN_REL_STD[f] * np.abs(np.ravel(getattr(p, f)))
                          for f in fields])
    sizes = [np.size(getattr(p, f)) for f in fields]

    def to_params(base, theta):
        parts, k = {}, 0
        for f, m in zip(fields, sizes, strict=True):
            parts[f] = theta[k:k + m].reshape(jnp.shape(getattr(base, f)))
            k += m
        return base.replace(**parts)

    draws = X.draws_from_covariance(p, mean, np.diag(std**2), to_params, n,
                                    jax.random.PRNGKey(seed + 1))
    return p, draws


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--params", default=None, help="identification export (default stand-in)")
    ap.add_argument("--no-baseline", action="store_true")
    args = ap.parse_args(argv)

    if args.params is None:
        identified, draws = stand_in(args.samples, args.seed)
        src = "stand-in (true rig, Stribeck zeroed; diagonal covariance)"
    else:
        from ctrl.compare import load_identified, parameter_draws

        identified, record = load_identified(args.params)
        draws, why = parameter_draws(record, args.samples, args.seed, params=identified)
        if draws is None:
            raise SystemExit(f"bench_compare: {why}")
        src = args.params
    plant = default_plant_config()
    profile = ident.iso14242_walking()
    sensors = SensorConfig.default()
    design, t_design = _timed(lambda: design_gains(identified, profile=profile))
    n_var = len(X.DEFAULT_VARIANTS)
    print(f"devices {jax.devices()}, load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores; parameters: {src}")
    print(f"{n_var} variants + {args.samples} draws of (b), {args.cycles} cycles + 0.2 s "
          f"warm-up each ({(n_var + args.samples) * (args.cycles * profile.period + 0.2):.0f} "
          f"s simulated); gain design {t_design:.2f} s (first call)")

    def comparison(concurrent=True):
        return X.run_comparison(identified, plant, profile, n_cycles=args.cycles,
                                seed=args.seed, design=design, sensor_cfg=sensors,
                                cov_draws=draws, concurrent=concurrent)

    r1, t1 = _timed(comparison)
    r2, t2 = _timed(comparison)
    for v in r1.variants:  # same inputs, same compiled programs: identical results
        np.testing.assert_array_equal(r1.metrics[v].rms_deg, r2.metrics[v].rms_deg)
    np.testing.assert_array_equal(r1.uncertainty.metrics.rms_deg, r2.uncertainty.metrics.rms_deg)
    for stage in r1.timing:
        print(f"  {stage:<14} first {r1.timing[stage]:6.2f} s, second {r2.timing[stage]:6.2f} s"
              f" (compile ~{r1.timing[stage] - r2.timing[stage]:.1f} s)")
    print(f"whole comparison: first call {t1:.2f} s (compile ~{t1 - t2:.1f} s), after compile "
          f"{t2:.2f} s -> {t2 / TARGET_S:.2f} of the {TARGET_S:g} s target "
          f"({'met' if t2 < TARGET_S else 'MISSED'})")
    for s in X.headline(r2)["sentences"]:
        print("  " + s)
    # baseline: the bank and the lanes one after the other (the programs are compiled)
    t_seq = min(_timed(lambda: comparison(concurrent=False))[1] for _ in range(2))
    t_con = min(t2, _timed(comparison)[1])
    r3 = comparison(concurrent=False)
    for v in r1.variants:
        np.testing.assert_array_equal(r3.metrics[v].rms_deg, r2.metrics[v].rms_deg)
    np.testing.assert_array_equal(r3.uncertainty.metrics.rms_deg, r2.uncertainty.metrics.rms_deg)
    print(f"bank and lanes one after the other {t_seq:.2f} s, at once (two threads) "
          f"{t_con:.2f} s: {t_seq / t_con:.2f}x (best of 2, results identical)")

    if not args.no_baseline:
        from ctrl.control.controllers import augmented_friction

        ctl = augmented_friction(identified, design)
        n = n_steps_of(profile, args.cycles) + 200

        def one():
            res = simulate(plant, ctl, profile, n / 1000.0, jax.random.PRNGKey(args.seed),
                           sensors)
            return jax.block_until_ready(res)

        _, tb1 = _timed(one)
        res, tb2 = _timed(one)
        e = np.asarray(res.ref.q - res.q)[200:]
        rms_b = float(np.rad2deg(np.sqrt(np.mean(np.sum(e**2, -1)))))
        ref_b = float(r2.metrics[IDENTIFIED].rms_norm_deg[PLATFORM])
        # the same closed loop unbatched: only rounding differs (see tests/control/test_compare.py)
        assert abs(rms_b / ref_b - 1) < 1e-6, (rms_b, ref_b)
        runs = n_var + args.samples
        print(f"baseline: one run of (b) unbatched {tb2:.2f} s (compile ~{tb1 - tb2:.1f} s); "
              f"{runs} runs one by one ~{runs * tb2:.1f} s -> batched comparison is "
              f"{runs * tb2 / t2:.2f}x faster")


if __name__ == "__main__":
    main()
