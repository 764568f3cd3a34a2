"""Identification accuracy on the simulated rig's logs: Monte Carlo over run seeds.

    python -m experiments.studies.rig_identification --out DIR [--seeds 20] [--cycles 20]
        [--executor local|ray] [--address ADDR] [--force]

Per seed the simulated rig is driven, logged and identified as ``hipsim identify`` does by
default (``ident.identify_log``). The seeds run as a sweep (the built-in spec
``experiments/sweep/specs/rig_identification.toml`` with the options substituted) into
``DIR.sweep`` beside DIR, on either executor, and an interrupted study resumes there; then
``results.csv``, ``results.md`` and ``config.json`` are written into DIR
(``docs/identification.md``, "experiments.studies.rig_identification").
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

__all__ = ["run_seed", "seed_result", "study_spec", "summarise", "main"]

_COLS = ["name", "unit", "truth", "bias_pct", "spread_pct", "spread_corrected_pct",
         "std_noise_pct", "efficiency", "coverage_stated", "coverage_noise_only"]


def study_spec(seeds: int = 20, cycles: int = 20) -> str:
    """TOML text of the study's sweep (the built-in spec itself with the defaults)."""
    import tomllib

    from experiments.sweep.spec import builtin_spec_path, to_toml

    d = tomllib.loads(builtin_spec_path("rig_identification").read_text(encoding="utf-8"))
    d["grid"].update(cycles=[int(cycles)], seed={"range": [0, int(seeds)]})
    return to_toml(d)


def seed_result(row: dict) -> dict:
    """One sweep row (``experiments.sweep``, this study's spec) as the per-seed record.

    Returns:
        Plain dict: ``seed``, ``rows`` (per base parameter: name, unit, truth, estimate,
        corrected = estimate / common factor, std_stated, std_noise, inside_stated,
        inside_noise), ``gain_z``, ``common_factor``, ``cutoff_hz``, ``heldout_nrms``.

    Raises:
        RuntimeError: the row records an error.
    """
    from experiments.sweep.tasks import column_name

    if row["status"] != "ok":
        raise RuntimeError(f"seed {row['seed']}: {row['error']}")
    k = row["common_factor"]
    rows = []
    for name, unit in zip(row["quantity_names"], row["quantity_units"], strict=True):
        def c(prefix, name=name):
            return row[column_name(prefix, name)]

        rows.append({"name": name, "unit": unit, "truth": c("truth"), "estimate": c("est"),
                     "corrected": c("est") / k, "std_stated": c("std"),
                     "std_noise": c("std_noise"), "inside_stated": c("in95"),
                     "inside_noise": c("in95_noise")})
    return {"seed": row["seed"], "rows": rows,
            "gain_z": [row[f"gain_z_{i}"] for i in (1, 2, 3)], "common_factor": float(k),
            "cutoff_hz": float(row["cutoff_hz"]), "heldout_nrms": float(row["heldout_nrms"])}


def run_seed(seed: int, cycles: int) -> dict:
    """Simulate, log and identify one seed in this process (:func:`seed_result` of its row)."""
    from experiments.sweep.spec import expand, parse_spec
    from experiments.sweep.tasks import run_task

    spec = parse_spec(study_spec(seed + 1, cycles), "rig_identification")
    p = expand(spec)[seed]
    row = run_task(spec.settings(), [{"index": p.index, "key": p.key, "axes": p.axes}])[0]
    return seed_result(row)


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
    from experiments.sweep.runner import run_sweep
    from experiments.sweep.spec import parse_spec

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--cycles", type=int, default=20)
    ap.add_argument("--executor", choices=("local", "ray"), default="local")
    ap.add_argument("--address", default=None, help="with --executor ray: an existing cluster")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 3 or args.cycles < 4:
        raise SystemExit("--seeds >= 3 and --cycles >= 4 expected")
    check_run_dir(args.out, args.force, "config.json", SCHEMA, "study_rig_identification")
    t0 = time.perf_counter()
    spec = parse_spec(study_spec(args.seeds, args.cycles), "rig_identification")
    sweep_dir = args.out.with_name(args.out.name + ".sweep")
    res = run_sweep(spec, sweep_dir, executor=args.executor, address=args.address,
                    force=args.force)
    table = res.table
    cols = table.column_names
    results = [seed_result(dict(zip(cols, vals, strict=True)))
               for vals in zip(*(table.column(c).to_pylist() for c in cols), strict=True)]
    results.sort(key=lambda r: r["seed"])
    for r in results:
        print(f"seed {r['seed']}: cutoff {r['cutoff_hz']:g} Hz, held-out NRMS "
              f"{100 * r['heldout_nrms']:.2f} %, gain z {np.round(r['gain_z'], 2).tolist()}",
              file=sys.stderr)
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
               "sweep": {"folder": str(sweep_dir), "spec_hash": spec.hash,
                         "points": res.n_points, "run_now": res.n_run, "wall_s": res.wall_s},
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
