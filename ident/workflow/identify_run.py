"""The library path from a run log to fitted models: :func:`identify_log` -> :class:`IdentifyRun`.

One call does what ``hipsim identify`` does short of the simulator: hold-out split, cutoff
choice, sample selection, torque gains, fits, held-out validation, cutoff sensitivity and the
comparison with a synthetic log's true parameters (``docs/identification.md``, "From a rig
log").
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ident.fit.data import IdentData
from ident.fit.driver import identify
from ident.fit.result import FitResult, Prior
from ident.fit.solvers import (
    LeastSquares,
    Solver,
    WeightedLeastSquares,
    check_solver,
    solver_from_name,
)
from ident.logs.runlog import RunLog, read_log
from ident.logs.validate import LogFormatError
from ident.model.params import Params, default_params
from ident.model.params_io import params_from_json_dict
from ident.model.regressor import (
    IdentSpec,
    linear_coords,
    model_spec,
    nonlinear_values,
    predict_torque_chunked,
)
from ident.model.transmission import lead_per_radian
from ident.workflow.cutoff import CutoffChoice, select_cutoff
from ident.workflow.prepare import (
    LogConsistencyError,
    PrepConfig,
    check_attitude,
    prepare_data,
    screw_speed_min,
)
from ident.workflow.signal import FKError
from ident.workflow.torque_gain import (
    TorqueGains,
    add_calibration_uncertainty,
    calibration_directions,
)

__all__ = ["SCHEMA", "TIMING_WORSE_BY", "Validation", "TruthRow", "IdentifyRun", "identify_log",
           "mapped_truth", "torque_timing_check", "truth_rows", "validate_fit"]

SCHEMA = "hipsim.identify/1"
"""Schema of the run configuration (``IdentifyRun.config``, ``config.json``)."""


@dataclass(frozen=True)
class Validation:
    """Torque prediction of one fit on one validation set.

    Attributes:
        name: "held-out", or the name given with ``extra_validation``.
        n_samples: N.
        rms: (3,) [N m]; nrms: (3,) [1] per screw; nrms_total: [1] all screws.
        nrms_moving: (3,) [1] per screw on the samples where every screw turns faster than
            ``reversal_speed``; moving_fraction: share of such samples.
        t: (N,) [s]; measured, predicted: (N, 3) [N m] (for the plots).
    """

    name: str
    n_samples: int
    rms: np.ndarray
    nrms: np.ndarray
    nrms_total: float
    nrms_moving: np.ndarray
    moving_fraction: float
    t: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray


@dataclass(frozen=True)
class TruthRow:
    """One fitted quantity against the truth (SI, the quantity's unit).

    Attributes:
        name, unit: the quantity; estimate, std: the fit.
        truth: the true rig mapped into the fitted structure (:func:`mapped_truth`).
        structural: the fitted structure's noise-free limit on the same motion (NaN if not
            computed).
        error_pct: 100 (estimate - truth) / |truth|; inside_ci95: truth in the 95 % interval.
    """

    name: str
    unit: str
    estimate: float
    std: float
    truth: float
    structural: float
    error_pct: float
    inside_ci95: bool


@dataclass(frozen=True)
class IdentifyRun:
    """Outcome of :func:`identify_log`.

    Attributes:
        methods: the methods, in order (the first one is the main one).
        fits: method -> :class:`~ident.fit.result.FitResult`.
        validation: method -> list of :class:`Validation` (held-out first, then the extra
            sets in the order given).
        truth: method -> list of :class:`TruthRow`, or None (no true parameters).
        notes: what was skipped or assumed, in words.
        config: plain-JSON description of the inputs and options.
        timings: stage -> wall seconds.
        cutoff: :class:`ident.workflow.cutoff.CutoffChoice` when the cutoff was
            cross-validated.
        gains: :class:`ident.workflow.torque_gain.TorqueGains` when the torques were
            rescaled.
        gains_truth: (3,) the true mean-one torque scales where the caller knows them, else
            None (:func:`identify_log` leaves it None).
        sensitivity: the first method's estimates refitted at the neighbouring candidate
            cutoffs, when the cutoff was cross-validated (plain JSON: ``cutoffs_hz``,
            ``chosen_hz``, ``shift_pct`` quantity -> [%], ``std_pct``,
            ``max_shift_over_std``).
        data: the fitted :class:`~ident.fit.data.IdentData` (selected, rescaled).
        reversal: the output-error stage's result when a caller above ``ident`` ran it
            (``ctrl.sysid.reversal.ReversalRun``; the main fit's ``params`` are then its
            identified parameters); None otherwise.
        checks: the consistency checks of the log (plain JSON), for a report to print:
            ``"timing"``: the torque and load timing used (``torque_timing``,
            ``load_timing``, from the sidecar) and the torque-timing check
            (:func:`torque_timing_check`: ``nrms`` under each timing, ``worse_by``,
            ``warning``); ``"attitude"``:
            :meth:`ident.workflow.prepare.AttitudeCheck.to_json_dict`. None when the checks
            were turned off.
    """

    methods: tuple[str, ...]
    fits: dict
    validation: dict
    truth: dict | None
    notes: tuple[str, ...]
    config: dict
    timings: dict
    cutoff: CutoffChoice | None = None
    gains: TorqueGains | None = None
    gains_truth: np.ndarray | None = None
    sensitivity: dict | None = None
    data: IdentData | None = None
    reversal: object = None
    checks: dict | None = None


TIMING_WORSE_BY = 0.01
"""[1] the stated torque timing "fits clearly worse" when the residual sum of squares of a
weighted least-squares fit under it exceeds the one under the other timing by more than 1 %.
Measured (2026-12-18) on analytic 4-cycle ISO logs with the rig's 5 mN m torque noise, both
timings and two noise seeds each: the wrongly stated timing gave +2.0 to +2.5 %, the right
one -1.9 to -2.5 %; on the shipped simulated-rig log (period torques) the stated timing
gives -4.5 % at 50 Hz and -17 % at 100 Hz. Noisier torques shrink the difference (it is a
signal-to-noise ratio): then no warning is given, as the data cannot tell the timings apart."""


@contextlib.contextmanager
def _fk_names(source: str):
    """Forward-kinematics failures name the log (the sample is named by ``signal``)."""
    try:
        yield
    except FKError as err:
        raise FKError(f"{source}: {err}") from None


def _with_torque_timing(log: RunLog, timing: str) -> RunLog:
    return RunLog(t=log.t, theta=log.theta, tau=log.tau, load=log.load, attitude=log.attitude,
                  ref_q=log.ref_q, ref_load=log.ref_load,
                  meta={**log.meta, "torque_timing": timing})


def torque_timing_check(train_log: RunLog, nominal: Params, cutoff_hz: float,
                        prep: PrepConfig, spec: IdentSpec, stated_data: IdentData) -> dict:
    """Fit the data under both torque timings and compare the residuals.

    A weighted least-squares fit of the linear structure ``spec`` on the fitting samples
    under the sidecar's ``torque_timing`` (``stated_data``, already prepared) and under the
    other one; the stated timing is flagged when its relative residual sum of squares exceeds
    the other's by more than :data:`TIMING_WORSE_BY`.

    Returns:
        Plain JSON: ``stated``, ``other``, ``nrms`` {timing: [1] total NRMS}, ``worse_by``
        (RSS(stated) / RSS(other) - 1), ``warning`` (a sentence, or "").
    """
    stated = train_log.meta["torque_timing"]
    other = "instant" if stated == "period" else "period"
    d_other = prepare_data(_with_torque_timing(train_log, other), nominal, cutoff_hz, prep,
                           spec=spec).data
    nrms = {}
    for timing, d in ((stated, stated_data), (other, d_other)):
        nrms[timing] = float(identify(d, WeightedLeastSquares(), spec=spec,
                                      nominal=nominal).residuals.nrms_total)
    worse = nrms[stated] ** 2 / nrms[other] ** 2 - 1.0
    warning = ""
    if worse > TIMING_WORSE_BY:
        warning = (f"the sidecar's torque_timing = {stated!r} fits clearly worse than "
                   f"{other!r}: the residual sum of squares is {100 * worse:.1f} % larger "
                   f"(NRMS {100 * nrms[stated]:.3f} % vs {100 * nrms[other]:.3f} %); if the "
                   f"drive reports {'sampled' if other == 'instant' else 'period-mean'} "
                   f"torques, set torque_timing = {other!r} (a wrong timing biases the screw "
                   "inertia and the viscous terms by a few %)")
    return {"stated": stated, "other": other, "nrms": nrms, "worse_by": float(worse),
            "limit": TIMING_WORSE_BY, "warning": warning}

def validate_fit(fit: FitResult, data: IdentData, t, name: str,
                 reversal_speed: float) -> Validation:
    """The torque prediction of ``fit`` on ``data``.

    Args:
        fit: a fit.
        data: (N samples) validation data, processed like the fitted data.
        t: (N,) [s] their times.
        name: the set's name.
        reversal_speed: [rad/s] threshold of the "moving" NRMS.

    Returns:
        :class:`Validation`.
    """
    # in the fixed-size chunks of the fit's own prediction: one program for every set
    pred = predict_torque_chunked(fit.params, data.q, data.qd, data.qdd, data.load)
    tau = np.asarray(data.tau)
    r = tau - pred
    rms = np.sqrt(np.mean(r**2, axis=0))
    ref = np.sqrt(np.mean(tau**2, axis=0))
    moving = screw_speed_min(fit.params, data) > reversal_speed
    if moving.any():
        nm = np.sqrt(np.sum(r[moving] ** 2, axis=0) / np.sum(tau[moving] ** 2, axis=0))
    else:
        nm = np.full(3, np.nan)
    return Validation(name=name, n_samples=int(tau.shape[0]), rms=rms, nrms=rms / ref,
                      nrms_total=float(np.sqrt(np.sum(r**2) / np.sum(tau**2))),
                      nrms_moving=nm, moving_fraction=float(moving.mean()), t=np.asarray(t),
                      measured=tau, predicted=pred)


def mapped_truth(true: Params, spec: IdentSpec) -> Params:
    """The true rig in the fitted structure: slider friction folded into the screw terms.

    Args:
        true: :class:`~ident.model.params.Params` of the true rig.
        spec: the fitted selection; the folding applies only when it does not fit slider
            friction itself.

    Returns:
        Params with screw_coulomb + (p/2pi) slider_coulomb, screw_viscous +
        (p/2pi)^2 slider_viscous and zero slider friction.
    """
    fields = {f for f, _ in spec.linear}
    if fields & {"slider_coulomb", "slider_viscous"}:
        return true
    c = float(lead_per_radian(true))
    return true.replace(
        screw_coulomb=np.asarray(true.screw_coulomb) + c * np.asarray(true.slider_coulomb),
        screw_viscous=np.asarray(true.screw_viscous) + c**2 * np.asarray(true.slider_viscous),
        slider_coulomb=np.zeros(3), slider_viscous=np.zeros(3))


def truth_rows(fit: FitResult, true: Params, structural=None) -> list[TruthRow]:
    """Each fitted quantity against the true rig mapped into the fit's structure.

    Args:
        fit: a fit.
        true: the true rig's parameters.
        structural: (K,) the structure's noise-free estimates, or None (NaN in the rows).

    Returns:
        One :class:`TruthRow` per fitted quantity, in the fit's order.
    """
    m = mapped_truth(true, fit.spec)
    tv = np.concatenate([fit.report.beta_from_theta(np.asarray(linear_coords(fit.spec, m))),
                         np.asarray(nonlinear_values(fit.spec, m))])
    rows = []
    for k, name in enumerate(fit.names):
        est, tru = float(fit.theta[k]), float(tv[k])
        lo, hi = fit.ci95[k]
        rows.append(TruthRow(
            name=name, unit=fit.units[k], estimate=est, std=float(fit.std[k]), truth=tru,
            structural=float(structural[k]) if structural is not None else math.nan,
            error_pct=100 * (est - tru) / abs(tru) if tru != 0 else math.nan,
            inside_ci95=bool(lo <= tru <= hi)))
    return rows


def _solvers(solvers) -> tuple[Solver, ...]:
    if solvers is None:
        return (WeightedLeastSquares(),)
    if isinstance(solvers, (str, Solver)):
        solvers = (solvers,)
    out = tuple(solver_from_name(s) if isinstance(s, str) else check_solver(s)
                for s in solvers)
    if not out:
        raise ValueError("solvers: expected at least one solver")
    names = [s.method for s in out]
    if len(set(names)) != len(names):
        raise ValueError(f"solvers: duplicate methods in {names}")
    return out


def _cutoff_sensitivity(fit, choice, cutoff_hz, train_log, nominal, prep, spec, prior):
    """The fit repeated at the candidate cutoffs next to the chosen one (same processing).

    The derivative estimate is the one input error the intervals do not contain; how far
    the estimates move between neighbouring cutoffs is a direct look at its size.
    """
    cands = [float(c) for c in choice.candidates]
    i = cands.index(float(cutoff_hz))
    neigh = [cands[j] for j in (i - 1, i + 1) if 0 <= j < len(cands)]
    solver = LeastSquares() if fit.method == "ls" else WeightedLeastSquares()
    shifts, used = [], []
    for fc in neigh:
        d = prepare_data(train_log, nominal, fc, prep, spec=spec).data
        f = identify(d, solver, spec=spec, nominal=nominal, prior=prior)
        if f.names != fit.names:  # another base: not comparable entry by entry
            continue
        used.append(fc)
        shifts.append(100 * (f.theta - fit.theta) / np.abs(fit.theta))
    sh = np.asarray(shifts).reshape(len(used), len(fit.names))
    std_pct = 100 * fit.std / np.abs(fit.theta)
    ratio = np.max(np.abs(sh), axis=0) / std_pct if used else np.zeros(len(fit.names))
    return {"cutoffs_hz": used, "chosen_hz": float(cutoff_hz),
            "shift_pct": {n: sh[:, k].tolist() for k, n in enumerate(fit.names)},
            "std_pct": std_pct.tolist(), "max_shift_over_std": ratio.tolist()}


def identify_log(log, *, nominal: Params | None = None, model: str = "default",
                 solvers: Sequence[Solver | str] | None = None, prep: PrepConfig | None = None,
                 prior_rel_std: float | None = None,
                 extra_validation: Sequence[tuple[str, RunLog]] = (),
                 progress: Callable[[str], None] | None = None,
                 source: str | None = None, consistency_checks: bool = True,
                 accept_edited_table: bool = False) -> IdentifyRun:
    """Identify a run log with one or more solvers and validate the fits.

    The defaults are those of ``hipsim identify``: the same call gives the same estimates.

    Args:
        log: a :class:`~ident.logs.runlog.RunLog` or the path of a log
            (``.csv``/``.parquet``/stem).
        nominal: nominal :class:`~ident.model.params.Params` (default
            ``ident.default_params()``).
        model: fitted structure, a name from :data:`ident.model.regressor.MODELS`.
        solvers: solver objects (:mod:`ident.fit.solvers`) or method names, one per method
            (default ``(WeightedLeastSquares(),)``); the first is the main one.
        prep: :class:`~ident.workflow.prepare.PrepConfig` (default ``PrepConfig()``).
        prior_rel_std: optional Gaussian prior on the base parameters
            (:class:`~ident.fit.result.Prior` with this relative std).
        extra_validation: (name, RunLog) pairs of further validation runs (e.g. another
            profile), processed like the held-out cycles with the fitting data's gains; the
            second element may also be a function of no arguments that returns the RunLog
            (a run still being simulated in another thread: called when it is needed).
        progress: called with a short label before each stage (host progress reporting).
        source: how the log is named in ``config["source"]`` (default its path, or
            "RunLog").
        consistency_checks: check the measured attitude against the screw angles (a
            disagreement raises LogConsistencyError naming the likely cause) and the torque
            timing against the other one (a note and ``checks["timing"]["warning"]`` when
            the stated one fits clearly worse); results in ``IdentifyRun.checks``.
        accept_edited_table: passed to :func:`ident.logs.runlog.read_log` for a path.

    Returns:
        :class:`IdentifyRun` (``gains_truth`` None).

    Raises:
        FileNotFoundError: no such log. ident.logs.validate.LogFormatError: malformed log
            (also a non-periodic one: identification splits the log into cycles).
        ident.workflow.prepare.LogConsistencyError: the attitude contradicts the screw
            angles (with ``consistency_checks``).
        ident.workflow.signal.FKError: forward kinematics failed (naming the log).
        TypeError: a solver that is not a solver object or name.
        ValueError: bad options (named), too few cycles for the hold-out, too few samples
            left by the selection.
    """
    timings: dict[str, float] = {}
    notes: list[str] = []
    say = progress or (lambda _label: None)
    prep = PrepConfig() if prep is None else prep
    if not isinstance(prep, PrepConfig):
        raise TypeError(f"prep: expected a PrepConfig, got {type(prep).__name__}")
    solver_objs = _solvers(solvers)
    methods = tuple(s.method for s in solver_objs)
    spec = model_spec(model)
    lin_spec = model_spec("default") if spec.nonlinear else spec
    prior = None if prior_rel_std is None else Prior(rel_std=float(prior_rel_std))
    nominal_src = "ident.default_params()" if nominal is None else "custom"
    nominal = default_params() if nominal is None else nominal
    extra_validation = tuple(extra_validation)
    for k, item in enumerate(extra_validation):
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)
                and (isinstance(item[1], RunLog) or callable(item[1]))):
            raise ValueError(f"extra_validation[{k}]: expected a (name, RunLog) pair, got "
                             f"{type(item).__name__}")
    holdout = prep.holdout_cycles

    t0 = time.perf_counter()
    if not isinstance(log, RunLog):
        say("reading log")
        source = str(log) if source is None else source
        log = read_log(log, accept_edited_table=accept_edited_table)
    source = "RunLog" if source is None else source
    if log.meta["profile"]["period_s"] is None:
        raise LogFormatError(source, "the sidecar's profile.period_s is null (a non-periodic "
                             "run): identification splits a log into cycles for the hold-out "
                             "and the cutoff cross-validation; set profile.period_s [s] in the "
                             "sidecar (for a TDMS import: the mapping's profile.period_s)",
                             kind="sidecar_invalid")
    checks = None
    if consistency_checks:
        att = check_attitude(log, nominal, source=source)
        if not att.ok:
            raise LogConsistencyError(att.message)
        checks = {"attitude": att.to_json_dict(),
                  "timing": {"torque_timing": log.meta["torque_timing"],
                             "load_timing": log.meta["load_timing"]}}
    n_cyc = log.cycles()
    if n_cyc - holdout < 1:
        raise ValueError(f"{source}: {n_cyc} whole cycle(s) of {log.meta['profile']['period_s']}"
                         f" s, need at least {holdout + 1} for {holdout} held-out cycle(s) and "
                         "one to fit")
    train_log = log.slice_cycles(0, n_cyc - holdout) if holdout else log
    timings["read"] = time.perf_counter() - t0

    cutoff_choice = None
    cutoff_hz = prep.cutoff_hz
    if cutoff_hz == "auto":
        t0 = time.perf_counter()
        period = float(log.meta["profile"]["period_s"] or 1.0)
        # alternate cycles; a single fitting cycle is split into alternate half cycles
        fold_s = period if n_cyc - holdout >= 2 else period / 2
        with _fk_names(source):
            cutoff_choice = select_cutoff(
                train_log, nominal, prep, spec=lin_spec, fold_s=fold_s,
                progress=lambda label: say(f"cross-validating the derivative cutoff: {label}"))
        cutoff_hz = cutoff_choice.cutoff_hz
        notes.append(f"derivative cutoff {cutoff_hz:g} Hz chosen by cross-validation "
                     f"({cutoff_choice.folds}; table below)")
        timings["cutoff_cv"] = time.perf_counter() - t0
    cutoff_hz = float(cutoff_hz)

    t0 = time.perf_counter()
    say(f"derivatives ({prep.derivatives}, {cutoff_hz:g} Hz)")
    with _fk_names(source):
        fitting = prepare_data(train_log, nominal, cutoff_hz, prep, spec=lin_spec)
    data, gains = fitting.data, fitting.gains
    if prep.min_screw_speed > 0:
        notes.append(f"fit on {data.n_samples} of {fitting.n_processed} samples: those with "
                     f"every screw faster than {prep.min_screw_speed:g} rad/s and none slower "
                     f"within {1e3 * prep.reversal_guard_s:g} ms (velocity reversals "
                     "excluded)")
    if gains is not None:
        say("torque gains")
        notes.append("measured torques rescaled by the relative gains "
                     + ", ".join(f"{v:.5f} +- {e:.5f}" for v, e in zip(gains.scale, gains.std,
                                                                      strict=True))
                     + " (mean kept at 1; their uncertainty is added to the linear fits' "
                     "covariance)")
    timings["derivatives"] = time.perf_counter() - t0
    if checks is not None:
        t0 = time.perf_counter()
        say("torque-timing check")
        checks["timing"].update(torque_timing_check(train_log, nominal, cutoff_hz, prep,
                                                    lin_spec, data))
        if checks["timing"]["warning"]:
            notes.append("WARNING: " + checks["timing"]["warning"])
        timings["timing_check"] = time.perf_counter() - t0
    dhash = f"{log.content_hash()}:cycles[0:{n_cyc - holdout})"

    cal_std = prep.torque_calibration_std / math.sqrt(3.0) if gains is not None else 0.0
    directions = None
    if gains is not None and not spec.nonlinear:
        directions = calibration_directions(data, spec, nominal)  # one for every method
    fits = {}
    for solver in solver_objs:
        m = solver.method
        t0 = time.perf_counter()
        say(f"fit {m}")
        fits[m] = identify(data, solver, spec=spec, nominal=nominal, prior=prior,
                           dataset_hash=f"sha256:{dhash}")
        if directions is not None:
            fits[m] = add_calibration_uncertainty(fits[m], data, cal_std, nominal, directions,
                                                  gains)
        timings[f"fit_{m}"] = time.perf_counter() - t0
    if cal_std > 0 and not spec.nonlinear:
        notes.append(f"intervals include the common torque-calibration uncertainty "
                     f"{100 * cal_std:.3g} % (the mean of three "
                     f"{100 * prep.torque_calibration_std:g} % per-motor errors, which torque "
                     "data cannot reveal)")
    elif prep.torque_calibration_std > 0:
        notes.append("intervals from the noise alone: they do not include the torque-"
                     "calibration error" + (" (a nonlinear spec)" if gains is not None else
                                            " (torque gains off: the per-motor errors bias "
                                            "the shared parameters)"))

    sensitivity = None
    if cutoff_choice is not None and not spec.nonlinear and len(cutoff_choice.candidates) > 1:
        t0 = time.perf_counter()
        say("cutoff sensitivity")
        sensitivity = _cutoff_sensitivity(fits[methods[0]], cutoff_choice, cutoff_hz,
                                          train_log, nominal, prep, lin_spec, prior)
        big = [n for n, r in zip(fits[methods[0]].names, sensitivity["max_shift_over_std"],
                                 strict=True) if r > 1]
        if big:
            notes.append("the neighbouring derivative cutoffs move " + ", ".join(big)
                         + " by more than their std: their intervals do not contain that "
                         "processing error (table 'Sensitivity to the derivative cutoff')")
        timings["cutoff_sensitivity"] = time.perf_counter() - t0

    validation = {m: [] for m in methods}
    if holdout:
        say("validation: held-out cycles")
        with _fk_names(source):
            held = prepare_data(log.slice_cycles(n_cyc - holdout, n_cyc), nominal, cutoff_hz,
                                prep, select=False, gains=gains)
        for m in methods:
            validation[m].append(validate_fit(fits[m], held.data, held.t, "held-out",
                                              prep.reversal_speed))
    else:
        notes.append("no held-out cycles (holdout_cycles = 0): no held-out validation")
    for k, (name, vlog) in enumerate(extra_validation):
        t0 = time.perf_counter()
        say(f"validation: {name}")
        if not isinstance(vlog, RunLog):
            vlog = vlog()
            if not isinstance(vlog, RunLog):
                raise ValueError(f"extra_validation[{k}] ({name}): the function returned "
                                 f"{type(vlog).__name__}, expected a RunLog")
        vd = prepare_data(vlog, nominal, cutoff_hz, prep, select=False, gains=gains)
        for m in methods:
            validation[m].append(validate_fit(fits[m], vd.data, vd.t, name,
                                              prep.reversal_speed))
        timings[f"validation_{name}"] = time.perf_counter() - t0

    truth = None
    if log.meta.get("true_params"):
        true = params_from_json_dict(log.meta["true_params"], source=f"{source}: true_params")
        truth = {m: truth_rows(fits[m], true) for m in methods}
        if "screw_stribeck" not in {f for f, _ in spec.linear} and np.any(
                np.asarray(true.screw_stribeck) > 0):
            notes.append("the true rig has a screw Stribeck excess "
                         f"{np.asarray(true.screw_stribeck).tolist()} N m at "
                         f"{float(true.screw_stribeck_velocity):g} rad/s that the fitted model "
                         "lacks: the fit spreads it over Coulomb, viscous and c_0")
    config = {
        "schema": SCHEMA, "source": source, "log_content_hash": log.content_hash(),
        "log_cycles": int(n_cyc), "methods": list(methods), "model": model,
        "derivatives": prep.derivatives, "cutoff_hz": cutoff_hz,
        "holdout_cycles": int(holdout),
        "extra_validation": [name for name, _ in extra_validation],
        "cutoff_selection": None if cutoff_choice is None else cutoff_choice.to_json_dict(),
        "cutoff_sensitivity": sensitivity,
        "torque_gains": None if gains is None else gains.to_json_dict(),
        "torque_calibration_std": float(prep.torque_calibration_std),
        "prior_rel_std": prior_rel_std, "min_screw_speed_rad_s": float(prep.min_screw_speed),
        "reversal_guard_s": float(prep.reversal_guard_s),
        "reversal_speed_rad_s": float(prep.reversal_speed), "n_fit_samples": data.n_samples,
        "nominal": nominal_src,
        "torque_timing": log.meta["torque_timing"], "load_timing": log.meta["load_timing"],
        "checks": checks,
    }
    return IdentifyRun(methods=methods, fits=fits, validation=validation, truth=truth,
                       notes=tuple(notes), config=config, timings=timings,
                       cutoff=cutoff_choice, gains=gains, sensitivity=sensitivity, data=data,
                       checks=checks)
