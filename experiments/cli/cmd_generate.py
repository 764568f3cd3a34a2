"""``hipsim generate``: a synthetic rig log from the simulated true rig.

    hipsim generate --profile iso14242-walking --cycles 20 --seed 0 --out DIR

Parses the options into a plant, sensors and profile, calls :func:`ctrl.rig.generate_log`
and writes ``DIR/log.csv`` (or ``log.parquet``) + ``DIR/log.json`` and ``DIR/config.json``
(schema ``hipsim.generate/1``), built beside DIR and renamed into place; an existing DIR is
replaced only with ``--force`` and only if it is an earlier ``hipsim generate`` output.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

from experiments.cli.rundir import build_run_dir, check_run_dir

NAME = "generate"
HELP = "simulate the true rig and write a synthetic identification log"
SCHEMA = "hipsim.generate/1"
NOTES = "synthetic log of the simulated true rig (hipsim generate)"
TRUE_PARAMS_DEFAULT = "ctrl.rig.true_rig.default_true_params()"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="iso14242-walking",
                   help="built-in profile name or a profile CSV (default %(default)s)")
    p.add_argument("--period", type=float, default=None,
                   help="cycle period [s] (default 1, or the period_s a profile CSV declares, "
                        "as hipsim design-excitation writes)")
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
    """Resolve the arguments into (profile, plant_cfg, sensor_cfg, collector, config dict).

    Raises:
        ValueError: an option out of range or a bad combination (the message names it).
    """
    import ident
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_collector, default_plant_config, default_true_params

    if not 0 <= args.seed < 2**63:  # JAX's PRNGKey takes a 64-bit seed; larger overflows
        raise ValueError(f"--seed: expected an integer in 0 .. 2**63 - 1, got {args.seed}")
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
    if args.period is not None and not (math.isfinite(args.period) and args.period > 0):
        raise ValueError(f"--period: expected a positive number of seconds, got {args.period}")
    from ident.model.profiles import BUILTIN_PROFILES

    profile = ident.builtin_profile(args.profile, period=args.period)
    if args.profile not in BUILTIN_PROFILES:
        _warn_other_period(args.profile, args.period)
    args.period = float(profile.period)  # recorded in the log's config and command line
    if args.true_params is not None:
        params = ident.load_params(args.true_params)
        params_src = str(args.true_params)
    else:
        params = default_true_params()
        params_src = TRUE_PARAMS_DEFAULT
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
    from ctrl.rig.generate import check_profile_workspace

    check_profile_workspace(params, profile)  # before the gains are designed on it
    collector = default_collector(profile)
    config = run_config(profile=args.profile, period=args.period, cycles=args.cycles,
                        warmup_cycles=args.warmup_cycles, seed=args.seed, fmt=args.format,
                        params_source=params_src, plant=plant, sensors=sensors,
                        ideal_sensors=args.ideal_sensors, collector=collector,
                        command="hipsim generate " + " ".join(_argv_of(args)))
    return profile, plant, sensors, collector, config


def _warn_other_period(path, period: float | None) -> None:
    """A designed profile played at another period than its own leaves its limits."""
    from ident.model.profiles import declared_period

    own = declared_period(path)
    if own is not None and period is not None and not math.isclose(period, own, rel_tol=1e-9):
        r = own / period
        print(f"hipsim generate: warning: --period {period:g}: {path} declares period_s = "
              f"{own:g}; played in {period:g} s its speeds scale by {r:.3g}x and its "
              f"accelerations by {r * r:.3g}x, outside the limits it was designed within",
              file=sys.stderr)


def run_config(*, profile: str, period: float, cycles: int, warmup_cycles: int, seed: int,
               fmt: str, params_source: str, plant, sensors, ideal_sensors: bool, collector,
               command: str) -> dict:
    """The frozen generation configuration (``config.json``, schema ``hipsim.generate/1``).

    Args:
        profile: the profile as given (built-in name or CSV path).
        period: [s] cycle period.
        cycles, warmup_cycles: logged and dropped cycles.
        seed: PRNG seed.
        fmt: table format, ``"csv"`` or ``"parquet"``.
        params_source: where the true parameters came from (text).
        plant, sensors: the :class:`~ctrl.rig.plant.PlantConfig` and
            :class:`~ctrl.rig.sensors.SensorConfig` that run.
        ideal_sensors: whether the sensors are ideal.
        collector: the data-collection controller.
        command: the regenerating command line (:func:`command_line`).

    Returns:
        Plain-JSON dict.
    """
    from ctrl.rig.collect import collect_pd_info

    return {
        "schema": SCHEMA,
        "profile": profile, "period_s": float(period), "cycles": int(cycles),
        "warmup_cycles": int(warmup_cycles), "seed": int(seed),
        "format": fmt, "control_rate_hz": 1000.0,
        "true_params_source": params_source,
        "plant": plant.to_dict(), "sensors": sensors.to_dict(),
        "ideal_sensors": bool(ideal_sensors),
        "controller": collect_pd_info(collector),
        "command": command,
    }


def command_line(**options) -> str:
    """The ``hipsim generate`` command that regenerates a run with these option values.

    Args:
        **options: option values by their argparse destination (``cycles=3``,
            ``ideal_sensors=True``, ``true_params=Path(...)``); the others keep their
            defaults. The output directory is written as ``DIR``.

    Returns:
        The command line, e.g. ``"hipsim generate --profile iso14242-walking ... --out DIR"``.

    Raises:
        ValueError: an option name that ``hipsim generate`` does not have.
    """
    parser = argparse.ArgumentParser(prog="hipsim generate")
    add_arguments(parser)
    args = parser.parse_args(["--out", "DIR"])
    unknown = sorted(set(options) - set(vars(args)))
    if unknown:
        raise ValueError(f"command_line: unknown option(s) {unknown}")
    for k, v in options.items():
        setattr(args, k, v)
    return "hipsim generate " + " ".join(_argv_of(args))


def _argv_of(args) -> list[str]:
    period = 1.0 if args.period is None else args.period  # None: a built-in's 1 s
    out = ["--profile", args.profile, "--period", repr(float(period)),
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


def write_files(folder: Path, log, config: dict, fmt: str) -> None:
    """Write ``log.<fmt>``, ``log.json`` and ``config.json`` into the existing ``folder``."""
    from ident.logs.runlog import write_log

    write_log(log, folder / f"log.{fmt}", format=fmt)
    with open(folder / "config.json", "w", encoding="utf-8", newline="") as f:
        f.write(json.dumps(config, indent=2, sort_keys=True, allow_nan=False) + "\n")


@contextlib.contextmanager
def cycle_progress(total: int, enabled: bool = True):
    """A ``progress(done, total)`` callback drawing a bar of cycles on stderr (or nothing)."""
    bar = None
    if enabled:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="cycle", desc="hipsim generate", file=sys.stderr)

    def progress(done: int, n: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        yield progress
    finally:
        if bar is not None:
            bar.close()


def generate(args, progress: bool = True):
    """Simulate and write the run directory; returns (out path, RunLog)."""
    from ctrl.rig.generate import generate_log
    from ident.core.errors import check_output_location

    out = Path(args.out)
    _check_target(out, args.force)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{parent}: the parent folder of --out does not exist")
    check_output_location(out, "--out", is_dir=True)  # before the (long) simulation
    profile, plant, sensors, collector, config = build(args)
    with cycle_progress(args.warmup_cycles + args.cycles, progress) as bar:
        log = generate_log(plant, sensors, profile, args.cycles, args.seed,
                           skip_cycles=args.warmup_cycles, collector=collector, progress=bar,
                           notes=NOTES,
                           extra={"generate": {"schema": SCHEMA, "command": config["command"]}})
    build_run_dir(out, lambda tmp: write_files(tmp, log, config, args.format),
                  lambda: _check_target(out, args.force))
    return out, log


def run(args) -> int:
    import numpy as np

    from ctrl.rig.true_rig import PAPER_TORQUE_MAX

    out, log = generate(args, progress=not args.no_progress)
    tmax = np.asarray(log.tau).max(axis=0) * 1e3
    print(f"wrote {out}/log.{args.format} ({log.n_samples} samples, {args.cycles} cycles, "
          f"seed {args.seed}) and config.json")
    print("measured torque maxima [N mm]: "
          + ", ".join(f"{a:.1f}" for a in tmax)
          + "  (paper: " + ", ".join(f"{1e3 * b:.0f}" for b in PAPER_TORQUE_MAX) + ")")
    return 0
