"""Cost of the online friction estimator: inside the closed loop, and against filterpy.

Prints, in one process:

- the closed-loop simulation of the default rig (1 kHz, default sensors) with the adaptive
  variant (``ctrl.control.adaptive.augmented_adaptive``: the tracked regressor and the
  random-walk Kalman step every sample) and, as the baseline, the same loop with the fixed
  identified feedforward (``augmented-friction``): the difference per sample is the
  estimator's cost in the loop (the regressor's 8 extra tangents and the filter step);
- the JAX filter step alone (``ident.track.kalman.kf_scan``: 8 parameters, 3 measured rows,
  gated), per sample, against filterpy's ``KalmanFilter`` predict + update on the host
  (the reference implementation), and their ratio; the two are checked to agree first.

- ``hipsim track`` over a long test (``--stream-cycles``, default 1,000 cycles in blocks of
  50, simulated once with ``experiments.studies.tracking.write_blocks`` or read from
  ``--blocks DIR``): ``ident.track.stream.track_logs`` in this process with the next block
  prepared in a worker thread (``prefetch=True``, the default) against one block after
  another (``prefetch=False``, the baseline), their tables checked identical; then the
  command itself in a fresh process (``python -m experiments.cli track``, JAX start-up,
  tracing and loading the cached programs included), its wall time, real-time factor and
  peak RSS.

Timings are the best of ``--repeats`` after a compile run; on a shared machine they move by
tens of percent between runs. Run:

    python benchmarks/bench_track.py [--cycles 3] [--repeats 3] [--stream-cycles 1000]
                                     [--blocks DIR] [--skip-loop]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np


def _best(f, repeats):
    out, best = None, float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(f())
        best = min(best, time.perf_counter() - t0)
    return out, best


def closed_loop(cycles, repeats):
    import ident
    from ctrl.compare.variants import build_variant
    from ctrl.control.gains import design_gains
    from ctrl.rig.closed_loop import n_steps_of, sim_init, sim_run
    from ctrl.rig.plant import static_params
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config

    profile = ident.iso14242_walking()
    plant = default_plant_config()
    params = static_params(plant)
    design = design_gains(params, profile=profile)
    sensors = SensorConfig.default()
    key = jax.random.PRNGKey(0)
    n = n_steps_of(profile, cycles)
    out = {}
    for v in ("augmented-friction", "augmented-adaptive"):
        c = build_variant(v, params, params, design)
        carry = sim_init(plant, c, profile, key, sensors)
        t0 = time.perf_counter()
        jax.block_until_ready(sim_run(plant, c, profile, key, sensors, carry, 0, n))
        compile_s = time.perf_counter() - t0
        res, best = _best(lambda c=c, carry=carry: sim_run(plant, c, profile, key, sensors,
                                                           carry, 0, n), repeats)
        if not np.all(np.isfinite(np.asarray(res[1].q))):
            raise SystemExit(f"{v}: the closed loop went non-finite")
        out[v] = {"us_per_sample": best / n * 1e6, "compile_s": compile_s}
    return out, n


def filter_alone(n, repeats):
    from filterpy.kalman import KalmanFilter

    from ident.track.kalman import kf_init, kf_scan

    rng = np.random.default_rng(0)
    P = 8
    H = rng.normal(size=(n, 3, P))
    z = rng.normal(size=(n, 3))
    mask = rng.random((n, 3)) > 0.1
    Q, r, P0 = np.eye(P) * 1e-6, np.full(3, 0.01), np.eye(P)
    (s, (xs, _)), best_j = _best(lambda: kf_scan(kf_init(np.zeros(P), P0), H, z, mask, Q, r),
                                 repeats + 1)
    kf = KalmanFilter(dim_x=P, dim_z=3)
    kf.x, kf.P, kf.F, kf.Q, kf.R = np.zeros((P, 1)), P0.copy(), np.eye(P), Q, np.diag(r)
    m_f = mask.astype(float)
    t0 = time.perf_counter()
    for k in range(n):
        kf.predict()
        kf.update((z[k] * m_f[k])[:, None], H=H[k] * m_f[k][:, None])
    best_f = time.perf_counter() - t0
    err = float(np.abs(np.asarray(s.x) - kf.x[:, 0]).max() / np.abs(kf.x).max())
    if err > 1e-9:
        raise SystemExit(f"JAX and filterpy disagree: relative {err:.3g}")
    return {"jax_us_per_sample": best_j / n * 1e6, "filterpy_us_per_sample": best_f / n * 1e6,
            "relative_difference": err}


def stream(cycles: int, repeats: int, blocks: Path | None):
    """``hipsim track`` over ``cycles`` cycles (see the module doc); prints its table."""
    import resource
    import shutil
    import subprocess
    import sys
    import tempfile

    from experiments.studies.tracking import _rig, write_blocks
    from ident.model.params_io import save_params
    from ident.track.stream import track_logs

    tmp = Path(tempfile.mkdtemp(prefix="bench_track_"))
    try:
        _, params, _ = _rig()
        per_block = 50
        if blocks is None:
            blocks = tmp / "blocks"
            t0 = time.perf_counter()
            write_blocks(blocks, max(1, cycles // per_block), per_block)
            print(f"simulated {cycles} cycles in {time.perf_counter() - t0:.1f} s")
        files = sorted(f for f in blocks.iterdir() if f.suffix in (".parquet", ".csv"))
        n_cycles = len(files) * per_block
        warm = tmp / "warm"
        warm.mkdir()
        for f in files[:2]:
            for g in (f, f.with_suffix(".json")):
                shutil.copy(g, warm / g.name)
        track_logs([warm], tmp / "out_warm", params, plots=False)  # compile
        best = {}
        for r in range(repeats):
            for pre in (False, True):
                out = tmp / f"out_{pre}_{r}"
                t0 = time.perf_counter()
                track_logs([blocks], out, params, prefetch=pre)
                best[pre] = min(best.get(pre, float("inf")), time.perf_counter() - t0)
        a = (tmp / "out_False_0" / "cycles.csv").read_bytes()
        b = (tmp / "out_True_0" / "cycles.csv").read_bytes()
        if a != b:
            raise SystemExit("prefetch changed the per-cycle table")
        print(f"track_logs over {n_cycles} cycles ({len(files)} blocks), in this process after "
              f"compiling, best of {repeats} (plots included):")
        for pre, label in ((False, "one block after another (baseline)"),
                           (True, "next block prepared in a thread")):
            print(f"  {label:38s} {best[pre]:6.2f} s, {n_cycles / best[pre]:6.1f}x real time")
        print(f"  ratio baseline / prefetch {best[False] / best[True]:.2f} (tables identical)")
        pfile = tmp / "params.json"
        save_params(params, pfile)
        walls = []
        for r in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "experiments.cli", "track", str(blocks),
                            "--out", str(tmp / f"cli_{r}"), "--params", str(pfile),
                            "--no-progress"], check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        print(f"hipsim track in a fresh process (start-up, tracing, cached programs, the "
              f"torque-gain replay and plots included), {repeats} runs:")
        print(f"  wall {min(walls):.2f}-{max(walls):.2f} s, {n_cycles / max(walls):.1f}-"
              f"{n_cycles / min(walls):.1f}x real time, peak RSS {peak:.0f} MB")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stream-cycles", type=int, default=1000)
    ap.add_argument("--blocks", type=Path, default=None,
                    help="block logs of 50 cycles each to stream (default: simulate them)")
    ap.add_argument("--skip-loop", action="store_true",
                    help="only the streaming part")
    args = ap.parse_args(argv)
    if not args.skip_loop:
        loop_and_filter(args)
    if args.stream_cycles > 0:
        stream(args.stream_cycles, args.repeats, args.blocks)


def loop_and_filter(args):
    loop, n = closed_loop(args.cycles, args.repeats)
    base = loop["augmented-friction"]["us_per_sample"]
    adapt = loop["augmented-adaptive"]["us_per_sample"]
    print(f"closed loop, {n} samples, best of {args.repeats}:")
    print(f"  augmented-friction (baseline, no estimator) {base:8.2f} us/sample")
    print(f"  augmented-adaptive (regressor + Kalman step) {adapt:8.2f} us/sample")
    print(f"  estimator cost in the loop: {adapt - base:.2f} us/sample (target <= 5), "
          f"ratio {adapt / base:.3f}")
    f = filter_alone(20000, args.repeats)
    print("Kalman step alone (8 parameters, 3 rows, gated), 20000 samples:")
    print(f"  JAX kf_scan {f['jax_us_per_sample']:.2f} us/sample, filterpy "
          f"{f['filterpy_us_per_sample']:.2f} us/sample, ratio filterpy / JAX "
          f"{f['filterpy_us_per_sample'] / f['jax_us_per_sample']:.1f} (agree to "
          f"{f['relative_difference']:.1e})")


if __name__ == "__main__":
    main()
