"""Iterative fits on the full model: Levenberg-Marquardt (optimistix) and Adam (optax).

Unconstrained log variables (every fitted value is ``scale * exp(u)``), one ``residual(u,
args)`` with three model paths that agree to rounding, and a Gauss-Newton covariance at the
solution (``docs/identification.md``, "ident.fit.nonlinear").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import optimistix as optx

from ident.core.aot import exported_jit
from ident.fit.codes import IdentCode
from ident.model.dynamics import torque
from ident.model.regressor import (
    IdentSpec,
    linear_coords,
    nonlinear_values,
    regressor,
    with_linear_coords,
    with_nonlinear_values,
)

__all__ = [
    "Structure",
    "NLProblem",
    "make_problem",
    "to_physical",
    "from_physical",
    "residual",
    "fit_lm",
    "MoreLevenbergMarquardt",
    "fit_adam",
    "gauss_newton_cov",
    "IterativeSolution",
]


@dataclass(frozen=True)
class Structure:
    """Static (hashable) structure of an iterative fit.

    Attributes:
        spec: the selection.
        base, dependent: indices of the base / dependent linear coordinates.
        path: "compressed", "regressor" or "direct" (see the module docstring).
        has_prior: whether prior residual rows are appended.
    """

    spec: IdentSpec
    base: tuple[int, ...]
    dependent: tuple[int, ...]
    path: str = "regressor"
    has_prior: bool = False

    def __post_init__(self):
        if self.path not in ("compressed", "regressor", "direct"):
            raise ValueError(
                f"path: expected 'compressed', 'regressor' or 'direct', got {self.path!r}")
        if self.path == "compressed" and self.spec.n_nonlinear:
            raise ValueError("path 'compressed' needs a spec without nonlinear entries (the "
                             "regressor changes with the widths)")

    @property
    def n_vars(self) -> int:
        return len(self.base) + self.spec.n_nonlinear


class NLProblem(NamedTuple):
    """Array arguments of :func:`residual` (a pytree).

    Attributes:
        nominal: Params supplying every value not fitted.
        nl_scale: (Q,) scale of the nonlinear entries' exp variables.
        theta_nom: (P,) nominal linear coordinates (the dependent ones are kept).
        Y, tau0: (N, 3, P), (N, 3) regressor at the nominal nonlinear values.
        scales: (P,) column scales of the linear coordinates.
        Rc: (P + 1, P + 1) R factor of the weighted, scaled, stacked [Y | tau - tau0]
            ("compressed" path; zeros otherwise).
        q, qd, qdd, load, tau: the data, (N, 3) x 3, (N,), (N, 3).
        sqrt_w: (3,) per-screw weights 1/sigma_i [1/(N m)].
        n_rows: 3N, the number of data rows (the mean square divides by it).
        lumping: (r, P - r) beta = theta_B + L theta_D.
        prior_mean, prior_isd: (r + Q,) prior means and inverse std (zeros when no prior).
    """

    nominal: object
    nl_scale: jax.Array
    theta_nom: jax.Array
    Y: jax.Array
    tau0: jax.Array
    scales: jax.Array
    Rc: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    load: jax.Array
    tau: jax.Array
    sqrt_w: jax.Array
    n_rows: jax.Array
    lumping: jax.Array
    prior_mean: jax.Array
    prior_isd: jax.Array


def make_problem(struct: Structure, nominal, nl_scale, Y, tau0, data_arrays, sqrt_w, lumping,
                 scales, Rc=None, prior_mean=None, prior_isd=None) -> NLProblem:
    """Assemble :class:`NLProblem` (arrays converted to float64 jax arrays).

    Raises:
        ValueError: path "compressed" without ``Rc``.
    """
    if struct.path == "compressed" and Rc is None:
        raise ValueError("make_problem: path 'compressed' needs Rc")
    p = len(struct.spec.linear)
    n = struct.n_vars
    f = partial(jnp.asarray, dtype=jnp.float64)
    q, qd, qdd, load, tau = (f(a) for a in data_arrays)
    n_rows = f(tau.size)
    if Y is None:  # the caller kept no regressor: only the "regressor" path reads it
        if struct.path == "regressor":
            raise ValueError("make_problem: path 'regressor' needs Y")
        Y = jnp.zeros((1, 3, p))
    if struct.path == "compressed":
        # the compressed rows need none of the N-sized arrays: drop them, so one compiled
        # solver serves every data length
        q = qd = qdd = tau = jnp.zeros((1, 3))
        load = jnp.zeros((1,))
        Y, tau0 = jnp.zeros((1, 3, p)), jnp.zeros((1, 3))
    return NLProblem(
        nominal=nominal, nl_scale=f(nl_scale).reshape(-1),
        theta_nom=linear_coords(struct.spec, nominal), Y=f(Y), tau0=f(tau0),
        scales=f(scales), Rc=f(np.zeros((p + 1, p + 1)) if Rc is None else Rc), q=q, qd=qd,
        qdd=qdd, load=load, tau=tau, sqrt_w=f(sqrt_w), n_rows=n_rows,
        lumping=f(lumping).reshape(len(struct.base), len(struct.dependent)),
        prior_mean=f(np.zeros(n) if prior_mean is None else prior_mean),
        prior_isd=f(np.zeros(n) if prior_isd is None else prior_isd))


def to_physical(struct: Structure, u, prob: NLProblem):
    """Unconstrained u (r + Q,) -> (theta (P,) linear coordinates, nl (Q,) values)."""
    r = len(struct.base)
    base = jnp.asarray(struct.base)
    theta = prob.theta_nom.at[base].set(prob.scales[base] * jnp.exp(u[:r]))
    nl = prob.nl_scale * jnp.exp(u[r:])
    return theta, nl


def from_physical(struct: Structure, params, prob: NLProblem):
    """Physical ``params`` -> unconstrained u (r + Q,) (base coordinates, nonlinear entries).

    Raises:
        ValueError: a base coordinate or nonlinear value of ``params`` is not > 0.
    """
    base = list(struct.base)
    theta = np.asarray(linear_coords(struct.spec, params))[base]
    nl = np.asarray(nonlinear_values(struct.spec, params))
    vals = np.concatenate([theta, nl])
    if not np.all(vals > 0):
        bad = [i for i in range(vals.size) if not vals[i] > 0]
        raise ValueError(f"from_physical: variables {bad} are not > 0 ({vals[bad].tolist()}); "
                         "the exp reparametrisation needs positive starting values")
    sc = np.concatenate([np.asarray(prob.scales)[base], np.asarray(prob.nl_scale)])
    return jnp.asarray(np.log(vals / sc))


def _model(struct: Structure, theta, nl, prob: NLProblem):
    spec = struct.spec
    if struct.path == "direct":
        p = with_linear_coords(with_nonlinear_values(prob.nominal, spec, nl), spec, theta)
        return torque(p, prob.q, prob.qd, prob.qdd, prob.load)
    if spec.n_nonlinear:
        Y, tau0 = regressor(with_nonlinear_values(prob.nominal, spec, nl), spec, prob.q,
                            prob.qd, prob.qdd, prob.load)
    else:
        Y, tau0 = prob.Y, prob.tau0
    return tau0 + jnp.einsum("nkp,p->nk", Y, theta)


def _base_values(struct: Structure, theta, nl, prob: NLProblem):
    beta = theta[jnp.asarray(struct.base)]
    if struct.dependent:
        beta = beta + prob.lumping @ theta[jnp.asarray(struct.dependent)]
    return jnp.concatenate([beta, nl])


def _data_residual(struct: Structure, theta, nl, prob: NLProblem):
    if struct.path == "compressed":
        # |Rc [theta / s; -1]| = |W^1/2 (tau0 + Y theta - tau)| exactly (see fit_linear)
        return prob.Rc @ jnp.concatenate([theta / prob.scales, -jnp.ones(1)])
    return ((_model(struct, theta, nl, prob) - prob.tau) * prob.sqrt_w).reshape(-1)


def residual(struct: Structure, u, prob: NLProblem):
    """Weighted residuals at unconstrained u: (3N,) data rows ((P + 1,) rows with the same
    sum of squares on the "compressed" path), then (r + Q,) prior rows if any."""
    theta, nl = to_physical(struct, u, prob)
    r = _data_residual(struct, theta, nl, prob)
    if struct.has_prior:
        pr = (_base_values(struct, theta, nl, prob) - prob.prior_mean) * prob.prior_isd
        r = jnp.concatenate([r, pr])
    return r


class IterativeSolution(NamedTuple):
    """Output of :func:`fit_lm` / :func:`fit_adam` (host values).

    Attributes:
        u: (r + Q,) final unconstrained variables (lm: the solution; adam: the lowest-loss
            finite iterate).
        theta: (P,) linear coordinates; nl: (Q,) nonlinear values, at ``u``.
        code: an :class:`~ident.fit.codes.IdentCode` value (SUCCESS, MAX_STEPS, DIVERGED,
            FAILED).
        iterations: steps taken.
        loss: final mean-square weighted residual (data + prior rows) / (3N).
        history: adam: the loss at every ``ceil(max_steps / 1024)``-th step (at most 1024
            values); lm: None.
    """

    u: np.ndarray
    theta: np.ndarray
    nl: np.ndarray
    code: int
    iterations: int
    loss: float
    history: np.ndarray | None


def _quiet(*args, **kwargs) -> None:
    return None


class MoreLevenbergMarquardt(optx.AbstractGaussNewton):
    """optimistix Levenberg-Marquardt (damped Gauss-Newton steps, QR solves) with Moré's
    trust-region rule: the region grows x5 when the actual/predicted reduction ratio exceeds
    0.75 and shrinks x0.25 below 0.25.

    ``optx.LevenbergMarquardt`` uses the cutoffs 0.01 / 0.99: on this mildly nonlinear problem
    (exp reparametrisation, smooth-sign widths) the ratio sits between them, the damping never
    falls, and the weakly excited directions creep (100 steps without meeting the tolerance,
    against 42 steps to convergence with these cutoffs on the same 2-cycle problem).
    """

    rtol: float
    atol: float
    norm: Callable = optx.max_norm
    descent: optx.DampedNewtonDescent = optx.DampedNewtonDescent()
    search: optx.ClassicalTrustRegion = optx.ClassicalTrustRegion(
        high_cutoff=0.75, low_cutoff=0.25, high_constant=5.0, low_constant=0.25)
    verbose: Callable = _quiet


@exported_jit(static_argnames=("struct", "max_steps"))
def _lm_jit(struct, u0, prob, rtol, atol, max_steps):
    solver = MoreLevenbergMarquardt(rtol=rtol, atol=atol)
    sol = optx.least_squares(lambda u, a: residual(struct, u, a), solver, u0, args=prob,
                             max_steps=max_steps, throw=False)
    u = sol.value
    loss = jnp.sum(residual(struct, u, prob) ** 2) / prob.n_rows
    finite = jnp.all(jnp.isfinite(u)) & jnp.isfinite(loss)
    code = jnp.where(sol.result == optx.RESULTS.successful, int(IdentCode.SUCCESS),
                     jnp.where(sol.result == optx.RESULTS.nonlinear_max_steps_reached,
                               int(IdentCode.MAX_STEPS), int(IdentCode.FAILED)))
    code = jnp.where(finite, code, int(IdentCode.DIVERGED))
    u = jnp.where(finite, u, u0)
    return u, code, sol.stats["num_steps"], loss


def fit_lm(struct: Structure, u0, prob: NLProblem, rtol: float = 1e-8, atol: float = 1e-6,
           max_steps: int = 100) -> IterativeSolution:
    """Levenberg-Marquardt (optimistix) on :func:`residual`, jitted.

    Args:
        struct: static structure; u0: (r + Q,) start; prob: arrays.
        rtol, atol: optimistix Cauchy termination: every |du| < atol + rtol |u| (u in log
            units) and every |dr_i| < atol + rtol |r_i| (weighted residual rows, noise-std
            units). atol applies to each residual row, and rows near zero make it binding: 1e-6
            noise stds is far below anything measurable, while 1e-10 stalls on rounding.
        max_steps: iteration limit.

    Returns:
        :class:`IterativeSolution` (on divergence, u is the start point: optimistix does not
        expose its iterates).
    """
    u, code, steps, loss = _lm_jit(struct, jnp.asarray(u0), prob, jnp.asarray(float(rtol)),
                                   jnp.asarray(float(atol)), int(max_steps))
    theta, nl = to_physical(struct, u, prob)
    return IterativeSolution(np.asarray(u), np.asarray(theta), np.asarray(nl), int(code),
                             int(steps), float(loss), None)


HISTORY_LENGTH = 1024  # loss samples kept (every ceil(max_steps / 1024)-th step)


class _AdamState(NamedTuple):
    k: jax.Array
    u: jax.Array
    opt_state: object
    u_best: jax.Array
    loss_best: jax.Array
    since: jax.Array
    hist: jax.Array
    done: jax.Array
    code: jax.Array


@exported_jit(static_argnames=("struct",))
def _adam_jit(struct, u0, prob, hyper):
    """Adam with step size lr * 0.5^(k / half_life) (floor 1e-3 lr); hyper-parameters traced
    (one compiled loop per structure). ``hyper`` = (lr, max_steps, tol, window, gtol,
    divergence_factor, half_life)."""
    lr, max_steps, tol, window, gtol, div, half_life = hyper
    opt = optax.scale_by_adam()
    stride = jnp.maximum(1, jnp.ceil(max_steps / HISTORY_LENGTH)).astype(jnp.int32)

    def loss_fn(u):
        return jnp.sum(residual(struct, u, prob) ** 2) / prob.n_rows

    vg = jax.value_and_grad(loss_fn)
    loss0 = loss_fn(u0)

    def cond(s):
        return (~s.done) & (s.k < max_steps)

    def body(s):
        loss, g = vg(s.u)
        gnorm = jnp.sqrt(jnp.sum(g**2))
        bad = (~jnp.isfinite(loss)) | (~jnp.isfinite(gnorm)) | (loss > div * loss0)
        better = (~bad) & (loss < s.loss_best)
        improved = (~bad) & (loss < s.loss_best * (1.0 - tol))
        since = jnp.where(improved, 0, s.since + 1)
        conv = (~bad) & ((since >= window) | (gnorm <= gtol))
        hist = jnp.where(s.k % stride == 0, s.hist.at[s.k // stride].set(loss), s.hist)
        g = jnp.where(bad, 0.0, g)
        direction, opt_state = opt.update(g, s.opt_state, s.u)
        step = jnp.maximum(lr * 0.5 ** (s.k / half_life), 1e-3 * lr)
        done = bad | conv
        code = jnp.where(bad, int(IdentCode.DIVERGED),
                         jnp.where(conv, int(IdentCode.SUCCESS), s.code))
        return _AdamState(
            k=s.k + 1, u=jnp.where(done, s.u, s.u - step * direction), opt_state=opt_state,
            u_best=jnp.where(better, s.u, s.u_best),
            loss_best=jnp.where(better, loss, s.loss_best), since=since, hist=hist, done=done,
            code=code)

    ok0 = jnp.isfinite(loss0)
    init = _AdamState(
        k=jnp.asarray(0), u=u0, opt_state=opt.init(u0), u_best=u0,
        loss_best=jnp.where(ok0, jnp.inf, loss0), since=jnp.asarray(0),
        hist=jnp.full((HISTORY_LENGTH,), jnp.nan), done=~ok0,
        code=jnp.where(ok0, int(IdentCode.MAX_STEPS), int(IdentCode.DIVERGED)))
    s = jax.lax.while_loop(cond, body, init)
    return s.u_best, s.code, s.k, s.loss_best, s.hist, stride


def fit_adam(struct: Structure, u0, prob: NLProblem, learning_rate: float = 0.02,
             max_steps: int = 30000, tol: float = 1e-12, window: int = 100, gtol: float = 0.0,
             divergence_factor: float = 1e6, half_life: int = 2000) -> IterativeSolution:
    """Adam (optax) on the mean square of :func:`residual`, one jitted ``lax.while_loop``.

    Stopping rule: the best loss so far has not improved by more than ``tol`` (relative) for
    ``window`` steps, or the gradient norm is <= ``gtol`` (code 0); ``max_steps`` reached
    (code 1). (Comparing the best loss, not the loss ``window`` steps ago, keeps Adam's
    oscillation about the minimum from passing for convergence.) Divergence check: a
    non-finite loss or gradient, or a loss above ``divergence_factor`` times the initial one,
    stops the loop with code 2. Every exit returns the best finite iterate seen, never NaN
    parameters. The hyper-parameters are traced: changing them does not recompile.

    Args:
        struct, u0, prob: as :func:`fit_lm`.
        learning_rate: initial Adam step size in u (log) units, ~ relative change per step;
            it halves every ``half_life`` steps (down to 1e-3 of the initial value), so the
            iterates settle instead of circling the minimum at a fixed step size.
        max_steps, tol, window, gtol, divergence_factor: see above.

    Returns:
        :class:`IterativeSolution` with the loss history.
    """
    if int(window) < 1 or int(max_steps) < 1 or not half_life > 0:
        raise ValueError(f"fit_adam: window, max_steps and half_life must be positive, got "
                         f"{window}, {max_steps}, {half_life}")
    hyper = tuple(jnp.asarray(float(x)) for x in (learning_rate, max_steps, tol, window, gtol,
                                                 divergence_factor, half_life))
    u, code, k, loss, hist, stride = _adam_jit(struct, jnp.asarray(u0), prob, hyper)
    theta, nl = to_physical(struct, u, prob)
    hist = np.asarray(hist)[: -(-int(k) // int(stride))]
    return IterativeSolution(np.asarray(u), np.asarray(theta), np.asarray(nl), int(code),
                             int(k), float(loss), hist)


@exported_jit(static_argnames=("struct",))
def _nl_jacobian(struct, theta, nl, prob):
    """Weighted data residual (3N,) and its Jacobian (3N, Q) wrt nl, through the dynamics."""
    direct = Structure(struct.spec, struct.base, struct.dependent, "direct", struct.has_prior)

    def res(v):
        return _data_residual(direct, theta, v, prob)

    return res(nl), jax.jacfwd(res)(nl)


def _jacobian(struct, theta, nl, prob):
    """Weighted data residual and its Jacobian wrt (beta, nl) physical, (M,), (M, r + Q)."""
    spec = struct.spec
    base = jnp.asarray(struct.base)
    if struct.path == "compressed":
        J = prob.Rc[:, base] / prob.scales[base]
        return _data_residual(struct, theta, nl, prob), J
    Y = prob.Y
    if spec.n_nonlinear:  # the regressor at the fitted widths (same shapes: no new compile)
        Y, _ = regressor(with_nonlinear_values(prob.nominal, spec, nl), spec, prob.q, prob.qd,
                         prob.qdd, prob.load)
    J = (Y[:, :, base] * prob.sqrt_w[None, :, None]).reshape(-1, base.shape[0])
    if spec.n_nonlinear:
        r, Jn = _nl_jacobian(struct, theta, nl, prob)
        return r, jnp.concatenate([J, Jn], axis=1)
    return _data_residual(struct, theta, nl, prob), J


def gauss_newton_cov(struct: Structure, theta, nl, prob: NLProblem, scales):
    """Gauss-Newton covariance of (beta, nl) at a solution (see the module docstring).

    Args:
        struct, prob: as :func:`fit_lm`; theta (P,), nl (Q,): the solution.
        scales: (r + Q,) column scales for a well-conditioned inversion.

    Returns:
        ``(cov (r+Q, r+Q), s2)`` with s2 = |weighted data residual|^2 / (3N - r - Q).
    """
    r, J = _jacobian(struct, jnp.asarray(theta), jnp.asarray(nl), prob)
    r, J = np.asarray(r), np.asarray(J)
    n_par = J.shape[1]
    dof = max(int(prob.n_rows) - n_par, 1)
    s2 = float(r @ r) / dof
    scales = np.asarray(scales, dtype=np.float64)
    Js = J * scales
    if struct.has_prior:
        info = Js.T @ Js / s2 + np.diag((np.asarray(prob.prior_isd) * scales) ** 2)
        cov_s = np.linalg.inv(info)
    else:
        R = np.linalg.qr(Js, mode="r")
        Rinv = np.linalg.solve(R, np.eye(n_par))
        cov_s = s2 * (Rinv @ Rinv.T)
    return cov_s * np.outer(scales, scales), s2
