"""Friction laws: small pure functions with documented parameters and units.

Coulomb, viscous, Stribeck, the load-dependent moment of eq. 16 and LuGre; Coulomb terms
use the smooth sign ``tanh(v / width)``. See docs/model.md, section "ident.model.friction".
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "smooth_sign",
    "smooth_unit",
    "coulomb",
    "viscous",
    "stribeck",
    "load_dependent_moment",
    "LuGreParams",
    "lugre_state_derivative",
    "lugre_force",
]


def smooth_sign(v, width):
    """tanh(v / width): a smooth sign with velocity width ``width`` (same unit as v)."""
    return jnp.tanh(v / width)


def smooth_unit(w, width):
    """Smooth unit vector w / sqrt(|w|^2 + width^2) over the last axis (..., 3).

    Equals w/|w| for |w| >> width and goes to zero (continuously, differentiably) at rest,
    where the direction of a Coulomb moment is undefined.
    """
    return w / jnp.sqrt(jnp.sum(w * w, axis=-1, keepdims=True) + width**2)


def coulomb(v, fc, width):
    """Smooth Coulomb law fc tanh(v / width); fc [N or N m] >= 0."""
    return fc * smooth_sign(v, width)


def viscous(v, b):
    """Viscous law b v; b [N s/m or N m s/rad] >= 0."""
    return b * v


def stribeck(v, fc, fs, vs, b, width):
    """Stribeck law (fc + fs exp(-(v/vs)^2)) tanh(v/width) + b v.

    Args:
        v: velocity.
        fc: Coulomb level (>= 0).
        fs: static breakaway excess above the Coulomb level (>= 0); fs = 0 gives Coulomb.
        vs: Stribeck characteristic velocity (> 0), same unit as v.
        b: viscous coefficient.
        width: smooth-sign width, same unit as v.
    """
    return (fc + fs * jnp.exp(-((v / vs) ** 2))) * smooth_sign(v, width) + b * v


def load_dependent_moment(omega, load, r_h, mu_h, r_t, mu_t, m_m, g, width):
    """Hip joint + thrust bearing friction moment of one platform (eq. 16) [N m], (..., 3).

    tau_mf = u(omega) (r_h mu_h |F_e| + r_t mu_t |F_e + m_m g|), with u the smooth unit
    vector of :func:`smooth_unit` (width [rad/s]).

    Args:
        omega: (..., 3) [rad/s] platform angular velocity.
        load: (...,) [N] axial load F_e (compressive positive).
        r_h, mu_h, r_t, mu_t: hip radius [m], factor [1], thrust radius [m], factor [1].
        m_m: [kg] platform mass; g: [m/s^2].
        width: [rad/s] direction smoothing width.
    """
    mag = r_h * mu_h * jnp.abs(load) + r_t * mu_t * jnp.abs(load + m_m * g)
    return smooth_unit(omega, width) * mag[..., None]


class LuGreParams(NamedTuple):
    """LuGre dynamic friction parameters for one contact (plant use).

    Attributes:
        sigma0: bristle stiffness [N m/rad or N/m].
        sigma1: bristle damping [N m s/rad or N s/m].
        fc: Coulomb level; fs: static level (>= fc); vs: Stribeck velocity; b: viscous
            coefficient (sigma2), in the units of the contact.
    """

    sigma0: jax.Array
    sigma1: jax.Array
    fc: jax.Array
    fs: jax.Array
    vs: jax.Array
    b: jax.Array


def _lugre_g(v, p: LuGreParams):
    return p.fc + (p.fs - p.fc) * jnp.exp(-((v / p.vs) ** 2))


def lugre_state_derivative(z, v, p: LuGreParams):
    """dz/dt = v - sigma0 |v| z / g(v) for bristle deflection z (same unit as position)."""
    return v - p.sigma0 * jnp.abs(v) * z / _lugre_g(v, p)


def lugre_force(z, v, p: LuGreParams):
    """F = sigma0 z + sigma1 dz/dt + b v. In steady state this is the Stribeck curve."""
    return p.sigma0 * z + p.sigma1 * lugre_state_derivative(z, v, p) + p.b * v
