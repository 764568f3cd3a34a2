"""The controller comparison on the simulated rig: every variant, then the uncertainty.

:func:`run_comparison` runs each variant of :data:`ctrl.compare.variants.VARIANTS` on the
true rig after a warm-up, with common random numbers, and then variant (b) over parameter
draws; ``docs/controllers.md`` gives the window, the error definition and the compiled
programs.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ctrl.compare.metrics import TrackingMetrics, metrics_from_sim, tracking_metrics
from ctrl.compare.variants import (
    DEFAULT_VARIANTS,
    PLATFORM,
    VARIANTS,
    build_variant,
    check_variant_inputs,
)
from ctrl.control import controllers as C
from ctrl.control.friction_observer import LuGreModel
from ctrl.control.gains import GainDesign, design_gains
from ctrl.rig.closed_loop import n_steps_of, sim_init, sim_run
from ctrl.rig.parallel import batch_map
from ctrl.rig.plant import PlantConfig, static_params
from ctrl.rig.sensors import SensorConfig
from ident.core.aot import exported_jit
from ident.core.linalg3 import solve3
from ident.model.dynamics import torque
from ident.model.params import Params
from ident.model.profiles import Profile
from ident.model.transmission import screw_jacobian
from ident.model.workspace import check_workspace

__all__ = ["UncertaintySpread", "ComparisonResult", "run_comparison", "warm_comparison",
           "program_design"]

_CHUNK_MAX = 400  # samples per compiled chunk at most (progress granularity)


class UncertaintySpread(NamedTuple):
    """Variant (b) re-run with S parameter draws (numpy).

    Attributes:
        metrics: :class:`TrackingMetrics` with a leading (S,) axis.
        failed: (S,) bool, draws whose run went non-finite (excluded from ``summary``).
        summary: {"mean", "std", "min", "p2.5", "p50", "p97.5", "max"} of the RMS error norm
            of platform m2 [deg] over the finite draws.
    """

    metrics: TrackingMetrics
    failed: np.ndarray
    summary: dict


class ComparisonResult(NamedTuple):
    """Outcome of :func:`run_comparison` (numpy arrays, SI unless named ``_deg``).

    Attributes:
        variants: names run, in order.
        metrics: name -> :class:`TrackingMetrics` over the window.
        sims: name -> :class:`SimResult` of the whole run (warm-up included; for plots).
        t_start, t_end: [s] the window [t_start, t_end).
        period: [s] profile period.
        torque_limit: [N m] the plant's actuator limit.
        uncertainty: :class:`UncertaintySpread`, or None when no draws were given.
        mismatch: the feedforward model error of the identified parameters against the
            true ones along the reference over the window: ``tau_rms``/``tau_max`` (3,)
            [N m] of torque(true) - torque(identified), and ``predicted_rms_deg``, the
            quasi-static tracking error it causes through the PD, |J_theta^-1 dtau / K_p|.
        config: plain-JSON description of the run.
        timing: wall seconds per stage (the first call includes compilation).
    """

    variants: tuple
    metrics: dict
    sims: dict
    t_start: float
    t_end: float
    period: float
    torque_limit: np.ndarray
    uncertainty: UncertaintySpread | None
    mismatch: dict
    config: dict
    timing: dict


@dataclass(frozen=True, eq=False)
class _Static:
    """Static configuration of the compiled programs, compared by value."""

    variants: tuple
    design: GainDesign

    def _key(self):
        d = self.design
        return (self.variants, d.kp.tobytes(), d.kd.tobytes(), np.asarray(d.q0).tobytes(),
                d.estimator, d.dt, d.delay_samples, d.bandwidth_hz, d.damping)

    def __eq__(self, other):
        return isinstance(other, _Static) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())


_VERIFICATION = ("inertia", "target_poles", "poles_continuous", "poles_discrete",
                 "equivalent_hz", "equivalent_damping", "gain_margin_db", "phase_margin_deg",
                 "gain_crossover_hz", "phase_crossover_hz", "mimo_poles", "inertia_diag_range")


def _program_design(design: GainDesign) -> GainDesign:
    """The design as the compiled programs hold it (static): the PD gains kp, kd zero, since
    they travel as data (``gains``, :func:`_gains_of`), and the verification fields empty.
    The gains are the part of a design that depends on the identified parameters (the
    reflected inertia), so one program serves every identification, and a warm-up can
    compile it before the identification ends (:func:`warm_comparison`)."""
    empty = np.zeros(0)
    return dataclasses.replace(design, kp=np.zeros(3), kd=np.zeros(3), mimo_radius_max=0.0,
                               **dict.fromkeys(_VERIFICATION, empty))


def program_design(*, bandwidth_hz: float = 20.0, damping: float = 0.7, dt: float = 1e-3,
                   delay_samples: int = 1, estimator_bandwidth_hz: float = 200.0,
                   estimator_damping: float = 0.7, q0=None) -> GainDesign:
    """What the compiled programs hold of a :func:`ctrl.control.gains.design_gains` design
    with these arguments (:func:`_program_design` of it), without designing the gains: no
    reflected inertia, no python-control (which imports matplotlib's pyplot: not in a
    warm-up thread while the caller draws figures). For :func:`warm_comparison`."""
    from ctrl.control.estimators import alpha_beta_gains

    empty = np.zeros(0)
    return GainDesign(
        kp=np.zeros(3), kd=np.zeros(3), bandwidth_hz=float(bandwidth_hz),
        damping=float(damping), dt=float(dt), delay_samples=int(delay_samples),
        estimator=alpha_beta_gains(estimator_bandwidth_hz, estimator_damping, dt),
        estimator_bandwidth_hz=float(estimator_bandwidth_hz),
        estimator_damping=float(estimator_damping),
        q0=np.zeros(3) if q0 is None else np.asarray(q0, dtype=float), mimo_radius_max=0.0,
        **dict.fromkeys(_VERIFICATION, empty))


def _gains_of(design: GainDesign) -> jax.Array:
    """(2, 3) [N m/rad; N m s/rad] the design's kp and kd (the programs' ``gains``)."""
    return jnp.asarray(np.stack([np.asarray(design.kp, dtype=np.float64),
                                 np.asarray(design.kd, dtype=np.float64)]))


def _design(st: _Static, gains) -> GainDesign:
    """Inside a program: the static design with the gains of the data."""
    return dataclasses.replace(st.design, kp=gains[0], kd=gains[1])


def _bank(st: _Static, identified: Params, lugre: LuGreModel | None, plant: PlantConfig,
          gains):
    # lugre (the identified LuGre model) is None unless given; the plant is passed on to the
    # builders that take it (the LuGre oracle), the others get its params exactly as before
    design = _design(st, gains)
    return C.controller_bank(*(build_variant(v, identified, static_params(plant), design,
                                             identified_lugre=lugre, true_plant=plant)
                               for v in st.variants))


def _rate(st: _Static) -> float:
    return 1.0 / st.design.dt


@exported_jit(static_argnames=("st",))
def _variants_init(st, identified, lugre, plant, profile, key, sensors, gains):
    c = sim_init(plant, _bank(st, identified, lugre, plant, gains), profile, key, sensors,
                 _rate(st))
    lanes = len(st.variants)
    c = jax.tree.map(lambda x: jnp.broadcast_to(x, (lanes,) + jnp.shape(x)), c)
    return c._replace(ctrl=C.select(c.ctrl, jnp.arange(lanes)))


@exported_jit(static_argnames=("st", "n_steps"))
def _variants_chunk(st, identified, lugre, plant, profile, key, sensors, gains, carry, k0,
                    n_steps):
    bank = _bank(st, identified, lugre, plant, gains)
    return batch_map(lambda c: sim_run(plant, bank, profile, key, sensors, c, k0, n_steps,
                                       _rate(st)), carry)


# The variants that are the augmented PD of some parameter set (the structure of variant (b),
# :func:`ctrl.control.controllers.augmented_friction`, with other Params): they run as lanes
# of the draws' program, their parameters data, not as branches of the bank.
_AUGMENTED_FAMILY = {
    "augmented-rigid": lambda identified, true: C.rigid_body_params(identified),
    "augmented-friction": lambda identified, true: identified,
    "augmented-oracle": lambda identified, true: true,
}


@exported_jit(static_argnames=("st",))
def _lanes_init(st, lanes, plant, profile, key, sensors, gains):
    design = _design(st, gains)
    return batch_map(lambda p: sim_init(plant, C.augmented_friction(p, design), profile,
                                        key, sensors, _rate(st)), lanes)


@exported_jit(static_argnames=("st", "n_steps", "n_full"))
def _lanes_chunk(st, lanes, plant, profile, key, sensors, gains, carry, k0, n_steps, n_full):
    """The augmented PD of each lane's Params; the first ``n_full`` lanes (the variants) return
    their whole :class:`SimResult`, the others (the draws) only q and tau."""
    design = _design(st, gains)

    def lane(p, c):
        return sim_run(plant, C.augmented_friction(p, design), profile, key, sensors, c,
                       k0, n_steps, _rate(st))

    carry, r = batch_map(lane, lanes, carry)
    return carry, (jax.tree.map(lambda x: x[:n_full], r), r.q[n_full:], r.tau[n_full:])


class _MergedProgress:
    """``progress(stage, done, total)`` of two jobs that run at once, reported in order.

    A stage both jobs report (``"variants"`` without draws) is as far as the slower of them;
    every report of a stage is further than the one before; the lanes' last report is held
    until :meth:`finish` (after the bank's thread is joined), so it is the last one, as
    when the two ran one after the other.
    """

    def __init__(self, progress, stages: dict[str, str]):
        self._progress, self._stages = progress, stages
        self._at = dict.fromkeys(stages, 0)
        self._sent: dict[str, int] = {}
        self._held = None
        self._lock = threading.Lock()

    def __call__(self, job: str, done: int, total: int) -> None:
        with self._lock:
            self._at[job] = done
            stage = self._stages[job]
            k = min(self._at[j] for j, s in self._stages.items() if s == stage)
            if k <= self._sent.get(stage, 0):
                return
            if k >= total and stage == self._stages["lanes"]:
                self._held = (stage, k, total)
                return
            self._sent[stage] = k
            self._progress(stage, k, total)

    def finish(self) -> None:
        if self._held is not None:
            held, self._held = self._held, None
            self._progress(*held)


def _chunk_size(n: int) -> int:
    """Samples per chunk of :func:`_chunked` (equal chunks of at most :data:`_CHUNK_MAX`)."""
    return math.ceil(n / max(1, math.ceil(n / _CHUNK_MAX)))


def _chunked(init, chunk, n, stage, progress):
    """Run ``chunk(carry, k0, m)`` over n samples in equal chunks; outputs cut to n."""
    m = _chunk_size(n)
    n_chunks = math.ceil(n / m)
    carry, parts = init(), []
    for j in range(n_chunks):
        carry, out = chunk(carry, j * m, m)
        parts.append(out)
        if progress is not None:
            progress(stage, min((j + 1) * m, n), n)
    out = jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs], axis=1), *parts)
    return jax.tree.map(lambda x: x[:, :n], out)


def _nonfinite_sample(x) -> int | None:
    bad = ~np.all(np.isfinite(np.asarray(x).reshape(np.shape(x)[0], -1)), axis=-1)
    return int(np.argmax(bad)) if bad.any() else None


def _check_draws(identified: Params, draws: Params) -> int:
    ls, ts = jax.tree.flatten(identified)
    ld, td = jax.tree.flatten(draws)
    if ts != td:
        raise ValueError("cov_draws: expected a stacked Params with the identified params' "
                         f"structure, got {td}")
    s = {np.shape(d)[:1] for d in ld}
    if len(s) != 1 or any(np.shape(d)[1:] != np.shape(x) for d, x in zip(ld, ls, strict=True)):
        raise ValueError("cov_draws: every leaf must have shape (S,) + the identified leaf's "
                         "shape, with one S")
    (n,) = s.pop()
    if n < 1:
        raise ValueError("cov_draws: need at least one draw")
    return n




@exported_jit
def _mismatch_arrays(identified, true_params, kp, q, qd, qdd, load):
    both = jax.tree.map(lambda a, b: jnp.stack([a, b]), true_params, identified)
    tau = jax.vmap(torque, in_axes=(0, None, None, None, None))(both, q, qd, qdd, load)
    dtau = tau[0] - tau[1]  # one copy of the dynamics in the program (compile time)
    jth = jax.vmap(screw_jacobian, in_axes=(None, 0))(identified, q)
    return dtau, solve3(jth, dtau / kp)


def _mismatch(identified, true_params, sim, keep, design):
    dtau, e = _mismatch_arrays(identified, true_params, jnp.asarray(design.kp), sim.ref.q,
                               sim.ref.qd, sim.ref.qdd, sim.load)
    dtau, e = np.asarray(dtau)[keep], np.asarray(e)[keep]
    return {"tau_rms": np.sqrt(np.mean(dtau**2, axis=0)), "tau_max": np.abs(dtau).max(axis=0),
            "predicted_rms_deg": float(np.rad2deg(np.sqrt(np.mean(np.sum(e**2, -1)))))}


def _summary(x):
    if x.size == 0:
        return {}
    q = np.percentile(x, [2.5, 50, 97.5])
    return {"mean": float(x.mean()), "std": float(x.std(ddof=1)) if x.size > 1 else 0.0,
            "min": float(x.min()), "p2.5": float(q[0]), "p50": float(q[1]),
            "p97.5": float(q[2]), "max": float(x.max())}


class _Plan(NamedTuple):
    """The checked inputs of :func:`run_comparison` and the arguments of its programs."""

    variants: tuple
    identified: Params
    identified_lugre: LuGreModel | None
    design: GainDesign
    sensor_cfg: SensorConfig
    rate: float
    n_warm: int
    n: int
    n_draws: int | None
    args: tuple  # (true plant, profile, PRNG key, sensors, gains)
    bank: tuple  # the structurally different variants (one program, a branch each)
    family: tuple  # the augmented variants: lanes of one program with the draws
    lanes: Params | None  # (len(family) + S,) stacked Params, or None


def _plan(identified, true_plant_cfg, profile, n_cycles, seed, design, sensor_cfg,
          cov_draws, variants, warmup_s, identified_lugre) -> _Plan:
    """Check :func:`run_comparison`'s arguments (raising its errors) and build its
    programs' arguments."""
    variants = tuple(variants)
    unknown = [v for v in variants if v not in VARIANTS]
    if not variants or unknown or len(set(variants)) != len(variants):
        raise ValueError(f"variants: expected distinct names from {sorted(VARIANTS)}, got "
                         f"{variants}")
    check_variant_inputs(variants, identified_lugre=identified_lugre,
                         friction_law=true_plant_cfg.friction_law)
    if identified_lugre is not None:
        identified_lugre = LuGreModel(*(jnp.broadcast_to(jnp.asarray(x, jnp.float64), (3,))
                                        for x in identified_lugre))
    if not (isinstance(n_cycles, int | np.integer) and n_cycles >= 1):
        raise ValueError(f"n_cycles: expected an integer >= 1, got {n_cycles!r}")
    sensor_cfg = SensorConfig.default() if sensor_cfg is None else sensor_cfg
    design = design_gains(identified, profile=profile) if design is None else design
    if design.delay_samples != true_plant_cfg.delay:
        raise ValueError(f"design: delay_samples {design.delay_samples} differs from the "
                         f"plant's delay {true_plant_cfg.delay}")
    rate = 1.0 / design.dt
    n_warm = round(warmup_s * rate)
    if warmup_s < 0 or abs(n_warm - warmup_s * rate) > 1e-9 * max(1.0, warmup_s * rate):
        raise ValueError(f"warmup_s: expected >= 0 s and whole samples at {rate:g} Hz, got "
                         f"{warmup_s}")
    n = n_warm + n_steps_of(profile, n_cycles, rate)
    q_ref = profile.angles(profile.sample(1000))[0]
    rep = check_workspace(true_plant_cfg.params, q_ref, what="the profile on the true rig")
    if not rep.ok:
        raise ValueError(rep.message)
    n_draws = None if cov_draws is None else _check_draws(identified, cov_draws)
    key = jax.random.PRNGKey(seed)
    # two programs: the bank of the structurally different variants, and the augmented PD
    # over lanes of Params (the augmented variants, then the draws)
    family = tuple(v for v in variants if v in _AUGMENTED_FAMILY)
    bank = tuple(v for v in variants if v not in _AUGMENTED_FAMILY)
    lanes = None
    if family or n_draws is not None:
        true_static = static_params(true_plant_cfg)
        lanes = [_AUGMENTED_FAMILY[v](identified, true_static) for v in family]
        lanes = jax.tree.map(lambda *xs: jnp.stack(xs), *lanes) if lanes else None
        if n_draws is not None:
            lanes = cov_draws if lanes is None else jax.tree.map(
                lambda a, b: jnp.concatenate([a, jnp.asarray(b, a.dtype)]), lanes,
                cov_draws)
    return _Plan(variants=variants, identified=identified, identified_lugre=identified_lugre,
                 design=design, sensor_cfg=sensor_cfg, rate=rate, n_warm=n_warm, n=n,
                 n_draws=n_draws, args=(true_plant_cfg, profile, key, sensor_cfg,
                                        _gains_of(design)),
                 bank=bank, family=family, lanes=lanes)


def _bank_programs(pl: _Plan):
    """(init program, chunk program, their leading arguments, the chunk's trailing ones) of
    the bank: ``init(*head)``, ``chunk(*head, carry, k0, m, *tail)``."""
    st = _Static(variants=pl.bank, design=_program_design(pl.design))
    return _variants_init, _variants_chunk, (st, pl.identified, pl.identified_lugre,
                                             *pl.args), ()


def _lanes_programs(pl: _Plan):
    """As :func:`_bank_programs`, of the lanes (the augmented variants, then the draws)."""
    st = _Static(variants=("augmented-lanes",), design=_program_design(pl.design))
    return _lanes_init, _lanes_chunk, (st, pl.lanes, *pl.args), (len(pl.family),)


def _run_chunked(programs, n, stage, progress):
    init, chunk, head, tail = programs
    return _chunked(lambda: init(*head), lambda c, k0, m: chunk(*head, c, k0, m, *tail), n,
                    stage, progress)


def warm_comparison(identified: Params, true_plant_cfg: PlantConfig, profile: Profile,
                    n_cycles: int = 3, seed: int = 0, design: GainDesign | None = None,
                    sensor_cfg: SensorConfig | None = None, n_draws: int = 0, *,
                    variants: tuple = DEFAULT_VARIANTS, warmup_s: float = 0.2,
                    identified_lugre: LuGreModel | None = None,
                    prefetch: bool = False, programs: str = "all") -> bool:
    """Compile the programs :func:`run_comparison` will run, without running the loops.

    For a worker thread (:func:`ident.core.aot.warm_in_background`) started before the
    identification ends: the programs depend on the shapes of the parameters, the number of
    draws, the rig, the profile and the design's static part (rate, delay, estimator,
    bandwidth), not on the identified values or the gains (data), so ``identified`` and
    ``design`` may be the nominal ones (or ``design`` :func:`program_design`, which needs no
    python-control). ``n_draws`` stands for a ``cov_draws`` of that many
    draws (0: none). A later :func:`run_comparison` with other shapes compiles its own.
    ``prefetch``: also load the programs an earlier process compiled (``ident.core.aot``'s
    ``prefetch``), for a warm process. ``programs``: ``"all"``, or one of the independent
    sets, for warm-up threads at once: ``"lanes"`` (the augmented variants and the draws,
    which :func:`run_comparison` runs in the calling thread), ``"bank"`` (the structurally
    different variants, which it runs in a worker thread) or ``"mismatch"`` (the
    feedforward mismatch after the runs). Returns whether every program was compiled (or
    loaded) here; raises as :func:`run_comparison`.
    """
    if programs not in ("all", "lanes", "bank", "mismatch"):
        raise ValueError(f"warm_comparison: programs must be 'all', 'lanes', 'bank' or "
                         f"'mismatch', got {programs!r}")
    draws = None if not n_draws else jax.tree.map(
        lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float64), (n_draws,) + jnp.shape(x)),
        identified)
    pl = _plan(identified, true_plant_cfg, profile, n_cycles, seed, design, sensor_cfg,
               draws, variants, warmup_s, identified_lugre)
    m = _chunk_size(pl.n)
    w = (lambda f: f.prefetch) if prefetch else (lambda f: f.warm)
    ok = True
    lanes = programs in ("all", "lanes") and pl.lanes is not None
    bank = programs in ("all", "bank") and bool(pl.bank)
    for progs in ([_lanes_programs(pl)] if lanes else []) + (
            [_bank_programs(pl)] if bank else []):
        init, chunk, head, tail = progs
        ok &= w(init)(*head)
        carry = init(*head)  # the start state (its program is compiled now: microseconds)
        # k0: a Python int, as _chunked's
        ok &= w(chunk)(*head, carry, 0, m, *tail)
    if programs in ("lanes", "bank"):
        return ok
    # the feedforward mismatch along the first variant's reference ((n, 3) and (n,) host
    # arrays, as the runs return them)
    plant = pl.args[0]
    z3, z1 = np.zeros((pl.n, 3)), np.zeros(pl.n)
    ok &= w(_mismatch_arrays)(pl.identified, static_params(plant), jnp.asarray(pl.design.kp),
                              z3, z3, z3, z1)
    return ok


def run_comparison(identified: Params, true_plant_cfg: PlantConfig, profile: Profile,
                   n_cycles: int = 3, seed: int = 0, design: GainDesign | None = None,
                   sensor_cfg: SensorConfig | None = None, cov_draws: Params | None = None, *,
                   variants: tuple = DEFAULT_VARIANTS, warmup_s: float = 0.2,
                   progress: Callable[[str, int, int], None] | None = None,
                   identified_lugre: LuGreModel | None = None,
                   concurrent: bool = True) -> ComparisonResult:
    """Run every variant, then variant (b) over the parameter draws.

    Args:
        identified: the identified parameters (variant (b); geometry for every variant).
        true_plant_cfg: the simulated rig; its ``params`` feed the oracle (c), and with
            ``friction_law="lugre"`` its ``params`` and ``lugre_sigma0``/``lugre_sigma1``
            the LuGre oracle ``"augmented-lugre-oracle"``.
        profile: the motion profile.
        n_cycles: whole cycles in the window (>= 1), after the warm-up.
        seed: PRNG seed of every run.
        design: the gains of every variant; default ``design_gains(identified, profile=...)``
            (20 Hz, zeta 0.7, 1 kHz, delay 1).
        sensor_cfg: default ``SensorConfig.default()``.
        cov_draws: Params with (S,) + shape leaves (e.g.
            :func:`ctrl.compare.draws.draws_from_fit`), or None to skip the uncertainty step.
        variants: names from :data:`VARIANTS`.
        warmup_s: [s] excluded start (whole control samples).
        progress: called as ``progress(stage, done, total)`` after each chunk; stage is
            "variants" or "uncertainty".
        identified_lugre: the identified LuGre dynamic parameters (sigma0, sigma1 (3,)) of
            variant ``"augmented-lugre"`` (its static part is ``identified``), or None.
        concurrent: run the bank of structurally different variants in a worker thread
            while this thread runs the augmented lanes and the draws (the default; the
            results are the same bit for bit); False runs them one after the other.

    Returns:
        :class:`ComparisonResult`.

    Raises:
        ValueError: bad arguments, a profile outside the rig's workspace, a design whose
            delay differs from the plant's, a variant whose run goes non-finite,
            ``"augmented-lugre"`` without ``identified_lugre``, or
            ``"augmented-lugre-oracle"`` on a rig whose friction law is not ``"lugre"``.
    """
    pl = _plan(identified, true_plant_cfg, profile, n_cycles, seed, design, sensor_cfg,
               cov_draws, variants, warmup_s, identified_lugre)
    variants, design, sensor_cfg, identified_lugre = (pl.variants, pl.design, pl.sensor_cfg,
                                                      pl.identified_lugre)
    rate, n_warm, n, n_draws = pl.rate, pl.n_warm, pl.n, pl.n_draws
    bank, family = pl.bank, pl.family
    timing = {}
    sims = {}
    lanes_stage = "variants" if n_draws is None else "uncertainty"
    both = concurrent and bool(bank) and pl.lanes is not None
    # the two programs are independent: with both, the bank runs in a worker thread while
    # this thread runs the lanes (XLA compiles and runs each outside the GIL, so on two
    # cores the first call compiles both at once and later calls overlap their loops);
    # each program's numbers are those of a run alone
    merged = _MergedProgress(progress, {"bank": "variants", "lanes": lanes_stage}) if (
        both and progress is not None) else None

    def run_bank():
        t0 = time.perf_counter()
        prog = progress if merged is None else (lambda s_, k, m: merged("bank", k, m))
        out = _run_chunked(_bank_programs(pl), n, "variants", prog)
        return out, time.perf_counter() - t0

    pool = ThreadPoolExecutor(1, thread_name_prefix="hipsim-bank") if both else None
    try:
        fut = pool.submit(run_bank) if both else None
        if bank and not both:
            out, timing["variants_s"] = run_bank()
            sims.update({v: jax.tree.map(lambda x, i=i: x[i], out) for i, v in enumerate(bank)})
        q = tau = None
        if pl.lanes is not None:
            prog = progress if merged is None else (lambda s_, k, m: merged("lanes", k, m))
            t0 = time.perf_counter()
            full, q, tau = _run_chunked(_lanes_programs(pl), n, lanes_stage, prog)
            timing["lanes_s"] = time.perf_counter() - t0
        if fut is not None:
            out, timing["variants_s"] = fut.result()
            sims.update({v: jax.tree.map(lambda x, i=i: x[i], out) for i, v in enumerate(bank)})
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
    if merged is not None:
        merged.finish()
    if family or n_draws is not None:
        sims.update({v: jax.tree.map(lambda x, i=i: x[i], full) for i, v in enumerate(family)})
        lanes_s = timing.pop("lanes_s")
        if n_draws is None:
            timing["variants_s"] = max(timing.get("variants_s", 0.0), lanes_s)
        else:
            timing["uncertainty_s"] = lanes_s
    sims = {v: sims[v] for v in variants}
    for v, s in sims.items():
        k = _nonfinite_sample(np.concatenate([s.q, s.qd, s.tau], axis=-1))
        if k is not None:
            raise ValueError(f"variant {v!r}: the closed loop went non-finite at sample {k} "
                             f"(t = {k / rate:.3f} s)")
    t_start, t_end = n_warm / rate, n / rate
    limit = np.asarray(true_plant_cfg.torque_limit)
    metrics = {v: jax.tree.map(np.asarray, metrics_from_sim(s, limit, t_start=t_start))
               for v, s in sims.items()}
    first = sims[variants[0]]
    keep = np.asarray(first.t) >= t_start
    mismatch = _mismatch(identified, static_params(true_plant_cfg), first, keep, design)

    spread = None
    if n_draws is not None:
        t0 = time.perf_counter()
        failed = ~np.all(np.isfinite(q).reshape(n_draws, -1)
                         & np.isfinite(tau).reshape(n_draws, -1), axis=-1)
        # one draw at a time: the compiled metrics of the variants serve (no batched compile)
        per = [tracking_metrics(first.t, np.stack([qi, qi], axis=-2), first.ref.q,
                                first.ref.qd, ti, limit, t_start)
               for qi, ti in zip(q, tau, strict=True)]
        m = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *per)
        spread = UncertaintySpread(metrics=m, failed=failed,
                                   summary=_summary(m.rms_norm_deg[~failed, PLATFORM]))
        timing["uncertainty_s"] += time.perf_counter() - t0
    config = {
        "profile": profile.name, "period_s": float(profile.period), "n_cycles": int(n_cycles),
        "warmup_s": float(t_start), "window_s": [t_start, t_end], "seed": int(seed),
        "control_rate_hz": rate, "variants": list(variants),
        "uncertainty_samples": 0 if n_draws is None else int(n_draws),
        "attitude": "true", "headline_platform": f"m{PLATFORM + 1}",
        "plant": true_plant_cfg.to_dict(), "sensors": sensor_cfg.to_dict(),
        "design": {"bandwidth_hz": design.bandwidth_hz, "damping": design.damping,
                   "kp_Nm_per_rad": design.kp.tolist(), "kd_Nms_per_rad": design.kd.tolist(),
                   "delay_samples": design.delay_samples, "stable": design.stable},
    }
    if identified_lugre is not None:  # only then: configs of the other runs are unchanged
        config["identified_lugre"] = {
            "sigma0_Nm_per_rad": np.asarray(identified_lugre.sigma0).tolist(),
            "sigma1_Nms_per_rad": np.asarray(identified_lugre.sigma1).tolist()}
    return ComparisonResult(
        variants=variants, metrics=metrics, sims=sims, t_start=t_start, t_end=t_end,
        period=float(profile.period), torque_limit=limit, uncertainty=spread,
        mismatch=mismatch, config=config, timing=timing)
