"""Closed-loop simulation speed of the default rig at 1 kHz control.

Prints, in one process: the compile time and the simulated seconds per wall second (x real
time) of

- one run, with the default adaptive sub-stepping and, as the baseline, with every period
  at the fine sub-step count (the integration before adaptive sub-stepping);
- a batch of seeds: ``jax.vmap`` on one device (baseline), and
  :func:`ctrl.simulate.simulate_batch`, which splits the batch across the CPU cores shown as
  devices (:mod:`ctrl.parallel`; this script shows one device per core, ``--devices``);
- one evaluation of the plant's forward dynamics (a calm period costs 4 x coarse_substeps
  such evaluations, a period near a reversal 4 x substeps), by the two methods of
  :func:`ctrl.plant.plant_accel` (the torque at four accelerations, used by one run; forward
  mode, used under vmap), in one run and per lane of a 50-lane batch.

Every timed result is checked against the others first (same runs, same arithmetic).
Run:

    python benchmarks/bench_sim.py [--cycles 5] [--batch 100] [--repeats 3] [--devices N]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5)
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3, help="timed calls, best kept")
    ap.add_argument("--devices", type=int, default=None,
                    help="CPU devices to show (default: one per core, at most 8)")
    return ap.parse_args(argv)


def main(argv=None):
    args = _args(argv)
    from experiments.host import ENV_DEVICES, configure_host_devices

    if args.devices is not None:
        os.environ[ENV_DEVICES] = str(args.devices)
    configure_host_devices()  # before JAX starts

    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    import ident
    from ctrl.plant import plant_substeps
    from ctrl.sensors import SensorConfig
    from ctrl.simulate import n_steps_of, simulate, simulate_batch
    from ctrl.true_rig import default_collector, default_plant_config

    def timed(fn, repeats=args.repeats):
        """(result, best wall time of ``repeats`` calls after the first, compile estimate)."""
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        first = time.perf_counter() - t0
        best = np.inf
        for _ in range(repeats):
            t1 = time.perf_counter()
            out = jax.block_until_ready(fn())
            best = min(best, time.perf_counter() - t1)
        return out, best, first - best

    prof = ident.iso14242_walking()
    cfg = default_plant_config()
    fixed = dataclasses.replace(cfg, coarse_substeps=0)
    ctl = default_collector(prof)
    sens = SensorConfig.default()
    chunk = n_steps_of(prof, 1)
    sim_s = args.cycles * prof.period
    print(f"devices: {jax.devices()}; {os.cpu_count()} CPUs")
    print(f"sub-steps: {cfg.substeps} near reversals, {cfg.coarse_substeps} in calm periods "
          f"(baseline: {fixed.substeps} in every period)")

    def one(c, seed=0):
        return simulate(c, ctl, prof, args.cycles, jax.random.PRNGKey(seed), sens,
                        chunk_steps=chunk)

    res, t_run, c_run = timed(lambda: one(cfg))
    base, t_base, c_base = timed(lambda: one(fixed))
    n_sub = np.asarray(jax.vmap(lambda q, qd: plant_substeps(cfg, q, qd))(res.q, res.qd))
    dq = float(np.abs(np.asarray(res.q) - np.asarray(base.q)).max())
    print(f"  adaptive vs fixed: mean {n_sub.mean():.2f} sub-steps per period, "
          f"{(n_sub > cfg.coarse_substeps).mean():.1%} of periods fine; "
          f"max |q difference| {dq:.2g} rad")
    print(f"single run, fixed   : {sim_s / t_base:7.1f}x real time (compile {c_base:.1f} s)")
    print(f"single run, adaptive: {sim_s / t_run:7.1f}x real time (compile {c_run:.1f} s), "
          f"{t_base / t_run:.2f}x the fixed")

    keys = jax.random.split(jax.random.PRNGKey(1), args.batch)
    keys = keys.at[0].set(jax.random.PRNGKey(0))

    def vmapped():
        return jax.vmap(lambda k: simulate(cfg, ctl, prof, args.cycles, k, sens,
                                           chunk_steps=chunk))(keys)

    def split():
        return simulate_batch(cfg, ctl, prof, args.cycles, keys, sens, chunk_steps=chunk)

    rv, t_v, c_v = timed(vmapped)
    rs, t_s, c_s = timed(split)
    d_lane = float(np.abs(np.asarray(rv.tau[0]) - np.asarray(res.tau)).max())
    d_split = float(np.abs(np.asarray(rv.tau) - np.asarray(rs.tau)).max())
    print(f"  lane 0 vs the single run: max |tau difference| {d_lane:.3g} N m; "
          f"split vs vmap: {d_split:.3g} N m")
    agg_v, agg_s = args.batch * sim_s / t_v, args.batch * sim_s / t_s
    print(f"batch of {args.batch}, vmap on one device : {agg_v:7.1f}x real time aggregate "
          f"(compile {c_v:.1f} s)")
    print(f"batch of {args.batch}, split over {len(jax.devices())} devices: {agg_s:7.1f}x "
          f"real time aggregate (compile {c_s:.1f} s), {t_v / t_s:.2f}x the vmap")

    # one evaluation of the plant's accelerations, inside a scan over the ISO states (as in
    # the simulation: varying inputs, one small program per step), by the two methods of
    # ctrl.plant: the torque at four accelerations (what one run uses) and forward mode
    # (what a vmapped batch uses), unbatched and over 50 lanes
    from ctrl.plant import _accel_forward, _accel_probes, _model_params

    pm = _model_params(cfg)
    n = 1000
    st = jax.vmap(prof)(jnp.arange(n) / 1000.0)
    lanes = 1e-3 * jax.random.normal(jax.random.PRNGKey(2), (50, 3))

    def scan_of(accel, batched):
        @jax.jit
        def run():
            def body(s, x):
                q, qd, qdd, load = x
                if batched:
                    a = jax.vmap(lambda dq, ss: accel(pm, q + dq + ss, qd, qdd, load))(lanes, s)
                else:
                    a = accel(pm, q + s, qd, qdd, load)
                return s + 1e-12 * a, a
            return jax.lax.scan(body, jnp.zeros((50, 3) if batched else 3), st)[1]
        return run

    per = {}
    for batched in (False, True):
        outs = {}
        for name, accel in (("probes", _accel_probes), ("forward", _accel_forward)):
            outs[name], t, _ = timed(scan_of(accel, batched))
            per[name, batched] = t / n / (50 if batched else 1) * 1e6
        d = float(np.abs(np.asarray(outs["probes"]) - np.asarray(outs["forward"])).max())
        what = "per lane, 50 lanes" if batched else "one run"
        print(f"plant accelerations, {what}: four-acceleration probes "
              f"{per['probes', batched]:.3f} us, forward mode (baseline) "
              f"{per['forward', batched]:.3f} us per evaluation, ratio "
              f"{per['forward', batched] / per['probes', batched]:.2f}x; max |qdd difference| "
              f"{d:.2g} rad/s^2")
    print(f"target 500x real time: single run {sim_s / t_run / 500:.3f} of it, the split "
          f"batch (aggregate) {agg_s / 500:.3f}")


if __name__ == "__main__":
    main()
