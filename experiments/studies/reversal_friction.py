"""Reversal friction on the simulated rig: Monte Carlo over run seeds, and compensation.

    python -m experiments.studies.reversal_friction --out DIR [--seeds 20] [--cycles 20]
        [--law stribeck|lugre] [--compare-seeds 3] [--force]

Per seed the simulated rig (friction law ``--law``) is driven, logged and identified with
``ctrl.sysid.identify_reversals`` (replay, inverse model, output error on the reversal
windows, free-run validation on the 2 held-out cycles); per seed of the first
``--compare-seeds``, the identified model then feeds the augmented PD on the same rig
(``ctrl.compare.run_comparison``, 3 cycles) beside plain PD, rigid feedforward, the smooth
inverse model and the oracle. Each seed's record is appended to ``DIR/seeds.jsonl`` as it
finishes (a rerun resumes there); ``results.md`` and ``summary.json`` are written at the end
(docs/identification.md, "experiments.studies.reversal_friction").
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

SCHEMA = "hipsim.study_reversal_friction/1"

__all__ = ["run_seed", "summarise", "main"]


def _truth(plant) -> dict:
    """The true values of the output-error parameters (slider friction folded into the
    screw Coulomb level, as the fitted model lumps it)."""
    from ident.model.transmission import lead_per_radian

    p = plant.params
    c = float(lead_per_radian(p))
    out = {}
    for i in range(3):
        out[f"screw_coulomb[{i}]"] = float(p.screw_coulomb[i] + c * p.slider_coulomb[i])
        out[f"screw_stribeck[{i}]"] = float(p.screw_stribeck[i])
    out["screw_stribeck_velocity"] = float(p.screw_stribeck_velocity)
    out["screw_width"] = float(plant.sign_width)
    # LuGre: the fitted model lumps the sliders' (sharp, static) Coulomb torque into the
    # bristle levels, so its fc is (screw + slider) / screw = 1.077 times the plant's LuGre
    # fc; the same presliding deflection fc / sigma0 then needs sigma0 (and sigma1) scaled
    # by that ratio: that is the truth of the lumped structure (the plant's own sigma0,
    # sigma1 are kept as *_plant)
    ratio = float(np.mean([(p.screw_coulomb[i] + c * p.slider_coulomb[i]) / p.screw_coulomb[i]
                           for i in range(3)]))
    for k in ("lugre_sigma0", "lugre_sigma1"):
        out[k + "_plant"] = float(getattr(plant, k)[0])
        out[k] = ratio * out[k + "_plant"]
    return out


def run_seed(seed: int, cycles: int, law: str = "stribeck", compare: bool = False) -> dict:
    """Simulate, log and identify one seed (and compare controllers if ``compare``)."""
    import jax

    import ident
    from ctrl.compare.comparison import run_comparison
    from ctrl.rig.closed_loop import run_sensor_errors
    from ctrl.rig.generate import generate_log
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config
    from ctrl.sysid.reversal import identify_reversals

    t0 = time.perf_counter()
    profile = ident.iso14242_walking()
    plant = default_plant_config(friction_law=law)
    sensors = SensorConfig.default()
    log = generate_log(plant, sensors, profile, cycles, seed)
    t_gen = time.perf_counter() - t0
    structure = "lugre" if law == "lugre" else "stribeck"
    rr = identify_reversals(log, structure=structure)
    truth = _truth(plant)
    g = np.asarray(run_sensor_errors(sensors, jax.random.PRNGKey(seed)).torque_gain)
    rows = []
    for n, v, s, cr in zip(rr.oe.names, rr.oe.values, rr.oe.std, rr.oe.rel_std_cr,
                           strict=True):
        t = truth[n.replace("[0]", "").replace("[1]", "").replace("[2]", "")
                  if n.startswith("lugre") else n]
        rows.append({"name": n, "truth": t, "estimate": float(v), "std": float(s),
                     "rel_std_cr": float(cr), "held": n in rr.oe.held})
    inv = rr.inverse
    inv_rows = [{"name": r.name, "truth": float(r.truth), "estimate": float(r.estimate),
                 "std": float(r.std), "inside": bool(r.inside_ci95)}
                for r in inv.truth[inv.methods[0]]]
    val = {k: {"nrms_total": v.nrms_total, "nrms_reversal": v.nrms_reversal.tolist(),
               "reversal_max_pct": v.reversal_max_pct.tolist()}
           for k, v in rr.validation.items()}
    out = {"seed": seed, "law": law, "rows": rows, "inverse_rows": inv_rows,
           "validation": val, "gain_est": rr.torque_gain.tolist(),
           "gain_true": (1.0 + g).tolist(), "oe_code": int(rr.oe.code),
           "oe_iterations": rr.oe.iterations, "oe_s": rr.timings.get("output_error"),
           "generate_s": t_gen, "timings": rr.timings,
           "inverse_heldout_nrms": float(inv.validation[inv.methods[0]][0].nrms_total)}
    if compare:
        variants = ("plain-pd", "augmented-rigid", "augmented-friction", "augmented-oracle")
        lugre = None
        if law == "lugre":  # the identified observer and the LuGre rig's own oracle
            from ctrl.control.friction_observer import lugre_model_of_plant

            variants += ("augmented-lugre", "augmented-lugre-oracle")
            lugre = lugre_model_of_plant(rr.plant)
        res = run_comparison(rr.params, plant, profile, n_cycles=3, seed=seed,
                             variants=variants, identified_lugre=lugre)
        smooth = run_comparison(inv.fits[inv.methods[0]].params, plant, profile, n_cycles=3,
                                seed=seed, variants=("augmented-friction",))
        out["tracking_rms"] = _rms_of(res)
        out["tracking_rms"]["augmented-friction (smooth inverse model)"] = _rms_of(smooth)[
            "augmented-friction"]
    out["elapsed_s"] = time.perf_counter() - t0
    return out


def _rms_of(res) -> dict:
    """Variant -> RMS tracking-error norm of the controlled platform [deg] (the headline's)."""
    from ctrl.compare.variants import PLATFORM

    return {v: float(res.metrics[v].rms_norm_deg[PLATFORM]) for v in res.variants}


def summarise(results: list[dict], truth: dict | None = None) -> dict:
    """Bias, spread and 95 % coverage per parameter; validation and tracking statistics.

    ``truth``: name -> true value (default: the values recorded with each seed)."""
    out = {"n_seeds": len(results), "parameters": [], "inverse": []}
    for j, first in enumerate(results[0]["rows"]):
        rs = [r["rows"][j] for r in results]
        t = first["truth"] if truth is None else truth[first["name"]]
        fitted = [r for r in rs if not r["held"]]
        err = np.array([100 * (r["estimate"] - t) / abs(t) for r in fitted])
        inside = [abs(r["estimate"] - t) <= 1.96 * r["std"] for r in fitted]
        out["parameters"].append({
            "name": first["name"], "truth": t, "held_in": len(rs) - len(fitted),
            "rel_std_cr_pct": float(100 * np.median([r["rel_std_cr"] for r in rs])),
            "bias_pct": float(err.mean()) if err.size else math.nan,
            "spread_pct": float(err.std(ddof=1)) if err.size > 1 else math.nan,
            "mean_std_pct": float(np.mean([100 * r["std"] / abs(t) for r in fitted]))
            if fitted else math.nan,
            "coverage": float(np.mean(inside)) if inside else math.nan})
    for j, first in enumerate(results[0]["inverse_rows"]):
        rs = [r["inverse_rows"][j] for r in results]
        t = first["truth"]
        err = np.array([100 * (r["estimate"] - t) / abs(t) if t else math.nan for r in rs])
        out["inverse"].append({"name": first["name"], "truth": t,
                               "bias_pct": float(np.nanmean(err)),
                               "spread_pct": float(np.nanstd(err, ddof=1)),
                               "coverage": float(np.mean([r["inside"] for r in rs]))})
    val = {}
    for k in results[0]["validation"]:
        vs = [r["validation"][k] for r in results]
        val[k] = {"nrms_total_mean_pct": 100 * float(np.mean([v["nrms_total"] for v in vs])),
                  "nrms_total_max_pct": 100 * float(np.max([v["nrms_total"] for v in vs])),
                  "nrms_reversal_max_pct": 100 * float(np.max([v["nrms_reversal"]
                                                                for v in vs])),
                  "reversal_error_max_pct_of_peak": float(np.max([v["reversal_max_pct"]
                                                                   for v in vs]))}
    out["validation"] = val
    ge = np.array([r["gain_est"] for r in results])
    gt = np.array([r["gain_true"] for r in results])
    out["replay_gain_error_max_pct"] = float(100 * np.max(np.abs(ge / gt - 1)))
    out["oe_iterations_max"] = int(max(r["oe_iterations"] for r in results))
    out["oe_s_median"] = float(np.median([r["oe_s"] for r in results]))
    out["oe_converged"] = int(sum(r["oe_code"] == 0 for r in results))
    comp = [r["tracking_rms"] for r in results if "tracking_rms" in r]
    if comp:
        names = list(comp[0])
        out["tracking_rms_deg"] = {n: float(np.mean([c[n] for c in comp])) for n in names}
        o = out["tracking_rms_deg"].get("augmented-lugre-oracle",
                                        out["tracking_rms_deg"]["augmented-oracle"])
        out["tracking_over_oracle"] = {n: v / o for n, v in out["tracking_rms_deg"].items()}
    return out


def _md(s: dict, args) -> str:
    lines = [f"# Reversal friction on the simulated rig ({args.law} law)", "",
             f"{s['n_seeds']} seeds x {args.cycles} ISO cycles (2 held out), "
             "`ctrl.sysid.identify_reversals`. Errors in % of the truth; coverage = share of "
             "seeds whose 95 % interval holds the truth.", "",
             "| parameter | truth | bias % | spread % | mean stated std % | CR std % "
             "(median) | coverage | held by the Fisher test |", "|---|---|---|---|---|---|---|---|"]
    for p in s["parameters"]:
        lines.append(f"| {p['name']} | {p['truth']:.6g} | {p['bias_pct']:+.3f} | "
                     f"{p['spread_pct']:.3f} | {p['mean_std_pct']:.3f} | "
                     f"{p['rel_std_cr_pct']:.3f} | {p['coverage']:.2f} | {p['held_in']} |")
    lines += ["", "Inverse-model stage (torques divided by the replayed gains):", "",
              "| quantity | truth | bias % | spread % | coverage |", "|---|---|---|---|---|"]
    for p in s["inverse"]:
        lines.append(f"| {p['name']} | {p['truth']:.6g} | {p['bias_pct']:+.3f} | "
                     f"{p['spread_pct']:.3f} | {p['coverage']:.2f} |")
    lines += ["", "Held-out validation by free-run simulation:", "",
              "| model | NRMS mean % | NRMS max % | NRMS within +-50 ms of reversals, max % | "
              "reversal error, max % of peak torque |", "|---|---|---|---|---|"]
    for k, v in s["validation"].items():
        lines.append(f"| {k} | {v['nrms_total_mean_pct']:.2f} | {v['nrms_total_max_pct']:.2f} "
                     f"| {v['nrms_reversal_max_pct']:.2f} | "
                     f"{v['reversal_error_max_pct_of_peak']:.2f} |")
    if "lugre_plant_values" in s:
        lines += ["", "LuGre truth: the fitted model lumps the sliders' Coulomb torque into "
                  "the bristle levels (fc 7.7 % above the plant's screw-only LuGre fc), so "
                  "the same presliding deflection fc / sigma0 needs sigma0 and sigma1 scaled "
                  "by that ratio; the table's truth is the scaled value, the plant's own is "
                  + ", ".join(f"{k} {v:g}" for k, v in s["lugre_plant_values"].items())
                  + "."]
    if "tracking_rms_deg" in s:
        lines += ["", "Tracking (controlled platform, 3 cycles, mean over the compared seeds):",
                  "", "| variant | RMS error norm [deg] | / the rig's oracle |", "|---|---|---|"]
        for n, v in s["tracking_rms_deg"].items():
            lines.append(f"| {n} | {v:.3e} | {s['tracking_over_oracle'][n]:.2f} |")
    lines += ["", f"Output error: {s['oe_converged']}/{s['n_seeds']} converged, at most "
              f"{s['oe_iterations_max']} Jacobian evaluations, median {s['oe_s_median']:.1f} s "
              "per fit (with compile of the first); replayed torque gains within "
              f"{s['replay_gain_error_max_pct']:.3f} % of the truth.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    from ident.core.atomic import atomic_write_text

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--law", choices=("stribeck", "lugre"), default="stribeck")
    ap.add_argument("--compare-seeds", type=int, default=3)
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 3 or args.cycles < 4:
        raise SystemExit("--seeds >= 3 and --cycles >= 4 expected")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "seeds.jsonl"
    key = {"schema": SCHEMA, "cycles": args.cycles, "law": args.law}
    head = args.out / "study.json"
    if head.exists() and json.loads(head.read_text()) != key and not args.force:
        raise SystemExit(f"{args.out}: holds a study with other settings "
                         f"({head.read_text().strip()}); use --force or another folder")
    if args.force and path.exists():
        path.unlink()
    atomic_write_text(head, json.dumps(key) + "\n", overwrite=True)
    done = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                done[r["seed"]] = r
    t0 = time.perf_counter()
    for s in range(args.seeds):
        if s in done:
            continue
        r = run_seed(s, args.cycles, args.law, compare=s < args.compare_seeds)
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps(r) + "\n")
            f.flush()
            os.fsync(f.fileno())
        done[s] = r
        print(f"seed {s}: OE {r['oe_iterations']} Jacobians {r['oe_s']:.1f} s, held-out "
              f"NRMS {100 * r['validation'][list(r['validation'])[-1]]['nrms_total']:.2f} % "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    from ctrl.rig.true_rig import default_plant_config

    results = [done[s] for s in range(args.seeds)]
    truth = _truth(default_plant_config(friction_law=args.law))
    summ = summarise(results, truth)
    if args.law == "lugre":
        summ["lugre_plant_values"] = {k: truth[k + "_plant"] for k in ("lugre_sigma0",
                                                                       "lugre_sigma1")}
    md = _md(summ, args)
    atomic_write_text(args.out / "summary.json", json.dumps(summ, indent=2) + "\n",
                      overwrite=True)
    atomic_write_text(args.out / "results.md", md, overwrite=True)
    print(md)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
