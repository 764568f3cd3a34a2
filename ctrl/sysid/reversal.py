"""The whole reversal-friction identification of a log, and its validation by simulation.

:func:`identify_reversals` chains the stages (docs/identification.md, "Output error at the
reversals"):

1. replay the log's collection PD (:func:`ctrl.sysid.output_error.replay_log`): it checks the
   sidecar's controller against the logged torques and gives each torque measurement's gain
   against the command it measured;
2. the inverse-model fit of ``ident.identify_log`` on the fast samples (inertias, eq. 16 load
   terms, Coulomb and viscous), on the torques divided by those gains;
3. output error (:func:`ctrl.sysid.output_error.fit_output_error`) on windows around the
   reversals of the training cycles, for the low-velocity structure (``stribeck`` or
   ``lugre``), every other value from stage 2, whose covariance is propagated into the
   output-error intervals;
4. validation on the held-out cycles by free-run simulation (:func:`simulate_validation`):
   the model under the log's PD, reference and measured load, its torque against the
   measured one, overall, inside +-50 ms around each reversal, and the largest reversal
   error as a share of the peak torque (the paper's own model misses by 19-27 % there).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import numpy as np

from ctrl.rig.plant import PlantConfig
from ctrl.sysid.output_error import (
    OE_STRUCTURES,
    SETTLE,
    CollectorInfo,
    Nuisance,
    OEFit,
    OEStructure,
    collector_info,
    fit_output_error,
    oe_data_from_log,
    replay_log,
    reversal_samples,
    rollout_compiled,
    warm_output_error,
    warm_rollout,
    windows_of,
)
from ident.core.aot import warm_in_background
from ident.model.params import Params
from ident.workflow.signal import warm_kinematics

__all__ = ["STRUCTURES", "START_VALUES", "SimValidation", "ReversalRun", "simulate_validation",
           "identify_reversals", "model_plant"]

STRUCTURES = ("smooth", "stribeck", "lugre")
"""Friction structures of ``hipsim identify --model``: ``smooth`` (the inverse model alone:
Coulomb with a fixed smooth-sign width and viscous, the reversals cut), ``stribeck`` and
``lugre`` (:data:`ctrl.sysid.output_error.OE_STRUCTURES`, fitted by output error)."""

START_VALUES = {"screw_stribeck": 0.1, "screw_stribeck_velocity": 10.0, "screw_width": 0.5,
                "lugre_sigma0": 100.0, "lugre_sigma1": 1.0}
"""Generic start values of the output-error parameters (the paper gives none): a Stribeck
excess of 0.1 x the Coulomb level from the inverse model, a Stribeck velocity of 10 rad/s,
a smooth-sign width of 0.5 rad/s, sigma0 = 100 N m/rad (a presliding deflection fc / sigma0
of a few mrad of screw angle, a few um at the slider) and sigma1 = 1 N m s/rad. None is the
simulated rig's true value."""

REVERSAL_WINDOW_S = 0.05
"""[s] half-width of the windows around each reversal in which the validation NRMS and the
reversal error are computed (the +-50 ms of the issue and docs)."""


def model_plant(params: Params, info: CollectorInfo, friction_law: str,
                substeps: int = 6) -> PlantConfig:
    """The model's :class:`PlantConfig` for output error: ``params``, the law, the drives'
    torque limit from the sidecar, LuGre at :data:`START_VALUES` (no hydraulic terms are
    used: the model takes the measured load)."""
    import jax.numpy as jnp

    return PlantConfig(
        params=params, sign_width=jnp.asarray(0.25), lugre_sigma0=jnp.full(
            3, START_VALUES["lugre_sigma0"]), lugre_sigma1=jnp.full(3, START_VALUES[
                "lugre_sigma1"]),
        torque_limit=jnp.asarray(min(info.torque_limit, 1e6)), hydraulic_tau=jnp.asarray(0.015),
        hydraulic_noise=jnp.asarray(0.0), friction_law=friction_law, delay=info.delay,
        substeps=substeps, coarse_substeps=0)


class SimValidation(NamedTuple):
    """A model's free-run simulation of a log segment against the measured torque.

    Attributes:
        name: the model's label.
        t: (n,) [s]; measured, simulated: (n, 3) [N m] torque (the simulated one is the
            model's applied, delayed command); screw_speed: (n, 3) [rad/s] (filtered, log).
        nrms_total: [1] sqrt(sum e^2 / sum tau^2) over all screws; nrms: (3,) per screw.
        nrms_reversal: (3,) [1] per screw inside +-:data:`REVERSAL_WINDOW_S` of its
            reversals; reversal_max_pct: (3,) [%] largest |error| there / peak |tau|.
        n_samples: samples compared.
    """

    name: str
    t: np.ndarray
    measured: np.ndarray
    simulated: np.ndarray
    screw_speed: np.ndarray
    nrms_total: float
    nrms: np.ndarray
    nrms_reversal: np.ndarray
    reversal_max_pct: np.ndarray
    n_samples: int


def _reversal_mask(speed, fs, half_s):
    v = np.asarray(speed)
    mask = np.zeros(v.shape, dtype=bool)
    h = int(round(half_s * fs))
    for i in range(3):
        for k in reversal_samples(v[:, i]):
            mask[max(0, k - h):k + h + 1, i] = True
    return mask


def _validation_inputs(log, params: Params, plant: PlantConfig, info: CollectorInfo,
                       source: str):
    """(signals, k0, data, structure) of :func:`simulate_validation`: one window from the
    first sample after the settling where every screw turns faster than 15 rad/s."""
    sig = replay_log(log, params, info, source=source)
    fast = np.all(np.abs(sig.screw_speed) >= 15.0, axis=1)
    cand = np.nonzero(fast[SETTLE:])[0]
    if not cand.size:
        raise ValueError(f"{source}: no sample where every screw turns faster than 15 rad/s")
    k0 = SETTLE + int(cand[0])
    data = windows_of(sig, [k0], [sig.u.shape[0] - k0], pad=False)
    struct = OEStructure("validation", plant.friction_law, ("screw_width",), plant.substeps)
    return sig, k0, data, struct


_KINEMATIC_FIELDS = ("lever_length", "platform_radius", "base_radius", "heights",
                     "screw_lead")
"""The Params fields the output error's windows depend on (the replay and the log's gait
state use the kinematics alone): windows made with one Params serve another that agrees on
these (the inverse model fits none of them)."""


def _same_kinematics(a: Params, b: Params) -> bool:
    return a.conv == b.conv and all(
        np.array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
        for f in _KINEMATIC_FIELDS)


def _training_windows(log, structure: str, nominal: Params, prep, info: CollectorInfo,
                      oe_options: dict, source: str):
    """(the training cycles, their output-error windows with the nominal kinematics), or
    None where the log does not give them (the output-error stage then raises as it
    would without them)."""
    n_cyc = log.cycles()
    hold = prep.holdout_cycles
    if n_cyc - hold < 1:
        return None
    train = log.slice_cycles(0, n_cyc - hold) if hold else log
    opts = {k: v for k, v in oe_options.items() if k in ("cutoff_hz", "pre_s", "post_s")}
    try:
        data, _ = oe_data_from_log(train, nominal, info, source=source, **opts)
    except ValueError:
        return None
    return train, data


def _warm(train, data, log, structure: str, nominal: Params, prep, info: CollectorInfo,
          oe_options: dict, source: str) -> None:
    """Compile the programs of :func:`identify_reversals`' later stages (the output-error
    residual, and Jacobian where it has its own program, on the training windows, the
    validation rollouts of the held-out
    cycles) from the log and the nominal parameters, without running them; for the warm-up
    thread (:func:`ident.core.aot.warm_in_background`), while the inverse model is fitted.
    The programs depend on the shapes of the windows, which come from the log and the
    kinematics (those of the nominal parameters, which the inverse model keeps); a stage
    that needs other programs compiles them itself. Quietly does nothing for a log the
    stages refuse (they raise then)."""
    from ident.core.aot import compiling_here

    st: OEStructure = OE_STRUCTURES[structure]
    opts = {k: v for k, v in oe_options.items() if k == "jacobian"}
    # a process whose programs all came from the cache so far loads these ones here, while
    # the caller replays the log and fits the inverse model (host work, mostly)
    prefetch = not compiling_here()
    compiled = warm_output_error(train, nominal, model_plant(nominal, info, st.friction_law,
                                                            st.substeps),
                                 st, info=info, data=data, source=source, prefetch=prefetch,
                                 **opts)
    n_cyc, hold = log.cycles(), prep.holdout_cycles
    if not (hold and compiled):  # not compiled here: read from the cache, or compiled already
        return
    held = log.slice_cycles(n_cyc - hold, n_cyc)
    for law, sub in (("smooth", 6), (st.friction_law, st.substeps)):
        plant = model_plant(nominal, info, law, sub)
        try:
            _, _, vdata, struct = _validation_inputs(held, nominal, plant, info, source)
        except ValueError:
            return
        warm_rollout(struct, nominal, plant, info, vdata, prefetch=prefetch)


def simulate_validation(log, params: Params, plant: PlantConfig, info: CollectorInfo,
                        name: str, *, torque_gain=None, source: str = "log") -> SimValidation:
    """Free-run simulation of ``log`` (one rollout from its first fast sample to its end).

    Args:
        log: a log segment (e.g. the held-out cycles).
        params, plant: the model (``plant.friction_law`` "smooth" or "lugre").
        info: the collection PD.
        name: label.
        torque_gain: (3,) gains the measured torques are divided by (default ones).
        source: how errors name the log.
    """
    sig, k0, data, struct = _validation_inputs(log, params, plant, info, source)
    n = sig.u.shape[0]
    u_sim = np.asarray(rollout_compiled(struct, params, plant.replace(params=params), info,
                                        data))[0]
    d = sig.delay
    applied = np.concatenate([np.asarray(data.pending)[0], u_sim[:n - k0 - d]], axis=0) if d \
        else u_sim
    g = np.ones(3) if torque_gain is None else np.asarray(torque_gain, dtype=np.float64)
    meas = sig.tau[k0:] / g
    e = meas - applied
    sp = sig.screw_speed[k0:]
    rm = _reversal_mask(sp, sig.fs, REVERSAL_WINDOW_S)
    peak = np.max(np.abs(meas), axis=0)
    nrms_rev = np.array([math.sqrt(np.sum(e[rm[:, i], i] ** 2) / np.sum(meas[rm[:, i], i] ** 2))
                         if rm[:, i].any() else math.nan for i in range(3)])
    rmax = np.array([100.0 * np.max(np.abs(e[rm[:, i], i])) / peak[i] if rm[:, i].any()
                     else math.nan for i in range(3)])
    return SimValidation(
        name=name, t=np.asarray(log.t)[k0:], measured=meas, simulated=applied,
        screw_speed=sp, nrms_total=float(np.sqrt(np.sum(e**2) / np.sum(meas**2))),
        nrms=np.sqrt(np.sum(e**2, axis=0) / np.sum(meas**2, axis=0)), nrms_reversal=nrms_rev,
        reversal_max_pct=rmax, n_samples=int(n - k0))


class ReversalRun(NamedTuple):
    """Outcome of :func:`identify_reversals`.

    Attributes:
        structure: "smooth", "stribeck" or "lugre".
        inverse: the stage-2 :class:`ident.workflow.identify_run.IdentifyRun`.
        oe: the :class:`~ctrl.sysid.output_error.OEFit` (None for "smooth").
        params: the identified :class:`~ident.model.params.Params` (stage 2 with the
            output-error values substituted); plant: the model's PlantConfig (LuGre sigma).
        torque_gain: (3,) [1] replayed torque gains the log's torques were divided by;
            replay_std: (3,) [N m] the replay's residual std (the torque noise).
        validation: label -> :class:`SimValidation` on the held-out cycles ("inverse model"
            and, with output error, the structure's name).
        info: the collection PD; timings: stage -> [s]; notes: in words.
        true_params, true_plant: the rig's truth where the caller knows it (a synthetic
            log's sidecar), for reports; None otherwise.
    """

    structure: str
    inverse: object
    oe: OEFit | None
    params: Params
    plant: PlantConfig
    torque_gain: np.ndarray
    replay_std: np.ndarray
    validation: dict
    info: CollectorInfo
    timings: dict
    notes: tuple[str, ...]
    true_params: Params | None = None
    true_plant: PlantConfig | None = None


def identify_reversals(log, *, structure: str = "stribeck", nominal: Params | None = None,
                       prep=None, solvers=None, oe_options: dict | None = None,
                       inverse_options: dict | None = None, progress=None,
                       source: str | None = None, on_inverse=None) -> ReversalRun:
    """Identify a log with the reversal friction (stages in the module docstring).

    Args:
        log: a :class:`~ident.logs.runlog.RunLog` or its path; its sidecar must hold
            ``extra.collector`` (the collection PD) and ``extra.plant.delay``.
        structure: a name from :data:`STRUCTURES`.
        nominal, prep, solvers: of the inverse-model stage (``ident.identify_log``); the
            torque-gain estimate there is replaced by the replay's gains.
        oe_options: more keywords for :func:`~ctrl.sysid.output_error.fit_output_error`.
        inverse_options: more keywords for ``ident.identify_log`` (``model``,
            ``prior_rel_std``, ``extra_validation``).
        progress: called with a stage label.
        source: how errors name the log.
        on_inverse: called with the inverse model's
            :class:`~ident.workflow.identify_run.IdentifyRun` as soon as it is fitted, before
            the output error (e.g. to draw its validation figure meanwhile).

    Raises:
        ValueError: unknown structure, no controller information in the sidecar, a replay
            that does not reproduce the logged torques, windows shorter than a reversal.
    """
    import ident
    from ident.logs.runlog import read_log

    if structure not in STRUCTURES:
        raise ValueError(f"model: expected one of {STRUCTURES}, got {structure!r}")
    say = progress or (lambda _s: None)
    if not hasattr(log, "meta"):
        source = str(log) if source is None else source
        log = read_log(log)
    source = "log" if source is None else source
    nominal = ident.default_params() if nominal is None else nominal
    prep = ident.PrepConfig() if prep is None else prep
    timings, notes = {}, []
    info = collector_info(log.meta, source)
    windows = None
    # the derivatives' forward-kinematics and gait-rate programs compile in a lane of their
    # own while this thread replays the log (cold identify 15.8 -> 15.5 s, the mean of eight
    # alternating pairs, 2026-12-24)
    warm_in_background(warm_kinematics, nominal, lane="warm-kinematics")
    if structure != "smooth" and "data" not in (oe_options or {}):
        # the training windows first (they need the kinematics only), so that the output
        # error's and the validation's programs compile in the warm-up thread while this
        # one replays the log and fits the inverse model
        windows = _training_windows(log, structure, nominal, prep, info, oe_options or {},
                                    source)
        if windows is not None:
            warm_in_background(_warm, *windows, log, structure, nominal, prep, info,
                               oe_options or {}, source)
    t0 = time.perf_counter()
    say("replay")
    sig = replay_log(log, nominal, info, source=source)
    gain = sig.replay_gain
    clog = dataclasses.replace(log, tau=np.asarray(log.tau) / gain)
    notes.append(f"torques divided by the replayed gains {np.round(gain, 5).tolist()} (the "
                 "measured torque against the command the collection PD issued; assumes the "
                 "drives apply the command exactly)")
    timings["replay"] = time.perf_counter() - t0
    say("inverse model")
    t0 = time.perf_counter()
    run = ident.identify_log(clog, nominal=nominal, prep=dataclasses.replace(
        prep, torque_gains=False, torque_calibration_std=0.0), solvers=solvers, source=source,
        progress=say, **(inverse_options or {}))
    timings["inverse"] = time.perf_counter() - t0
    if on_inverse is not None:
        on_inverse(run)
    main = run.fits[run.methods[0]]
    p1 = main.params
    n_cyc = int(run.config["log_cycles"])
    hold = int(run.config["holdout_cycles"])
    train = clog.slice_cycles(0, n_cyc - hold) if hold else clog
    held = clog.slice_cycles(n_cyc - hold, n_cyc) if hold else None
    oe = None
    plant = model_plant(p1, info, "smooth")
    params = p1
    if structure != "smooth":
        st: OEStructure = OE_STRUCTURES[structure]
        plant = model_plant(p1, info, st.friction_law, st.substeps)
        prior, start = {}, {}
        for i in range(3):  # only if a structure refits the Coulomb levels
            nm = f"screw_coulomb[{i}]"
            if nm in main.names and nm in st.fitted:
                k = main.names.index(nm)
                prior[nm] = (float(main.theta[k]), float(main.std[k]))
                start[nm] = float(main.theta[k])
        for n in st.fitted:
            field = n.split("[")[0]
            if field == "screw_stribeck":
                i = int(n[len(field) + 1:-1])
                start[n] = START_VALUES[field] * float(np.asarray(p1.screw_coulomb)[i])
            elif field in START_VALUES:
                start[n] = START_VALUES[field]
        # the other base parameters of the inverse model: their uncertainty is propagated
        rep = main.report
        cnames = list(rep.names)
        fitted_here = set(st.fitted)
        nidx = [int(b) for b in rep.base if cnames[b] not in fitted_here]
        kidx = [j for j, b in enumerate(rep.base) if cnames[b] not in fitted_here]
        nuis = Nuisance(spec=main.spec, index=tuple(nidx),
                        cov=np.asarray(main.cov)[np.ix_(kidx, kidx)])
        say(f"output error ({structure})")
        t0 = time.perf_counter()
        opts = dict(oe_options or {})
        if windows is not None and _same_kinematics(p1, nominal):
            opts["data"] = windows[1]  # the windows made before, with the same kinematics
        oe = fit_output_error(train, p1, plant, st, info=info, prior=prior, start=start,
                              nuisance=nuis, source=source, **opts)
        timings["output_error"] = time.perf_counter() - t0
        params, plant = oe.params, oe.plant
        notes.append(f"output error ({structure}): {oe.message}; {oe.n_windows} windows")
    validation = {}
    if held is not None:
        say("validation by simulation")
        t0 = time.perf_counter()
        validation["inverse model"] = simulate_validation(
            held, p1, model_plant(p1, info, "smooth"), info, "inverse model", source=source)
        if oe is not None:
            validation[structure] = simulate_validation(held, params, plant, info, structure,
                                                        source=source)
        timings["validation"] = time.perf_counter() - t0
    return ReversalRun(structure=structure, inverse=run, oe=oe, params=params, plant=plant,
                       torque_gain=gain, replay_std=sig.replay_std, validation=validation,
                       info=info, timings=timings, notes=tuple(notes))
