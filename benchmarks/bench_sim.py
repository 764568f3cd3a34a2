"""Closed-loop simulation speed of the default rig at 1 kHz control.

Prints, in one process: the compile time and the simulated seconds per wall second (x real
time) of

- one run, with the default adaptive sub-stepping and, as the baseline, with every period
  at the fine sub-step count (the integration before adaptive sub-stepping);
- a batch of seeds: ``jax.vmap`` on one device (baseline), and
  :func:`ctrl.rig.closed_loop.simulate_batch`, which splits the batch across the CPU cores shown as
  devices (:mod:`ctrl.rig.parallel`; this script shows one device per core, ``--devices``);
- the cost of one step split into its parts, from the two single runs: the time per
  evaluation of the plant's dynamics (a calm period costs 4 x coarse_substeps evaluations,
  a period near a reversal 4 x substeps) and the rest of the step (sensors, controller,
  logging), and what that implies for the 500x target (a difference of two timings: on a
  shared machine it moves by tens of percent from run to run);
- the floor of the issue's scheme (RK4 at a sub-step of the control period), timed directly:
  one RK4 sub-step per period and nothing else, along the run's states; and the whole run
  with one sub-step in every period, reversals included (stable there, but about a count
  off: not a configuration to log with, only the ceiling of the scheme's speed).

Then the same single run and split batch in a child process with XLA:CPU's small-loop
hoisting off (``HIPSIM_XLA_SMALL_LOOP_BYTES=0``, see ``ident.core.xla_options``), the baseline of
that option: XLA reads its options once per process, so this one baseline cannot run in
the same process. Its results are compared with this process's before the ratio is printed.

Every timed result is checked against the others first (same runs, same arithmetic).
Run:

    python benchmarks/bench_sim.py [--cycles 5] [--batch 100] [--repeats 3] [--devices N]
                                   [--no-child]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5)
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3, help="timed calls, best kept")
    ap.add_argument("--devices", type=int, default=None,
                    help="CPU devices to show (default: one per core, at most 8)")
    ap.add_argument("--no-child", action="store_true",
                    help="skip the child-process baseline with small-loop hoisting off")
    ap.add_argument("--child-out", default=None, help=argparse.SUPPRESS)  # the child's mode
    return ap.parse_args(argv)


def _timed(fn, repeats):
    """(result, best wall time of ``repeats`` calls after the first, compile estimate)."""
    import jax
    import numpy as np

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t1 = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t1)
    return out, best, first - best


def _workload(args):
    """The timed runs, shared by this process and the baseline child: the default rig and
    collector, ``one(plant_cfg)`` (seed 0) and ``split()`` (the batch of seeds, lane 0 =
    seed 0, split over the devices)."""
    import jax

    import ident
    from ctrl.rig.closed_loop import n_steps_of, simulate, simulate_batch
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_collector, default_plant_config

    prof = ident.iso14242_walking()
    cfg, ctl, sens = default_plant_config(), default_collector(prof), SensorConfig.default()
    chunk = n_steps_of(prof, 1)
    keys = jax.random.split(jax.random.PRNGKey(1), args.batch)
    keys = keys.at[0].set(jax.random.PRNGKey(0))

    def one(c):
        return simulate(c, ctl, prof, args.cycles, jax.random.PRNGKey(0), sens,
                        chunk_steps=chunk)

    def split():
        return simulate_batch(cfg, ctl, prof, args.cycles, keys, sens, chunk_steps=chunk)

    return dict(prof=prof, cfg=cfg, ctl=ctl, sens=sens, chunk=chunk, keys=keys, one=one,
                split=split)


def main(argv=None):
    args = _args(argv)
    from ident.core.runtime import ENV_DEVICES, configure_host_devices

    if args.devices is not None:
        os.environ[ENV_DEVICES] = str(args.devices)
    configure_host_devices()  # before JAX starts
    if args.child_out is not None:
        return _child(args)

    import dataclasses

    import jax
    import numpy as np

    from ctrl.rig.closed_loop import simulate
    from ctrl.rig.plant import plant_substeps
    from ident.core.xla_options import ENV_SMALL_LOOPS, SMALL_LOOP_OPTION

    def timed(fn):
        return _timed(fn, args.repeats)

    w = _workload(args)
    prof, cfg, ctl, sens, chunk, keys = (w[k] for k in ("prof", "cfg", "ctl", "sens", "chunk",
                                                        "keys"))
    one, split = w["one"], w["split"]
    fixed = dataclasses.replace(cfg, coarse_substeps=0)
    sim_s = args.cycles * prof.period
    n_steps = args.cycles * chunk
    print(f"devices: {jax.devices()}; {os.cpu_count()} CPUs")
    print(f"sub-steps: {cfg.substeps} near reversals, {cfg.coarse_substeps} in calm periods "
          f"(baseline: {fixed.substeps} in every period)")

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

    def vmapped():
        return jax.vmap(lambda k: simulate(cfg, ctl, prof, args.cycles, k, sens,
                                           chunk_steps=chunk))(keys)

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

    # per step: a + e * (evaluations per period), from the fixed and the adaptive run
    ev_a, ev_f = 4 * float(n_sub.mean()), 4.0 * fixed.substeps
    e = (t_base - t_run) / n_steps / (ev_f - ev_a)
    a = t_run / n_steps - e * ev_a
    print(f"per step: {e * 1e6:.2f} us per dynamics evaluation x {ev_a:.1f} evaluations "
          f"(adaptive; {ev_f:.0f} fixed) + {a * 1e6:.2f} us for the rest; 500x real time "
          f"allows {1e6 / 500 / 1000:.1f} us per 1 ms step, and one RK4 sub-step per period "
          f"alone costs {4 * e * 1e6:.1f} us")
    # the floor of any run under the scheme, timed directly rather than inferred:
    # one RK4 sub-step per period (the fewest the scheme allows) and nothing else, along the
    # run's own states, each period's start depending on the previous result (as in a run)
    dt = 1.0 / 1000.0  # the workload's control period [s]
    t_sub = _substep_floor(cfg, res, dt, args.repeats)
    floor_cfg = dataclasses.replace(cfg, substeps=1, coarse_substeps=0)
    r1, t_one, c_one = timed(lambda: one(floor_cfg))
    dq1 = float(np.abs(np.asarray(r1.q) - np.asarray(base.q)).max())
    print(f"floor: one RK4 sub-step per period alone (no sensors, controller or logging), "
          f"timed along the run's states: {t_sub * 1e6:.2f} us per step, at most "
          f"{dt / t_sub:.0f}x real time for any run integrated this way")
    print(f"floor: the whole run with one sub-step in every period, reversals included "
          f"(max |q difference| from the fixed run {dq1:.2g} rad, "
          f"{dq1 / (2 * np.pi / float(sens.encoder_counts)):.2f} encoder counts): "
          f"{sim_s / t_one:7.1f}x real time "
          f"(compile {c_one:.1f} s), {t_one / n_steps * 1e6:.2f} us per step, "
          f"{t_run / t_one:.2f}x the adaptive run")
    print(f"target 500x real time: single run {sim_s / t_run / 500:.3f} of it, the split "
          f"batch (aggregate) {agg_s / 500:.3f}")
    if args.no_child:
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "child.npz")
        # this process's XLA_FLAGS holds the option (ident set it): drop it, and set 0
        env = dict(os.environ, **{ENV_SMALL_LOOPS: "0"})
        flags = [f for f in env.get("XLA_FLAGS", "").split() if SMALL_LOOP_OPTION not in f]
        env["XLA_FLAGS"] = " ".join(flags)
        cmd = [sys.executable, os.path.abspath(__file__), "--cycles", str(args.cycles),
               "--batch", str(args.batch), "--repeats", str(args.repeats), "--child-out", out]
        if args.devices is not None:
            cmd += ["--devices", str(args.devices)]
        subprocess.run(cmd, env=env, check=True)
        got = np.load(out)
        info = json.loads(str(got["info"]))
        d1 = float(np.abs(got["tau_run"] - np.asarray(res.tau)).max())
        d2 = float(np.abs(got["tau_split"] - np.asarray(rs.tau)).max())
    print(f"baseline, small-loop hoisting off (child process; max |tau difference| from this "
          f"process: one run {d1:.2g} N m, batch {d2:.2g} N m):")
    print(f"  single run, adaptive: {sim_s / info['t_run']:7.1f}x real time (compile "
          f"{info['c_run']:.1f} s); hoisting on: {info['t_run'] / t_run:.2f}x this speed")
    print(f"  batch split over {len(jax.devices())} devices: "
          f"{args.batch * sim_s / info['t_split']:7.1f}x real time aggregate (compile "
          f"{info['c_split']:.1f} s); hoisting on: {info['t_split'] / t_s:.2f}x this speed")


def _substep_floor(cfg, res, dt, repeats):
    """Wall time per period [s] of ``plant_integrate`` with one RK4 sub-step, in a scan over
    the periods of ``res`` (logged q, qd, z, applied tau and load). Each period starts from
    its logged state nudged by 1e-200 times the previous period's result, a dependency
    that leaves the values unchanged (the nudge rounds away against the angles)
    but stops XLA from overlapping periods, as the state chain of a real run does."""
    import jax
    import jax.numpy as jnp
    from jax import lax

    from ctrl.rig.plant import plant_integrate

    @jax.jit
    def run(q, qd, z, tau, load):
        def body(prev, x):
            q0, qd0, z0, u, f = x
            q1, qd1, z1, _ = plant_integrate(cfg, q0 + 1e-200 * prev, qd0, z0, u, f, dt, 1)
            return q1 - q0, None

        last, _ = lax.scan(body, jnp.zeros(3), (q, qd, z, tau, load))
        return last

    args = (res.q, res.qd, res.z, res.tau, res.load)
    _, best, _ = _timed(lambda: run(*args), repeats)
    return best / res.q.shape[0]


def _child(args):
    """The baseline process: the single run and the split batch, written to ``--child-out``."""
    import numpy as np

    w = _workload(args)
    info, taus = {}, {}
    for name, fn in (("run", lambda: w["one"](w["cfg"])), ("split", w["split"])):
        r, info[f"t_{name}"], info[f"c_{name}"] = _timed(fn, args.repeats)
        taus[f"tau_{name}"] = np.asarray(r.tau)
    np.savez(args.child_out, info=json.dumps(info), **taus)


if __name__ == "__main__":
    main()
