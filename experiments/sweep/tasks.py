"""The task function: a batch of points in, one result row per point out.

:func:`run_task` is a pure function of its inputs (the spec's settings and the points) apart
from the timing columns: the same points give the same numbers in any process, which is
what lets the executors (``experiments.sweep.executors``) run it in-process or on Ray. It
calls the library's stage functions (:func:`ctrl.rig.generate.generate_log`,
:func:`ident.workflow.identify_run.identify_log`,
:func:`ctrl.compare.comparison.run_comparison`), never the CLI.

A point that raises is retried once (``[run] retries``) and then recorded with
``status = "error"`` and the message; the other points of the batch go on.

Batches: least squares on exact motion fits every seed of a task in one vmapped call
(:func:`_exact_ls_batch`); on the simulated rig with ``[generate] vmap = true`` the seeds of
a task are simulated in one vmapped closed-loop run (:func:`_rig_logs`) and the later
stages run per point on their logs. A point of such a batch that fails is retried alone
(its own ``generate_log``), so retries stay per point.
"""

from __future__ import annotations

import os
import re
import socket
import time
import traceback

import numpy as np

__all__ = ["run_task", "base_row", "column_name", "TIMING_PREFIX", "NON_RESULT_COLUMNS"]

TIMING_PREFIX = "time_"
NON_RESULT_COLUMNS = ("pid", "host")
"""Columns that say where and how fast a row was computed, not what it found: they differ
between runs; every other numeric column is a pure function of the spec and the point."""


def column_name(prefix: str, name: str) -> str:
    """``prefix__name`` with the quantity name in lower case, non-alphanumerics as ``_``."""
    return f"{prefix}__{re.sub(r'[^0-9a-zA-Z]+', '_', name).strip('_').lower()}"


def run_task(settings: dict, points: list[dict], compile_cache: str | None = None,
             task_index: int = 0) -> list[dict]:
    """Run the spec's stages on each point of one batch.

    Args:
        settings: :meth:`experiments.sweep.spec.SweepSpec.settings` (plain JSON).
        points: dicts with ``index``, ``key`` and ``axes`` (every axis); those of one task
            differ only in the seed.
        compile_cache: folder of JAX's persistent compile cache, or None (off); the same for
            every worker, so a program compiled once is loaded by the others.
        task_index: the task's number, recorded in each row.

    Returns:
        One row (flat dict of str/int/float/bool) per point, in order.
    """
    from ident.core.runtime import ENV_CACHE, enable_compile_cache

    enable_compile_cache({ENV_CACHE: compile_cache or "off"})
    exact = settings["generate"]["source"] == "exact"
    if exact and "identify" in settings["stages"] and points[0]["axes"]["method"] == "ls":
        return _exact_ls_batch(settings, points, task_index)
    if not exact and settings["generate"].get("vmap", False):
        return _rig_batch(settings, points, task_index)
    return [_with_retries(settings, p, task_index) for p in points]


def base_row(settings: dict, p: dict, task_index: int) -> dict:
    """The columns every row has: the point, the spec hash, the axes, status, versions."""
    import jax

    from ident.core.version import software_version

    return {"point": int(p["index"]), "point_key": p["key"], "task": int(task_index),
            "spec_hash": settings["spec_hash"], **p["axes"], "status": "ok", "error": "",
            "attempts": 1, "software_version": software_version(),
            "jax_version": jax.__version__, "host": socket.gethostname(), "pid": os.getpid()}


def _with_retries(settings, p, task_index, log=None, generate_s: float = 0.0) -> dict:
    """One point, retried; ``log``: its log from a vmapped batch run (the first attempt
    uses it, or raises it when it is the exception of that seed), ``generate_s`` its share
    of that run's wall time."""
    tries = 1 + int(settings.get("retries", 1))
    for attempt in range(1, tries + 1):
        row = base_row(settings, p, task_index)
        row["attempts"] = attempt
        t0 = time.perf_counter()
        try:
            if attempt == 1 and log is not None:
                if isinstance(log, Exception):
                    raise log
                row.update(_rig_point(settings, p["axes"], log=log, generate_s=generate_s))
            else:
                row.update(_point(settings, p["axes"]))
        except Exception as err:  # recorded: the sweep goes on (module docstring)
            if attempt < tries:
                continue
            row = base_row(settings, p, task_index)
            row.update(status="error", attempts=attempt,
                       error=f"{type(err).__name__}: {err}"[:2000],
                       traceback=traceback.format_exc()[-4000:])
        row[f"{TIMING_PREFIX}point_s"] = time.perf_counter() - t0 + (
            generate_s if attempt == 1 and log is not None else 0.0)
        return _keep(settings, row)
    raise AssertionError("unreachable")  # pragma: no cover


_GROUPS = {"estimates": ("est__", "std__", "std_noise__", "crb__", "truth__",
                         "quantity_"),
           "errors": ("err_pct__",), "coverage": ("in95__", "in95_noise__"),
           "gains": ("gain_", "common_factor"),
           "validation": ("heldout_nrms", "cutoff_hz", "fit_code", "fit_message"),
           "tracking": ("rms_m2_deg", "max_m2_deg", "reversal_m2_deg", "rms_ratio",
                        "tau_rms_max", "saturation_max", "mismatch_deg", "draw_"),
           "timings": (TIMING_PREFIX,)}


def _keep(settings, row: dict) -> dict:
    """Drop the column groups that ``[outputs] keep`` does not list."""
    drop = tuple(p for g, ps in _GROUPS.items() if g not in settings["outputs"]["keep"]
                 for p in ps)
    return {k: v for k, v in row.items() if not (drop and k.startswith(drop))}


def _sensors(settings, axes):
    from ctrl.rig.sensors import SensorConfig

    base = SensorConfig.ideal() if settings["generate"]["ideal_sensors"] else (
        SensorConfig.default())
    return SensorConfig.make(**{**base.to_dict(), "torque_noise": float(axes["torque_noise"]),
                                "torque_gain_error": float(axes["torque_gain_error"])})


def _point(settings, axes) -> dict:
    if settings["generate"]["source"] == "exact":
        return _exact_point(settings, axes)
    return _rig_point(settings, axes)


def _rig_setup(settings, axes):
    """(profile, plant, sensors) of a rig point."""
    from ctrl.rig.true_rig import default_plant_config
    from ident.model.profiles import builtin_profile

    return (builtin_profile(axes["profile"]),
            default_plant_config(friction_law=axes["friction_law"]), _sensors(settings, axes))


def _log_columns(log) -> dict:
    tau = np.asarray(log.tau)
    return {"n_samples": int(tau.shape[0]),
            "log_tau_rms_max": float(np.sqrt(np.mean(tau**2, axis=0)).max()),
            "log_hash": log.content_hash()}


def _rig_point(settings, axes, log=None, generate_s: float = 0.0) -> dict:
    """generate -> identify -> compare on the simulated rig (the stages of the spec).

    ``log``: the point's log from a vmapped batch run (:func:`_rig_logs`), which then
    replaces the generate stage (``generate_s``: its share of that run's wall time).
    """
    import dataclasses

    import jax

    from ctrl.rig.closed_loop import run_sensor_errors
    from ctrl.rig.generate import generate_log
    from ident.workflow.identify_run import identify_log
    from ident.workflow.prepare import PrepConfig

    g, idn, stages = settings["generate"], settings["identify"], settings["stages"]
    row = {}
    t0 = time.perf_counter()
    profile, plant, sensors = _rig_setup(settings, axes)
    if log is None:
        log = generate_log(plant, sensors, profile, int(axes["cycles"]), int(axes["seed"]),
                           skip_cycles=g["warmup_cycles"], control_rate_hz=g["rate_hz"])
    row.update(_log_columns(log))
    row[f"{TIMING_PREFIX}generate_s"] = (time.perf_counter() - t0) + generate_s
    if "identify" not in stages:
        return row

    t0 = time.perf_counter()
    method = axes["method"]
    prep = PrepConfig(derivatives=idn["derivatives"], cutoff_hz=idn["cutoff_hz"],
                      holdout_cycles=idn["holdout_cycles"],
                      min_screw_speed=idn["min_screw_speed"], torque_gains=idn["torque_gains"],
                      torque_calibration_std=idn["torque_calibration_std"])
    run = identify_log(log, model=axes["model"], solvers=[method], prep=prep)
    fit = run.fits[method]
    row.update(fit_code=fit.code.name, fit_message=fit.message[:500],
               cutoff_hz=float(run.config["cutoff_hz"]))
    if run.validation[method]:
        row["heldout_nrms"] = float(run.validation[method][0].nrms_total)
    noise = None
    if idn["noise_only_intervals"]:
        noise = identify_log(log, model=axes["model"], solvers=[method], prep=dataclasses.replace(
            prep, cutoff_hz=run.config["cutoff_hz"], torque_calibration_std=0.0))
    row["quantity_names"] = [tr.name for tr in run.truth[method]]
    row["quantity_units"] = [tr.unit for tr in run.truth[method]]
    for j, tr in enumerate(run.truth[method]):
        row[column_name("est", tr.name)] = float(tr.estimate)
        row[column_name("std", tr.name)] = float(tr.std)
        row[column_name("truth", tr.name)] = float(tr.truth)
        row[column_name("err_pct", tr.name)] = float(tr.error_pct)
        row[column_name("in95", tr.name)] = bool(tr.inside_ci95)
        if noise is not None:
            nr = noise.truth[method][j]
            row[column_name("std_noise", tr.name)] = float(nr.std)
            row[column_name("in95_noise", tr.name)] = bool(nr.inside_ci95)
    gerr = np.asarray(run_sensor_errors(sensors, jax.random.PRNGKey(int(axes["seed"])))
                      .torque_gain)
    s = 1.0 / (1.0 + gerr)
    row["common_factor"] = float(1.0 / np.mean(1.0 / (1.0 + gerr)))
    if run.gains is not None:
        truth = s / s.mean()  # the mean-one torque scales the seed drew
        for i in range(3):
            row[f"gain_scale_{i + 1}"] = float(run.gains.scale[i])
            row[f"gain_std_{i + 1}"] = float(run.gains.std[i])
            row[f"gain_truth_{i + 1}"] = float(truth[i])
            row[f"gain_z_{i + 1}"] = float((run.gains.scale[i] - truth[i]) / run.gains.std[i])
    row[f"{TIMING_PREFIX}identify_s"] = time.perf_counter() - t0
    if "compare" not in stages:
        return row

    t0 = time.perf_counter()
    row.update(_compare(settings, axes, fit, plant, profile, sensors))
    row[f"{TIMING_PREFIX}compare_s"] = time.perf_counter() - t0
    return row


def _compare(settings, axes, fit, plant, profile, sensors) -> dict:
    """run_comparison of (reference, controller) with the identified parameters; with
    ``[compare] draws = S`` also variant (b) over S draws from the fit's covariance (as
    ``hipsim identify`` then ``hipsim compare --uncertainty-samples S``), its band kept."""
    from ctrl.compare.comparison import run_comparison
    from ctrl.compare.variants import PLATFORM

    c = settings["compare"]
    ctl, ref = axes["controller"], c["reference"]
    variants = (ref,) if ctl == ref else (ref, ctl)
    identified, draws, why = _parameter_draws(fit, int(c.get("draws", 0)), int(axes["seed"]))
    res = run_comparison(identified, plant, profile, n_cycles=c["cycles"],
                         seed=int(axes["seed"]), sensor_cfg=sensors, variants=variants,
                         warmup_s=c["warmup_s"], cov_draws=draws)
    m, mr = res.metrics[ctl], res.metrics[ref]
    rms, rms_ref = float(m.rms_norm_deg[PLATFORM]), float(mr.rms_norm_deg[PLATFORM])
    row = {"rms_m2_deg": rms, "rms_m2_deg_reference": rms_ref,
           "rms_ratio": rms / rms_ref if rms_ref > 0 else float("nan"),
           "max_m2_deg": float(np.max(m.max_deg[PLATFORM])),
           "reversal_m2_deg": float(np.nanmean(m.reversal_deg[PLATFORM])),
           "tau_rms_max": float(np.max(m.tau_rms)),
           "saturation_max": float(np.max(m.saturation_fraction)),
           "mismatch_deg": float(np.max(res.mismatch["predicted_rms_deg"]))}
    if int(c.get("draws", 0)):
        u = res.uncertainty
        row.update(draw_columns(None if u is None else
                                np.asarray(u.metrics.rms_norm_deg)[:, PLATFORM],
                                None if u is None else np.asarray(u.failed), rms_ref,
                                int(c["draws"]), why))
    return row


def _parameter_draws(fit, n: int, seed: int):
    """(identified Params, draws or None, why not) for the compare stage.

    The draws are those ``hipsim compare`` makes from the ``hipsim identify`` export of the
    fit (:func:`ctrl.compare.draws.parameter_draws` of the record
    :func:`ident.fit.export.fit_to_dict` gives, read back in memory): seed
    ``fold_in(PRNGKey(seed), 1)``. The Params returned are the export's (bit-identical to
    ``fit.params``). A fit that cannot be exported (NONPHYSICAL) has no draws: why says so.
    """
    if n == 0:
        return fit.params, None, ""
    from ctrl.compare.draws import parameter_draws
    from ident.fit.export import fit_from_dict, fit_to_dict
    from ident.model.params_io import ParamsFileError

    try:
        params, record = fit_from_dict(fit_to_dict(fit, created_utc="1970-01-01T00:00:00Z"))
    except (ValueError, ParamsFileError) as err:
        return fit.params, None, f"no draws: the fit cannot be exported ({err})"[:500]
    draws, why = parameter_draws(record, n, seed, params=params)
    return params, draws, why


DRAW_QUANTILES = (2.5, 50.0, 97.5)
"""[%] quantiles of the draw band kept in the row."""


def draw_columns(rms_deg, failed, rms_reference: float, n: int, why: str = "") -> dict:
    """The row's columns of the draw band of variant (b).

    Args:
        rms_deg: (S,) [deg] RMS tracking-error norm of platform m2 per draw, or None (no
            draws were run: every number NaN, ``draw_note`` says why).
        failed: (S,) bool, the draws whose closed loop went non-finite (left out).
        rms_reference: [deg] the reference controller's RMS on the point's run.
        n: draws asked for; why: the reason there are none.

    Returns:
        ``draw_n`` (asked), ``draw_failed``, ``draw_rms_m2_deg_pQ`` and ``draw_rms_ratio_pQ``
        (the RMS over the reference's) for Q in :data:`DRAW_QUANTILES` (``p2_5``, ``p50``,
        ``p97_5``; NaN when no draw finished), ``draw_note``.
    """
    out = {"draw_n": int(n), "draw_failed": int(n if failed is None else np.sum(failed)),
           "draw_note": why}
    ok = (np.asarray([], float) if rms_deg is None
          else np.asarray(rms_deg, float)[~np.asarray(failed, bool)])
    for q in DRAW_QUANTILES:
        v = float(np.percentile(ok, q)) if ok.size else float("nan")
        tag = f"p{q:g}".replace(".", "_")
        out[f"draw_rms_m2_deg_{tag}"] = v
        out[f"draw_rms_ratio_{tag}"] = v / rms_reference if rms_reference > 0 else float(
            "nan")
    return out


def _rig_logs(settings, axes, seeds: list[int]) -> list:
    """The logs of ``seeds`` (one configuration) from one vmapped closed-loop run
    (:func:`ctrl.rig.generate.generate_logs`): per seed its RunLog or its ValueError."""
    from ctrl.rig.generate import generate_logs

    g = settings["generate"]
    profile, plant, sensors = _rig_setup(settings, axes)
    return generate_logs(plant, sensors, profile, int(axes["cycles"]), seeds,
                         skip_cycles=int(g["warmup_cycles"]), control_rate_hz=g["rate_hz"])


def _rig_batch(settings, points, task_index) -> list[dict]:
    """The simulated rig, ``[generate] vmap``: the task's seeds in one vmapped run, then
    the other stages per point. If the batched run itself fails, each point runs alone."""
    t0 = time.perf_counter()
    try:
        logs = _rig_logs(settings, points[0]["axes"], [int(p["axes"]["seed"]) for p in points])
    except Exception:  # the whole run: every point on its own path, with its own retries
        return [_with_retries(settings, p, task_index) for p in points]
    share = (time.perf_counter() - t0) / len(points)
    return [_with_retries(settings, p, task_index, log=log, generate_s=share)
            for p, log in zip(points, logs, strict=True)]


def _exact_rows(prob, sigma, beta, std, crb) -> list[dict]:
    rows = []
    for b, s in zip(beta, std, strict=True):
        row = {"n_samples": int(prob.data.tau.shape[0]), "quantity_names": list(prob.names),
               "quantity_units": list(prob.units)}
        for k, name in enumerate(prob.names):
            tru = float(prob.truth[k])
            row[column_name("est", name)] = float(b[k])
            row[column_name("std", name)] = float(s[k])
            row[column_name("crb", name)] = float(crb[k])
            row[column_name("truth", name)] = tru
            row[column_name("err_pct", name)] = (100 * (float(b[k]) - tru) / abs(tru)
                                                 if tru else float("nan"))
            row[column_name("in95", name)] = bool(abs(b[k] - tru) <= _z95() * s[k])
        rows.append(row)
    return rows


def _z95():
    from experiments.sweep.exact import Z95

    return Z95


def _exact_point(settings, axes) -> dict:
    """Exact motion (``experiments.sweep.exact``): one seed, any method."""
    from experiments.sweep.exact import make_problem, mc_least_squares, noisy_torque
    from ident.fit.driver import identify
    from ident.fit.solvers import solver_from_name

    t0 = time.perf_counter()
    prob = make_problem(int(axes["cycles"]), settings["generate"]["rate_hz"], axes["profile"])
    sigma, gain = float(axes["torque_noise"]), float(axes["torque_gain_error"])
    seed = int(axes["seed"])
    tau = np.asarray(noisy_torque(prob, sigma, [seed], gain))[0]
    row = {"n_samples": int(tau.shape[0]),
           "log_tau_rms_max": float(np.sqrt(np.mean(tau**2, axis=0)).max()),
           f"{TIMING_PREFIX}generate_s": time.perf_counter() - t0}
    if "identify" not in settings["stages"]:
        return row
    t0 = time.perf_counter()
    fit = identify(prob.data._replace(tau=tau), solver_from_name(axes["method"]),
                   nominal=prob.nominal)
    if tuple(fit.names) != tuple(prob.names):
        raise RuntimeError(f"identify fitted {fit.names}, the problem's base is {prob.names}")
    _, _, crb = mc_least_squares(prob, sigma, [seed], gain)
    row.update(_exact_rows(prob, sigma, fit.theta[None], fit.std[None], crb)[0])
    row.update(fit_code=fit.code.name, fit_message=fit.message[:500])
    row[f"{TIMING_PREFIX}identify_s"] = time.perf_counter() - t0
    return row


def _exact_ls_batch(settings, points, task_index) -> list[dict]:
    """Exact motion, least squares: every seed of the batch in one vmapped call."""
    from experiments.sweep.exact import make_problem, mc_least_squares

    axes = points[0]["axes"]
    seeds = [int(p["axes"]["seed"]) for p in points]
    tries = 1 + int(settings.get("retries", 1))
    for attempt in range(1, tries + 1):
        t0 = time.perf_counter()
        try:
            prob = make_problem(int(axes["cycles"]), settings["generate"]["rate_hz"],
                                axes["profile"])
            beta, std, crb = mc_least_squares(prob, float(axes["torque_noise"]), seeds,
                                              float(axes["torque_gain_error"]))
            rows = _exact_rows(prob, float(axes["torque_noise"]), beta, std, crb)
        except Exception as err:  # the whole batch fails together
            if attempt < tries:
                continue
            msg = f"{type(err).__name__}: {err}"[:2000]
            tb = traceback.format_exc()[-4000:]
            return [_keep(settings, {**base_row(settings, p, task_index), "status": "error",
                                     "error": msg, "traceback": tb, "attempts": attempt})
                    for p in points]
        dt = (time.perf_counter() - t0) / len(points)
        out = []
        for p, r in zip(points, rows, strict=True):
            row = {**base_row(settings, p, task_index), **r, "attempts": attempt,
                   "fit_code": "SUCCESS", f"{TIMING_PREFIX}identify_s": dt,
                   f"{TIMING_PREFIX}point_s": dt}
            out.append(_keep(settings, row))
        return out
    raise AssertionError("unreachable")  # pragma: no cover
