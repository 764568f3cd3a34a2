"""Identification accuracy on the simulated rig's logs: Monte Carlo over run seeds.

    python -m experiments.studies.rig_identification --out DIR [--seeds 20] [--cycles 20]
        [--force]

Per seed the simulated rig is driven, logged and identified as ``hipsim identify`` does by
default (``ident.identify_log``); writes ``results.csv``, ``results.md`` and ``config.json``
into DIR (``docs/identification.md``, "experiments.studies.rig_identification").
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

SCHEMA = "hipsim.study_rig_identification/1"

__all__ = ["run_seed", "summarise", "main"]

_COLS = ["name", "unit", "truth", "bias_pct", "spread_pct", "spread_corrected_pct",
         "std_noise_pct", "efficiency", "coverage_stated", "coverage_noise_only"]


def run_seed(seed: int, cycles: int, prep=None) -> dict:
    """Simulate, log and identify one seed; the per-parameter records and the gains.

    Args:
        seed: run seed (sensor noise, gain errors, hydraulic noise).
        cycles: logged ISO cycles (after one warm-up).
        prep: :class:`ident.workflow.prepare.PrepConfig` of both fits (default: the
            ``hipsim identify`` defaults).

    Returns:
        Plain dict: ``seed``, ``rows`` (per base parameter), ``gain_z``, ``common_factor``,
        ``cutoff_hz``, ``heldout_nrms``.
    """
    import dataclasses

    import jax

    import ident
    from ctrl.rig.closed_loop import n_steps_of, run_sensor_errors, simulate, to_runlog
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_collector, default_plant_config

    profile = ident.iso14242_walking()
    plant = default_plant_config()
    sensors = SensorConfig.default()
    ctl = default_collector(profile)
    key = jax.random.PRNGKey(seed)
    sim = jax.device_get(simulate(plant, ctl, profile, cycles + 1, key, sensors,
                                  chunk_steps=n_steps_of(profile, 1)))
    log = to_runlog(sim, profile, seed=seed, plant_cfg=plant, sensor_cfg=sensors,
                    controller_name=ctl.name, skip_cycles=1)
    prep = ident.PrepConfig() if prep is None else prep
    stated = ident.identify_log(log, prep=prep)
    noise = ident.identify_log(log, prep=dataclasses.replace(
        prep, cutoff_hz=stated.config["cutoff_hz"], torque_calibration_std=0.0))
    g = np.asarray(run_sensor_errors(sensors, key).torque_gain)
    k = 1.0 / np.mean(1.0 / (1.0 + g))
    s = 1.0 / (1.0 + g)
    gains_truth = s / s.mean()  # the mean-one torque scales the seed drew
    rows = []
    for a, b in zip(stated.truth["wls"], noise.truth["wls"], strict=True):
        assert a.name == b.name
        rows.append({"name": a.name, "unit": a.unit, "truth": a.truth, "estimate": a.estimate,
                     "corrected": a.estimate / k, "std_stated": a.std, "std_noise": b.std,
                     "inside_stated": a.inside_ci95, "inside_noise": b.inside_ci95})
    gz = (stated.gains.scale - gains_truth) / stated.gains.std
    return {"seed": seed, "rows": rows, "gain_z": gz.tolist(), "common_factor": float(k),
            "cutoff_hz": float(stated.config["cutoff_hz"]),
            "heldout_nrms": float(stated.validation["wls"][0].nrms_total)}


def summarise(results: list[dict]) -> list[dict]:
    """Per base parameter statistics over the seeds (``docs/identification.md``)."""
    out = []
    for j, first in enumerate(results[0]["rows"]):
        rs = [r["rows"][j] for r in results]
        truth = first["truth"]
        err = np.array([100 * (r["estimate"] - truth) / abs(truth) for r in rs])
        cor = np.array([100 * (r["corrected"] - truth) / abs(truth) for r in rs])
        sn = float(np.mean([100 * r["std_noise"] / abs(truth) for r in rs]))
        out.append({
            "name": first["name"], "unit": first["unit"], "truth": truth,
            "bias_pct": float(err.mean()), "spread_pct": float(err.std(ddof=1)),
            "spread_corrected_pct": float(cor.std(ddof=1)), "std_noise_pct": sn,
            "efficiency": float(cor.std(ddof=1) / sn) if sn > 0 else math.nan,
            "coverage_stated": float(np.mean([r["inside_stated"] for r in rs])),
            "coverage_noise_only": float(np.mean([r["inside_noise"] for r in rs]))})
    return out


def _md(rows: list[dict]) -> str:
    lines = ["| quantity | truth | bias % | spread % | spread, common factor removed % | "
             "noise std % | efficiency | coverage (stated) | coverage (noise only) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['truth']:.6g} {r['unit']} | {r['bias_pct']:+.3f} | "
                     f"{r['spread_pct']:.3f} | {r['spread_corrected_pct']:.3f} | "
                     f"{r['std_noise_pct']:.3f} | {r['efficiency']:.2f} | "
                     f"{r['coverage_stated']:.2f} | {r['coverage_noise_only']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from experiments.cli.rundir import build_run_dir, check_run_dir

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 3 or args.cycles < 4:
        raise SystemExit("--seeds >= 3 and --cycles >= 4 expected")
    check_run_dir(args.out, args.force, "config.json", SCHEMA, "study_rig_identification")
    t0 = time.perf_counter()
    results = []
    for s in range(args.seeds):
        results.append(run_seed(s, args.cycles))
        print(f"seed {s}: cutoff {results[-1]['cutoff_hz']:g} Hz, held-out NRMS "
              f"{100 * results[-1]['heldout_nrms']:.2f} %, gain z "
              f"{np.round(results[-1]['gain_z'], 2).tolist()}  "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    rows = summarise(results)
    gz = np.array([r["gain_z"] for r in results])
    gains = {"gain_z_rms": float(np.sqrt(np.mean(gz**2))),
             "gain_inside_1.96": float(np.mean(np.abs(gz) < 1.96)),
             "cutoffs_hz": sorted({r["cutoff_hz"] for r in results}),
             "heldout_nrms_mean": float(np.mean([r["heldout_nrms"] for r in results])),
             "heldout_nrms_max": float(np.max([r["heldout_nrms"] for r in results]))}
    md = ["# Identification accuracy on the simulated rig (Monte Carlo over run seeds)", "",
          f"{args.seeds} seeds, {args.cycles} ISO cycles each (2 held out), `hipsim identify` "
          "defaults. Errors in % of the truth; efficiency = spread with the common torque "
          "factor removed / mean noise-only std.", "", _md(rows), "",
          "Relative torque gains and validation:", "", "```", json.dumps(gains, indent=2),
          "```", ""]

    def fill(tmp: Path) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=_COLS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in _COLS})
        (tmp / "results.csv").write_text(buf.getvalue(), encoding="utf-8")
        (tmp / "results.md").write_text("\n".join(md), encoding="utf-8")
        cfg = {"schema": SCHEMA, "seeds": args.seeds, "cycles": args.cycles,
               "elapsed_s": time.perf_counter() - t0, "gains": gains,
               "per_seed": [{k: v for k, v in r.items() if k != "rows"} for r in results],
               "command": "python -m experiments.studies.rig_identification "
                          + " ".join(sys.argv[1:] if argv is None else argv)}
        (tmp / "config.json").write_text(json.dumps(cfg, indent=2) + "\n", encoding="utf-8")

    build_run_dir(args.out, fill,
                  lambda: check_run_dir(args.out, args.force, "config.json", SCHEMA,
                                        "study_rig_identification"))
    print("\n".join(md))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
