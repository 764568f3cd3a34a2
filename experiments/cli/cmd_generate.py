"""``hipsim generate``: a synthetic rig log from the simulated true rig.

    hipsim generate --profile iso14242-walking --cycles 20 --seed 0 --out DIR

runs the closed loop (true rig of :mod:`ctrl.rig.true_rig`, sensors of :mod:`ctrl.rig.sensors`,
data-collection PD of :mod:`ctrl.rig.collect`) for ``--warmup-cycles`` + ``--cycles`` cycles in
chunks of one cycle (a progress bar counts them), drops the warm-up, and writes

- ``DIR/log.csv`` (or ``log.parquet``) + ``DIR/log.json``: the log (:mod:`ident.logs.runlog`), with
  the true parameters and the plant/sensor configuration in the sidecar;
- ``DIR/config.json``: the frozen generation configuration (schema ``hipsim.generate/1``).

The same arguments give a bit-identical directory. Everything is written into a temporary
directory beside DIR and renamed into place; an existing DIR is refused unless ``--force``
(and even then only an earlier ``hipsim generate`` output or an empty directory is replaced).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import jax
import numpy as np

from experiments.cli.rundir import build_run_dir, check_run_dir

NAME = "generate"
HELP = "simulate the true rig and write a synthetic identification log"
SCHEMA = "hipsim.generate/1"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="iso14242-walking",
                   help="built-in profile name or a profile CSV (default %(default)s)")
    p.add_argument("--period", type=float, default=1.0, help="cycle period [s] (default 1)")
    p.add_argument("--cycles", type=int, default=20, help="cycles to log (default 20)")
    p.add_argument("--warmup-cycles", type=int, default=1,
                   help="cycles simulated and dropped before logging (default 1)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv",
                   help="table format (default csv)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing output directory of an earlier run")
    p.add_argument("--friction", choices=("smooth", "stribeck", "lugre"), default="stribeck",
                   help="friction law of the plant (default %(default)s)")
    p.add_argument("--delay", type=int, default=1, help="control delay [samples] (default 1)")
    p.add_argument("--substeps", type=int, default=6,
                   help="RK4 sub-steps of a control period near a reversal (default 6)")
    p.add_argument("--coarse-substeps", type=int, default=None,
                   help="RK4 sub-steps of a calm period, away from reversals (default 1; "
                        "0: --substeps in every period; lugre: always 0)")
    p.add_argument("--true-params", type=Path, default=None,
                   help="hipsim.params/1 JSON of the true rig (default: calibrated rig)")
    p.add_argument("--ideal-sensors", action="store_true",
                   help="no sensor noise, quantisation, gain error or drift (not with the "
                        "sensor options below)")
    p.add_argument("--torque-noise", type=float, default=None,
                   help="measured-torque noise std [N m] (default 0.005)")
    p.add_argument("--ahrs-noise-deg", type=float, default=None,
                   help="AHRS noise std [deg] (default 0.05)")
    p.add_argument("--load-noise", type=float, default=None,
                   help="load-cell noise std [N] (default 5)")
    p.add_argument("--hydraulic-noise", type=float, default=None,
                   help="loading-system load noise std [N] (default 20)")
    p.add_argument("--encoder-counts", type=float, default=None,
                   help="motor encoder counts per revolution, 0 = no quantisation "
                        "(default 131072, 17 bits)")
    p.add_argument("--torque-gain-error", type=float, default=None,
                   help="std of the per-motor torque gain error drawn once per run [1] "
                        "(default 0.01)")
    p.add_argument("--ahrs-bias-walk-deg", type=float, default=None,
                   help="AHRS bias random-walk intensity [deg/sqrt(s)] (default 0.03)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


# the sensor options: option -> (SensorConfig field, conversion to SI); none goes with
# --ideal-sensors
_SENSOR_OPTIONS = {
    "torque-noise": ("torque_noise", float),
    "ahrs-noise-deg": ("ahrs_noise", math.radians),
    "load-noise": ("load_noise", float),
    "encoder-counts": ("encoder_counts", float),
    "torque-gain-error": ("torque_gain_error", float),
    "ahrs-bias-walk-deg": ("ahrs_bias_walk", math.radians),
}


def _opt(args, name):
    return getattr(args, name.replace("-", "_"))


def _check_int(name, v, lo):
    if v < lo:
        raise ValueError(f"--{name}: expected an integer >= {lo}, got {v}")


def _check_nonneg(name, v):
    if v is not None and not (math.isfinite(v) and v >= 0):
        raise ValueError(f"--{name}: expected a finite value >= 0, got {v}")


def build(args):
    """Resolve the arguments into (profile, plant_cfg, sensor_cfg, controller, config dict)."""
    import ident
    from ctrl.rig.collect import collect_pd_info
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_collector, default_plant_config, default_true_params

    _check_int("cycles", args.cycles, 1)
    _check_int("warmup-cycles", args.warmup_cycles, 0)
    _check_int("delay", args.delay, 0)
    _check_int("substeps", args.substeps, 1)
    if args.coarse_substeps is not None:
        _check_int("coarse-substeps", args.coarse_substeps, 0)
    for name in ("hydraulic-noise", *_SENSOR_OPTIONS):
        _check_nonneg(name, _opt(args, name))
    given = [n for n in _SENSOR_OPTIONS if _opt(args, n) is not None]
    if args.ideal_sensors and given:
        raise ValueError(f"--ideal-sensors turns every sensor error off; it cannot be combined "
                         f"with {', '.join('--' + n for n in given)}")
    if not (math.isfinite(args.period) and args.period > 0):
        raise ValueError(f"--period: expected a positive number of seconds, got {args.period}")
    profile = ident.builtin_profile(args.profile, period=args.period)
    if args.true_params is not None:
        params = ident.load_params(args.true_params)
        params_src = str(args.true_params)
    else:
        params = default_true_params()
        params_src = "ctrl.rig.true_rig.default_true_params()"
    try:  # PlantConfig checks how the sub-step counts fit together and with the law
        plant = default_plant_config(params, friction_law=args.friction, delay=args.delay,
                                     substeps=args.substeps,
                                     coarse_substeps=args.coarse_substeps)
    except ValueError as err:
        raise ValueError(f"--substeps {args.substeps} / --coarse-substeps "
                         f"{args.coarse_substeps} / --friction {args.friction}: {err}") from None
    if args.hydraulic_noise is not None:
        plant = plant.replace(hydraulic_noise=args.hydraulic_noise)
    if args.ideal_sensors:
        sensors = SensorConfig.ideal()
    else:
        if args.encoder_counts is not None and args.encoder_counts != round(args.encoder_counts):
            raise ValueError(f"--encoder-counts: expected a whole number of counts per "
                             f"revolution, got {args.encoder_counts}")
        sensors = SensorConfig.default().replace(
            **{field: conv(_opt(args, n)) for n, (field, conv) in _SENSOR_OPTIONS.items()
               if _opt(args, n) is not None})
    controller = default_collector(profile)
    # n_steps_of raises if the period does not hold a whole number of samples
    from ctrl.rig.closed_loop import n_steps_of

    n_steps_of(profile, 1)
    q_ref, _, _ = profile.angles(profile.sample(1000))
    rep = ident.check_workspace(params, q_ref, what=f"profile {args.profile!r} on the true rig")
    if not rep.ok:
        raise ValueError(rep.message)
    config = {
        "schema": SCHEMA,
        "profile": args.profile, "period_s": float(args.period), "cycles": int(args.cycles),
        "warmup_cycles": int(args.warmup_cycles), "seed": int(args.seed),
        "format": args.format, "control_rate_hz": 1000.0,
        "true_params_source": params_src,
        "plant": plant.to_dict(), "sensors": sensors.to_dict(),
        "ideal_sensors": bool(args.ideal_sensors),
        "controller": collect_pd_info(controller),
        "command": "hipsim generate " + " ".join(_argv_of(args)),
    }
    return profile, plant, sensors, controller, config


def _argv_of(args) -> list[str]:
    out = ["--profile", args.profile, "--period", repr(float(args.period)),
           "--cycles", str(args.cycles), "--warmup-cycles", str(args.warmup_cycles),
           "--seed", str(args.seed), "--format", args.format, "--friction", args.friction,
           "--delay", str(args.delay), "--substeps", str(args.substeps)]
    if args.coarse_substeps is not None:
        out += ["--coarse-substeps", str(args.coarse_substeps)]
    if args.true_params is not None:
        out += ["--true-params", str(args.true_params)]
    if args.ideal_sensors:
        out.append("--ideal-sensors")
    for name in (*_SENSOR_OPTIONS, "hydraulic-noise"):
        v = _opt(args, name)
        if v is not None:
            out += [f"--{name}", repr(float(v))]
    out += ["--out", "DIR"]
    return out


def _check_target(out: Path, force: bool) -> None:
    check_run_dir(out, force, "config.json", SCHEMA, "hipsim generate")


def _check_run(sim, plant, args) -> None:
    """Refuse a diverged run (e.g. too few --substeps for the friction's stiffness)."""
    import ident

    bad = ~np.all(np.isfinite(np.asarray(sim.q)) & np.isfinite(np.asarray(sim.qd)), axis=-1)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"the simulation diverged at sample {k} (t = {k / 1000:.3f} s): "
                         f"non-finite state; increase --substeps (now {args.substeps})")
    rep = ident.check_workspace(plant.params, np.asarray(sim.q), what="the simulated rig")
    if not rep.ok:
        raise ValueError(f"{rep.message}; the run is not usable (unstable control or too "
                         f"few --substeps, now {args.substeps})")


def generate(args, progress: bool = True):
    """Simulate and write the run directory; returns (out path, RunLog)."""
    from ctrl.rig.closed_loop import n_steps_of, simulate, to_runlog
    from ident.logs.runlog import write_log

    out = Path(args.out)
    _check_target(out, args.force)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{parent}: the parent folder of --out does not exist")
    profile, plant, sensors, controller, config = build(args)
    total = args.warmup_cycles + args.cycles
    chunk = n_steps_of(profile, 1)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="cycle", desc="hipsim generate", file=sys.stderr)

    def on_chunk(done, n):
        if bar is not None:
            bar.update(round(done / chunk) - bar.n)

    try:
        sim = simulate(plant, controller, profile, total, jax.random.PRNGKey(args.seed),
                       sensors, chunk_steps=chunk, on_chunk=on_chunk)
        sim = jax.device_get(sim)
    finally:
        if bar is not None:
            bar.close()
    _check_run(sim, plant, args)
    log = to_runlog(sim, profile, seed=int(args.seed), plant_cfg=plant, sensor_cfg=sensors,
                    controller_name=controller.name, skip_cycles=args.warmup_cycles,
                    notes="synthetic log of the simulated true rig (hipsim generate)",
                    extra={"generate": {"schema": SCHEMA, "command": config["command"]}})

    def fill(tmp: Path) -> None:
        write_log(log, tmp / f"log.{args.format}", format=args.format)
        with open(tmp / "config.json", "w", encoding="utf-8", newline="") as f:
            f.write(json.dumps(config, indent=2, sort_keys=True, allow_nan=False) + "\n")

    build_run_dir(out, fill, lambda: _check_target(out, args.force))
    return out, log, sim


def run(args) -> int:
    from ctrl.rig.true_rig import PAPER_TORQUE_MAX

    out, log, _ = generate(args, progress=not args.no_progress)
    tmax = np.asarray(log.tau).max(axis=0) * 1e3
    print(f"wrote {out}/log.{args.format} ({log.n_samples} samples, {args.cycles} cycles, "
          f"seed {args.seed}) and config.json")
    print("measured torque maxima [N mm]: "
          + ", ".join(f"{a:.1f}" for a in tmax)
          + "  (paper: " + ", ".join(f"{1e3 * b:.0f}" for b in PAPER_TORQUE_MAX) + ")")
    return 0
