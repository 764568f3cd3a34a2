"""The lead-screw transmission between slider heights and motor angles: theta = 2 pi L_1 / p."""

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.aot import exported_jit
from ident.core.chunks import map_chunks
from ident.core.linalg3 import matmul
from ident.model.leg_kinematics import kinematics
from ident.model.params import Params

__all__ = ["lead_per_radian", "screw_angles", "screw_jacobian", "screw_ratio", "screw_state",
           "screw_states", "slider_heights"]


def screw_ratio(params: Params):
    """2 pi / p [rad/m]: screw angle per metre of slider travel."""
    return 2 * jnp.pi / params.screw_lead


def lead_per_radian(params: Params):
    """p / (2 pi) [m/rad]: slider travel per radian of screw angle."""
    return params.screw_lead / (2 * jnp.pi)


def screw_angles(params: Params, L):
    """Screw angles [rad] of platform-1 slider heights L (..., 3) [m].

    Linear, so it maps slider velocities [m/s] and accelerations [m/s^2] to screw rates and
    accelerations too. The encoder zero is at L = 0.
    """
    return screw_ratio(params) * L


def slider_heights(params: Params, theta):
    """Platform-1 slider heights L (..., 3) [m] of screw angles theta [rad] (also rates)."""
    return theta * lead_per_radian(params)


def screw_state(params: Params, q, qd=None):
    """Screw angles (..., 3) [rad] and rates [rad/s] of gait angles q [rad] and rates qd."""
    qd = jnp.zeros_like(q) if qd is None else qd
    k = kinematics(params, q, qd, jnp.zeros_like(q))
    return screw_angles(params, k.L[..., 0, :]), screw_angles(params, k.Ld)


@exported_jit
def _screw_state_rows(params: Params, q, qd):
    return jax.vmap(screw_state, in_axes=(None, 0, 0))(params, q, qd)


def screw_states(params: Params, q, qd):
    """:func:`screw_state` of host arrays q, qd (N, 3) [rad, rad/s] -> two numpy (N, 3)
    arrays [rad, rad/s], in fixed-size chunks (one compiled program for every N; the same
    per-sample arithmetic as the vmapped function)."""
    q = np.asarray(q, dtype=np.float64)
    qd = np.asarray(qd, dtype=np.float64)
    return map_chunks(lambda a, b: _screw_state_rows(params, a, b), q, qd)


def screw_jacobian(params: Params, q):
    """J_theta = d theta / d q = (2 pi / p) J G (..., 3, 3) [rad/rad] at gait angles q."""
    z = jnp.zeros_like(q)
    k = kinematics(params, q, z, z)
    return screw_ratio(params) * matmul(k.J, k.G)
