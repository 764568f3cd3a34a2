"""Online state estimation from the rig's sensors, as small pure ``init``/``update`` pieces.

An alpha-beta tracking filter (position and rate of a sampled signal, with its frequency
response, delay and noise gain) and the encoder pose by warm-started forward kinematics;
``docs/controllers.md`` gives the design and its delay and noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.linalg3 import matmul, solve3
from ident.model.leg_kinematics import kinematics
from ident.model.params import Params
from ident.model.transmission import screw_ratio

__all__ = [
    "AlphaBetaGains",
    "AlphaBetaState",
    "Estimator",
    "alpha_beta_gains",
    "alpha_beta",
    "alpha_beta_matrices",
    "alpha_beta_response",
    "alpha_beta_noise_gain",
    "encoder_pose",
]


class AlphaBetaGains(NamedTuple):
    """Gains of the alpha-beta filter.

    Attributes:
        alpha: () [1] position correction gain, 0 < alpha < 2.
        beta: () [1] rate correction gain (times 1/dt), 0 < beta < 4 - 2 alpha.
        dt: sample period [s] (a Python float: static).
    """

    alpha: float
    beta: float
    dt: float


class AlphaBetaState(NamedTuple):
    """Filter state: position estimate ``x`` and rate estimate ``v``, same shape as y."""

    x: jax.Array
    v: jax.Array


class Estimator(NamedTuple):
    """An estimator as two pure functions.

    ``init(y0, v0) -> state`` and ``update(state, y) -> state``; the estimates are the
    state's fields.
    """

    init: Callable
    update: Callable


def alpha_beta_gains(bandwidth_hz: float, damping: float = 0.7,
                     dt: float = 1e-3) -> AlphaBetaGains:
    """Alpha-beta gains that place the filter poles at exp(s dt) of a 2nd-order loop.

    Args:
        bandwidth_hz: natural frequency f_n [Hz] of the continuous tracking loop
            s^2 + 2 zeta w s + w^2 (w = 2 pi f_n); must lie below the Nyquist rate.
        damping: damping ratio zeta [1] (> 0; 1 is critically damped).
        dt: sample period [s].

    Returns:
        :class:`AlphaBetaGains` with alpha = 1 - z1 z2 and beta = (1 - z1)(1 - z2).

    Raises:
        ValueError: non-positive arguments, or a bandwidth at or above 1 / (2 dt).
    """
    if not (bandwidth_hz > 0 and damping > 0 and dt > 0):
        raise ValueError(
            f"alpha_beta_gains: bandwidth_hz, damping and dt must be > 0, got "
            f"{bandwidth_hz}, {damping}, {dt}")
    if bandwidth_hz >= 0.5 / dt:
        raise ValueError(
            f"alpha_beta_gains: bandwidth_hz {bandwidth_hz} is not below the Nyquist rate "
            f"{0.5 / dt} Hz of dt = {dt} s")
    w = 2 * math.pi * bandwidth_hz
    decay = math.exp(-damping * w * dt)
    if damping < 1:
        zsum = 2 * decay * math.cos(w * math.sqrt(1 - damping**2) * dt)
    else:
        zsum = 2 * decay * math.cosh(w * math.sqrt(damping**2 - 1) * dt)
    zprod = decay**2
    alpha = 1 - zprod
    beta = 1 - zsum + zprod
    return AlphaBetaGains(alpha=float(alpha), beta=float(beta), dt=float(dt))


def alpha_beta(gains: AlphaBetaGains) -> Estimator:
    """The alpha-beta tracking filter as an :class:`Estimator` (docs/controllers.md).

    ``init(y0, v0)`` returns the state one sample before the first sample y0, such that
    ``update(state, y0)`` gives exactly (x, v) = (y0, v0) (v0 broadcast to y0's shape);
    ``update(state, y)`` takes the new sample y (any shape) and returns the new state.
    """
    a, b, dt = gains.alpha, gains.beta, gains.dt

    def init(y0, v0):
        # the state one sample before y0, on the line through y0 with slope v0: the first
        # update(state, y0) then has zero innovation and returns (y0, v0)
        y0 = jnp.asarray(y0, dtype=jnp.float64)
        v0 = jnp.broadcast_to(jnp.asarray(v0, jnp.float64), y0.shape)
        return AlphaBetaState(x=y0 - dt * v0, v=v0)

    def update(state: AlphaBetaState, y):
        x_pred = state.x + dt * state.v
        r = y - x_pred
        return AlphaBetaState(x=x_pred + a * r, v=state.v + (b / dt) * r)

    return Estimator(init=init, update=update)


def alpha_beta_matrices(gains: AlphaBetaGains):
    """Discrete state space of the filter from the sample y_k to the rate estimate v_k.

    s_k = F s_{k-1} + G y_k, v_k = C s_{k-1} + D y_k with s = (x, v).

    Returns:
        (F (2, 2), G (2, 1), C (1, 2), D (1, 1)) numpy arrays (host side, for
        python-control: ``control.ss(F, G, C, D, dt)``).
    """
    a, b, dt = gains.alpha, gains.beta, gains.dt
    F = np.array([[1 - a, (1 - a) * dt], [-b / dt, 1 - b]])
    G = np.array([[a], [b / dt]])
    sel = np.array([[0.0, 1.0]])
    return F, G, sel @ F, sel @ G


def _rate_tf(gains: AlphaBetaGains, f_hz):
    F, G, C, D = alpha_beta_matrices(gains)
    z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) * gains.dt)
    out = []
    for zi in np.atleast_1d(z):
        out.append((C @ np.linalg.solve(zi * np.eye(2) - F, G) + D)[0, 0])
    return np.asarray(out).reshape(np.shape(f_hz))


def alpha_beta_response(gains: AlphaBetaGains, f_hz):
    """Rate estimate relative to the true rate, for a sinusoid at f_hz [Hz] (host side).

    Returns:
        (gain [1], equivalent delay [s]) arrays shaped like ``f_hz``: the ratio
        H_v(e^{j w dt}) / (j w) as magnitude and -phase / w.
    """
    f = np.asarray(f_hz, dtype=float)
    w = 2 * np.pi * f
    ratio = _rate_tf(gains, f) / (1j * w)
    return np.abs(ratio), -np.angle(ratio) / w


def alpha_beta_noise_gain(gains: AlphaBetaGains) -> float:
    """Rate-estimate standard deviation per unit white position noise [1/s] (host side).

    The H2 norm of y -> v: sqrt(D^2 + C P C^T) with P the stationary state covariance
    solving P = F P F^T + G G^T (unit-variance input).
    """
    F, G, C, D = alpha_beta_matrices(gains)
    # Lyapunov equation by Kronecker vectorisation (2x2: exact and cheap)
    P = np.linalg.solve(np.eye(4) - np.kron(F, F), (G @ G.T).reshape(-1)).reshape(2, 2)
    # v_k = C s_{k-1} + D y_k; s_{k-1} is independent of y_k
    return float(np.sqrt(D[0, 0] ** 2 + (C @ P @ C.T)[0, 0]))


def encoder_pose(params: Params, n_iter: int = 2):
    """Gait angles from encoder screw angles by warm-started Newton steps.

    Args:
        params: geometry used for the forward kinematics.
        n_iter: Newton iterations per sample (static). Two suffice at 1 kHz (see module
            docstring); use more to start from far away (``init`` uses ``4 * n_iter + 4``).

    Returns:
        ``(init, update)``: ``init(theta, q_guess) -> q`` and
        ``update(q_prev, theta) -> (q, J_theta (3, 3))``, with theta (3,) [rad] screw angles
        (theta_i = 2 pi L_1i / p), q (3,) [rad] gait angles, and J_theta (3, 3) the screw
        Jacobian at the iterate before the last step (reused from that step's kinematics;
        it differs from J_theta(q) by O(last step), ~1e-6 relative at 1 kHz).
    """
    two_pi_over_p = screw_ratio(params)

    def step(q, theta):
        z = jnp.zeros_like(q)
        k = kinematics(params, q, z, z)
        jth = two_pi_over_p * matmul(k.J, k.G)
        return q - solve3(jth, two_pi_over_p * k.L[..., 0, :] - theta), jth

    def run(q, theta, n):
        # a fixed trip count: one copy of the kinematics in the program, differentiable
        return jax.lax.fori_loop(0, n, lambda _, c: step(c[0], theta),
                                 (q, jnp.eye(3) * two_pi_over_p))

    def init(theta, q_guess):
        return run(jnp.asarray(q_guess, jnp.float64), theta, 4 * n_iter + 4)[0]

    def update(q_prev, theta):
        return run(q_prev, theta, n_iter)

    return init, update
