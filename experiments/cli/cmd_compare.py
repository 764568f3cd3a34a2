"""``hipsim compare``: every controller variant on the simulated rig, then the uncertainty.

    hipsim compare --params RUN_DIR/params.json [--profile iso14242-walking] [--cycles 3]
                   [--uncertainty-samples 100] [--friction stribeck|lugre|smooth]
                   [--drift none|warmup|mu-step|mu-ramp [--drift-size X]]
                   [--out DIR] [--force]

With ``--friction lugre`` the variants gain ``augmented-lugre-oracle`` (the LuGre observer
with the rig's true bristle parameters) and, when ``RUN_DIR/reversal.json`` comes from
``hipsim identify --model lugre``, ``augmented-lugre`` (the observer with the identified
ones).

With ``--drift`` the rig's friction drifts over the run (``ctrl.rig.drift.drift_preset``
over the warm-up plus the measured cycles: ``warmup`` lowers the screw Coulomb and viscous
torques by 30 %, ``mu-step`` / ``mu-ramp`` raise mu_h by 30 %; ``--drift-size`` changes the
relative size) and the variants gain ``augmented-adaptive`` (the identified model with its
friction followed online, ``ctrl.control.adaptive``) and ``augmented-drift-oracle`` (the
feedforward of the drifting truth), beside the fixed identified model (b).

Parses the options, calls :func:`ctrl.compare.run_comparison` (parameters and draws from
:func:`ctrl.compare.load_identified` / :func:`ctrl.compare.parameter_draws`), prints the
tables and writes the files of :mod:`experiments.cli.compare_report` into ``--out``
(default ``compare/`` beside the params file), refusing to replace them without ``--force``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

NAME = "compare"
HELP = "compare the controller variants on the simulated rig"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", required=True, type=Path,
                   help="identified parameters: hipsim.params/1 JSON or identification export")
    p.add_argument("--profile", default="iso14242-walking",
                   help="built-in profile name or a profile CSV (default %(default)s)")
    p.add_argument("--cycles", type=int, default=3,
                   help="cycles measured after the 0.2 s warm-up (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: compare/ beside --params)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    p.add_argument("--uncertainty-samples", type=int, default=100,
                   help="parameter draws for the uncertainty of variant (b); 0 skips "
                        "(default %(default)s)")
    p.add_argument("--bandwidth-hz", type=float, default=20.0,
                   help="PD design bandwidth [Hz] (default %(default)s)")
    p.add_argument("--friction", choices=("smooth", "stribeck", "lugre"), default="stribeck",
                   help="friction law of the simulated rig (default %(default)s)")
    p.add_argument("--true-params", type=Path, default=None,
                   help="hipsim.params/1 JSON of the true rig (default: calibrated rig)")
    p.add_argument("--drift", choices=("none", "warmup", "mu-step", "mu-ramp"), default="none",
                   help="friction drift of the rig over the run; adds the adaptive and the "
                        "drifting-oracle variants (default %(default)s)")
    p.add_argument("--drift-size", type=float, default=None,
                   help="relative size of the drift (default -0.3 for warmup, +0.3 else)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _argv_of(args) -> list[str]:
    out = ["--params", str(args.params), "--profile", args.profile, "--cycles",
           str(args.cycles), "--seed", str(args.seed), "--uncertainty-samples",
           str(args.uncertainty_samples), "--bandwidth-hz", repr(float(args.bandwidth_hz)),
           "--friction", args.friction]
    if args.true_params is not None:
        out += ["--true-params", str(args.true_params)]
    if getattr(args, "drift", "none") != "none":
        out += ["--drift", args.drift]
        if args.drift_size is not None:
            out += ["--drift-size", repr(float(args.drift_size))]
    return out + ["--out", str(args.out) if args.out is not None else "DEFAULT"]


def identified_lugre(params_path: Path):
    """The identified LuGre bristle model beside a params file (``reversal.json`` of a
    ``hipsim identify --model lugre`` run), or None when there is none."""
    import json

    import numpy as np

    from ctrl.control.friction_observer import LuGreModel

    path = Path(params_path).parent / "reversal.json"
    if not path.is_file():
        return None
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        if d.get("structure") != "lugre":
            return None
        vals = dict(zip(d["names"], d["values"], strict=True))
        return LuGreModel(sigma0=np.full(3, float(vals["lugre_sigma0"])),
                          sigma1=np.full(3, float(vals["lugre_sigma1"])))
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: expected the reversal.json of hipsim identify --model lugre "
                         f"(names and values with lugre_sigma0, lugre_sigma1): {e}") from None


def run(args) -> int:
    import ident
    from ctrl.compare import format_comparison, load_identified, parameter_draws, run_comparison
    from ctrl.control.gains import design_gains
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config, default_true_params
    from experiments.cli.compare_report import FILES, write_comparison

    if args.cycles < 1:
        raise ValueError(f"--cycles: expected an integer >= 1, got {args.cycles}")
    if args.uncertainty_samples < 0:
        raise ValueError(f"--uncertainty-samples: expected >= 0, got {args.uncertainty_samples}")
    if not (math.isfinite(args.bandwidth_hz) and args.bandwidth_hz > 0):
        raise ValueError(f"--bandwidth-hz: expected a positive number, got {args.bandwidth_hz}")
    out = args.out if args.out is not None else Path(args.params).parent / "compare"
    there = [str(out / f) for f in FILES if (out / f).exists()]
    if there and not args.force:  # before any simulation
        raise FileExistsError(f"{', '.join(there)} already exist(s); pass --force to replace")
    from ident.core.errors import check_output_location

    check_output_location(out, "--out", is_dir=True)  # a read-only folder fails before the work
    identified, record = load_identified(args.params)
    if record is not None and record.code.name != "SUCCESS":
        print(f"hipsim compare: warning: the fit in {args.params} ended {record.code.name} "
              f"({record.message})", file=sys.stderr)
    true = default_true_params() if args.true_params is None else \
        ident.load_params(args.true_params)
    plant = default_plant_config(true, friction_law=args.friction)
    profile = ident.builtin_profile(args.profile)
    drift_name = getattr(args, "drift", "none")
    if drift_name != "none":
        from ctrl.rig.drift import drift_preset

        if args.drift_size is not None and not (math.isfinite(args.drift_size)
                                                and args.drift_size > -1):
            raise ValueError(f"--drift-size: expected a number > -1, got {args.drift_size}")
        plant = plant.replace(drift=drift_preset(
            drift_name, 0.2 + args.cycles * float(profile.period), args.drift_size))
    design = design_gains(identified, bandwidth_hz=args.bandwidth_hz, profile=profile)
    if not design.stable:
        raise ValueError(f"the gain design at {args.bandwidth_hz:g} Hz is not stable on the "
                         f"sampled loop:\n{design.summary()}")
    draws, why = parameter_draws(record, args.uncertainty_samples, args.seed,
                                 params=identified)
    if why:
        print(f"hipsim compare: {why}", file=sys.stderr)
    bars = {}

    def progress(stage, done, total):
        if args.no_progress:
            return
        from tqdm import tqdm

        if stage not in bars:
            bars[stage] = tqdm(total=total, unit="sample", desc=stage, file=sys.stderr)
        bar = bars[stage]
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    from ctrl.compare.variants import DEFAULT_VARIANTS

    variants = tuple(DEFAULT_VARIANTS)
    lugre = identified_lugre(args.params)
    if args.friction == "lugre":  # the LuGre rig gets its own oracle (and the identified
        variants += ("augmented-lugre-oracle",)  # LuGre observer when identify fitted one)
        if lugre is not None:
            variants += ("augmented-lugre",)
    if drift_name != "none":  # the drifting rig: online estimates and the drifting truth
        variants += ("augmented-adaptive", "augmented-drift-oracle")
    result = run_comparison(identified, plant, profile, n_cycles=args.cycles, seed=args.seed,
                            design=design, sensor_cfg=SensorConfig.default(), cov_draws=draws,
                            progress=progress, variants=variants,
                            identified_lugre=lugre if args.friction == "lugre" else None)
    result = result._replace(config={
        **result.config, "identified_source": str(args.params),
        "true_params_source": str(args.true_params or "ctrl.rig.true_rig.default_true_params()"),
        "uncertainty_note": why, "command": "hipsim compare " + " ".join(_argv_of(args))})
    print(format_comparison(result))
    paths = write_comparison(result, out, overwrite=args.force)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
