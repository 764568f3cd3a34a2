"""The rig's limits as normalised constraint values on a time grid.

Every limit of :class:`ident.design.limits.RigLimits` becomes one or more columns g of a
(N, C) array with g <= 0 where the limit holds: g = (value - bound) / size, ``size`` the
limit's own scale (the bound for a magnitude limit, the range width for a range), so g = 0.01
means "1 % of the limit beyond it". The same function serves the optimiser (traced, with the
``safety`` tightening) and the final check (a denser grid, no tightening).

Columns (:data:`CONSTRAINT_NAMES`): gait-angle ranges (low and high for FE, AA, IER), slider
stroke of both platforms, slider speed and acceleration, motor torque of the true rig (its
friction included) against ``torque_fraction * torque_peak``, the J_a margin of every lever,
the J_b margin and the eq. 2 radicand (both platforms share the rotation, so their Jacobians
and margins are equal and one set of columns covers both), and the load range and rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ident.design.limits import RigLimits
from ident.design.trajectory import FourierTrajectory, evaluate, ramp_in, ramp_out
from ident.model.dynamics import torque
from ident.model.leg_kinematics import kinematics
from ident.model.params import Params
from ident.model.workspace import singularity_margins

__all__ = [
    "CONSTRAINT_NAMES",
    "CONSTRAINT_GROUPS",
    "constraint_values",
    "constraint_columns",
    "segment_samples",
    "trajectory_constraints",
    "ConstraintReport",
    "check_constraints",
    "home_sliders",
]

_AX = ("FE", "AA", "IER")
CONSTRAINT_NAMES = (
    *(f"{a} >= min" for a in _AX), *(f"{a} <= max" for a in _AX),
    *(f"stroke platform {j} slider {i}" for j in (1, 2) for i in (1, 2, 3)),
    *(f"slider speed {i}" for i in (1, 2, 3)),
    *(f"slider acceleration {i}" for i in (1, 2, 3)),
    *(f"motor torque {i}" for i in (1, 2, 3)),
    *(f"J_a margin lever {i}" for i in (1, 2, 3)),
    "J_b margin", *(f"workspace (eq. 2) leg {i}" for i in (1, 2, 3)),
    "load >= min", "load <= max", "load rate",
)
"""Names of the constraint columns, in order."""

CONSTRAINT_GROUPS = {
    "gait-angle range": tuple(range(0, 6)), "slider stroke": tuple(range(6, 12)),
    "slider speed": (12, 13, 14), "slider acceleration": (15, 16, 17),
    "motor torque": (18, 19, 20), "J_a singularity margin": (21, 22, 23),
    "J_b singularity margin": (24,), "workspace": (25, 26, 27),
    "load range": (28, 29), "load rate": (30,),
}
"""Which columns belong to which limit."""


def home_sliders(params: Params) -> jax.Array:
    """(2, 3) [m] slider positions L at the home pose q = 0 (the stroke's centre)."""
    z = jnp.zeros(3)
    return kinematics(params, z, z, z).L


def constraint_columns(params: Params, limits: RigLimits, q, k, tau, load, load_rate,
                       tighten: float = 0.0):
    """:func:`constraint_values` from precomputed kinematics ``k`` and torques ``tau`` (N, 3)."""
    rng = jnp.asarray(limits.angle_ranges)
    span = rng[:, 1] - rng[:, 0]
    L0 = home_sliders(params)
    stroke = (jnp.abs(k.L - L0) / limits.stroke - 1.0).reshape(q.shape[0], 6)
    a_m, b_m = singularity_margins(params, k)
    flo, fhi = limits.load_range
    l2 = params.lever_length**2
    cols = [
        (rng[:, 0] - q) / span, (q - rng[:, 1]) / span, stroke,
        jnp.abs(k.Ld) / limits.slider_speed - 1.0,
        jnp.abs(k.Ldd) / limits.slider_accel - 1.0,
        jnp.abs(tau) / limits.torque_limit - 1.0,
        (limits.a_margin - a_m) / max(limits.a_margin, 0.1),
        ((limits.b_margin - b_m) / max(limits.b_margin, 0.01))[:, None],
        (limits.radicand_margin - k.radicand) / l2,
        ((flo - load) / (fhi - flo))[:, None], ((load - fhi) / (fhi - flo))[:, None],
        (jnp.abs(load_rate) / limits.load_rate - 1.0)[:, None],
    ]
    return jnp.concatenate(cols, axis=1) + tighten


def constraint_values(params: Params, true_params: Params, limits: RigLimits, q, qd, qdd,
                      load, load_rate, tighten: float = 0.0):
    """Normalised constraint values (N, C) at N samples (traceable; g <= 0 is feasible).

    Args:
        params: the geometry (nominal parameters).
        true_params: the rig whose torque is limited (its friction included).
        limits: the limits (static host values).
        q, qd, qdd: (N, 3) gait angles [rad], rates [rad/s], accelerations [rad/s^2].
        load, load_rate: (N,) [N], [N/s].
        tighten: [1] added to every column (the optimiser's safety tightening).

    Returns:
        (N, C) array, columns :data:`CONSTRAINT_NAMES`.
    """
    k = kinematics(params, q, qd, qdd)
    tau = torque(true_params, q, qd, qdd, load)
    return constraint_columns(params, limits, q, k, tau, load, load_rate, tighten)


def segment_samples(traj: FourierTrajectory, n_grid: int):
    """The periodic part and both ramps at ``n_grid`` points each: (q, qd, qdd, load, rate).

    Periodic part and ramp in at t_k = k T / n_grid, ramp out at t_k + T / n_grid (so that
    its end at rest is included); arrays (3 n_grid, ...) in that order (traceable).
    """
    t = jnp.arange(n_grid) * (traj.period / n_grid)
    parts = [evaluate(traj, t), ramp_in(traj, t), ramp_out(traj, t + traj.period / n_grid)]
    return tuple(jnp.concatenate([p[i] for p in parts], axis=0) for i in range(5))


def trajectory_constraints(params: Params, true_params: Params, limits: RigLimits,
                           traj: FourierTrajectory, n_grid: int, tighten: float = 0.0):
    """Constraint values of the periodic motion and both ramps on a grid of ``n_grid`` per period.

    Returns:
        (3 n_grid, C): the periodic part at t_k = k T / n_grid, then the ramp in and the
        ramp out at the same times (traceable).
    """
    return constraint_values(params, true_params, limits, *segment_samples(traj, n_grid),
                             tighten=tighten)


_tc_jit = jax.jit(trajectory_constraints, static_argnames=("limits", "n_grid"))


@dataclass(frozen=True)
class ConstraintReport:
    """Constraints of a trajectory on a grid (host values).

    Attributes:
        n_grid: samples per period (periodic part and each ramp).
        worst: (C,) max g per column over the grid (<= 0: met), :data:`CONSTRAINT_NAMES`.
        where: (C,) [s] time of that worst value within its segment.
        segment: (C,) "cycle", "ramp in" or "ramp out" of that worst value.
        feasible: every column <= 0.
    """

    n_grid: int
    worst: np.ndarray
    where: np.ndarray
    segment: tuple[str, ...]
    feasible: bool

    def violated(self) -> list[str]:
        """Names of the violated constraints with their worst excess, in words."""
        return [f"{CONSTRAINT_NAMES[c]}: {100 * self.worst[c]:.2f} % of the limit beyond it "
                f"at t = {self.where[c]:.4f} s of the {self.segment[c]}"
                for c in np.flatnonzero(self.worst > 0)]

    def group_margins(self) -> dict[str, float]:
        """Per limit: the smallest margin -max(g) over its columns (fraction of the limit)."""
        return {g: float(-self.worst[list(c)].max()) for g, c in CONSTRAINT_GROUPS.items()}


def check_constraints(params: Params, true_params: Params, limits: RigLimits,
                      traj: FourierTrajectory, n_grid: int) -> ConstraintReport:
    """Check the periodic motion and both ramps on ``n_grid`` samples per period (host call)."""
    g = np.asarray(_tc_jit(params, true_params, limits, traj, int(n_grid)))
    n = int(n_grid)
    worst = g.max(axis=0)
    idx = g.argmax(axis=0)
    seg_names = ("cycle", "ramp in", "ramp out")
    dt = traj.period / n
    where = np.array([(i % n) * dt + (dt if i // n == 2 else 0.0) for i in idx])
    return ConstraintReport(n_grid=n, worst=worst, where=where,
                            segment=tuple(seg_names[i // n] for i in idx),
                            feasible=bool((worst <= 0).all()))
