"""``hipsim identify``: identify a log, validate, and write a run directory.

    hipsim identify DATASET --method wls [--method lm ...] --out RUN_DIR [--force]
                    [--derivatives butter|kalman] [--cutoff-hz auto|HZ] [--holdout-cycles 2]
                    [--no-validation-profile] [--model auto|smooth|stribeck|lugre]
                    [--inverse-model default|stribeck|stribeck-nonlinear]
                    [--prior-rel-std R] [--min-screw-speed 10] [--reversal-guard-s 0]
                    [--no-torque-gains] [--accept-edited-log]

DATASET is a log (``log.csv``/``log.parquet``, or a directory holding exactly one ``log``
table, e.g. the output of ``hipsim generate``). RUN_DIR gets ``params.json`` (the first
method's export, for ``hipsim compare --params``), ``fit_<method>.json``, ``report.md``,
``validation.png`` and ``config.json`` (:func:`experiments.cli.identify_report.write_identify_run`).
Exit status 0 when ``params.json`` was written, 1 when the first fit could not be exported
(NONPHYSICAL: the run directory is still written and ``report.md`` says why), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "identify"
HELP = "identify the model parameters from a log and write params, report and plots"


def _cutoff(text: str):
    if text == "auto":
        return "auto"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected 'auto' or a number [Hz], got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive cutoff [Hz], got {text!r}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", type=Path, help="log table, its stem, or a directory with log.*")
    p.add_argument("--method", action="append", choices=("ls", "wls", "lm", "adam"),
                   help="identification method; repeat for several (default wls; the first "
                        "is exported as params.json; hipsim pipeline runs wls and adam, the "
                        "second as the optax cross-check, which a single identify need not "
                        "pay for)")
    p.add_argument("--out", required=True, type=Path, help="run directory to write")
    p.add_argument("--force", action="store_true",
                   help="replace an existing run directory of an earlier hipsim identify")
    p.add_argument("--derivatives", choices=("butter", "kalman"), default="butter",
                   help="derivative estimator (default %(default)s)")
    p.add_argument("--cutoff-hz", type=_cutoff, default="auto",
                   help="smoothing cutoff [Hz], or 'auto': chosen by cross-validating the "
                        "torque prediction over alternate cycles (default %(default)s)")
    p.add_argument("--holdout-cycles", type=int, default=2,
                   help="last cycles held out for validation (default %(default)s)")
    p.add_argument("--no-validation-profile", action="store_true",
                   help="skip the simulated sinusoid-profile validation run")
    p.add_argument("--validation-profile", default="sinusoid",
                   help="profile of the validation run (default %(default)s)")
    p.add_argument("--model", choices=("auto", "smooth", "stribeck", "lugre"), default="auto",
                   help="friction structure: smooth (the inverse model alone, reversals cut), "
                        "stribeck or lugre (then output error through the closed loop at the "
                        "reversals: needs the collection PD in the sidecar), auto (stribeck "
                        "when the sidecar records the collection PD, else smooth; default)")
    p.add_argument("--inverse-model", choices=("default", "stribeck", "stribeck-nonlinear"),
                   default="default",
                   help="structure of the inverse-model stage (default %(default)s; stribeck "
                        "adds the screw Stribeck excess at a fixed Stribeck velocity; "
                        "stribeck-nonlinear also fits that velocity and the smooth-sign "
                        "width: needs --method lm or adam, meant with --min-screw-speed 0)")
    p.add_argument("--prior-rel-std", type=float, default=0.0,
                   help="Gaussian prior on the base parameters, relative std (default "
                        "%(default)s: no prior; as [identify] prior_rel_std of a config)")
    p.add_argument("--min-screw-speed", type=float, default=10.0,
                   help="fit only samples with every |screw rate| above this [rad/s]; the "
                        "reversals, where the plant sticks and the Stribeck excess lives, are "
                        "left out (default %(default)s; 0: all)")
    p.add_argument("--reversal-guard-s", type=float, default=None,
                   help="with --min-screw-speed, also leave out the samples this close to a "
                        "slower one [s]: the derivative filter smears a reversal's "
                        "acceleration step over a few of its time constants (default 0: "
                        "none; 0.01-0.02 s removes that bias on low-noise data; as "
                        "[identify] reversal_guard_s of a config)")
    p.add_argument("--reversal-guard-ms", type=float, default=None,
                   help="the same in milliseconds (kept for older scripts)")
    p.add_argument("--no-torque-gains", action="store_true",
                   help="do not rescale the three measured torques to a consistent "
                        "calibration before fitting (ident.torque_gain)")
    p.add_argument("--torque-calibration-std", type=float, default=0.01,
                   help="per-motor std of the torque-constant calibration [1]; its common "
                        "part (/ sqrt 3) goes into the intervals (default %(default)s)")
    p.add_argument("--accept-edited-log", action="store_true",
                   help="read a log table whose content no longer matches the table_sha256 "
                        "its sidecar recorded (an edited table; default: refused)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _log_path(ds: Path) -> Path:
    if ds.suffix.lower() == ".tdms":
        raise ValueError(f"{ds}: a TDMS recording; convert it into a log first: hipsim "
                         f"import-tdms {ds} --map MAPPING.json --out DIR, then hipsim identify "
                         "DIR (docs/log-format.md, 'TDMS import')")
    if ds.is_dir():
        found = [ds / n for n in ("log.csv", "log.parquet") if (ds / n).exists()]
        if len(found) != 1:
            raise FileNotFoundError(f"{ds}: expected exactly one of log.csv, log.parquet in "
                                    f"this directory, found {len(found)}")
        return found[0]
    return ds


def _guard_s(args) -> float:
    s, ms = args.reversal_guard_s, args.reversal_guard_ms
    if s is not None and ms is not None:
        raise ValueError("--reversal-guard-s and --reversal-guard-ms: give one of them")
    return s if s is not None else (0.0 if ms is None else ms / 1000.0)


def _prep(args):
    """The :class:`ident.workflow.prepare.PrepConfig` of the options (checked there)."""
    from ident.workflow.prepare import PrepConfig

    return PrepConfig(derivatives=args.derivatives, cutoff_hz=args.cutoff_hz,
                      min_screw_speed=args.min_screw_speed,
                      reversal_guard_s=_guard_s(args),
                      torque_gains=not args.no_torque_gains,
                      torque_calibration_std=args.torque_calibration_std,
                      holdout_cycles=args.holdout_cycles)


def _check_simulator_entries(log, side) -> None:
    """Name the sidecar and key when ``extra.plant`` / ``extra.sensors`` cannot rebuild the rig.

    The report's validation run and torque-gain truth rebuild the simulated rig from these
    entries (``identify_report.plant_of``); a wrong value would otherwise fail deep inside
    that code without naming the file or the key.

    Raises:
        LogFormatError: naming ``side`` and ``extra.plant`` or ``extra.sensors``.
    """
    from experiments.cli.identify_report import plant_of
    from ident.logs.validate import LogFormatError
    from ident.model.params import default_params
    from ident.model.params_io import params_from_json_dict

    extra = log.meta.get("extra") or {}
    tp = log.meta.get("true_params")
    for key in ("plant", "sensors"):
        if key not in extra:
            continue
        try:
            true = params_from_json_dict(tp, f"{side}: true_params") if tp else default_params()
            plant_of({"extra": {key: extra[key]}}, true)
        except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as err:
            raise LogFormatError(side, f"sidecar 'extra.{key}' cannot describe the simulated "
                                 f"rig ({type(err).__name__}: {err}); expected the entry that "
                                 "hipsim generate writes", kind="sidecar_invalid") from None


def _prior(rel_std: float) -> float | None:
    """The ``--prior-rel-std`` value for the library: 0 (no prior) is None there."""
    import math

    if not (math.isfinite(rel_std) and 0 <= rel_std <= 10):
        raise ValueError(f"--prior-rel-std: expected a finite relative std in 0 .. 10 (0: no "
                         f"prior), got {rel_std}")
    return None if rel_std == 0 else rel_std


def _pct(a) -> str:
    return ", ".join(f"{100 * x:.2f} %" for x in a)


def run(args) -> int:
    from experiments.cli.identify_report import check_run_dir, identify_rig_log, write_identify_run
    from ident.core.errors import check_output_location
    from ident.core.runtime import import_in_background
    from ident.fit.solvers import solver_from_name
    from ident.logs.runlog import read_log, sidecar_path

    methods = tuple(args.method or ["wls"])
    dup = sorted({m for m in methods if methods.count(m) > 1})
    if dup:
        raise ValueError(f"--method: {dup} given more than once; each method runs once")
    solvers = tuple(solver_from_name(m) for m in methods)
    prep = _prep(args)  # bad values are named before the log is read
    log_path = _log_path(Path(args.dataset))
    validation_profile = None if args.no_validation_profile else args.validation_profile
    n_stages = (3 + len(methods) + 2 + (2 if validation_profile else 0)
                + (len(prep.cutoff_candidates) + 1 if prep.cutoff_hz == "auto" else 0)
                + (1 if prep.torque_gains else 0))
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=n_stages, desc="hipsim identify", unit="stage", file=sys.stderr)

    from ident.core.compile_profile import mark

    def progress(label: str) -> None:
        mark(label)  # a stage of HIPSIM_COMPILE_PROFILE's table (benchmarks/bench_pipeline.py)
        if bar is not None:
            bar.set_postfix_str(label)
            bar.update(1)

    check_run_dir(Path(args.out), args.force)  # fail before the (long) fit
    check_output_location(args.out, "--out", is_dir=True)
    log = read_log(log_path, accept_edited_table=args.accept_edited_log)
    # the derivative filters need scipy.signal (0.8-1.1 s to import): imported beside the
    # first compiles (cold identify 15.7 -> 15.2 s, five alternating pairs, 2026-12-24)
    import_in_background("scipy.signal")
    _check_simulator_entries(log, sidecar_path(log_path))
    try:
        # the path when it reads back unchanged: the report then names the file
        res = identify_rig_log(log if args.accept_edited_log else log_path, solvers=solvers,
                               prep=prep, model=args.inverse_model,
                               structure=args.model,
                               prior_rel_std=_prior(args.prior_rel_std),
                               validation_profile=validation_profile, progress=progress,
                               source=str(log_path), draw_ahead=True)
    finally:
        if bar is not None:
            bar.close()
    mark("writing the report and figures")
    status = write_identify_run(res, args.out, force=args.force)
    for m in methods:
        print(res.fits[m].summary_table())
        for v in res.validation[m]:
            print(f"validation {v.name} ({m}): NRMS "
                  + ", ".join(f"{100 * x:.2f} %" for x in v.nrms)
                  + "; away from reversals " + ", ".join(f"{100 * x:.2f} %"
                                                          for x in v.nrms_moving))
        print()
    if res.reversal is not None:
        rr = res.reversal
        print(f"output error ({rr.structure}): {rr.oe.message}")
        for n, v, sd in zip(rr.oe.names, rr.oe.values, rr.oe.std, strict=True):
            print(f"  {n:26s} {v:12.6g}  std {'held' if sd != sd else f'{sd:.3g}'}")
        for k, v in rr.validation.items():
            print(f"held-out simulation ({k}): NRMS {100 * v.nrms_total:.2f} %, within 50 ms of "
                  f"reversals {_pct(v.nrms_reversal)}, largest reversal error "
                  f"{', '.join(f'{x:.1f} %' for x in v.reversal_max_pct)} of the peak torque")
        print()
    extra = " reversals.png, friction.png, reversal.json," if res.reversal is not None else ""
    print(f"wrote {args.out}/ (report.md, validation.png,{extra} config.json, fit_*.json)")
    if status.get("params") is not None:
        print(f"hipsim identify: params.json NOT written: {status['params']}", file=sys.stderr)
        return 1
    print(f"params: {args.out}/params.json")
    return 0
