"""Tracking metrics of a closed-loop run: attitude errors, errors at reversals, torques.

Pure jnp functions (jit/vmap-able) over a window ``t >= t_start``; errors in degrees,
torques in N m. ``docs/controllers.md`` defines each metric.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["TrackingMetrics", "tracking_metrics", "metrics_from_sim", "format_metrics"]

_AXES = ("FE", "AA", "IER")


class TrackingMetrics(NamedTuple):
    """Metrics of one run (with vmap: batch axes first).

    Attributes:
        rms_deg: (2, 3) [deg] RMS error per platform (m1, m2) and axis (FE, AA, IER).
        max_deg: (2, 3) [deg] max |error|.
        rms_norm_deg: (2,) [deg] sqrt(mean over samples of |error vector|^2) per platform.
        reversal_deg: (2, 3) [deg] mean |error| at the reversals of each axis (NaN if none).
        n_reversals: (3,) int, reversals of each axis in the window.
        tau_rms: (3,) [N m] RMS motor torque per screw.
        tau_max: (3,) [N m] max |motor torque| per screw.
        saturation_fraction: (3,) [1] fraction of the window's samples at the limit.
        saturation_s: (3,) [s] time at the limit.
        duration_s: () [s] window length (samples times the sample period).
    """

    rms_deg: jax.Array
    max_deg: jax.Array
    rms_norm_deg: jax.Array
    reversal_deg: jax.Array
    n_reversals: jax.Array
    tau_rms: jax.Array
    tau_max: jax.Array
    saturation_fraction: jax.Array
    saturation_s: jax.Array
    duration_s: jax.Array


def _check_shapes(t, attitude, ref_q, ref_qd, tau):
    n = np.shape(t)
    if len(n) != 1 or n[0] < 2:
        raise ValueError(f"tracking_metrics: t must have shape (N,) with N >= 2, got {n}")
    n = n[0]
    for name, x, shape in (("attitude", attitude, (n, 2, 3)), ("ref_q", ref_q, (n, 3)),
                           ("ref_qd", ref_qd, (n, 3)), ("tau", tau, (n, 3))):
        if tuple(np.shape(x)) != shape:
            raise ValueError(f"tracking_metrics: {name} must have shape {shape}, got "
                             f"{tuple(np.shape(x))}")


def tracking_metrics(t, attitude, ref_q, ref_qd, tau, torque_limit, t_start=0.0,
                     rtol: float = 1e-9) -> TrackingMetrics:
    """Tracking metrics of one run (docs/controllers.md).

    Args:
        t: (N,) [s] sample times, uniformly spaced.
        attitude: (N, 2, 3) [rad] attitude of platforms m1, m2 (true or measured).
        ref_q: (N, 3) [rad] reference gait angles.
        ref_qd: (N, 3) [rad/s] reference rates (for the reversals).
        tau: (N, 3) [N m] motor torque applied.
        torque_limit: () or (3,) [N m] actuator limit.
        t_start: [s] only samples with t >= t_start count.
        rtol: [1] relative tolerance for "at the limit".

    Returns:
        :class:`TrackingMetrics`.

    Raises:
        ValueError: wrong shapes (checked at trace time), or an empty window (checked when
            t and t_start are concrete).
    """
    _check_shapes(t, attitude, ref_q, ref_qd, tau)
    if not any(isinstance(x, jax.core.Tracer) for x in (t, t_start)):
        tn = np.asarray(t)
        if not np.any(tn >= t_start):
            raise ValueError(f"tracking_metrics: t_start {float(t_start)} s is after the last "
                             f"sample ({tn[-1]} s): empty window")
    return _metrics(jnp.asarray(t, jnp.float64), jnp.asarray(attitude), jnp.asarray(ref_q),
                    jnp.asarray(ref_qd), jnp.asarray(tau), jnp.asarray(torque_limit),
                    jnp.asarray(t_start), rtol)


@functools.partial(jax.jit, static_argnames="rtol")
def _metrics(t, attitude, ref_q, ref_qd, tau, torque_limit, t_start, rtol):
    w = (t >= t_start).astype(jnp.float64)  # (N,) window mask
    n_w = jnp.sum(w)
    err = jnp.rad2deg(jnp.asarray(ref_q)[:, None, :] - jnp.asarray(attitude))  # (N, 2, 3)
    wm = w[:, None, None]
    rms = jnp.sqrt(jnp.sum(wm * err**2, axis=0) / n_w)
    mx = jnp.max(wm * jnp.abs(err), axis=0)
    rms_norm = jnp.sqrt(jnp.sum(w[:, None] * jnp.sum(err**2, axis=-1), axis=0) / n_w)
    pos = jnp.asarray(ref_qd) > 0
    rev = jnp.concatenate([jnp.zeros((1, 3), bool), pos[1:] != pos[:-1]], axis=0)
    rev = rev & (w[:, None] > 0) & (jnp.concatenate([jnp.zeros(1), w[:-1]])[:, None] > 0)
    n_rev = jnp.sum(rev, axis=0)
    rsum = jnp.sum(rev[:, None, :] * jnp.abs(err), axis=0)
    rev_mean = jnp.where(n_rev > 0, rsum / jnp.maximum(n_rev, 1), jnp.nan)
    tau = jnp.asarray(tau)
    tau_rms = jnp.sqrt(jnp.sum(w[:, None] * tau**2, axis=0) / n_w)
    tau_max = jnp.max(w[:, None] * jnp.abs(tau), axis=0)
    at_lim = jnp.abs(tau) >= (1 - rtol) * jnp.asarray(torque_limit)
    sat = jnp.sum(w[:, None] * at_lim, axis=0) / n_w
    dt = (t[-1] - t[0]) / (t.shape[0] - 1)
    duration = n_w * dt
    return TrackingMetrics(
        rms_deg=rms, max_deg=mx, rms_norm_deg=rms_norm, reversal_deg=rev_mean,
        n_reversals=n_rev.astype(jnp.int32), tau_rms=tau_rms, tau_max=tau_max,
        saturation_fraction=sat, saturation_s=sat * duration, duration_s=duration)


def metrics_from_sim(sim, torque_limit, t_start=0.0, attitude: str = "true",
                     rtol: float = 1e-9) -> TrackingMetrics:
    """Metrics of a :class:`ctrl.rig.closed_loop.SimResult` (one run, or use vmap).

    Args:
        sim: the result (fields ``t, q, tau, ref, meas``).
        torque_limit: () or (3,) [N m] actuator limit (the plant's ``torque_limit``).
        t_start: [s] start of the window.
        attitude: ``"true"``: the plant's attitude (both platforms share it in the model);
            ``"measured"``: the AHRS readings of m1 and m2 (static choice).
        rtol: as :func:`tracking_metrics`.

    Raises:
        ValueError: unknown ``attitude``.
    """
    if attitude == "true":
        att = jnp.stack([sim.q, sim.q], axis=-2)
    elif attitude == "measured":
        att = sim.meas.attitude
    else:
        raise ValueError(f"metrics_from_sim: attitude must be 'true' or 'measured', got "
                         f"{attitude!r}")
    return tracking_metrics(sim.t, att, sim.ref.q, sim.ref.qd, sim.tau, torque_limit,
                            t_start, rtol)


def format_metrics(m: TrackingMetrics, name: str = "") -> str:
    """A plain-text table of one run's metrics (host side)."""
    m = jax.tree.map(np.asarray, m)
    lines = [f"{name}: window {float(m.duration_s):.3f} s" if name else
             f"window {float(m.duration_s):.3f} s"]
    for j in range(2):
        for i, ax in enumerate(_AXES):
            rv = m.reversal_deg[j, i]
            rv_s = "n/a" if np.isnan(rv) else f"{rv:.4g}"
            lines.append(f"  m{j + 1} {ax:<3} rms {m.rms_deg[j, i]:.4g} deg  max "
                         f"{m.max_deg[j, i]:.4g} deg  at reversals ({int(m.n_reversals[i])}) "
                         f"{rv_s} deg")
        lines.append(f"  m{j + 1} |e| rms {m.rms_norm_deg[j]:.4g} deg")
    for i in range(3):
        lines.append(f"  screw {i + 1} tau rms {m.tau_rms[i]:.4g} N m  max {m.tau_max[i]:.4g} "
                     f"N m  at limit {100 * m.saturation_fraction[i]:.3g} % "
                     f"({m.saturation_s[i]:.4g} s)")
    return "\n".join(lines)
