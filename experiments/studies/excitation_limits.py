"""What the rig's limits cost the identification: excitation designs with limits widened.

    python -m experiments.studies.excitation_limits --out DIR [--harmonics 5] [--period 2]
        [--cycles 20] [--starts 8] [--criterion a] [--only NAME ...] [--resume | --force]

The issue's targets for a designed identification run (a scaled condition number <= 30 and
every base parameter's relative Cramer-Rao std <= 0.5 % in 20 cycles) are not met under the
rig's default limits (docs/excitation.md). This study asks which limit binds and by how much:
it designs the same trajectory family (``hipsim design-excitation`` with these options) once
at the defaults and once per variant, each variant widening one limit (gait-angle ranges,
slider stroke, slider speed, load range) or all of them together, plus a design with twice the
harmonics and one with twice the period at the default limits. For each it reports the
condition number, the worst relative std, those of c_0 and lever_I_t, the cycles the worst
parameter would need for 0.5 % (the std falls as 1 / sqrt(C)), the feasible starts and the
active limits. Every design is checked on a grid ten times denser than the optimised one, as
in the CLI.

Each variant's result is written to ``DIR/variants/NAME.json`` as it completes (``--resume``
continues an interrupted study); ``DIR/results.json`` and ``DIR/results.md`` hold the table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

SCHEMA = "hipsim.study_excitation_limits/1"
COND_TARGET = 30.0
REL_STD_TARGET = 0.005

__all__ = ["VARIANTS", "variant_limits", "run_variant", "main"]


def _widen(rng, f):
    """(lo, hi) widened by factor f about its centre."""
    lo, hi = rng
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return (c - f * h, c + f * h)


# name -> (what changes, RigLimits changes (a function of the defaults), design options)
VARIANTS = {
    "defaults": ("the rig's default limits", lambda d: {}, {}),
    "angles x1.5": ("gait-angle ranges 1.5x wider about their centres",
                    lambda d: {k: _widen(getattr(d, k), 1.5)
                               for k in ("fe_range", "aa_range", "ier_range")}, {}),
    "stroke x1.5": ("slider stroke 1.5x (105 mm either side of home)",
                    lambda d: {"stroke": 1.5 * d.stroke}, {}),
    "speed x1.5": ("slider speed 1.5x (0.75 m/s: a servo above its rated 3000 rpm)",
                   lambda d: {"slider_speed": 1.5 * d.slider_speed}, {}),
    "load 300-4500 N": ("load range 300-4500 N (1.5x the ISO maximum)",
                      lambda d: {"load_range": (d.load_range[0], 1.5 * d.load_range[1])}, {}),
    "all x1.5": ("angles, stroke, speed and load range all 1.5x",
                 lambda d: {**{k: _widen(getattr(d, k), 1.5)
                               for k in ("fe_range", "aa_range", "ier_range")},
                            "stroke": 1.5 * d.stroke, "slider_speed": 1.5 * d.slider_speed,
                            "load_range": (d.load_range[0], 1.5 * d.load_range[1])}, {}),
    "all x2": ("angles, stroke, speed and load range all 2x",
               lambda d: {**{k: _widen(getattr(d, k), 2.0)
                             for k in ("fe_range", "aa_range", "ier_range")},
                          "stroke": 2.0 * d.stroke, "slider_speed": 2.0 * d.slider_speed,
                          "load_range": (d.load_range[0], 2.0 * d.load_range[1])}, {}),
    "2x harmonics": ("default limits, twice the harmonics", lambda d: {}, {"harmonics": 2}),
    "2x period": ("default limits, twice the period and the harmonics (the same frequencies,"
                  " twice the samples per cycle)", lambda d: {}, {"period": 2, "harmonics": 2}),
}


def variant_limits(name: str):
    """The :class:`ident.design.limits.RigLimits` of variant ``name``."""
    from ident.design.limits import RigLimits

    d = RigLimits()
    changes = VARIANTS[name][1](d)
    return d.replace(**changes) if changes else d


def run_variant(name: str, harmonics: int, period: float, cycles: int, starts: int,
                seed: int, criterion: str) -> dict:
    """Design variant ``name``; a plain dict of its numbers (or its error)."""
    from experiments.cli.cmd_design import design

    opts = VARIANTS[name][2]
    k = harmonics * opts.get("harmonics", 1)
    T = period * opts.get("period", 1)
    t0 = time.perf_counter()
    row = {"name": name, "what": VARIANTS[name][0], "harmonics": k, "period_s": T,
           "cycles": cycles, "criterion": criterion}
    try:
        res, _prob = design(k, T, cycles, starts, seed, criterion, limits=variant_limits(name))
    except ValueError as e:  # an infeasible design is a result of the study, not a crash
        row.update(error=f"{type(e).__name__}: {e}", elapsed_s=time.perf_counter() - t0)
        return row
    p = res.prediction
    rel = dict(zip(p.names, p.rel_std.tolist(), strict=True))
    wn, wv = p.worst
    margins = res.check.group_margins()
    row.update(
        condition_number=p.condition_number, worst=wn, worst_rel_std=wv,
        c_0_rel_std=rel.get("c_0", math.nan), lever_I_t_rel_std=rel.get("lever_I_t", math.nan),
        cycles_for_target=int(math.ceil(cycles * (wv / REL_STD_TARGET) ** 2)),
        best_without_lever_I_t=max(v for n, v in rel.items() if n != "lever_I_t"),
        log_det=p.log_det, n_feasible=res.n_feasible, n_starts=len(res.starts),
        active=[g for g, m in margins.items() if m < 2 * res.limits.safety],
        weakest=[dict(d) for d in p.weakest],
        unit_norm_condition_number=p.unit_norm_condition_number,
        timings_s=res.timings, elapsed_s=time.perf_counter() - t0, rel_std=rel)
    return row


def _iso_numbers(cycles: int) -> dict:
    """The ISO 14242-1 walking cycle's numbers on the same measures (default limits)."""
    from experiments.cli.cmd_design import default_problem, iso_prediction

    p = iso_prediction(default_problem(), cycles)
    wn, wv = p.worst
    return {"condition_number": p.condition_number, "worst": wn, "worst_rel_std": wv,
            "unit_norm_condition_number": p.unit_norm_condition_number}


def _md(rows, cfg, iso=None) -> str:
    lines = [
        "# Excitation designs with the rig's limits widened", "",
        f"{cfg['harmonics']} harmonics, period {cfg['period']:g} s (unless the variant says "
        f"otherwise), {cfg['cycles']} cycles, criterion {cfg['criterion']}, "
        f"{cfg['starts']} random starts per design, each checked on a 10x denser grid.", "",
        "| variant | condition number | worst rel. std % | c_0 % | lever_I_t % | next worst % "
        "| cycles for 0.5 % | feasible | active limits | unit-norm condition number |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['name']} | {r['error']} | | | | | | | | |")
            continue
        lines.append(
            f"| {r['name']} | {r['condition_number']:.1f} | {100 * r['worst_rel_std']:.3f} "
            f"({r['worst']}) | {100 * r['c_0_rel_std']:.3f} | {100 * r['lever_I_t_rel_std']:.3f}"
            f" | {100 * r['best_without_lever_I_t']:.3f} | {r['cycles_for_target']} | "
            f"{r['n_feasible']}/{r['n_starts']} | {', '.join(r['active']) or '-'} | "
            f"{r.get('unit_norm_condition_number', math.nan):.1f} |")
    if iso is not None:
        lines.append(
            f"| ISO 14242-1 walking (not designed) | {iso['condition_number']:.1f} | "
            f"{100 * iso['worst_rel_std']:.3f} ({iso['worst']}) | | | | | | | "
            f"{iso['unit_norm_condition_number']:.1f} |")
    lines += ["", "The two weakest directions of each design (sqrt(lambda_max / lambda) of the "
              "gated, scaled base Gram matrix; the eigenvector's largest entries; the column "
              "norm of its largest entry relative to the largest column):", ""]
    for r in rows:
        if "weakest" in r:
            lines.append(f"- {r['name']}: " + "; ".join(
                f"{d['ratio']:.1f}: " + ", ".join(f"{n} {v:+.3f}" for n, v in d["components"])
                + f" (column {d['column_norm']:.3f})" for d in r["weakest"]))
    lines += ["", "Variants: " + "; ".join(f"**{r['name']}**: {r['what']}" for r in rows) + ".",
              "", f"Targets: condition number <= {COND_TARGET:g}, worst relative std <= "
              f"{100 * REL_STD_TARGET:g} % in {cfg['cycles']} cycles. \"next worst\": the "
              "largest relative std apart from lever_I_t's. \"cycles for 0.5 %\": the cycles "
              "of the same design at which its worst parameter would reach 0.5 %. \"unit-norm "
              "condition number\": the same Gram matrix with its columns scaled to unit norm "
              "instead of by the parameters' magnitudes, which measures collinearity alone.",
              ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    from experiments.studies.excitation import add_design_options
    from experiments.studies.studydir import open_study_dir
    from ident.core.atomic import atomic_write_text
    from ident.core.runtime import enable_compile_cache

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_design_options(ap, starts=8, criterion="a")
    ap.add_argument("--only", action="append", choices=tuple(VARIANTS), default=None,
                    help="run only these variants (repeat)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true")
    g.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    enable_compile_cache()
    out = Path(args.out)
    cfg = {"schema": SCHEMA, "harmonics": args.harmonics, "period": args.period,
           "cycles": args.cycles, "starts": args.starts, "seed": args.seed,
           "criterion": args.criterion}
    open_study_dir(out, cfg, args.resume, args.force, "study_excitation_limits", "variants")
    iso_path = out / "iso14242_walking.json"
    if not iso_path.exists():
        atomic_write_text(iso_path, json.dumps(_iso_numbers(args.cycles), indent=1) + "\n")
    iso = json.loads(iso_path.read_text(encoding="utf-8"))
    rows = []
    t0 = time.perf_counter()
    for name in args.only or VARIANTS:
        path = out / "variants" / (name.replace(" ", "_") + ".json")
        if path.exists():
            rows.append(json.loads(path.read_text(encoding="utf-8")))
            continue
        print(f"{name}: designing ({args.starts} starts)", file=sys.stderr, flush=True)
        r = run_variant(name, args.harmonics, args.period, args.cycles, args.starts, args.seed,
                        args.criterion)
        atomic_write_text(path, json.dumps(r, indent=1, allow_nan=True) + "\n")
        rows.append(r)
        msg = r.get("error") or (f"condition number {r['condition_number']:.1f}, worst "
                                 f"{100 * r['worst_rel_std']:.3f} % ({r['worst']})")
        print(f"  {msg} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    md = _md(rows, cfg, iso)
    atomic_write_text(out / "results.json", json.dumps(
        {"schema": SCHEMA, "config": cfg, "variants": rows}, indent=1, allow_nan=True) + "\n",
        overwrite=True)
    atomic_write_text(out / "results.md", md, overwrite=True)
    print(md)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
