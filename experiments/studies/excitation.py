"""Optimal excitation, verified end to end: design, check, simulate, identify over run seeds.

    python -m experiments.studies.excitation --out DIR [--harmonics 5] [--period 2]
        [--cycles 20] [--starts 20] [--seeds 20] [--criterion d|e|a] [--resume | --force]

1. Designs a trajectory (``hipsim design-excitation`` with these options; at least 20 random
   starts), each start checked on a grid ten times denser than the optimised one, and writes
   the design files into ``DIR/design/``.
2. Loads the written ``profile.csv`` back (the path ``hipsim generate --profile`` takes) and,
   per run seed, simulates ``cycles + 2`` cycles on the calibrated true rig at the default
   sensor noise (the 2 held-out cycles of ``identify_log`` leave ``cycles`` fitted, the
   number the design predicts for), identifies it with the ``hipsim identify`` defaults from
   the noise alone (``torque_calibration_std = 0``) and divides out the seed's common torque
   calibration factor (which no trajectory can reveal; ``experiments.studies.rig_identification``).
3. Compares, per base parameter, the spread of the estimates over the seeds with the design's
   predicted Cramer-Rao std (must be within 1.5x) and reports beside the ISO 14242-1 walking
   cycle's prediction.

Each seed's result is written to ``DIR/seeds/seed_NNN.json`` as it completes, so an
interrupted study continues with ``--resume``; ``DIR/results.json`` and ``DIR/results.md``
hold the summary (docs/excitation.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

SCHEMA = "hipsim.study_excitation/1"
RATIO_TARGET = 1.5
COND_TARGET = 30.0
REL_STD_TARGET = 0.005

__all__ = ["main", "run_seed", "summarise", "add_design_options"]


def run_seed(profile, seed: int, cycles: int) -> dict:
    """Simulate ``cycles + 2`` cycles of ``profile`` with run seed ``seed`` and identify.

    Returns:
        Plain dict: ``seed``, ``common_factor``, ``cutoff_hz``, ``heldout_nrms`` and
        ``rows`` (name, truth, estimate, corrected estimate, the fit's noise std).
    """
    import dataclasses

    import jax

    import ident
    from ctrl.rig.closed_loop import run_sensor_errors
    from ctrl.rig.generate import generate_log
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config

    plant = default_plant_config()
    sensors = SensorConfig.default()
    log = generate_log(plant, sensors, profile, cycles + 2, seed)
    prep = dataclasses.replace(ident.PrepConfig(), torque_calibration_std=0.0)
    run = ident.identify_log(log, prep=prep)
    g = np.asarray(run_sensor_errors(sensors, jax.random.PRNGKey(seed)).torque_gain)
    k = float(1.0 / np.mean(1.0 / (1.0 + g)))
    rows = [{"name": r.name, "unit": r.unit, "truth": r.truth, "estimate": r.estimate,
             "corrected": r.estimate / k, "std_noise": r.std} for r in run.truth["wls"]]
    return {"seed": int(seed), "common_factor": k, "cutoff_hz": float(run.config["cutoff_hz"]),
            "heldout_nrms": float(run.validation["wls"][0].nrms_total),
            "n_fit_samples": int(run.config["n_fit_samples"]), "rows": rows}


def summarise(results: list[dict], prediction: dict, iso: dict) -> list[dict]:
    """Per base parameter: bias, spread (common factor removed), predicted std, ratio."""
    pred = dict(zip(prediction["names"], prediction["std"], strict=True))
    iso_rel = dict(zip(iso["names"], iso["rel_std"], strict=True))
    out = []
    for j, first in enumerate(results[0]["rows"]):
        rs = [r["rows"][j] for r in results]
        if any(r["name"] != first["name"] for r in rs):
            raise ValueError(f"seed results disagree on base parameter {j}")
        truth = first["truth"]
        cor = np.array([r["corrected"] for r in rs])
        spread = float(cor.std(ddof=1))
        p = pred.get(first["name"], math.nan)
        out.append({
            "name": first["name"], "unit": first["unit"], "truth": truth,
            "bias_pct": float(100 * (cor.mean() - truth) / abs(truth)),
            "spread": spread, "spread_pct": 100 * spread / abs(truth),
            "predicted_std": p, "predicted_rel_std_pct": 100 * p / abs(truth),
            "fit_noise_std_pct": float(np.mean([100 * r["std_noise"] / abs(truth) for r in rs])),
            "ratio": spread / p if p > 0 else math.nan,
            "iso_rel_std_pct": 100 * iso_rel.get(first["name"], math.nan)})
    return out


def _md(summary, design, iso, n_seeds, cycles, elapsed) -> str:
    pr = design["prediction"]
    worst_i = int(np.argmax(pr["rel_std"]))
    iso_worst = int(np.argmax(iso["rel_std"]))
    ratios = [r["ratio"] for r in summary]
    n_feas, n_starts = design["n_feasible"], len(design["starts"])
    ok = {
        "condition number <= 30": pr["condition_number"] <= COND_TARGET,
        "worst relative std <= 0.5 %": max(pr["rel_std"]) <= REL_STD_TARGET,
        f"every one of >= 20 starts feasible on the {design['config']['check_factor']}x grid":
            n_feas == n_starts and n_starts >= 20,
        "spread within 1.5x of the predicted std (every parameter, >= 20 seeds)":
            max(ratios) <= RATIO_TARGET and n_seeds >= 20,
    }
    lines = [
        "# Optimal excitation on the simulated rig", "",
        f"Design ({design['config'].get('criterion', 'd').upper()}-optimal): "
        f"{design['config']['n_harmonics']} harmonics, period "
        f"{design['config']['period']:g} s, {cycles} fitted cycles, {n_starts} random starts "
        f"({n_feas} feasible on a {design['check_grid']}-point grid per period and ramp, "
        f"{design['config']['check_factor']}x the optimised {design['n_grid']}); "
        f"optimisation {design['timings_s']['optimise']:.1f} s after a "
        f"{design['timings_s']['compile']:.1f} s compile.", "",
        f"- condition number of the scaled base regressor: **{pr['condition_number']:.1f}** "
        f"(ISO 14242-1 walking: {iso['condition_number']:.0f})",
        f"- worst predicted relative std: **{100 * pr['rel_std'][worst_i]:.3f} %** "
        f"({pr['names'][worst_i]}); ISO walking {100 * iso['rel_std'][iso_worst]:.2f} % "
        f"({iso['names'][iso_worst]})",
        f"- end to end over {n_seeds} run seeds: spread / predicted std "
        f"{min(ratios):.2f}..{max(ratios):.2f}", "",
        "| target | met |", "|---|---|",
        *[f"| {k} | {'yes' if v else '**no**'} |" for k, v in ok.items()], "",
        "| base parameter | truth | bias % | spread % | predicted std % | ratio | fit's noise "
        "std % | ISO predicted std % |", "|---|---|---|---|---|---|---|---|",
        *[f"| {r['name']} | {r['truth']:.6g} {r['unit']} | {r['bias_pct']:+.3f} | "
          f"{r['spread_pct']:.4f} | {r['predicted_rel_std_pct']:.4f} | {r['ratio']:.2f} | "
          f"{r['fit_noise_std_pct']:.4f} | {r['iso_rel_std_pct']:.3f} |" for r in summary], "",
        "Spread: std over the seeds of the estimates with the seed's common torque-calibration "
        "factor divided out; predicted std: the design's Cramer-Rao std from the sensor noise "
        "(torque gains fitted); bias: mean error against the true rig mapped into the fitted "
        "structure (the unmodelled Stribeck excess and slider friction stay in it).", "",
        f"Elapsed {elapsed:.0f} s.", ""]
    return "\n".join(lines)


def add_design_options(ap: argparse.ArgumentParser, starts: int, criterion: str) -> None:
    """The design options a design study shares with ``hipsim design-excitation`` (--out,
    --harmonics, --period, --cycles, --starts, --seed, --criterion)."""
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--harmonics", type=int, default=5)
    ap.add_argument("--period", type=float, default=2.0)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--starts", type=int, default=starts)
    ap.add_argument("--seed", type=int, default=0, help="seed of the design's starts")
    ap.add_argument("--criterion", choices=("d", "e", "a"), default=criterion,
                    help="design criterion (hipsim design-excitation --criterion)")


def main(argv=None) -> int:
    from experiments.cli.cmd_design import design, iso_prediction, reference_setup, write_design
    from experiments.studies.studydir import open_study_dir
    from ident.core.atomic import atomic_write_text
    from ident.core.runtime import enable_compile_cache

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_design_options(ap, starts=20, criterion="d")
    ap.add_argument("--seeds", type=int, default=20)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true")
    g.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 3 or args.starts < 1 or args.cycles < 1:
        raise SystemExit("--seeds >= 3, --starts >= 1 and --cycles >= 1 expected")
    enable_compile_cache()
    out = Path(args.out)
    cfg = {"schema": SCHEMA, "harmonics": args.harmonics, "period": args.period,
           "cycles": args.cycles, "starts": args.starts, "seed": args.seed,
           "criterion": args.criterion}
    open_study_dir(out, cfg, args.resume, args.force, "study_excitation", "seeds",
                   defaults={"criterion": "d"})  # a study from before --criterion: D-optimal
    t0 = time.perf_counter()
    say = print
    dj_path = out / "design" / "design.json"
    if not dj_path.exists():
        say(f"designing ({args.starts} starts)", file=sys.stderr)
        res, prob = design(args.harmonics, args.period, args.cycles, args.starts, args.seed,
                           args.criterion,
                           progress=lambda s: print("  " + s, file=sys.stderr, flush=True))
        iso = iso_prediction(prob, args.cycles)
        tmp = out / "design.tmp"
        tmp.mkdir(exist_ok=True)
        command = (f"python -m experiments.studies.excitation --harmonics {args.harmonics} "
                   f"--period {args.period!r} --cycles {args.cycles} --starts {args.starts} "
                   f"--criterion {args.criterion}")
        write_design(tmp, res, iso, prob.params, reference_setup()[1], command, out / "design",
                     float(prob.noise.torque_noise))
        tmp.rename(out / "design")
        say(f"design: {res.n_feasible}/{len(res.starts)} feasible, condition number "
            f"{res.prediction.condition_number:.1f}, worst rel std "
            f"{100 * res.prediction.worst[1]:.3f} % ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr)
    dj = json.loads(dj_path.read_text(encoding="utf-8"))
    import ident

    profile = ident.model.profiles.load_profile_csv(out / "design" / "profile.csv",
                                                    period=args.period, name="excitation")
    results = []
    for s in range(args.seeds):
        path = out / "seeds" / f"seed_{s:03d}.json"
        if path.exists():
            results.append(json.loads(path.read_text(encoding="utf-8")))
            continue
        r = run_seed(profile, s, args.cycles)
        atomic_write_text(path, json.dumps(r, indent=1) + "\n")
        results.append(r)
        say(f"seed {s}: cutoff {r['cutoff_hz']:g} Hz, held-out NRMS "
            f"{100 * r['heldout_nrms']:.2f} % ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr)
    summary = summarise(results, dj["prediction"], dj["iso14242_walking"])
    elapsed = time.perf_counter() - t0
    md = _md(summary, dj, dj["iso14242_walking"], len(results), args.cycles, elapsed)
    atomic_write_text(out / "results.json", json.dumps(
        {"schema": SCHEMA, "config": cfg, "summary": summary,
         "design": {k: dj[k] for k in ("prediction", "iso14242_walking", "n_feasible",
                                       "timings_s", "constraints", "starts")},
         "per_seed": [{k: v for k, v in r.items() if k != "rows"} for r in results]},
        indent=1, allow_nan=True) + "\n", overwrite=True)
    atomic_write_text(out / "results.md", md, overwrite=True)
    print(md)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
