"""Multi-start optimisation of an excitation trajectory under the rig's limits.

:func:`design_excitation` maximises the criterion of :mod:`ident.design.criterion` over the
Fourier coefficients of :mod:`ident.design.trajectory` with every limit of
:class:`ident.design.limits.RigLimits` enforced *during* the optimisation, by an augmented
Lagrangian on the constraint values of :mod:`ident.design.constraints` at every grid sample of
the period and both ramps (one multiplier per sample and limit):

    minimise  -crit(z) / r + sum_(n,c) [max(0, lam_nc + mu g_nc(z))^2 - lam_nc^2] / (2 mu)

with g tightened by ``limits.safety``; the inner problem is solved by Adam (optax) with the
exact gradient from ``jax.value_and_grad``, the multipliers are updated lam <- max(0, lam +
mu g) and mu grows geometrically between outer iterations. All starts run in one vmapped,
jitted program (one compile per shape). Each start is then checked without the tightening on
a grid ``check_factor`` (default 10) times denser; the best feasible start is kept, and a
design with no feasible start raises :class:`DesignInfeasibleError` naming the limits it
violates.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ident.core.errors import HipsimInputError
from ident.design.constraints import (
    CONSTRAINT_GROUPS,
    CONSTRAINT_NAMES,
    ConstraintReport,
    check_constraints,
    constraint_columns,
    constraint_values,
    segment_samples,
)
from ident.design.criterion import (
    CRITERIA,
    DesignProblem,
    Prediction,
    criterion_value,
    information_from_regressor,
    parameter_weights,
    predict,
    relative_weights,
)
from ident.design.limits import DesignInputError, LimitsError, RigLimits
from ident.design.trajectory import (
    ANGLE_UNIT,
    LOAD_MEAN_UNIT,
    LOAD_UNIT,
    FourierTrajectory,
    evaluate,
    from_vector,
    n_design_variables,
)
from ident.model.leg_kinematics import kinematics
from ident.model.params import Params
from ident.model.regressor import regressor
from ident.model.transmission import screw_ratio

__all__ = [
    "DesignConfig",
    "DesignResult",
    "StartResult",
    "DesignInfeasibleError",
    "design_excitation",
    "check_limits_satisfiable",
    "objective",
    "select_best",
    "random_starts",
    "load_harmonics_for",
    "MAX_HARMONICS",
    "PERIOD_RANGE",
    "MAX_FREQUENCY_HZ",
]

MAX_HARMONICS = 12
PERIOD_RANGE = (0.5, 60.0)
"""[s] allowed periods (whole milliseconds: the 1 kHz log needs whole samples per period)."""
MAX_FREQUENCY_HZ = 5.0
"""[Hz] highest allowed harmonic K / T (gait-like motion; the derivative cutoffs of the fit,
30-300 Hz, stay far above it)."""


class DesignInfeasibleError(HipsimInputError):
    """No start of the design ends feasible; the message names the violated limits."""


@dataclass(frozen=True)
class DesignConfig:
    """Options of :func:`design_excitation` (static).

    Attributes:
        n_harmonics: K, harmonics of the gait angles (1..:data:`MAX_HARMONICS`).
        period: [s] period T (:data:`PERIOD_RANGE`, whole ms, K / T <= 5 Hz).
        cycles: C, logged cycles the information is computed for (>= 1).
        n_load_harmonics: K_F; default min(K, floor(load_bandwidth_hz T)).
        n_grid: grid points per period for the criterion and the constraints; default
            max(64, 20 K).
        check_factor: the final check's grid is this many times denser (>= 1; 10).
        starts: random starts (>= 1); seed: their PRNG seed.
        criterion: ``"d"``, ``"e"`` or ``"a"`` (:data:`ident.design.criterion.CRITERIA`).
        weights: for ``"a"``: None (every base parameter, weight 1) or ``((name, w), ...)``
            (only these base parameters; names checked by :func:`design_excitation`).
        outer, inner: augmented-Lagrangian outer iterations and Adam steps per outer one.
        learning_rate: Adam step size in design units; mu0, mu_growth: penalty weight and
            its growth per outer iteration.
        start_scale: std of the random starting coefficients in design units.
    """

    n_harmonics: int = 5
    period: float = 2.0
    cycles: int = 20
    n_load_harmonics: int | None = None
    n_grid: int | None = None
    check_factor: int = 10
    starts: int = 8
    seed: int = 0
    criterion: str = "d"
    weights: tuple[tuple[str, float], ...] | None = None
    outer: int = 6
    inner: int = 120
    learning_rate: float = 0.03
    mu0: float = 30.0
    mu_growth: float = 3.0
    start_scale: float = 0.4

    def __post_init__(self):
        def integer(name, lo, hi=None):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo or (
                    hi is not None and v > hi):
                rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
                raise DesignInputError(f"{name}: expected an integer {rng}, got {v!r}")

        integer("n_harmonics", 1, MAX_HARMONICS)
        integer("cycles", 1)
        integer("check_factor", 1)
        integer("starts", 1)
        integer("seed", 0)
        integer("outer", 1)
        integer("inner", 1)
        T = self.period
        if isinstance(T, bool) or not isinstance(T, int | float) or not math.isfinite(T):
            raise DesignInputError(f"period: expected a number of seconds, got {T!r}")
        if not PERIOD_RANGE[0] <= T <= PERIOD_RANGE[1]:
            raise DesignInputError(f"period: {T:g} s is out of range; expected "
                                   f"{PERIOD_RANGE[0]:g}..{PERIOD_RANGE[1]:g} s")
        if abs(T * 1000 - round(T * 1000)) > 1e-9:
            raise DesignInputError(f"period: {T!r} s is not a whole number of milliseconds "
                                   "(the 1 kHz log needs whole samples per period)")
        if self.n_harmonics / T > MAX_FREQUENCY_HZ + 1e-12:
            raise DesignInputError(
                f"harmonics: {self.n_harmonics} harmonics of a {T:g} s period reach "
                f"{self.n_harmonics / T:g} Hz, above the {MAX_FREQUENCY_HZ:g} Hz allowed; use "
                f"at most {int(MAX_FREQUENCY_HZ * T)} harmonics or a longer period")
        if self.n_load_harmonics is not None:
            integer("n_load_harmonics", 1, MAX_HARMONICS)
        if self.n_grid is not None:
            integer("n_grid", 4 * self.n_harmonics + 2)
        if self.criterion not in CRITERIA:
            raise DesignInputError(f"criterion: expected one of {CRITERIA}, got "
                                   f"{self.criterion!r}")
        if self.weights is not None:
            try:
                pairs = tuple((str(n), float(v)) for n, v in self.weights)
            except (TypeError, ValueError):
                raise DesignInputError(f"weights: expected (name, weight) pairs, got "
                                       f"{self.weights!r}") from None
            object.__setattr__(self, "weights", pairs)  # hashable: the program's key
        if self.weights is not None and self.criterion != "a":
            raise DesignInputError(f"weights: only criterion 'a' takes weights, got criterion "
                                   f"{self.criterion!r}")
        if self.weights is not None and not self.weights:
            raise DesignInputError("weights: expected at least one (name, weight) pair")
        for n in ("learning_rate", "mu0", "mu_growth", "start_scale"):
            v = getattr(self, n)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise DesignInputError(f"{n}: expected a finite number > 0, got {v!r}")

    @property
    def grid(self) -> int:
        return self.n_grid if self.n_grid is not None else max(64, 20 * self.n_harmonics)


def load_harmonics_for(cfg: DesignConfig, limits: RigLimits) -> int:
    """K_F: the configured count, or min(K, floor(load_bandwidth_hz T)); checked >= 1."""
    kf_max = int(math.floor(limits.load_bandwidth_hz * cfg.period + 1e-9))
    kf = cfg.n_load_harmonics if cfg.n_load_harmonics is not None else min(cfg.n_harmonics,
                                                                            kf_max)
    if kf < 1 or kf > kf_max:
        raise LimitsError(
            f"load_bandwidth_hz: {limits.load_bandwidth_hz:g} Hz allows load harmonics up to "
            f"{kf_max} of a {cfg.period:g} s period, asked for {kf}: a load that cannot vary "
            "leaves c_F and c_0 inseparable")
    return kf


def check_limits_satisfiable(params: Params, true_params: Params, limits: RigLimits) -> None:
    """Refuse limits that no usable trajectory can meet, saying which (host call).

    Checks that (1) some pose within the gait-angle ranges meets the stroke, singularity and
    workspace limits at rest; (2) the slider speed limit allows the fit's minimum screw speed;
    (3) at such a pose the motor torque of the true rig, moving slowly at the minimum screw
    speed under the lowest load, stays below the torque bound for some direction of motion.

    Raises:
        LimitsError: naming the limit(s) that make every trajectory infeasible.
    """
    ranges = limits.angle_ranges
    v_min = limits.min_screw_speed / float(screw_ratio(params))
    if v_min >= limits.slider_speed * (1 - limits.safety):
        raise LimitsError(
            f"slider_speed: {limits.slider_speed:g} m/s leaves no room above the fit's minimum "
            f"screw speed {limits.min_screw_speed:g} rad/s = {v_min:.4g} m/s of slider speed: "
            "no sample could be used")
    g1 = [np.linspace(lo, hi, 7) for lo, hi in ranges]
    qs = np.stack(np.meshgrid(*g1, indexing="ij"), axis=-1).reshape(-1, 3)
    z = np.zeros_like(qs)
    f = np.full(qs.shape[0], limits.load_range[0])
    g = np.asarray(_cv_jit(params, true_params, limits, qs, z, z, f, np.zeros_like(f)))
    pose_cols = [c for grp in ("gait-angle range", "slider stroke", "J_a singularity margin",
                               "J_b singularity margin", "workspace")
                 for c in CONSTRAINT_GROUPS[grp]]
    gp = g[:, pose_cols]
    ok = (gp <= -limits.safety).all(axis=1)
    if not ok.any():
        best = int(np.argmin(gp.max(axis=1)))
        bad = [CONSTRAINT_NAMES[pose_cols[j]] for j in np.flatnonzero(gp[best] > -limits.safety)]
        raise LimitsError(
            "no pose within the gait-angle ranges meets the pose limits at rest (checked on a "
            f"7x7x7 grid); the best pose violates: {', '.join(bad)}")
    # slow motion at the minimum screw speed, each gait axis and direction, at the good poses
    good = qs[ok]
    tau_cols = list(CONSTRAINT_GROUPS["motor torque"])
    best_tau = np.inf
    for ax in range(3):
        for sgn in (-1.0, 1.0):
            qd = np.zeros_like(good)
            qd[:, ax] = sgn * 1e-3
            k = _kin_jit(params, jnp.asarray(good), jnp.asarray(qd), jnp.zeros_like(qd))
            sp = np.abs(np.asarray(k.Ld)).min(axis=1) * float(screw_ratio(params))
            scale = (limits.min_screw_speed * 1.5) / np.maximum(sp, 1e-12)
            qd = qd * scale[:, None]
            gg = np.asarray(_cv_jit(params, true_params, limits, good, qd, np.zeros_like(qd),
                                    np.full(good.shape[0], limits.load_range[0]),
                                    np.zeros(good.shape[0])))
            best_tau = min(best_tau, float(gg[:, tau_cols].max(axis=1).min()))
    if best_tau > -limits.safety:
        raise LimitsError(
            f"torque_peak / torque_fraction: the bound {limits.torque_limit:.4g} N m is below "
            "the true rig's friction and gravity torque at the slowest usable motion (every "
            f"screw at 1.5 x {limits.min_screw_speed:g} rad/s, load {limits.load_range[0]:g} N;"
            f" {100 * best_tau:+.1f} % of the bound at the best pose): no trajectory can move")


_cv_jit = jax.jit(constraint_values, static_argnames=("limits",))
_kin_jit = jax.jit(kinematics)  # one program for the six directions (op by op: 6 x ~1 s)


def objective(z, lam, mu, per, prob: DesignProblem, limits: RigLimits, cfg: DesignConfig,
              kf: int):
    """Augmented-Lagrangian objective of one start (scalar; module docstring).

    One kinematics and one regressor evaluation (of ``prob.torque_spec``) on the period's grid
    and both ramps give the information (periodic part) and every constraint (the true
    rig's torque is tau0 + Y theta_true).

    Args:
        z: (n,) design vector; lam: (3 n_grid, C) multipliers; mu: penalty weight.
        per: logged samples each grid point stands for (rate T C / n_grid).

    Returns:
        ``(value, (criterion, g))``: g (3 n_grid, C) the tightened constraint values.
    """
    traj = from_vector(z, cfg.n_harmonics, kf, cfg.period)
    n = cfg.grid
    q, qd, qdd, f, fd = segment_samples(traj, n)
    k = kinematics(prob.params, q, qd, qdd)
    Y, tau0 = regressor(prob.params, prob.torque_spec, q, qd, qdd, f)
    tau = tau0 + Y @ prob.theta_true
    M, _ = information_from_regressor(prob, Y[:n], tau[:n],
                                      screw_ratio(prob.params) * k.Ld[:n], per)
    r = M.shape[0]
    M = M + (1e-12 * jnp.trace(M) / r) * jnp.eye(r)  # keeps a start without motion finite
    rel = relative_weights(prob, cfg.weights) if cfg.criterion == "a" else None
    crit = criterion_value(M, cfg.criterion, rel) / (r if cfg.criterion == "d" else 1)
    g = constraint_columns(prob.params, limits, q, k, tau, f, fd, tighten=limits.safety)
    pen = jnp.sum(jnp.maximum(0.0, lam + mu * g) ** 2 - lam**2) / (2 * mu)
    return -crit + pen, (crit, g)


def _optimise_all(z0, per, prob, limits, cfg, kf):
    """All starts z0 (S, n) -> (z (S, n), history (S, outer, 3)).

    The criterion and the constraints recorded after each outer iteration are those of the
    last inner step's gradient evaluation (one objective in the program: half the compile).
    """
    opt = optax.adam(cfg.learning_rate)
    vg = jax.value_and_grad(objective, has_aux=True)
    n_c = len(CONSTRAINT_NAMES)

    def one(z):
        lam = jnp.zeros((3 * cfg.grid, n_c))

        def outer(carry, k):
            z, lam = carry
            mu = cfg.mu0 * cfg.mu_growth ** k
            state = opt.init(z)

            def inner(c, _):
                z, state, _crit, _g = c
                (_, (crit, g)), grad = vg(z, lam, mu, per, prob, limits, cfg, kf)
                grad = jnp.where(jnp.isfinite(grad), grad, 0.0)
                upd, state = opt.update(grad, state, z)
                return (optax.apply_updates(z, upd), state, crit, g), None

            init = (z, state, jnp.zeros(()), jnp.zeros((3 * cfg.grid, n_c)))
            (z, _, crit, g), _ = jax.lax.scan(inner, init, None, length=cfg.inner)
            lam = jnp.maximum(0.0, lam + mu * g)
            return (z, lam), jnp.stack([crit, jnp.max(g), mu])

        (z, _), hist = jax.lax.scan(outer, (z, lam), jnp.arange(cfg.outer, dtype=jnp.float64))
        return z, hist

    return jax.vmap(one)(z0)


_optimise_jit = jax.jit(_optimise_all, static_argnames=("limits", "cfg", "kf"))


def random_starts(cfg: DesignConfig, limits: RigLimits, kf: int) -> np.ndarray:
    """(S, n) starting design vectors: centre pose and mean load, random coefficients."""
    rng = np.random.default_rng(cfg.seed)
    K = cfg.n_harmonics
    n = n_design_variables(K, kf)
    z = rng.normal(0.0, cfg.start_scale, size=(cfg.starts, n))
    centre = limits.angle_ranges.mean(axis=1) / ANGLE_UNIT
    z[:, :3] = centre + 0.05 * rng.normal(size=(cfg.starts, 3))
    o = 3 + 6 * K
    z[:, o] = 0.5 * sum(limits.load_range) / LOAD_MEAN_UNIT
    z[:, o + 1:] *= 0.25 * (limits.load_range[1] - limits.load_range[0]) / LOAD_UNIT
    return z


@dataclass(frozen=True)
class StartResult:
    """One start's outcome (host values).

    Attributes:
        index: start number; z: (n,) final design vector; criterion: its criterion value
            (per base parameter for "d"); feasible: on the check grid, untightened;
        check: :class:`ConstraintReport` on the dense grid; history: (outer, 3) criterion,
            max tightened g and mu after each outer iteration.
    """

    index: int
    z: np.ndarray
    criterion: float
    feasible: bool
    check: ConstraintReport
    history: np.ndarray


@dataclass(frozen=True)
class DesignResult:
    """Outcome of :func:`design_excitation`.

    Attributes:
        trajectory: the best feasible start's :class:`FourierTrajectory`.
        config, limits: what was asked.
        n_load_harmonics: K_F used.
        prediction: :class:`ident.design.criterion.Prediction` on the dense grid.
        check: the best start's :class:`ConstraintReport` (dense grid, untightened).
        starts: every :class:`StartResult`, in start order.
        best: index of the kept start.
        timings: stage -> wall seconds (``compile`` and ``optimise`` separately).
    """

    trajectory: FourierTrajectory
    config: DesignConfig
    limits: RigLimits
    n_load_harmonics: int
    prediction: Prediction
    check: ConstraintReport
    starts: tuple[StartResult, ...]
    best: int
    timings: dict = field(default_factory=dict)

    @property
    def n_feasible(self) -> int:
        return sum(s.feasible for s in self.starts)


def _criterion_of(pred: Prediction, kind: str, w=None) -> float:
    """The criterion of a prediction on the dense grid (D: log det per base parameter; E:
    -log of the largest scaled variance, a bound on log lambda_min; A: -log of the weighted
    sum of relative variances, ``w`` (r,) the weights)."""
    if kind == "d":
        return pred.log_det / len(pred.names)
    if kind == "a":
        return float(-np.log(np.sum(np.asarray(w) * pred.rel_std**2)))
    return float(-2 * np.log(np.max(pred.std / np.abs(pred.reference))))


def select_best(results, cfg: DesignConfig) -> StartResult:
    """The feasible start with the largest criterion.

    Raises:
        DesignInfeasibleError: no start is feasible (the closest one's violations named).
    """
    feas = [r for r in results if r.feasible]
    if not feas:
        best = min(results, key=lambda r: float(r.check.worst.max()))
        raise DesignInfeasibleError(
            f"none of the {len(results)} starts ended feasible on the {cfg.check_factor}x "
            f"denser grid; the closest (start {best.index}) violates: "
            + "; ".join(best.check.violated()))
    return max(feas, key=lambda r: r.criterion)


def design_excitation(params: Params, true_params: Params, prob: DesignProblem,
                      limits: RigLimits | None = None, cfg: DesignConfig | None = None,
                      progress: Callable[[str], None] | None = None) -> DesignResult:
    """Design an excitation trajectory (host call; module docstring).

    Args:
        params: nominal parameters (geometry of the constraints).
        true_params: the rig whose motor torque is limited (its friction included;
            ``ident`` does not know the true rig: the caller passes it, e.g.
            ``ctrl.rig.true_rig.default_true_params()``).
        prob: :func:`ident.design.criterion.make_problem`.
        limits: default :class:`RigLimits`.
        cfg: default :class:`DesignConfig`.
        progress: called with a short label before each stage.

    Returns:
        :class:`DesignResult` of the best feasible start.

    Raises:
        LimitsError: limits that no trajectory can meet (named).
        DesignInputError: options out of range.
        DesignInfeasibleError: every start ended infeasible (the best one's violations named).
    """
    limits = RigLimits() if limits is None else limits
    cfg = DesignConfig() if cfg is None else cfg
    say = progress or (lambda _s: None)
    timings = {}
    kf = load_harmonics_for(cfg, limits)
    w = None
    if cfg.criterion == "a":
        try:
            w = parameter_weights(prob.base_names, cfg.weights)
        except ValueError as e:
            raise DesignInputError(str(e)) from None
    check_limits_satisfiable(params, true_params, limits)
    z0 = jnp.asarray(random_starts(cfg, limits, kf))
    say(f"compiling ({cfg.starts} starts, {cfg.n_harmonics} harmonics)")
    t0 = time.perf_counter()
    # the program depends on the shapes and the optimiser settings only (not on the seed, the
    # cycles or the check grid), so the compile cache serves every such design
    pcfg = dataclasses.replace(cfg, seed=0, cycles=1, check_factor=1, starts=1)
    per = jnp.asarray(prob.noise.rate_hz * cfg.period * cfg.cycles / cfg.grid)
    compiled = _optimise_jit.lower(z0, per, prob, limits, pcfg, kf).compile()
    timings["compile"] = time.perf_counter() - t0
    say("optimising")
    t0 = time.perf_counter()
    z, hist = jax.block_until_ready(compiled(z0, per, prob))
    timings["optimise"] = time.perf_counter() - t0
    z, hist = np.asarray(z), np.asarray(hist)
    say(f"checking on a {cfg.check_factor}x denser grid")
    t0 = time.perf_counter()
    n_dense = cfg.grid * cfg.check_factor
    t = np.arange(n_dense) * (cfg.period / n_dense)
    results, preds = [], []
    for s in range(cfg.starts):
        traj = from_vector(z[s], cfg.n_harmonics, kf, cfg.period)
        rep = check_constraints(params, true_params, limits, traj, n_dense)
        q, qd, qdd, f, _ = evaluate(traj, t)
        pred = predict(prob, q, qd, qdd, f, cfg.cycles, prob.noise.rate_hz * cfg.period / n_dense)
        crit = _criterion_of(pred, cfg.criterion, w)
        preds.append(pred)
        results.append(StartResult(index=s, z=z[s], criterion=crit,
                                   feasible=rep.feasible and bool(np.isfinite(crit)), check=rep,
                                   history=hist[s]))
    timings["check"] = time.perf_counter() - t0
    best = select_best(results, cfg)
    traj = from_vector(best.z, cfg.n_harmonics, kf, cfg.period)
    pred = preds[best.index]
    return DesignResult(trajectory=traj, config=cfg, limits=limits, n_load_harmonics=kf,
                        prediction=pred, check=best.check, starts=tuple(results),
                        best=best.index, timings=timings)
