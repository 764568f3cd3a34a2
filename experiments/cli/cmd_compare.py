"""``hipsim compare``: every controller variant on the simulated rig, then the uncertainty.

    hipsim compare --params RUN_DIR/params.json [--profile iso14242-walking] [--cycles 3]
                   [--seed 0] [--out DIR] [--force] [--uncertainty-samples 100]
                   [--bandwidth-hz 20] [--friction stribeck] [--true-params FILE]

``--params`` is the identified parameter set: a plain ``hipsim.params/1`` file (no
covariance: the uncertainty step is skipped, with a message) or an identification export
read by ``ident.fit.export.load_fit`` (with covariance: ``--uncertainty-samples`` draws of
variant (b)). The rig is ``ctrl.rig.true_rig.default_plant_config`` around ``--true-params``
(default: the calibrated true rig) with ``--friction``; sensors ``SensorConfig.default()``;
gains ``ctrl.control.gains.design_gains(identified, bandwidth_hz, profile=...)`` for every variant.
Prints the table and the headline, and writes ``comparison.csv``, ``comparison.json``,
``tracking_error.png`` and ``torque.png`` into ``--out`` (default: ``compare/`` beside the
params file), refusing to replace them without ``--force``. See :mod:`ctrl.compare.comparison`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

NAME = "compare"
HELP = "compare the controller variants on the simulated rig (issue 6)"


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
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def load_identified(path: Path):
    """(Params, fit record or None) from a params file or an identification export."""
    import ident
    from ident.model.params_io import SCHEMA

    try:
        schema = json.loads(Path(path).read_text(encoding="utf-8")).get("schema")
    except (OSError, ValueError, AttributeError):
        schema = None  # load_params gives the precise error
    if schema in (SCHEMA, None):
        return ident.load_params(path), None
    try:
        from ident.fit.export import load_fit
    except ImportError as err:
        raise ValueError(f"{path}: schema {schema!r} is not {SCHEMA!r}, and identification "
                         f"exports cannot be read here ({err})") from err
    return load_fit(path)


def parameter_draws(record, n: int, seed: int, params=None):
    """(draws, "") of the identified Params from an export's covariance, or (None, why).

    Args:
        record: the fit record of :func:`load_identified` (None for a plain params file).
        n: number of draws (0 skips).
        seed: the run's seed (the draws use ``fold_in(PRNGKey(seed), 1)``).
        params: the identified Params that came with ``record`` (needed to draw; without
            it the step is skipped with a message saying so).
    """
    import jax

    from ctrl.compare.comparison import draws_from_fit

    if record is None:
        return None, ("no covariance: --params is a plain hipsim.params/1 file, so the "
                      "uncertainty step is skipped (give an identification export)")
    if n == 0:
        return None, "--uncertainty-samples 0: uncertainty step skipped"
    if params is None:
        return None, ("parameter_draws: params= (the identified Params loaded with the record) "
                      "was not given: uncertainty step skipped")
    return draws_from_fit(params, record, n, jax.random.fold_in(jax.random.PRNGKey(seed), 1)), ""


def _fmt(x, w=9):
    return f"{'n/a':>{w}}" if x is None or (isinstance(x, float) and math.isnan(x)) else \
        f"{x:>{w}.3g}"


def format_result(result) -> str:
    """The printed tables (platform m2, degrees and N m) and the headline."""
    import numpy as np

    from ctrl.compare.comparison import PLATFORM, headline

    w = max(len(v) for v in result.variants)
    j = PLATFORM
    same = all(np.array_equal(result.metrics[v].rms_deg[0], result.metrics[v].rms_deg[1])
               for v in result.variants)
    lines = [f"tracking error [deg], platform m{j + 1}"
             + (" (m1 identical: both platforms share one rotation)" if same else "")
             + f", window {result.t_start:g}-{result.t_end:g} s",
             f"{'variant':<{w}} {'rms FE':>9} {'rms AA':>9} {'rms IER':>9} {'rms |e|':>9}"
             f" {'max FE':>9} {'max AA':>9} {'max IER':>9} {'rev FE':>9} {'rev AA':>9}"
             f" {'rev IER':>9}"]
    for v in result.variants:
        m = result.metrics[v]
        vals = [*m.rms_deg[j], m.rms_norm_deg[j], *m.max_deg[j], *m.reversal_deg[j]]
        lines.append(f"{v:<{w}} " + " ".join(_fmt(float(x)) for x in vals))
    lines += ["", "motor torque per screw [N m], time at the limit [s]",
              f"{'variant':<{w}} {'rms 1':>9} {'rms 2':>9} {'rms 3':>9} {'max 1':>9}"
              f" {'max 2':>9} {'max 3':>9} {'sat 1':>9} {'sat 2':>9} {'sat 3':>9}"]
    for v in result.variants:
        m = result.metrics[v]
        vals = [*m.tau_rms, *m.tau_max, *m.saturation_s]
        lines.append(f"{v:<{w}} " + " ".join(_fmt(float(x)) for x in vals))
    lines += ["", "headline (RMS attitude error norm):"]
    lines += [f"  {s}" for s in headline(result)["sentences"]]
    return "\n".join(lines)


def _argv_of(args) -> list[str]:
    out = ["--params", str(args.params), "--profile", args.profile, "--cycles",
           str(args.cycles), "--seed", str(args.seed), "--uncertainty-samples",
           str(args.uncertainty_samples), "--bandwidth-hz", repr(float(args.bandwidth_hz)),
           "--friction", args.friction]
    if args.true_params is not None:
        out += ["--true-params", str(args.true_params)]
    return out + ["--out", str(args.out) if args.out is not None else "DEFAULT"]


def run(args) -> int:
    import ident
    from ctrl.compare.comparison import run_comparison, write_comparison
    from ctrl.control.gains import design_gains
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config, default_true_params

    if args.cycles < 1:
        raise ValueError(f"--cycles: expected an integer >= 1, got {args.cycles}")
    if args.uncertainty_samples < 0:
        raise ValueError(f"--uncertainty-samples: expected >= 0, got {args.uncertainty_samples}")
    if not (math.isfinite(args.bandwidth_hz) and args.bandwidth_hz > 0):
        raise ValueError(f"--bandwidth-hz: expected a positive number, got {args.bandwidth_hz}")
    out = args.out if args.out is not None else Path(args.params).parent / "compare"
    from ctrl.compare.comparison import FILES

    there = [str(out / f) for f in FILES if (out / f).exists()]
    if there and not args.force:  # before any simulation
        raise FileExistsError(f"{', '.join(there)} already exist(s); pass --force to replace")
    identified, record = load_identified(args.params)
    if record is not None and record.code.name != "SUCCESS":
        print(f"hipsim compare: warning: the fit in {args.params} ended {record.code.name} "
              f"({record.message})", file=sys.stderr)
    true = default_true_params() if args.true_params is None else \
        ident.load_params(args.true_params)
    plant = default_plant_config(true, friction_law=args.friction)
    profile = ident.builtin_profile(args.profile)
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

    result = run_comparison(identified, plant, profile, n_cycles=args.cycles, seed=args.seed,
                            design=design, sensor_cfg=SensorConfig.default(), cov_draws=draws,
                            progress=progress)
    result = result._replace(config={
        **result.config, "identified_source": str(args.params),
        "true_params_source": str(args.true_params or "ctrl.rig.true_rig.default_true_params()"),
        "uncertainty_note": why, "command": "hipsim compare " + " ".join(_argv_of(args))})
    print(format_result(result))
    paths = write_comparison(result, out, overwrite=args.force)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
