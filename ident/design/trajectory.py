"""The excitation trajectory family: finite Fourier series of the gait angles and the load.

A :class:`FourierTrajectory` is periodic with period T:

    q_i(t) = a0_i + sum_k a_ik cos(2 pi k t / T) + b_ik sin(2 pi k t / T),   k = 1..K
    F(t)   = f0   + sum_m fa_m cos(2 pi m t / T) + fb_m sin(2 pi m t / T),   m = 1..K_F

(FE, AA, IER [rad]; load [N]), so its rates and accelerations are analytic. The run starts at
rest at the pose and load of t = 0 and reaches the periodic motion through a smooth ramp of
one period, q_ramp(t) = q(0) + s(t / T) (q(t) - q(0)) with the quintic smooth step
s(x) = 10 x^3 - 15 x^4 + 6 x^5 (s, s', s'' match 0 at the start and 1, 0, 0 at the end, so
position, rate and acceleration are continuous); it ends by the mirrored ramp back to rest.

The optimiser works on a flat, dimensionless vector z (:func:`to_vector`,
:func:`from_vector`): angle coefficient k is z * ``ANGLE_UNIT`` / k, load coefficient m is
z * ``LOAD_UNIT`` / m (harmonic k of a unit z has the same rate amplitude for every k).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ident.model.profiles import Profile

__all__ = [
    "FourierTrajectory",
    "ANGLE_UNIT",
    "LOAD_UNIT",
    "LOAD_MEAN_UNIT",
    "to_vector",
    "from_vector",
    "n_design_variables",
    "evaluate",
    "ramp_in",
    "ramp_out",
    "smooth_step",
    "to_profile",
    "run_table",
]

ANGLE_UNIT = 0.1
"""[rad] angle coefficient of a unit design variable (divided by the harmonic number)."""
LOAD_UNIT = 500.0
"""[N] load coefficient of a unit design variable (divided by the harmonic number)."""
LOAD_MEAN_UNIT = 1000.0
"""[N] the mean load of a unit design variable."""


@dataclass(frozen=True)
class FourierTrajectory:
    """A periodic Fourier trajectory of the gait angles and the axial load (a pytree).

    Attributes:
        a0: (3,) [rad] mean FE, AA, IER.
        a, b: (3, K) [rad] cosine and sine coefficients of harmonics 1..K.
        f0: () [N] mean load.
        fa, fb: (K_F,) [N] load cosine and sine coefficients of harmonics 1..K_F.
        period: [s] period T (static).
    """

    a0: jax.Array
    a: jax.Array
    b: jax.Array
    f0: jax.Array
    fa: jax.Array
    fb: jax.Array
    period: float = 1.0

    @property
    def n_harmonics(self) -> int:
        return int(np.shape(self.a)[-1])

    @property
    def n_load_harmonics(self) -> int:
        return int(np.shape(self.fa)[-1])


jax.tree_util.register_dataclass(FourierTrajectory,
                                 data_fields=["a0", "a", "b", "f0", "fa", "fb"],
                                 meta_fields=["period"])


def n_design_variables(n_harmonics: int, n_load_harmonics: int) -> int:
    """Length of the design vector: 3 (2K + 1) angle and 2 K_F + 1 load coefficients."""
    return 3 * (2 * n_harmonics + 1) + 2 * n_load_harmonics + 1


def from_vector(z, n_harmonics: int, n_load_harmonics: int, period: float) -> FourierTrajectory:
    """The trajectory of a design vector z (n,) (dimensionless; module docstring)."""
    K, KF = n_harmonics, n_load_harmonics
    k = jnp.arange(1, K + 1, dtype=jnp.float64)
    m = jnp.arange(1, KF + 1, dtype=jnp.float64)
    z = jnp.asarray(z, dtype=jnp.float64)
    a0 = z[:3] * ANGLE_UNIT
    a = z[3:3 + 3 * K].reshape(3, K) * ANGLE_UNIT / k
    b = z[3 + 3 * K:3 + 6 * K].reshape(3, K) * ANGLE_UNIT / k
    o = 3 + 6 * K
    f0 = z[o] * LOAD_MEAN_UNIT
    fa = z[o + 1:o + 1 + KF] * LOAD_UNIT / m
    fb = z[o + 1 + KF:o + 1 + 2 * KF] * LOAD_UNIT / m
    return FourierTrajectory(a0, a, b, f0, fa, fb, float(period))


def to_vector(traj: FourierTrajectory) -> jax.Array:
    """The design vector (n,) of a trajectory (inverse of :func:`from_vector`)."""
    k = jnp.arange(1, traj.n_harmonics + 1, dtype=jnp.float64)
    m = jnp.arange(1, traj.n_load_harmonics + 1, dtype=jnp.float64)
    return jnp.concatenate([
        jnp.asarray(traj.a0) / ANGLE_UNIT,
        (jnp.asarray(traj.a) * k / ANGLE_UNIT).reshape(-1),
        (jnp.asarray(traj.b) * k / ANGLE_UNIT).reshape(-1),
        jnp.atleast_1d(jnp.asarray(traj.f0) / LOAD_MEAN_UNIT),
        jnp.asarray(traj.fa) * m / LOAD_UNIT, jnp.asarray(traj.fb) * m / LOAD_UNIT])


def _series(c0, ca, cb, t, period):
    """Value, first and second time derivative of a Fourier series at t (N,)."""
    K = ca.shape[-1]
    w = 2 * jnp.pi * jnp.arange(1, K + 1, dtype=jnp.float64) / period  # (K,)
    ph = t[:, None] * w
    c, s = jnp.cos(ph), jnp.sin(ph)
    x = c0 + c @ ca.T + s @ cb.T
    xd = (-s * w) @ ca.T + (c * w) @ cb.T
    xdd = (-c * w**2) @ ca.T + (-s * w**2) @ cb.T
    return x, xd, xdd


def evaluate(traj: FourierTrajectory, t):
    """Periodic motion at times t (N,) [s].

    Returns:
        ``(q, qd, qdd, load, load_rate)``: (N, 3) [rad], [rad/s], [rad/s^2]; (N,) [N],
        (N,) [N/s].
    """
    t = jnp.asarray(t, dtype=jnp.float64)
    q, qd, qdd = _series(traj.a0, traj.a, traj.b, t, traj.period)
    f, fd, _ = _series(jnp.atleast_1d(traj.f0), traj.fa[None, :], traj.fb[None, :], t,
                       traj.period)
    return q, qd, qdd, f[:, 0], fd[:, 0]


def smooth_step(x):
    """Quintic smooth step s(x) = 10x^3 - 15x^4 + 6x^5 and its derivatives s', s'' (x in [0, 1])."""
    x = jnp.clip(x, 0.0, 1.0)
    s = x**3 * (10 - 15 * x + 6 * x**2)
    ds = 30 * x**2 * (1 - x) ** 2
    dds = 60 * x * (1 - x) * (1 - 2 * x)
    return s, ds, dds


def _ramp(traj, t, rising: bool):
    T = traj.period
    q, qd, qdd, f, fd = evaluate(traj, t)
    q_r, _, _, f_r, _ = evaluate(traj, jnp.zeros(1))
    x = jnp.asarray(t, dtype=jnp.float64) / T
    s, ds, dds = smooth_step(x if rising else 1.0 - x)
    sgn = 1.0 if rising else -1.0
    ds, dds = sgn * ds / T, dds / T**2
    dq, df = q - q_r, f - f_r
    qr = q_r + s[:, None] * dq
    qdr = ds[:, None] * dq + s[:, None] * qd
    qddr = dds[:, None] * dq + 2 * ds[:, None] * qd + s[:, None] * qdd
    return qr, qdr, qddr, f_r + s * df, ds * df + s * fd


def ramp_in(traj: FourierTrajectory, t):
    """The ramp from rest into the periodic motion, t (N,) in [0, T] [s] (as :func:`evaluate`)."""
    return _ramp(traj, t, True)


def ramp_out(traj: FourierTrajectory, t):
    """The ramp from the periodic motion back to rest, t (N,) in [0, T] (as :func:`evaluate`)."""
    return _ramp(traj, t, False)


_evaluate_jit = jax.jit(evaluate)
_ramp_jit = jax.jit(_ramp, static_argnames="rising")


@partial(jax.jit, static_argnames=("n",))
def _load_samples(traj, n):
    t = jnp.arange(n) * (traj.period / n)
    return evaluate(traj, t)[3]


def to_profile(traj: FourierTrajectory, n_load: int = 400, name: str = "excitation") -> Profile:
    """The trajectory as an :class:`ident.model.profiles.Profile` (the ISO profile's type).

    The angles keep their Fourier coefficients exactly; the load becomes ``n_load`` samples
    per period (the profile's periodic linear interpolation; with 400 samples its error is
    below (2 pi K_F / 400)^2 / 8 of the load amplitude, 0.2 % at K_F = 5).
    """
    if int(n_load) < 3:
        raise ValueError(f"n_load: expected at least 3 load samples, got {n_load}")
    load = np.asarray(_load_samples(traj, int(n_load)))
    return Profile(a0=jnp.asarray(traj.a0), a=jnp.asarray(traj.a), b=jnp.asarray(traj.b),
                   load_phase=jnp.asarray(np.arange(n_load) / n_load),
                   load_values=jnp.asarray(load), period=float(traj.period), name=name)


def run_table(traj: FourierTrajectory, cycles: int, rate_hz: float = 1000.0):
    """The whole run as set points: rest, ramp in, ``cycles`` periods, ramp out, rest.

    Returns:
        ``(t, q, qd, qdd, load)``: (N,) [s], (N, 3) [rad, rad/s, rad/s^2], (N,) [N], at
        ``rate_hz`` from 0 to (cycles + 2) T inclusive.
    """
    T = traj.period
    n = int(round(T * rate_hz))
    tt = np.arange(n) / rate_hz
    # compiled: op by op, the three evaluations dispatch ~100 small programs (4 s cold)
    parts = [_ramp_jit(traj, tt, True)] + [_evaluate_jit(traj, tt)] * int(cycles) + [
        _ramp_jit(traj, np.append(tt, T), False)]
    q = np.concatenate([np.asarray(p[0]) for p in parts])
    qd = np.concatenate([np.asarray(p[1]) for p in parts])
    qdd = np.concatenate([np.asarray(p[2]) for p in parts])
    f = np.concatenate([np.asarray(p[3]) for p in parts])
    t = np.arange(q.shape[0]) / rate_hz
    return t, q, qd, qdd, f
