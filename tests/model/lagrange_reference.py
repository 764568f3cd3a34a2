"""An independent second formulation of the manipulator's dynamics, for the tests only.

Lagrange's equations from the energy of every body, each body's pose written directly as a
function of the gait angles q from the geometry of ``MODEL.md`` (it does not call
:mod:`ident.model.leg_kinematics` or :mod:`ident.model.dynamics`): velocities come from
``jax.jvp`` of the
poses, and the generalised forces Q = d/dt dT/dqd - dT/dq + dV/dq from autodiff. The
motor torques follow from Q = J_theta^T tau with J_theta = d theta / dq,
theta_i = 2 pi L_1i / p.

Bodies (``MODEL.md`` "Dynamics"; the library's default lever model):

- 2 platforms: T = 1/2 omega . I_w omega, I_w = R diag(I_m) R^T, omega from skew(omega) =
  R-dot R^T (their centres of mass sit on the fixed rotation centres: no potential);
- 6 levers: T = 1/2 m_l |v_c|^2 + 1/2 I_t |omega_l|^2 with the spin-free lever
  (omega_l = e x e-dot, so |omega_l| = |e-dot|) and I_t = (I_xx + I_yy) / 2; V = m_l g z_c;
- 6 sliders: T = 1/2 m_L L-dot^2, V = m_L g L;
- 3 screws: T = 1/2 I_L theta-dot^2.

All functions act on one sample (q, qd of shape (3,)); vmap them for batches.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "rotation",
    "poses",
    "screw_angles",
    "angular_velocity",
    "kinetic_energy",
    "potential_energy",
    "generalised_forces",
    "motor_torques",
    "body_velocities",
]


def _rz(t):
    c, s = jnp.cos(t), jnp.sin(t)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(t):
    c, s = jnp.cos(t), jnp.sin(t)
    return jnp.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rx(t):
    c, s = jnp.cos(t), jnp.sin(t)
    return jnp.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation(params, q):
    """R = Rz(offset) Rz(gamma) Ry(beta) Rx(alpha), (alpha, beta, gamma) = signs * q; (3, 3)."""
    sa, sb, sg = params.conv.gait_signs
    off = np.deg2rad(params.conv.home_offset_deg)
    return _rz(off) @ _rz(sg * q[2]) @ _ry(sb * q[1]) @ _rx(sa * q[0])


def _circle(params, radius):
    phi = np.deg2rad(np.asarray(params.conv.joint_angles_deg))
    return radius * jnp.stack([jnp.cos(phi), jnp.sin(phi), jnp.zeros(3)], axis=-1)


def poses(params, q):
    """Positions of every body point that carries energy, for gait angles q (3,) [rad].

    Returns a dict: ``a`` (2, 3, 3) [m] spherical joints a_ji (platform j, leg i, xyz);
    ``L`` (2, 3) [m] slider heights of eq. 2; ``b`` (2, 3, 3) [m] universal-joint centres
    (c_ix, c_iy, L_ji); ``centre`` (2, 3, 3) [m] lever centres (a + b) / 2; ``e`` (2, 3, 3)
    unit lever directions (a - b) / l.
    """
    R = rotation(params, q)
    c = _circle(params, params.base_radius)  # (3 legs, xyz)
    r = _circle(params, params.platform_radius) @ R.T  # r_i = R r_ai, row i
    heights = params.heights
    a = jnp.stack([jnp.stack([0.0, 0.0, h]) + r for h in heights])  # (2, 3, 3)
    ell = params.lever_length
    horizontal = (a[..., 0] - c[:, 0]) ** 2 + (a[..., 1] - c[:, 1]) ** 2
    L = a[..., 2] - jnp.sqrt(ell**2 - horizontal)  # eq. 2: the slider is below its joint
    b = jnp.stack([jnp.broadcast_to(c[:, 0], L.shape), jnp.broadcast_to(c[:, 1], L.shape), L],
                  axis=-1)
    return {"a": a, "L": L, "b": b, "centre": 0.5 * (a + b), "e": (a - b) / ell}


def screw_angles(params, q):
    """theta_i = 2 pi L_1i / p (3,) [rad]."""
    return 2 * jnp.pi * poses(params, q)["L"][0] / params.screw_lead


def angular_velocity(params, q, qd):
    """Platform angular velocity omega (3,) [rad/s], world frame, from R-dot R^T."""
    R, Rd = jax.jvp(lambda x: rotation(params, x), (q,), (qd,))
    W = Rd @ R.T
    return jnp.stack([W[2, 1], W[0, 2], W[1, 0]])


def body_velocities(params, q, qd):
    """Pose dict of :func:`poses` and its time derivative along qd (same keys)."""
    return jax.jvp(lambda x: poses(params, x), (q,), (qd,))


def kinetic_energy(params, q, qd):
    """Total kinetic energy T(q, qd) [J] of the 17 bodies."""
    omega = angular_velocity(params, q, qd)
    R = rotation(params, q)
    w_body = R.T @ omega
    t_plat = 2 * 0.5 * jnp.sum(params.platform_inertia * w_body**2)
    _, dp = body_velocities(params, q, qd)
    it = 0.5 * (params.lever_inertia[0] + params.lever_inertia[1])
    t_lever = 0.5 * params.lever_mass * jnp.sum(dp["centre"] ** 2) + 0.5 * it * jnp.sum(
        dp["e"] ** 2)  # |omega_l| = |e-dot| for the spin-free lever
    t_slider = 0.5 * params.slider_mass * jnp.sum(dp["L"] ** 2)
    thd = jax.jvp(lambda x: screw_angles(params, x), (q,), (qd,))[1]
    t_screw = 0.5 * params.screw_inertia * jnp.sum(thd**2)
    return t_plat + t_lever + t_slider + t_screw


def potential_energy(params, q):
    """Gravity potential V(q) [J] of the levers and sliders (platform masses do no work)."""
    p = poses(params, q)
    g = params.gravity
    return g * (params.lever_mass * jnp.sum(p["centre"][..., 2])
                + params.slider_mass * jnp.sum(p["L"]))


def generalised_forces(params, q, qd, qdd):
    """Q = d/dt dT/dqd - dT/dq + dV/dq (3,) [N m / rad] in gait-angle coordinates."""
    def momentum(x, xd):
        return jax.grad(kinetic_energy, argnums=2)(params, x, xd)

    _, dmom = jax.jvp(momentum, (q, qd), (qd, qdd))
    dT_dq = jax.grad(kinetic_energy, argnums=1)(params, q, qd)
    dV_dq = jax.grad(potential_energy, argnums=1)(params, q)
    return dmom - dT_dq + dV_dq


def motor_torques(params, q, qd, qdd):
    """Screw torques tau (3,) [N m] with Q = J_theta^T tau, J_theta = d theta / dq."""
    Jth = jax.jacfwd(lambda x: screw_angles(params, x))(q)
    return jnp.linalg.solve(Jth.T, generalised_forces(params, q, qd, qdd))
