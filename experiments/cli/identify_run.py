"""One identification run of a log: fits, validation, truth comparison, run directory.

:func:`identify_dataset` is the experiment logic behind ``hipsim identify`` (and the
pipeline): it reads a log, splits off the last ``holdout_cycles`` cycles, turns both parts into
:class:`~ident.fit.data.IdentData` (:func:`ident.workflow.signal.ident_data_from_log`), fits every
requested method with :func:`ident.fit.driver.identify`, and validates:

- **held-out cycles** of the same log: normalised RMS error (NRMS = RMS(measured - predicted) /
  RMS(measured)) per screw, on all samples and on the samples away from velocity reversals
  (every screw faster than ``reversal_speed``): at a reversal the plant sticks, and the torque
  there is set by the controller, not by the friction law, which the smoothed derivatives
  cannot resolve (the plant's own model misses it by up to twice the Coulomb level);
- **a different profile**: a short closed-loop run of the true rig on ``validation_profile``
  (the log's sidecar ``true_params``, plant and sensor configuration; :mod:`ctrl.rig.closed_loop`),
  processed the same way. Skipped (with a note) for a rig log without true parameters.

Truth comparison (synthetic logs with ``true_params``): per fitted quantity, the estimate, the
truth mapped into the fitted model's structure, the error and whether the truth lies in the
95 % interval. The plant is richer than the fitted model: its sliders' Coulomb and viscous
friction act at the motor as (p / 2 pi) F_s and (p / 2 pi)^2 b_s theta-dot, so the mapped
truth folds them into the screw Coulomb and viscous coefficients (exact for the viscous term;
for the Coulomb term up to the smooth-sign width), and its Stribeck excess, absent from the
default model, has no counterpart. A second column, the *structural* (pseudo-true) value, is
what the fitted structure converges to on noise-free torque of the plant's model along the
same motion: estimate - structural is the error of the data (noise, derivative estimation,
sticking at reversals), structural - mapped is the cost of the model structure.

:func:`write_identify_run` writes ``params.json`` (export of the FIRST method, the file that
``hipsim compare --params`` and the controllers consume), ``fit_<method>.json``,
``report.md``, ``validation.png`` and ``config.json`` into a temporary directory and renames it
into place.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.cli.rundir import build_run_dir
from experiments.cli.rundir import check_run_dir as _check_run_dir
from ident.model.transmission import lead_per_radian

__all__ = [
    "SCHEMA",
    "MODELS",
    "Validation",
    "TruthRow",
    "IdentifyRun",
    "model_spec",
    "mapped_truth",
    "identify_dataset",
    "write_identify_run",
    "check_run_dir",
]

SCHEMA = "hipsim.identify/1"
MODELS = ("default", "stribeck")
"""Fitted model structures: ``default`` (MODEL.md: inertia, eq. 16, screw Coulomb + viscous)
and ``stribeck`` (the same plus the screw Stribeck excess at the nominal Stribeck velocity)."""
REVERSAL_GUARD_S = 0.0
"""[s] default reversal guard of the fit (:func:`ident.workflow.cutoff.moving_mask`): none. On the
simulated rig with ideal sensors a 10-20 ms guard removes the last 0.1-0.2 % of derivative
bias next to the reversals, but with the default sensor noise the samples it drops cost more
precision than the bias it removes (``docs/identification.md``, "Reversal guard")."""


def model_spec(model: str = "default"):
    """The :class:`~ident.model.regressor.IdentSpec` of a model name from :data:`MODELS`."""
    from ident.model.regressor import DEFAULT_LINEAR, IdentSpec, default_spec

    if model == "default":
        return default_spec()
    if model == "stribeck":
        return IdentSpec(linear=DEFAULT_LINEAR + tuple(("screw_stribeck", (i,))
                                                       for i in range(3)))
    raise ValueError(f"model: expected one of {MODELS}, got {model!r}")


@dataclass(frozen=True)
class Validation:
    """Torque prediction of one fit on one validation set.

    Attributes:
        name: "held-out" or "profile:<name>".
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
        truth: the true rig mapped into the fitted structure (module docstring).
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
    """Outcome of :func:`identify_dataset`.

    Attributes:
        methods: the methods, in order (the first one is exported as ``params.json``).
        fits: method -> :class:`~ident.fit.driver.FitResult`.
        validation: method -> list of :class:`Validation` (held-out first, then profile).
        truth: method -> list of :class:`TruthRow`, or None (no true parameters).
        notes: what was skipped or assumed, in words.
        config: plain-JSON description of the inputs and options.
        timings: stage -> wall seconds.
        cutoff: :class:`ident.workflow.cutoff.CutoffChoice` when the cutoff was cross-validated.
        gains: :class:`ident.workflow.torque_gain.TorqueGains` when the torques were rescaled.
        gains_truth: (3,) the true mean-one scales of a synthetic log (from its seed and
            sensor configuration), else None.
        sensitivity: the first method's estimates refitted at the neighbouring candidate
            cutoffs (:func:`_cutoff_sensitivity`), when the cutoff was cross-validated.
    """

    methods: tuple[str, ...]
    fits: dict
    validation: dict
    truth: dict | None
    notes: tuple[str, ...]
    config: dict
    timings: dict
    cutoff: object = None
    gains: object = None
    gains_truth: np.ndarray | None = None
    sensitivity: dict | None = None


def _validate(fit, data, t, name, reversal_speed) -> Validation:
    from ident.model.regressor import predict_torque
    from ident.workflow.cutoff import screw_speed_min

    pred = np.asarray(predict_torque(fit.params, data.q, data.qd, data.qdd, data.load))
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


def mapped_truth(true, spec):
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


def _truth_rows(fit, true, structural) -> list[TruthRow]:
    from ident.model.regressor import linear_coords, nonlinear_values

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


def _plant_of(meta, true):
    """(PlantConfig, SensorConfig) of a synthetic log's sidecar (defaults where absent)."""
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config

    extra = meta.get("extra") or {}
    pd = extra.get("plant") or {}
    plant = default_plant_config(true, friction_law=pd.get("friction_law", "stribeck"),
                                 delay=int(pd.get("delay", 1)),
                                 substeps=int(pd.get("substeps", 6)),
                                 coarse_substeps=int(pd.get("coarse_substeps", 0)))
    for k in ("sign_width", "torque_limit", "hydraulic_tau", "hydraulic_noise", "lugre_sigma0",
              "lugre_sigma1", "coarse_speed", "coarse_omega"):
        if k in pd:
            plant = plant.replace(**{k: pd[k]})
    sensors = SensorConfig.make(**extra["sensors"]) if "sensors" in extra else \
        SensorConfig.default()
    return plant, sensors


def _cutoff_sensitivity(fit, choice, cutoff_hz, train_log, nominal, derivatives, spec, prior,
                        min_screw_speed, gains_on, guard) -> dict:
    """The fit repeated at the candidate cutoffs next to the chosen one (same processing).

    The derivative estimate is the one input error the intervals do not contain; how far
    the estimates move between neighbouring cutoffs, whose cross-validated errors are close
    to the best one's, is a direct look at its size. Returns plain JSON: ``cutoffs_hz``,
    ``shift_pct`` (quantity -> [% change at each neighbour]), ``std_pct`` and
    ``max_shift_over_std`` (per quantity, in the fit's order).
    """
    from ident.fit.driver import identify
    from ident.workflow.cutoff import moving_mask
    from ident.workflow.signal import ident_data_from_log
    from ident.workflow.torque_gain import apply_torque_gains, estimate_torque_gains

    cands = [float(c) for c in choice.candidates]
    i = cands.index(float(cutoff_hz))
    neigh = [cands[j] for j in (i - 1, i + 1) if 0 <= j < len(cands)]
    method = "ls" if fit.method == "ls" else "wls"
    shifts, used = [], []
    for fc in neigh:
        d = ident_data_from_log(train_log, nominal, method=derivatives, cutoff_hz=fc)
        d = d.select(moving_mask(nominal, d, min_screw_speed, guard))
        if gains_on:
            d = apply_torque_gains(d, estimate_torque_gains(d, spec, nominal))
        f = identify(d, method, spec=spec, nominal=nominal, prior=prior)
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


def _true_torque_scales(meta, true) -> np.ndarray:
    """(3,) mean-one scales s_i = (1 / (1 + g_i)) / mean(1 / (1 + g)) of a synthetic log's
    drawn torque gain errors g_i (``ctrl.rig.closed_loop.run_sensor_errors`` with its seed)."""
    import jax

    from ctrl.rig.closed_loop import run_sensor_errors

    _, sensors = _plant_of(meta, true)
    g = np.asarray(run_sensor_errors(sensors, jax.random.PRNGKey(int(meta["seed"]))).torque_gain)
    s = 1.0 / (1.0 + g)
    return s / s.mean()


def _plant_model_params(plant):
    """Params whose ident.dynamics torque is the plant's ("smooth"/"stribeck" laws)."""
    p = plant.params
    if plant.friction_law == "smooth":
        return p
    w = float(plant.sign_width)
    return p.replace(screw_width=w, slider_width=w * float(lead_per_radian(p)))


def _simulate_profile(meta, true, profile_name, period, cycles, seed):
    """A RunLog of ``cycles`` cycles (after one warm-up) of the true rig on a profile."""
    import jax

    import ident
    from ctrl.rig.closed_loop import n_steps_of, simulate, to_runlog
    from ctrl.rig.true_rig import default_collector

    profile = ident.builtin_profile(profile_name, period=period)
    plant, sensors = _plant_of(meta, true)
    ctl = default_collector(profile)
    sim = simulate(plant, ctl, profile, cycles + 1, jax.random.PRNGKey(seed), sensors,
                   chunk_steps=n_steps_of(profile, 1))
    sim = jax.device_get(sim)
    if not np.all(np.isfinite(np.asarray(sim.q))):
        raise ValueError(f"validation run on profile {profile_name!r} diverged")
    return to_runlog(sim, profile, seed=seed, plant_cfg=plant, sensor_cfg=sensors,
                     controller_name=ctl.name, skip_cycles=1,
                     notes="validation run of hipsim identify")


def identify_dataset(log, methods=("wls",), derivatives: str = "butter",
                     cutoff_hz: float | str = "auto", holdout_cycles: int = 2,
                     validation_profile: str | None = "sinusoid", nominal=None,
                     progress: Callable[[str], None] | None = None, *, model: str = "default",
                     prior_rel_std: float | None = None, min_screw_speed: float = 10.0,
                     reversal_speed: float = 5.0, validation_cycles: int = 2,
                     validation_seed: int = 1, torque_gains: bool = True,
                     cutoff_candidates=None,
                     torque_calibration_std: float = 0.01,
                     reversal_guard_s: float = REVERSAL_GUARD_S) -> IdentifyRun:
    """Identify a log with one or more methods and validate the fits (module docstring).

    Args:
        log: a :class:`~ident.logs.runlog.RunLog` or the path of a log (``.csv``/``.parquet``/stem).
        methods: non-empty sequence from ``ident.fit.driver.METHODS``; the first is the main one.
        derivatives: "butter" or "kalman" (:func:`ident.workflow.signal.ident_data_from_log`).
        cutoff_hz: [Hz] smoothing cutoff of the derivatives, or ``"auto"``: chosen by
            two-fold cross-validation of the torque prediction on the fitting cycles
            (:func:`ident.workflow.cutoff.select_cutoff`, among ``cutoff_candidates``; alternate
            cycles, or alternate half cycles when a single cycle is fitted).
        holdout_cycles: last whole cycles kept out of the fit for validation (0: none).
        validation_profile: built-in profile of the different-profile validation run, or
            None to skip it (also skipped when the log has no ``true_params``).
        nominal: nominal :class:`~ident.model.params.Params` (default ``ident.default_params()``).
        progress: called with a short label before each stage (host progress reporting).
        model: fitted structure, see :data:`MODELS`.
        prior_rel_std: optional Gaussian prior on the base parameters
            (:class:`ident.fit.driver.Prior` with this relative std).
        min_screw_speed: [rad/s] fit only the samples where every screw turns faster than
            this (0: all samples); velocity reversals are where the plant sticks.
        reversal_speed: [rad/s] threshold of the "moving" validation NRMS.
        validation_cycles: cycles of the different-profile run (after one warm-up cycle).
        validation_seed: PRNG seed of that run.
        torque_gains: first make the three torque measurements consistent
            (:func:`ident.workflow.torque_gain.estimate_torque_gains` on the fitting samples; the same
            scales are applied to the validation data).
        cutoff_candidates: [Hz] cutoffs tried by ``"auto"`` (default
            ``ident.workflow.cutoff.CUTOFF_CANDIDATES``).
        torque_calibration_std: [1] per-motor std of the torque-constant calibration (1 %
            by default: a calibrated drive). With ``torque_gains`` only the common error,
            this / sqrt(3), remains, and it is added to every linear fit's covariance
            (:func:`ident.workflow.torque_gain.add_calibration_uncertainty`, which also adds the
            estimated relative gains' uncertainty); 0: no common part.
        reversal_guard_s: [s] with ``min_screw_speed``, also leave out the samples this close
            to a slower one (:func:`ident.workflow.cutoff.moving_mask`; default
            :data:`REVERSAL_GUARD_S`).

    Returns:
        :class:`IdentifyRun`.

    Raises:
        FileNotFoundError: no such log. ident.logs.runlog.LogFormatError: malformed log.
        ValueError: bad options (named), too few cycles for the hold-out, no samples left
            after ``min_screw_speed``.
    """
    import ident
    from ident.fit.driver import METHODS, Prior, identify
    from ident.logs.runlog import RunLog, read_log
    from ident.model.params_io import params_from_json_dict
    from ident.workflow.cutoff import moving_mask
    from ident.workflow.signal import ident_data_from_log

    timings: dict[str, float] = {}
    notes: list[str] = []
    say = progress or (lambda _label: None)
    methods = tuple(methods)
    if not methods:
        raise ValueError("methods: expected at least one method")
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"method: expected one of {METHODS}, got {m!r}")
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods: duplicate entries in {list(methods)}")
    if not (cutoff_hz == "auto" or (isinstance(cutoff_hz, (int, float))
                                    and not isinstance(cutoff_hz, bool)
                                    and math.isfinite(cutoff_hz) and cutoff_hz > 0)):
        raise ValueError(f"cutoff_hz: expected a positive number [Hz] or 'auto', got "
                         f"{cutoff_hz!r}")
    if not (math.isfinite(torque_calibration_std) and torque_calibration_std >= 0):
        raise ValueError(f"torque_calibration_std: expected a finite value >= 0, got "
                         f"{torque_calibration_std}")
    if derivatives not in ("butter", "kalman"):
        raise ValueError(f"derivatives: expected 'butter' or 'kalman', got {derivatives!r}")
    if not (isinstance(holdout_cycles, int) and holdout_cycles >= 0):
        raise ValueError(f"holdout_cycles: expected an integer >= 0, got {holdout_cycles!r}")
    if not (math.isfinite(min_screw_speed) and min_screw_speed >= 0):
        raise ValueError(f"min_screw_speed: expected a finite value >= 0 rad/s, got "
                         f"{min_screw_speed}")
    if not (math.isfinite(reversal_guard_s) and reversal_guard_s >= 0):
        raise ValueError(f"reversal_guard_s: expected a finite value >= 0 s, got "
                         f"{reversal_guard_s}")
    spec = model_spec(model)
    prior = None if prior_rel_std is None else Prior(rel_std=float(prior_rel_std))
    nominal_src = "ident.default_params()" if nominal is None else "custom"
    nominal = ident.default_params() if nominal is None else nominal

    t0 = time.perf_counter()
    say("reading log")
    source = "RunLog"
    if not isinstance(log, RunLog):
        source = str(log)
        log = read_log(log)
    n_cyc = log.cycles()
    if n_cyc - holdout_cycles < 1:
        raise ValueError(f"{source}: {n_cyc} whole cycle(s) of {log.meta['profile']['period_s']}"
                         f" s, need at least {holdout_cycles + 1} for {holdout_cycles} held-out "
                         "cycle(s) and one to fit")
    train_log = log.slice_cycles(0, n_cyc - holdout_cycles) if holdout_cycles else log
    guard = int(round(reversal_guard_s * float(log.sample_rate)))
    timings["read"] = time.perf_counter() - t0

    cutoff_choice = None
    if cutoff_hz == "auto":
        from ident.workflow.cutoff import CUTOFF_CANDIDATES, select_cutoff

        t0 = time.perf_counter()
        period = float(log.meta["profile"]["period_s"] or 1.0)
        # alternate cycles; a single fitting cycle is split into alternate half cycles
        fold_s = period if n_cyc - holdout_cycles >= 2 else period / 2
        cutoff_choice = select_cutoff(
            train_log, nominal, CUTOFF_CANDIDATES if cutoff_candidates is None
            else cutoff_candidates, method=derivatives, spec=model_spec("default")
            if spec.nonlinear else spec, min_screw_speed=min_screw_speed, fold_s=fold_s,
            reversal_guard=guard,
            progress=lambda label: say(f"cross-validating the derivative cutoff: {label}"))
        cutoff_hz = cutoff_choice.cutoff_hz
        notes.append(f"derivative cutoff {cutoff_hz:g} Hz chosen by cross-validation "
                     f"({cutoff_choice.folds}; table below)")
        timings["cutoff_cv"] = time.perf_counter() - t0
    cutoff_hz = float(cutoff_hz)

    t0 = time.perf_counter()
    say(f"derivatives ({derivatives}, {cutoff_hz:g} Hz)")

    def prep(lg):
        d = ident_data_from_log(lg, nominal, method=derivatives, cutoff_hz=cutoff_hz)
        n0 = (lg.n_samples - d.n_samples) // 2
        return d, np.asarray(lg.t)[n0:n0 + d.n_samples]

    data, _ = prep(train_log)
    held = prep(log.slice_cycles(n_cyc - holdout_cycles, n_cyc)) if holdout_cycles else None
    if min_screw_speed > 0:
        keep = moving_mask(nominal, data, min_screw_speed, guard)
        if keep.sum() < 100:
            raise ValueError(f"min_screw_speed = {min_screw_speed} rad/s with a reversal guard "
                             f"of {reversal_guard_s:g} s leaves {keep.sum()} of "
                             f"{data.n_samples} samples; need at least 100")
        notes.append(f"fit on {int(keep.sum())} of {data.n_samples} samples: those with every "
                     f"screw faster than {min_screw_speed:g} rad/s and none slower within "
                     f"{1e3 * reversal_guard_s:g} ms (velocity reversals excluded)")
        data = data.select(keep)
    timings["derivatives"] = time.perf_counter() - t0
    gains = None
    if torque_gains:
        from ident.workflow.torque_gain import apply_torque_gains, estimate_torque_gains

        t0 = time.perf_counter()
        say("torque gains")
        gains = estimate_torque_gains(data, model_spec("default") if spec.nonlinear else spec,
                                      nominal)
        data = apply_torque_gains(data, gains)
        if held is not None:
            held = (apply_torque_gains(held[0], gains), held[1])
        notes.append("measured torques rescaled by the relative gains "
                     + ", ".join(f"{v:.5f} +- {e:.5f}" for v, e in zip(gains.scale, gains.std,
                                                                      strict=True))
                     + " (mean kept at 1; their uncertainty is added to the linear fits' "
                     "covariance)")
        timings["torque_gains"] = time.perf_counter() - t0
    dhash = f"{log.content_hash()}:cycles[0:{n_cyc - holdout_cycles})"

    cal_std = torque_calibration_std / math.sqrt(3.0) if gains is not None else 0.0
    directions = None
    if gains is not None and not spec.nonlinear:
        from ident.workflow.torque_gain import add_calibration_uncertainty, calibration_directions

        directions = calibration_directions(data, spec, nominal)  # one for every method
    fits = {}
    for m in methods:
        t0 = time.perf_counter()
        say(f"fit {m}")
        fits[m] = identify(data, m, spec=spec, nominal=nominal, prior=prior,
                           dataset_hash=f"sha256:{dhash}")
        if directions is not None:
            fits[m] = add_calibration_uncertainty(fits[m], data, cal_std, nominal, directions,
                                                  gains)
        timings[f"fit_{m}"] = time.perf_counter() - t0
    if cal_std > 0 and not spec.nonlinear:
        notes.append(f"intervals include the common torque-calibration uncertainty "
                     f"{100 * cal_std:.3g} % (the mean of three {100 * torque_calibration_std:g}"
                     " % per-motor errors, which torque data cannot reveal)")
    elif torque_calibration_std > 0:
        notes.append("intervals from the noise alone: they do not include the torque-"
                     "calibration error" + (" (a nonlinear spec)" if gains is not None else
                                            " (torque gains off: the per-motor errors bias "
                                            "the shared parameters)"))

    sensitivity = None
    if cutoff_choice is not None and not spec.nonlinear and len(cutoff_choice.candidates) > 1:
        t0 = time.perf_counter()
        say("cutoff sensitivity")
        sensitivity = _cutoff_sensitivity(
            fits[methods[0]], cutoff_choice, cutoff_hz, train_log, nominal, derivatives, spec,
            prior, min_screw_speed, gains is not None, guard)
        big = [n for n, r in zip(fits[methods[0]].names, sensitivity["max_shift_over_std"],
                                 strict=True) if r > 1]
        if big:
            notes.append("the neighbouring derivative cutoffs move " + ", ".join(big)
                         + " by more than their std: their intervals do not contain that "
                         "processing error (table 'Sensitivity to the derivative cutoff')")
        timings["cutoff_sensitivity"] = time.perf_counter() - t0

    validation = {m: [] for m in methods}
    if held is not None:
        say("validation: held-out cycles")
        for m in methods:
            validation[m].append(_validate(fits[m], held[0], held[1], "held-out",
                                           reversal_speed))
    else:
        notes.append("no held-out cycles (holdout_cycles = 0): no held-out validation")

    true = None
    if log.meta.get("true_params"):
        true = params_from_json_dict(log.meta["true_params"], source=f"{source}: true_params")
    if validation_profile is not None and true is None:
        notes.append(f"different-profile validation ({validation_profile}) skipped: the log has "
                     "no true_params to simulate the rig with")
    elif validation_profile is not None:
        t0 = time.perf_counter()
        say(f"validation: simulate {validation_cycles} cycle(s) of {validation_profile}")
        vlog = _simulate_profile(log.meta, true, validation_profile,
                                 float(log.meta["profile"]["period_s"] or 1.0),
                                 validation_cycles, validation_seed)
        vd, vt = prep(vlog)
        if gains is not None:
            vd = apply_torque_gains(vd, gains)
        for m in methods:
            validation[m].append(_validate(fits[m], vd, vt, f"profile:{validation_profile}",
                                           reversal_speed))
        timings["validation_profile"] = time.perf_counter() - t0

    truth = None
    gains_truth = None
    if true is not None and gains is not None and log.meta.get("seed") is not None:
        gains_truth = _true_torque_scales(log.meta, true)
    if true is not None:
        say("truth comparison")
        structural = None
        if not spec.nonlinear:
            from ident.model.regressor import predict_torque

            plant, _ = _plant_of(log.meta, true)
            if plant.friction_law == "lugre":
                notes.append("structural values not computed: the plant's LuGre friction has "
                             "no Params torque")
            else:
                pm = _plant_model_params(plant)
                tau_pm = np.asarray(predict_torque(pm, data.q, data.qd, data.qdd, data.load))
                structural = identify(data._replace(tau=tau_pm), "ls", spec=spec,
                                      nominal=nominal).theta
        truth = {m: _truth_rows(fits[m], true, structural) for m in methods}
        if "screw_stribeck" not in {f for f, _ in spec.linear} and np.any(
                np.asarray(true.screw_stribeck) > 0):
            notes.append("the true rig has a screw Stribeck excess "
                         f"{np.asarray(true.screw_stribeck).tolist()} N m at "
                         f"{float(true.screw_stribeck_velocity):g} rad/s that the fitted model "
                         "lacks: the fit spreads it over Coulomb, viscous and c_0")
    config = {
        "schema": SCHEMA, "source": source, "log_content_hash": log.content_hash(),
        "log_cycles": int(n_cyc), "methods": list(methods), "model": model,
        "derivatives": derivatives, "cutoff_hz": float(cutoff_hz),
        "holdout_cycles": int(holdout_cycles), "validation_profile": validation_profile,
        "validation_cycles": int(validation_cycles), "validation_seed": int(validation_seed),
        "cutoff_selection": None if cutoff_choice is None else cutoff_choice.to_json_dict(),
        "cutoff_sensitivity": sensitivity,
        "torque_gains": None if gains is None else {
            **gains.to_json_dict(),
            "truth_scale": None if gains_truth is None else gains_truth.tolist()},
        "torque_calibration_std": float(torque_calibration_std),
        "prior_rel_std": prior_rel_std, "min_screw_speed_rad_s": float(min_screw_speed),
        "reversal_guard_s": float(reversal_guard_s),
        "reversal_speed_rad_s": float(reversal_speed), "n_fit_samples": data.n_samples,
        "nominal": nominal_src,
    }
    return IdentifyRun(methods=methods, fits=fits, validation=validation, truth=truth,
                       notes=tuple(notes), config=config, timings=timings,
                       cutoff=cutoff_choice, gains=gains, gains_truth=gains_truth,
                       sensitivity=sensitivity)


# --------------------------------------------------------------------------------- output


def check_run_dir(out: Path, force: bool) -> None:
    """Refuse an existing ``out`` unless ``force`` and it is an earlier identify run / empty.

    Raises:
        FileExistsError: naming the directory and what to do.
    """
    _check_run_dir(out, force, "config.json", SCHEMA, "hipsim identify")


def _fmt_pct(a) -> str:
    return ", ".join(f"{100 * x:.2f} %" for x in np.asarray(a))


def _report(run: IdentifyRun, exports: dict) -> str:
    from ident.fit.driver import IdentCode

    lines = ["# hipsim identify", "", f"Log: `{run.config['source']}` "
             f"(content hash {run.config['log_content_hash'][:16]}..., "
             f"{run.config['log_cycles']} cycles); model `{run.config['model']}`; derivatives "
             f"{run.config['derivatives']} at {run.config['cutoff_hz']:g} Hz; "
             f"{run.config['holdout_cycles']} held-out cycle(s); "
             f"{run.config['n_fit_samples']} fitted samples.", ""]
    if run.notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in run.notes] + [""]
    if run.cutoff is not None:
        lines += ["## Derivative cutoff (cross-validation)", "",
                  f"{run.cutoff.folds}; samples as fitted (every screw faster than "
                  f"{run.config['min_screw_speed_rad_s']:g} rad/s). `ident.workflow.cutoff` explains "
                  "the trade-off.", "", "```", run.cutoff.table(), "```", ""]
    if run.gains is not None:
        g = run.gains
        lines += ["## Torque gains", "",
                  "Relative calibration of the three torque measurements "
                  "(`ident.workflow.torque_gain`): tau_i is multiplied by scale_i before fitting; the "
                  "mean scale is fixed at 1 (torque data cannot check the overall torque "
                  "constant).", ""]
        if run.gains_truth is None:
            lines += ["| motor | scale | std |", "|---|---|---|"]
            lines += [f"| {i + 1} | {g.scale[i]:.5f} | {g.std[i]:.5f} |" for i in range(3)]
        else:
            lines += ["| motor | scale | std | truth (from the log's seed) |", "|---|---|---|---|"]
            lines += [f"| {i + 1} | {g.scale[i]:.5f} | {g.std[i]:.5f} | "
                      f"{run.gains_truth[i]:.5f} |" for i in range(3)]
        lines.append("")
    if run.sensitivity is not None and run.sensitivity["cutoffs_hz"]:
        sv = run.sensitivity
        fit = run.fits[run.methods[0]]
        cols = " | ".join(f"at {c:g} Hz" for c in sv["cutoffs_hz"])
        lines += ["## Sensitivity to the derivative cutoff", "",
                  f"{run.methods[0]} refitted at the neighbouring candidate cutoffs (change of "
                  f"each estimate in %, against its std in % at {sv['chosen_hz']:g} Hz). A "
                  "shift larger than the std is processing error the interval does not "
                  "contain.", "", f"| quantity | {cols} | std | max shift / std |",
                  "|---|" + "---|" * (len(sv["cutoffs_hz"]) + 2)]
        for k, n in enumerate(fit.names):
            vals = " | ".join(f"{v:+.2f} %" for v in sv["shift_pct"][n])
            lines.append(f"| {n} | {vals} | {sv['std_pct'][k]:.2f} % | "
                         f"{sv['max_shift_over_std'][k]:.2f} |")
        lines.append("")
    lines += ["## Validation (NRMS per screw)", "",
              f"'moving': samples with every screw faster than "
              f"{run.config['reversal_speed_rad_s']:g} rad/s (no velocity reversal).", "",
              "| method | set | N | NRMS screw 1, 2, 3 | total | NRMS moving | moving share |",
              "|---|---|---|---|---|---|---|"]
    for m in run.methods:
        fr = run.fits[m].residuals
        lines.append(f"| {m} | fitted data | {run.fits[m].n_samples} | {_fmt_pct(fr.nrms)} | "
                     f"{100 * fr.nrms_total:.2f} % | | |")
        for v in run.validation[m]:
            lines.append(f"| {m} | {v.name} | {v.n_samples} | {_fmt_pct(v.nrms)} | "
                         f"{100 * v.nrms_total:.2f} % | {_fmt_pct(v.nrms_moving)} | "
                         f"{100 * v.moving_fraction:.1f} % |")
    lines.append("")
    if run.truth is not None:
        lines += ["## Truth comparison", "",
                  "truth: the true rig mapped into the fitted structure (slider friction folded "
                  "into the screw terms); structural: the fitted structure's noise-free limit on "
                  "the same motion (estimate - structural = data error, structural - truth = "
                  "model-structure error).", ""]
        for m in run.methods:
            rows = run.truth[m]
            inside = sum(r.inside_ci95 for r in rows)
            lines += [f"### {m} ({inside} of {len(rows)} truths inside the 95 % interval)", "",
                      "| quantity | unit | estimate | std | truth | error | in 95 % CI | "
                      "structural |", "|---|---|---|---|---|---|---|---|"]
            for r in rows:
                lines.append(f"| {r.name} | {r.unit} | {r.estimate:.6g} | {r.std:.3g} | "
                             f"{r.truth:.6g} | {r.error_pct:+.2f} % | "
                             f"{'yes' if r.inside_ci95 else 'no'} | {r.structural:.6g} |")
            lines.append("")
    lines += ["## Fits", ""]
    for m in run.methods:
        f = run.fits[m]
        lines += [f"### {m}", "", f"export: {exports[m]}", "", "```", f.summary_table(), "```",
                  ""]
        if f.code == IdentCode.NONPHYSICAL:
            lines += ["This fit is NONPHYSICAL and is not exported (ident.export refuses it). "
                      "Try `--prior-rel-std 0.5`, a higher `--min-screw-speed`, another method, or "
                      "data that excite the weak directions.", ""]
    return "\n".join(lines) + "\n"


def _plot(run: IdentifyRun, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m0 = run.methods[0]
    sets = run.validation[m0]
    if not sets:
        fig, ax = plt.subplots(figsize=(6, 2))
        ax.text(0.5, 0.5, "no validation data", ha="center", va="center")
        ax.set_axis_off()
        fig.savefig(path, dpi=80)
        plt.close(fig)
        return
    fig, axes = plt.subplots(3, len(sets), figsize=(6 * len(sets), 7.5), squeeze=False,
                             sharex="col")
    for j, v in enumerate(sets):
        for i in range(3):
            ax = axes[i, j]
            ax.plot(v.t, 1e3 * v.measured[:, i], lw=0.8, color="0.3", label="measured")
            for m in run.methods:
                vm = next(x for x in run.validation[m] if x.name == v.name)
                ax.plot(vm.t, 1e3 * vm.predicted[:, i], lw=0.9,
                        label=f"{m} (NRMS {100 * vm.nrms[i]:.1f} %)")
            ax.set_ylabel(f"tau{i + 1} [N mm]")
            ax.legend(fontsize=7, loc="upper right")
            if i == 0:
                ax.set_title(v.name)
        axes[2, j].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_identify_run(run: IdentifyRun, out_dir, force: bool = False) -> dict:
    """Write the run directory atomically (module docstring).

    Args:
        run: the result of :func:`identify_dataset`.
        out_dir: RUN_DIR; its parent must exist.
        force: replace an existing RUN_DIR of an earlier identify run (or an empty one).

    Returns:
        ``{"params": reason-or-None, method: reason-or-None}``: None where the export was
        written, else why not (NONPHYSICAL or failed fits are not exported).

    Raises:
        FileExistsError: RUN_DIR exists (see :func:`check_run_dir`).
        FileNotFoundError: the parent folder does not exist.
    """
    from ident.fit.export import export_fit
    from ident.model.params_io import ParamsFileError

    out = Path(out_dir)
    check_run_dir(out, force)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{parent}: the parent folder of the run directory does not "
                                "exist")
    status: dict = {}

    def fill(tmp: Path) -> None:
        for k, m in enumerate(run.methods):
            targets = [tmp / f"fit_{m}.json"] + ([tmp / "params.json"] if k == 0 else [])
            for tgt in targets:
                key = "params" if tgt.name == "params.json" else m
                try:
                    export_fit(run.fits[m], tgt, "json")
                    status[key] = None
                except (ValueError, ParamsFileError) as err:
                    status[key] = str(err)
        exports = {m: f"fit_{m}.json" if status[m] is None else f"not written: {status[m]}"
                   for m in run.methods}
        (tmp / "report.md").write_text(_report(run, exports), encoding="utf-8")
        _plot(run, tmp / "validation.png")
        cfg = {**run.config, "timings_s": run.timings,
               "exports": {k: ("written" if v is None else v) for k, v in status.items()},
               "results": {m: _result_summary(run, m) for m in run.methods}}
        from ident.core.version import software_version

        cfg["software"] = {"name": "hipsim", "version": software_version()}
        (tmp / "config.json").write_text(json.dumps(cfg, indent=2, allow_nan=False,
                                                    default=_json_default) + "\n",
                                         encoding="utf-8")

    build_run_dir(out, fill, lambda: check_run_dir(out, force))
    return status


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _finite(a):
    a = np.asarray(a, dtype=np.float64)
    return [None if not np.isfinite(x) else float(x) for x in a.reshape(-1)]


def _result_summary(run: IdentifyRun, m: str) -> dict:
    f = run.fits[m]
    out = {"code": f.code.name, "elapsed_s": float(f.elapsed_s),
           "nrms_fitted": _finite(f.residuals.nrms),
           "validation": {v.name: {"nrms": _finite(v.nrms), "nrms_moving": _finite(
               v.nrms_moving)} for v in run.validation[m]}}
    if run.truth is not None:
        out["truth"] = [{"name": r.name, "estimate": r.estimate, "truth": r.truth,
                         "error_pct": None if not np.isfinite(r.error_pct) else r.error_pct,
                         "inside_ci95": r.inside_ci95} for r in run.truth[m]]
    return out
