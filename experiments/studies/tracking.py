"""Friction tracking on the drifting rig: the must-reach numbers of docs/tracking.md.

    python -m experiments.studies.tracking --out DIR [--step-cycles 12] [--step-seeds 7]
        [--wander-cycles 1000] [--warmup-cycles 600] [--only step|wander|warmup] [--force]

Four experiments, each on the simulated true rig (``ctrl.rig.true_rig``, default sensors,
seed 0; the offline fit = the rig's true static parameters, so that only what the tracker
does is measured):

1. **step**: mu_h steps by +30 % in the middle of the run; the Kalman estimate of mu_h
   (``ident.track``; the torques divided by the collection PD's replayed gains, as ``hipsim
   track`` does, and also as logged and with ideal torque sensors) after 1, 2, 3 cycles:
   its error against the truth, its 2-sigma band, and the Cramer-Rao bound of the samples
   since the step (at the sensor's torque noise);
2. **wander**: no drift, in blocks of 50 cycles through ``hipsim track`` (wall time, peak
   RSS); the range of the filter's mu_h and c_F from cycle 100 on;
3. **per cycle**: the per-cycle mu_h and c_F std against the one-cycle Cramer-Rao bound,
   and their scatter over the cycles of the no-drift run;
4. **warm-up**: ``hipsim compare``'s comparison on the rig whose screw Coulomb and viscous
   torques fall by 30 % (time constant a quarter of the run): the RMS tracking error of the
   adaptive variant, the fixed identified model and the drifting oracle.

Results go to ``DIR/results.json`` and ``DIR/results.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import jax
import numpy as np

__all__ = ["simulate_blocks", "write_blocks", "step_experiment", "step_seeds_experiment",
           "wander_experiment", "warmup_experiment", "main"]


def simulate_blocks(plant_cfg, sensor_cfg, profile, n_blocks: int, cycles_per_block: int,
                    seed: int, *, collector=None, control_rate_hz: float = 1000.0,
                    progress: Callable[[int, int], None] | None = None,
                    notes: str = "block of a simulated wear test") -> Iterator:
    """A long closed-loop test cut into block logs, simulated block by block (constant memory).

    One continuous run of the data-collection PD (no warm-up dropped: the test starts at
    t = 0 on the reference), seed ``seed``; block b holds cycles [b n, (b + 1) n) with
    n = ``cycles_per_block``. Each log's time restarts at 0 s (as a rig writes one file per
    block) and its sidecar records ``extra.block = {"index": b, "start_s": test time of its
    first sample, "n_blocks", "cycles_per_block"}`` beside the plant (with its drift).

    Yields:
        :class:`ident.logs.runlog.RunLog` per block, in order.

    Raises:
        ValueError: bad counts, or a run that went non-finite (naming the block).
    """
    from ctrl.rig.closed_loop import n_steps_of, sim_init, sim_run, to_runlog
    from ctrl.rig.collect import collect_pd_info
    from ctrl.rig.true_rig import default_collector

    for name, v in (("n_blocks", n_blocks), ("cycles_per_block", cycles_per_block)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise ValueError(f"simulate_blocks: {name}: expected an integer >= 1, got {v!r}")
    collector = default_collector(profile) if collector is None else collector
    key = jax.random.PRNGKey(seed)
    per_cycle = n_steps_of(profile, 1, control_rate_hz)
    carry = sim_init(plant_cfg, collector, profile, key, sensor_cfg, control_rate_hz)
    try:
        info = collect_pd_info(collector)
    except TypeError:
        info = None
    for b in range(int(n_blocks)):
        parts = []
        for c in range(int(cycles_per_block)):
            k0 = (b * cycles_per_block + c) * per_cycle
            carry, res = sim_run(plant_cfg, collector, profile, key, sensor_cfg, carry, k0,
                                 per_cycle, control_rate_hz)
            parts.append(jax.device_get(res))
        sim = jax.tree.map(lambda *xs: np.concatenate(xs, axis=0), *parts)
        if not np.all(np.isfinite(sim.q)):
            raise ValueError(f"simulate_blocks: block {b}: the closed loop went non-finite")
        start = b * cycles_per_block * per_cycle / control_rate_hz
        yield to_runlog(sim, profile, seed=int(seed), plant_cfg=plant_cfg,
                        sensor_cfg=sensor_cfg, controller_name=collector.name,
                        controller_info=info, control_rate_hz=control_rate_hz, notes=notes,
                        extra={"block": {"index": b, "start_s": start, "n_blocks": int(n_blocks),
                                         "cycles_per_block": int(cycles_per_block)}})
        if progress is not None:
            progress(b + 1, int(n_blocks))


WARMUP_VARIANTS = ("augmented-friction", "augmented-adaptive", "augmented-drift-oracle")
"""The warm-up comparison: the fixed identified model, the adaptive one, the drifting oracle."""


def warmup_experiment(cycles: int, *, size: float = -0.3, seed: int = 0, identified=None,
                      progress=None) -> dict:
    """The comparison on a rig whose screw Coulomb and viscous torques fall by ``size``
    over ``cycles`` cycles (:func:`ctrl.rig.drift.drift_preset` ``"warmup"``: time constant a
    quarter of the run), default sensors; ``identified`` defaults to the rig's true static
    parameters at t = 0 (the identification before the test, without its error).

    Returns:
        {"cycles", "size", "rms_deg": {variant: RMS error norm of platform m2 [deg]},
        "ratio_adaptive_over_oracle", "ratio_fixed_over_oracle", "rms_last_quarter_deg",
        "seconds"}.
    """
    from ctrl.compare.comparison import run_comparison
    from ctrl.compare.variants import PLATFORM
    from ctrl.rig.drift import drift_preset
    from ctrl.rig.plant import static_params
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config
    from ident.model.profiles import iso14242_walking

    profile = iso14242_walking()
    plant = default_plant_config()
    plant = plant.replace(drift=drift_preset("warmup", cycles * profile.period, size))
    identified = static_params(default_plant_config()) if identified is None else identified
    t0 = time.perf_counter()
    res = run_comparison(identified, plant, profile, n_cycles=cycles, seed=seed,
                         sensor_cfg=SensorConfig.default(), variants=WARMUP_VARIANTS,
                         progress=progress)
    rms = {v: float(res.metrics[v].rms_norm_deg[PLATFORM]) for v in WARMUP_VARIANTS}
    last = {}
    for v in WARMUP_VARIANTS:
        s = res.sims[v]
        t = np.asarray(s.t)
        keep = t >= res.t_start + 0.75 * (res.t_end - res.t_start)
        e = np.asarray(s.ref.q) - np.asarray(s.q)[:, PLATFORM] if np.ndim(s.q) == 3 else \
            np.asarray(s.ref.q) - np.asarray(s.q)
        last[v] = float(np.degrees(np.sqrt(np.mean(np.sum(e[keep] ** 2, axis=-1)))))
    oracle = rms["augmented-drift-oracle"]
    return {"cycles": int(cycles), "size": float(size), "rms_deg": rms,
            "ratio_adaptive_over_oracle": rms["augmented-adaptive"] / oracle,
            "ratio_fixed_over_oracle": rms["augmented-friction"] / oracle,
            "rms_last_quarter_deg": last, "seconds": time.perf_counter() - t0}


def _rig(drift=None, sensors=None):
    from ctrl.rig.plant import static_params
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config

    plant = default_plant_config()
    return (plant.replace(drift=drift) if drift is not None else plant,
            static_params(plant), SensorConfig.default() if sensors is None else sensors)


def write_blocks(folder, n_blocks: int, cycles_per_block: int, *, drift=None, seed: int = 0,
                 fmt: str = "parquet", progress=None) -> list[Path]:
    """Simulate a test (:func:`simulate_blocks`, default sensors) into ``folder`` as
    ``block000.<fmt>`` ...; returns the table paths."""
    import ident
    from ident.logs.runlog import write_log

    plant, _, sensors = _rig(drift)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for b, log in enumerate(simulate_blocks(plant, sensors, ident.iso14242_walking(), n_blocks,
                                            cycles_per_block, seed, progress=progress)):
        paths.append(write_log(log, folder / f"block{b:03d}.{fmt}", overwrite=True))
    return paths


def _crb_since(params, log, k_from, k_to, sensor_std):
    """Cramer-Rao bound of mu_h [1] from the gated samples k_from <= k < k_to of a one-block
    test (c_0 held, as the tracker; the 7 other coordinates unknown), at the torque noise."""
    from ident.track.data import track_data_from_log

    d = track_data_from_log(log, params)
    sel = (d.k >= k_from) & (d.k < k_to)
    H = np.delete(d.H[sel], 1, axis=2)
    w = d.mask[sel].astype(float)
    A = np.einsum("nmp,nm,nmq->pq", H, w, H) / sensor_std**2
    return math.sqrt(np.linalg.inv(A)[0, 0]) / float(params.hip_radius)


def step_experiment(cycles: int = 12, step_time: float = 6.45, size: float = 0.3,
                    seed: int = 0, sensors=None, gains: str = "replay") -> dict:
    """mu_h steps by ``size`` at ``step_time`` [s] (mid-cycle): the filter after 1, 2, 3
    cycles, against the truth and the bound of the samples since the step. ``gains``:
    ``"replay"`` divides the torques by the collection PD's replayed gains (what ``hipsim
    track`` does by default), ``"none"`` takes them as logged."""
    import ident
    from ctrl.rig.drift import DriftConfig
    from ident.track.tracker import Tracker, TrackerConfig

    if gains not in ("replay", "none"):
        raise ValueError(f"gains: expected 'replay' or 'none', got {gains!r}")
    plant, params, sensors = _rig(DriftConfig(mu_step=size, mu_step_time=step_time), sensors)
    t0 = time.perf_counter()
    (log,) = simulate_blocks(plant, sensors, ident.iso14242_walking(), 1, cycles, seed)
    from ctrl.sysid.output_error import replayed_torque_gain
    from ident.track.data import track_data_from_log

    g = replayed_torque_gain(log, params) if gains == "replay" else None
    trk = Tracker(params, TrackerConfig())
    rows = trk.process(track_data_from_log(log, params, torque_gain=g))
    mu0 = float(params.hip_mu)
    k_step = int(round(step_time * 1000))
    c_step = k_step // 1000
    before = [r for r in rows if r["cycle"] < c_step]
    bias = np.mean([r["kf_mu_h"] for r in before[-3:]]) / mu0  # the pre-step estimate / truth
    after = []
    for n in (1, 2, 3):
        r = next(r for r in rows if r["cycle"] == c_step + n)
        crb = _crb_since(params, log, k_step, (c_step + n + 1) * 1000,
                         TrackerConfig().sensor_noise_std)
        truth = mu0 * (1 + size)
        after.append({"cycles_after": n, "kf_mu_h": r["kf_mu_h"], "truth": truth,
                      "error": r["kf_mu_h"] - truth, "band_2sigma": 2 * r["kf_mu_h_std"],
                      "inside": bool(abs(r["kf_mu_h"] - truth) <= 2 * r["kf_mu_h_std"]),
                      "error_vs_biased_truth": r["kf_mu_h"] - truth * bias,
                      "inside_vs_biased_truth": bool(abs(r["kf_mu_h"] - truth * bias)
                                                     <= 2 * r["kf_mu_h_std"]),
                      "crb_since_step": crb, "band_over_crb": r["kf_mu_h_std"] / crb})
    alarms = [r["cycle"] for r in rows if r["alarm"]]
    return {"cycles": cycles, "step_time_s": step_time, "size": size, "alarm_cycles": alarms,
            "torque_gain": None if g is None else g.tolist(),
            "pre_step_ratio": float(bias), "after": after, "seconds": time.perf_counter() - t0}


def step_seeds_experiment(seeds: int = 7, cycles: int = 12) -> dict:
    """:func:`step_experiment` (replayed gains) over run seeds 0 .. seeds - 1: how often the
    error after 1, 2, 3 cycles is inside the stated 2-sigma band, the largest |error| / band
    and the mean error (a bias common to the seeds shows there)."""
    per = [step_experiment(cycles, seed=s) for s in range(int(seeds))]
    after = [a for r in per for a in r["after"]]
    rel = [a["error"] / a["truth"] for a in after]
    return {"seeds": int(seeds), "cycles": int(cycles),
            "inside": int(sum(a["inside"] for a in after)), "checks": len(after),
            "max_abs_error_over_band": max(abs(a["error"]) / a["band_2sigma"] for a in after),
            "mean_rel_error": float(np.mean(rel)), "rel_error_std": float(np.std(rel)),
            "alarm_in_step_cycle": sum(r["alarm_cycles"][:1] == [int(r["step_time_s"])]
                                       for r in per),
            "band_over_crb": [min(a["band_over_crb"] for a in after),
                              max(a["band_over_crb"] for a in after)]}


def wander_experiment(out: Path, cycles: int = 1000, cycles_per_block: int = 50,
                      seed: int = 0, skip: int = 100) -> dict:
    """No drift: ``cycles`` cycles in blocks, through ``hipsim track`` in a subprocess (wall
    time, peak RSS), then the filter's wander and the per-cycle std against the bound."""
    import resource
    import subprocess

    from ident.model.params_io import save_params
    from ident.track.stream import read_cycles

    _, params, _ = _rig()
    blocks = out / "blocks"
    t0 = time.perf_counter()
    n_blocks = cycles // cycles_per_block
    write_blocks(blocks, n_blocks, cycles_per_block, seed=seed)
    sim_s = time.perf_counter() - t0
    pfile = out / "offline_params.json"
    save_params(params, pfile, overwrite=True)
    res = {}
    for label, n in (("short", max(1, n_blocks // 5)), ("full", n_blocks)):
        sub = out / f"blocks_{label}"
        sub.mkdir(exist_ok=True)
        for f in sorted(blocks.iterdir())[:2 * n]:
            dst = sub / f.name
            if not dst.exists():
                os.link(f, dst)
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t1 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "experiments.cli", "track", str(sub), "--out",
                        str(out / f"track_{label}"), "--params", str(pfile), "--force",
                        "--no-progress"], check=True)
        wall = time.perf_counter() - t1
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        res[label] = {"cycles": n * cycles_per_block, "wall_s": wall,
                      "real_time_factor": n * cycles_per_block / wall,
                      "peak_rss_mb": max(peak, before) / 1024.0}
    t = read_cycles(out / "track_full" / "cycles.csv")
    keep = t["cycle"] >= skip
    mu0 = float(params.hip_mu)
    kf = t["kf_mu_h"][keep]
    cf = t["kf_c_F"][keep]
    good = t["complete"] & (t["n_rows"] > 2000)
    ratio_mu = t["mu_h_std"][good] / t["mu_h_crb"][good]
    ratio_cf = t["c_F_std"][good] / t["c_F_crb"][good]
    scatter_mu = np.std(t["mu_h"][good]) / np.mean(t["mu_h_crb"][good])
    scatter_cf = np.std(t["c_F"][good]) / np.mean(t["c_F_crb"][good])
    return {"simulated_s": sim_s, "track": res,
            "wander": {"from_cycle": skip, "mu_h_range_rel": float((kf.max() - kf.min()) / mu0),
                       "c_F_range_rel": float((cf.max() - cf.min()) / np.mean(cf)),
                       "mu_h_final_rel_error": float(kf[-1] / mu0 - 1),
                       "alarms": int(t["alarm"].sum())},
            "per_cycle": {"n_cycles": int(good.sum()),
                          "mu_h_crb_rel": float(np.mean(t["mu_h_crb"][good]) / mu0),
                          "c_F_crb_rel": float(np.mean(t["c_F_crb"][good] / t["c_F"][good])),
                          "mu_h_std_over_crb": [float(ratio_mu.mean()), float(ratio_mu.max())],
                          "c_F_std_over_crb": [float(ratio_cf.mean()), float(ratio_cf.max())],
                          "mu_h_scatter_over_crb": float(scatter_mu),
                          "c_F_scatter_over_crb": float(scatter_cf)}}


def _md(results: dict) -> str:
    return "# Friction tracking study\n\n```json\n" + json.dumps(results, indent=2) + "\n```\n"


def main(argv=None) -> int:
    from ident.core.atomic import atomic_write_text

    ap = argparse.ArgumentParser(prog="python -m experiments.studies.tracking")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--step-cycles", type=int, default=12)
    ap.add_argument("--step-seeds", type=int, default=7)
    ap.add_argument("--wander-cycles", type=int, default=1000)
    ap.add_argument("--warmup-cycles", type=int, default=600)
    ap.add_argument("--only", choices=("step", "wander", "warmup"), action="append")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    if args.out.exists() and not args.force and (args.out / "results.json").exists():
        raise SystemExit(f"{args.out}: has results; pass --force")
    args.out.mkdir(parents=True, exist_ok=True)
    only = set(args.only or ("step", "wander", "warmup"))
    path = args.out / "results.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    if "step" in only:
        from ctrl.rig.sensors import SensorConfig

        results["step"] = step_experiment(args.step_cycles)
        print(json.dumps(results["step"], indent=1), flush=True)
        # the torques as logged: the torque sensors' 1 % gain errors bias every estimate
        results["step_gains_as_logged"] = step_experiment(args.step_cycles, gains="none")
        print(json.dumps(results["step_gains_as_logged"], indent=1), flush=True)
        # without the torque sensors' 1 % gain errors (the pre-step bias)
        results["step_no_gain_error"] = step_experiment(
            args.step_cycles, sensors=SensorConfig.default().replace(torque_gain_error=0.0))
        print(json.dumps(results["step_no_gain_error"], indent=1), flush=True)
        results["step_seeds"] = step_seeds_experiment(args.step_seeds, args.step_cycles)
        print(json.dumps(results["step_seeds"], indent=1), flush=True)
    if "wander" in only:
        results["wander"] = wander_experiment(args.out, args.wander_cycles)
        print(json.dumps(results["wander"], indent=1), flush=True)
    if "warmup" in only:
        results["warmup"] = warmup_experiment(args.warmup_cycles)
        print(json.dumps(results["warmup"], indent=1), flush=True)
    atomic_write_text(path, json.dumps(results, indent=2) + "\n", overwrite=True)
    atomic_write_text(args.out / "results.md", _md(results), overwrite=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
