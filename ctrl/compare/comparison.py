"""Controller comparison on the simulated rig (issue 6): every variant, then the uncertainty.

:func:`run_comparison` runs each controller variant (:data:`VARIANTS`, all with the gains of
one :class:`ctrl.control.gains.GainDesign`) on the simulated true rig for a warm-up of ``warmup_s``
(default 0.2 s, excluded) followed by ``n_cycles`` whole cycles of the profile (the window of
every metric: t in [warmup_s, warmup_s + n_cycles T)), with the same PRNG key for every run
(common random numbers: the same sensor and load noise, so differences are the controllers').
Then, if parameter draws from the identification covariance are given, it re-runs variant
(b) (``augmented-friction``) with each draw and reports the spread of its tracking error.

Errors are the reference minus the plant's **true** attitude (``metrics_from_sim(...,
attitude="true")``; both platforms share one rotation in the model, so the m1 and m2 rows
are equal). The warm-up: the run starts on the reference with zero torque for the one-sample
delay and the rate filters at zero; the slowest closed-loop mode decays at >= 30 /s
(:mod:`ctrl.control.gains`), so after 0.2 s e^-6 of the start transient is left. Measured on the
default rig (ISO, seed 0): the oracle's RMS error is 1.49e-3 deg over [0, 1) s, 3.93e-4 over
[0.2, 1.2) s, and 3.85e-4, 3.83e-4, 3.91e-4 over [1, 2), [1.2, 2.2), [2, 3) s (its
window-to-window spread is 2 %); plain PD, (a), (b) and computed torque agree between
[0.2, 1.2) and [1.2, 2.2) s within 0.2 %, the workspace PD (drifting AHRS) within 4 %.

The oracle's floor (3.9e-4 deg on the default rig) is the sampled loop's, not the sensors'
or the model's: 3.9e-4 deg with ideal sensors, 3.5e-4 with the plant's own sharper Coulomb
width in the feedforward, 2.7e-4 on the ``"smooth"`` plant (the model exactly); over half of
its square sits near the screw reversals, where the friction torque changes within a 1 ms
period that the held, delayed torque cannot follow. :func:`headline` explains a missed
target with the numbers of the run (the identified model's torque mismatch and the
quasi-static error it predicts).

Compiled programs (the plant dominates the compile, ~15-30 s): one for all variants (a
:func:`ctrl.control.controllers.controller_bank`, one lane per variant under ``vmap``: the bank's
``lax.switch`` becomes a select, every lane evaluates every branch, cheap against the plant
for a handful of lanes) and one for the draws (``vmap`` of the closed loop of variant (b)
built inside the mapped function from the drawn :class:`~ident.model.params.Params`, a data
leaf). Both take the parameters as data and the gains as static configuration, and run in
chunks of equal length (progress per chunk), so a second comparison with other parameters
compiles nothing.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ctrl.compare.metrics import TrackingMetrics, metrics_from_sim, tracking_metrics
from ctrl.control import controllers as C
from ctrl.control.gains import GainDesign, design_gains
from ctrl.rig.closed_loop import n_steps_of, sim_init, sim_run
from ctrl.rig.parallel import batch_map
from ctrl.rig.plant import PlantConfig
from ctrl.rig.sensors import SensorConfig
from ident.core.linalg3 import solve3
from ident.model.dynamics import torque
from ident.model.params import Params
from ident.model.profiles import Profile
from ident.model.transmission import screw_jacobian
from ident.model.workspace import check_workspace

__all__ = [
    "VARIANTS",
    "DEFAULT_VARIANTS",
    "TARGETS",
    "UncertaintySpread",
    "ComparisonResult",
    "run_comparison",
    "draws_from_covariance",
    "draws_from_fit",
    "comparison_table",
    "headline",
    "write_comparison",
]

# name -> builder(identified, true_params, design); the variants and extra baselines
VARIANTS: dict[str, Callable[[Params, Params, GainDesign], Any]] = {
    "plain-pd": lambda p, t, d: C.plain_pd(p, d),
    "workspace-pd": lambda p, t, d: C.plain_workspace_pd(p, d),
    "augmented-rigid": lambda p, t, d: C.augmented_rigid(p, d),  # (a)
    "augmented-friction": lambda p, t, d: C.augmented_friction(p, d),  # (b)
    "augmented-oracle": lambda p, t, d: C.augmented_oracle(t, d),  # (c)
    "computed-torque-friction": lambda p, t, d: C.computed_torque_friction(p, d),
    "computed-torque-rigid": lambda p, t, d: C.computed_torque_rigid(p, d),
    "computed-torque-oracle": lambda p, t, d: C.computed_torque_oracle(t, d),
}
DEFAULT_VARIANTS = ("plain-pd", "workspace-pd", "augmented-rigid", "augmented-friction",
                    "augmented-oracle", "computed-torque-friction")
IDENTIFIED = "augmented-friction"
TARGETS = {"plain_over_identified": 5.0, "rigid_over_identified": 2.0,
           "identified_over_oracle": 1.2}
"""The issue's targets: plain / (b) >= 5, (a) / (b) >= 2, (b) / (c) <= 1.2 (RMS error)."""
PLATFORM = 1  # the controlled platform m2 (paper); its row gives the headline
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


def _bank(st: _Static, identified: Params, true_params: Params):
    return C.controller_bank(*(VARIANTS[v](identified, true_params, st.design)
                               for v in st.variants))


def _rate(st: _Static) -> float:
    return 1.0 / st.design.dt


@functools.partial(jax.jit, static_argnames="st")
def _variants_init(st, identified, plant, profile, key, sensors):
    c = sim_init(plant, _bank(st, identified, plant.params), profile, key, sensors, _rate(st))
    lanes = len(st.variants)
    c = jax.tree.map(lambda x: jnp.broadcast_to(x, (lanes,) + jnp.shape(x)), c)
    return c._replace(ctrl=C.select(c.ctrl, jnp.arange(lanes)))


@functools.partial(jax.jit, static_argnames=("st", "n_steps"))
def _variants_chunk(st, identified, plant, profile, key, sensors, carry, k0, n_steps):
    bank = _bank(st, identified, plant.params)
    return batch_map(lambda c: sim_run(plant, bank, profile, key, sensors, c, k0, n_steps,
                                       _rate(st)), carry)


@functools.partial(jax.jit, static_argnames="st")
def _draws_init(st, draws, plant, profile, key, sensors):
    return batch_map(lambda p: sim_init(plant, C.augmented_friction(p, st.design), profile,
                                        key, sensors, _rate(st)), draws)


@functools.partial(jax.jit, static_argnames=("st", "n_steps"))
def _draws_chunk(st, draws, plant, profile, key, sensors, carry, k0, n_steps):
    def lane(p, c):
        c, r = sim_run(plant, C.augmented_friction(p, st.design), profile, key, sensors, c,
                       k0, n_steps, _rate(st))
        return c, (r.q, r.tau)

    return batch_map(lane, draws, carry)


def _chunked(init, chunk, n, stage, progress):
    """Run ``chunk(carry, k0, m)`` over n samples in equal chunks; outputs cut to n."""
    n_chunks = max(1, math.ceil(n / _CHUNK_MAX))
    m = math.ceil(n / n_chunks)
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


def draws_from_covariance(mean: Params, theta, cov, to_params: Callable, n: int,
                          key) -> Params:
    """Gaussian parameter draws, stacked: ``to_params(mean, theta_s)`` for theta_s ~ N(theta, cov).

    Args:
        mean: the point estimate (structure of the draws).
        theta: (K,) estimated coordinates [their units].
        cov: (K, K) their covariance (symmetric positive semi-definite).
        to_params: ``(mean, theta_s (K,)) -> Params``, jnp-traceable (vmapped).
        n: number of draws S >= 1.
        key: PRNG key.

    Returns:
        Params with (S,) + shape leaves.

    Raises:
        ValueError: bad shapes, non-finite values, or a covariance that is not PSD.
    """
    theta = np.asarray(theta, np.float64)
    cov = np.asarray(cov, np.float64)
    k = theta.shape[0] if theta.ndim == 1 else -1
    if k < 1 or cov.shape != (k, k) or not (np.isfinite(theta).all() and np.isfinite(cov).all()):
        raise ValueError(f"draws_from_covariance: expected finite theta (K,) and cov (K, K), "
                         f"got {theta.shape} and {cov.shape}")
    if n < 1:
        raise ValueError(f"draws_from_covariance: n must be >= 1, got {n}")
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    if w.min() < -1e-9 * max(w.max(), 0.0):  # rounding of a PSD matrix stays above this
        raise ValueError(f"draws_from_covariance: cov is not positive semi-definite "
                         f"(smallest eigenvalue {w.min():.3g})")
    root = v * np.sqrt(np.clip(w, 0.0, None))
    z = np.asarray(jax.random.normal(key, (n, k)))
    samples = jnp.asarray(theta + z @ root.T)
    return jax.jit(jax.vmap(to_params, in_axes=(None, 0)))(mean, samples)


def draws_from_fit(params: Params, record, n: int, key) -> Params:
    """Draws of the identified Params from an export's covariance (``ident.fit.export.load_fit``).

    The export's covariance is over its ``identified`` quantities: the base parameters
    beta (combinations b = theta_base + lumping theta_dep of the linear coordinates) then
    the nonlinear entries. A draw sets the base coordinates to beta_s - lumping theta_dep
    with the dependent coordinates kept at their fixed values (as the fit does), maps them
    back with :func:`ident.model.regressor.with_linear_coords` (c_F, c_0 to hip_mu, thrust_mu),
    and sets the nonlinear entries; at the estimate it gives ``params`` back.

    Args:
        params, record: the pair that ``ident.fit.export.load_fit`` returns.
        n: number of draws S >= 1.
        key: PRNG key.

    Returns:
        Params with (S,) + shape leaves.
    """
    from ident.model.regressor import (
        coordinate_names,
        linear_coords,
        with_linear_coords,
        with_nonlinear_values,
    )

    spec, idf = record.spec, record.identifiability
    coord = coordinate_names(spec)
    bi = np.array([coord.index(c) for c in idf["base"]], dtype=int)
    di = np.array([coord.index(c) for c in idf["dependent"]], dtype=int)
    r = len(bi)
    lump = np.asarray(idf["lumping"], np.float64).reshape(r, len(di))
    theta0 = np.asarray(linear_coords(spec, params))
    offset = lump @ theta0[di] if len(di) else np.zeros(r)
    mean = np.array([e["value"] for e in record.identified], np.float64)

    def to_params(p, x):
        p = with_linear_coords(p, spec, jnp.asarray(theta0).at[bi].set(x[:r] - offset))
        return with_nonlinear_values(p, spec, x[r:]) if spec.nonlinear else p

    return draws_from_covariance(params, mean, record.covariance, to_params, n, key)


@jax.jit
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


def run_comparison(identified: Params, true_plant_cfg: PlantConfig, profile: Profile,
                   n_cycles: int = 3, seed: int = 0, design: GainDesign | None = None,
                   sensor_cfg: SensorConfig | None = None, cov_draws: Params | None = None, *,
                   variants: tuple = DEFAULT_VARIANTS, warmup_s: float = 0.2,
                   progress: Callable[[str, int, int], None] | None = None
                   ) -> ComparisonResult:
    """Run every variant, then variant (b) over the parameter draws (module docstring).

    Args:
        identified: the identified parameters (variant (b); geometry for every variant).
        true_plant_cfg: the simulated rig; its ``params`` feed the oracle (c).
        profile: the motion profile.
        n_cycles: whole cycles in the window (>= 1), after the warm-up.
        seed: PRNG seed of every run.
        design: the gains of every variant; default ``design_gains(identified, profile=...)``
            (20 Hz, zeta 0.7, 1 kHz, delay 1).
        sensor_cfg: default ``SensorConfig.default()``.
        cov_draws: Params with (S,) + shape leaves (e.g. :func:`draws_from_covariance`), or
            None to skip the uncertainty step.
        variants: names from :data:`VARIANTS`.
        warmup_s: [s] excluded start (whole control samples).
        progress: called as ``progress(stage, done, total)`` after each chunk; stage is
            "variants" or "uncertainty".

    Returns:
        :class:`ComparisonResult`.

    Raises:
        ValueError: bad arguments, a profile outside the rig's workspace, a design whose
            delay differs from the plant's, or a variant whose run goes non-finite.
    """
    variants = tuple(variants)
    unknown = [v for v in variants if v not in VARIANTS]
    if not variants or unknown or len(set(variants)) != len(variants):
        raise ValueError(f"variants: expected distinct names from {sorted(VARIANTS)}, got "
                         f"{variants}")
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
    st = _Static(variants=variants, design=design)
    key = jax.random.PRNGKey(seed)
    args = (true_plant_cfg, profile, key, sensor_cfg)
    timing = {}

    t0 = time.perf_counter()
    out = _chunked(lambda: _variants_init(st, identified, *args),
                   lambda c, k0, m: _variants_chunk(st, identified, *args, c, k0, m),
                   n, "variants", progress)
    timing["variants_s"] = time.perf_counter() - t0
    sims = {v: jax.tree.map(lambda x, i=i: x[i], out) for i, v in enumerate(variants)}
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
    mismatch = _mismatch(identified, true_plant_cfg.params, first, keep, design)

    spread = None
    if n_draws is not None:
        t0 = time.perf_counter()
        q, tau = _chunked(lambda: _draws_init(st, cov_draws, *args),
                          lambda c, k0, m: _draws_chunk(st, cov_draws, *args, c, k0, m),
                          n, "uncertainty", progress)
        failed = ~np.all(np.isfinite(q).reshape(n_draws, -1)
                         & np.isfinite(tau).reshape(n_draws, -1), axis=-1)
        # one draw at a time: the compiled metrics of the variants serve (no batched compile)
        per = [tracking_metrics(first.t, np.stack([qi, qi], axis=-2), first.ref.q,
                                first.ref.qd, ti, limit, t_start)
               for qi, ti in zip(q, tau, strict=True)]
        m = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *per)
        spread = UncertaintySpread(metrics=m, failed=failed,
                                   summary=_summary(m.rms_norm_deg[~failed, PLATFORM]))
        timing["uncertainty_s"] = time.perf_counter() - t0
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
    return ComparisonResult(
        variants=variants, metrics=metrics, sims=sims, t_start=t_start, t_end=t_end,
        period=float(profile.period), torque_limit=limit, uncertainty=spread,
        mismatch=mismatch, config=config, timing=timing)



# ---- reporting ------------------------------------------------------------------------------

_AXES = ("FE", "AA", "IER")
FILES = ("comparison.csv", "comparison.json", "tracking_error.png", "torque.png")
SCHEMA = "hipsim.compare/1"


def _num(x):
    x = float(x)
    return None if math.isnan(x) else x


def comparison_table(result: ComparisonResult) -> list[dict]:
    """One row per variant, platform (m1, m2) and axis (FE, AA, IER); degrees, N m, s.

    Columns: variant, platform, axis, rms_deg, max_deg, reversal_deg (mean |error| at the
    axis's reversals; None if it has none), n_reversals, rms_norm_deg (the platform's RMS
    error norm), then per screw i = 1..3 tau_rms_Nm_i, tau_max_Nm_i, saturation_s_i.
    """
    rows = []
    for v in result.variants:
        m = result.metrics[v]
        screw = {}
        for i in range(3):
            screw[f"tau_rms_Nm_{i + 1}"] = float(m.tau_rms[i])
            screw[f"tau_max_Nm_{i + 1}"] = float(m.tau_max[i])
            screw[f"saturation_s_{i + 1}"] = float(m.saturation_s[i])
        for j in range(2):
            for i, ax in enumerate(_AXES):
                rows.append({"variant": v, "platform": f"m{j + 1}", "axis": ax,
                             "rms_deg": float(m.rms_deg[j, i]), "max_deg": float(m.max_deg[j, i]),
                             "reversal_deg": _num(m.reversal_deg[j, i]),
                             "n_reversals": int(m.n_reversals[i]),
                             "rms_norm_deg": float(m.rms_norm_deg[j]), **screw})
    return rows


def headline(result: ComparisonResult) -> dict:
    """The issue's ratios of RMS attitude error (norm over FE, AA, IER, platform m2).

    Returns:
        {"rms_deg": {variant: value}, "ratios": {name: value}, "targets": :data:`TARGETS`,
        "met": {name: bool}, "oracle_gap_closed": (plain - b) / (plain - c),
        "sentences": [plain-text verdicts with the numbers]}; a ratio whose variants were
        not run is absent.
    """
    rms = {v: float(result.metrics[v].rms_norm_deg[PLATFORM]) for v in result.variants}
    pairs = {"plain_over_identified": ("plain-pd", IDENTIFIED),
             "rigid_over_identified": ("augmented-rigid", IDENTIFIED),
             "identified_over_oracle": (IDENTIFIED, "augmented-oracle")}
    ratios, met, say = {}, {}, []
    for name, (a, b) in pairs.items():
        if a not in rms or b not in rms:
            continue
        r = ratios[name] = rms[a] / rms[b]
        goal = TARGETS[name]
        ok = met[name] = r <= goal if name == "identified_over_oracle" else r >= goal
        rel = "<=" if name == "identified_over_oracle" else ">="
        verdict = "met" if ok else f"MISSED by a factor {max(r / goal, goal / r):.3g}"
        say.append(f"{a} / {b} = {r:.3g} (target {rel} {goal:g}): {verdict}")
    out = {"rms_deg": rms, "ratios": ratios, "targets": dict(TARGETS), "met": met}
    if {"plain-pd", IDENTIFIED, "augmented-oracle"} <= set(rms):
        gap = rms["plain-pd"] - rms["augmented-oracle"]
        out["oracle_gap_closed"] = (rms["plain-pd"] - rms[IDENTIFIED]) / gap
    if met.get("identified_over_oracle") is False:
        mm = result.mismatch
        oracle, kp = rms["augmented-oracle"], np.mean(result.config["design"]["kp_Nm_per_rad"])
        say.append(
            f"why: (b) exceeds the oracle by {rms[IDENTIFIED] - oracle:.3g} deg RMS. The "
            f"identified model's torque differs from the true parameters' by RMS "
            f"{_mnm(mm['tau_rms'])} mN m (max {_mnm(mm['tau_max'])}) along the reference; "
            f"through the PD (K_p {kp:.3g} N m/rad) that alone predicts "
            f"{mm['predicted_rms_deg']:.3g} deg RMS (quasi-static estimate; the loop "
            f"attenuates mismatch pulses shorter than its response). The oracle's own "
            f"{oracle:.3g} deg is the floor of the sampled loop (a torque held over each period "
            f"after a one-sample delay cannot follow friction that changes within a period: "
            f"the Coulomb flip at screw reversals, the eq. 16 moment turning with omega), so "
            f"the target leaves at most {0.2 * oracle:.2g} deg to model error, "
            f"{mm['predicted_rms_deg'] / (0.2 * oracle):.3g} times less than the mismatch above "
            f"gives: out of reach for a fitted model without the plant's friction terms. (b) "
            f"closes {100 * out['oracle_gap_closed']:.2f} % of the plain-PD-to-oracle gap.")
    u = result.uncertainty
    if u is not None and u.summary:
        s = u.summary
        say.append(f"uncertainty: (b) over {int((~u.failed).sum())} draws: RMS error "
                   f"{s['mean']:.3g} +- {s['std']:.2g} deg, 95 % range [{s['p2.5']:.3g}, "
                   f"{s['p97.5']:.3g}] deg" + (f"; {int(u.failed.sum())} draws went "
                                               "non-finite" if u.failed.any() else ""))
    out["sentences"] = say
    return out


def _mnm(x):
    return "[" + ", ".join(f"{1e3 * v:.3g}" for v in np.asarray(x)) + "]"


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return _num(x)
    return x


def _last_cycle(result, s):
    t = np.asarray(s.t)
    keep = t >= result.t_end - result.period - 0.5 / result.config["control_rate_hz"]
    return t[keep] - t[keep][0], keep


def _plots(result, err_path, tau_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    nv = len(result.variants)
    fig = Figure(figsize=(8.0, 1.9 * nv + 0.6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axs = fig.subplots(nv, 1, sharex=True, squeeze=False)[:, 0]
    for ax, v in zip(axs, result.variants, strict=True):
        s = result.sims[v]
        x, keep = _last_cycle(result, s)
        e = np.rad2deg(np.asarray(s.ref.q - s.q))[keep]
        for i, name in enumerate(_AXES):
            ax.plot(x, e[:, i], lw=0.8, label=name)
        ax.set_title(f"{v}: RMS |e| {result.metrics[v].rms_norm_deg[PLATFORM]:.3g} deg",
                     fontsize=9)
        ax.set_ylabel("error [deg]")
    axs[0].legend(fontsize=8, ncol=3)
    axs[-1].set_xlabel("time in the last cycle [s]")
    fig.savefig(err_path, dpi=110, format="png")
    fig = Figure(figsize=(8.0, 7.0), constrained_layout=True)
    FigureCanvasAgg(fig)
    axs = fig.subplots(3, 1, sharex=True)
    # a variant whose RMS torque is over twice the median (the workspace PD's AHRS noise)
    # is drawn faint behind the others, and the axes are scaled to the others
    level = {v: float(np.mean(result.metrics[v].tau_rms)) for v in result.variants}
    loud = {v for v in level if level[v] > 2 * np.median(list(level.values()))}
    top = np.zeros(3)
    for v in result.variants:
        s = result.sims[v]
        x, keep = _last_cycle(result, s)
        tau = np.asarray(s.tau)[keep]
        if v not in loud:
            top = np.maximum(top, np.abs(tau).max(axis=0))
        for i in range(3):
            axs[i].plot(x, tau[:, i], lw=0.7, label=v + (" (beyond the axes)" if v in loud
                                                          else ""),
                        alpha=0.3 if v in loud else 1.0, zorder=0 if v in loud else 2)
    for i in range(3):
        axs[i].set_ylabel(f"screw {i + 1} torque [N m]")
        if loud and top[i] > 0:
            axs[i].set_ylim(-1.15 * top[i], 1.15 * top[i])
    axs[0].set_title(f"applied motor torque (limit +-{float(np.max(result.torque_limit)):g} "
                     "N m)", fontsize=9)
    axs[0].legend(fontsize=7, ncol=2)
    axs[-1].set_xlabel("time in the last cycle [s]")
    fig.savefig(tau_path, dpi=110, format="png")


def write_comparison(result: ComparisonResult, out_dir, overwrite: bool = False) -> list:
    """Write :data:`FILES` into ``out_dir`` (created if missing; its parent must exist).

    Each file is written to a temporary file in ``out_dir`` and moved into place with
    ``os.replace``. Nothing is written if any of them exists and ``overwrite`` is False.

    Returns:
        The written paths.

    Raises:
        FileExistsError: an output exists and ``overwrite`` is False, or ``out_dir`` is a file.
        FileNotFoundError: the parent of ``out_dir`` does not exist.
    """
    import csv
    import json
    import os
    import tempfile
    from pathlib import Path

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a directory")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"{out.parent}: the parent folder of the output does not exist")
    paths = [out / f for f in FILES]
    there = [str(p) for p in paths if p.exists()]
    if there and not overwrite:
        raise FileExistsError(f"{', '.join(there)} already exist(s); pass --force "
                              "(overwrite=True) to replace")
    out.mkdir(exist_ok=True)
    rows = comparison_table(result)
    u = result.uncertainty
    doc = {"schema": SCHEMA, "config": result.config, "headline": headline(result),
           "rows": rows, "mismatch": result.mismatch, "timing": result.timing,
           "uncertainty": None if u is None else {
               "n_samples": int(u.failed.size), "n_failed": int(u.failed.sum()),
               "summary_rms_norm_deg": u.summary,
               "rms_norm_deg": u.metrics.rms_norm_deg[:, PLATFORM],
               "rms_deg": u.metrics.rms_deg[:, PLATFORM], "failed": u.failed}}
    tmps = {}
    try:
        for p in paths:
            fd, tmp = tempfile.mkstemp(dir=out, prefix=f".{p.name}.", suffix=".tmp")
            os.close(fd)
            tmps[p] = tmp
        with open(tmps[paths[0]], "w", encoding="utf-8", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows([{k: ("" if v is None else v) for k, v in r.items()} for r in rows])
        with open(tmps[paths[1]], "w", encoding="utf-8", newline="") as f:
            f.write(json.dumps(_jsonable(doc), indent=2, allow_nan=False) + "\n")
        _plots(result, tmps[paths[2]], tmps[paths[3]])
        for p, tmp in tmps.items():
            os.chmod(tmp, 0o644)
            os.replace(tmp, p)
    finally:
        for tmp in tmps.values():
            if os.path.exists(tmp):
                os.remove(tmp)
    return paths
