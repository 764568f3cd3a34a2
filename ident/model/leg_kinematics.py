"""Kinematics of the 2(3PUS+S) manipulator: gait angles -> platform motion -> sliders.

Paper eqs. 1-6; every function broadcasts over leading batch axes (rad, m). Frames are in
docs/conventions.md; the component-form implementation is described in docs/model.md,
section "ident.model.leg_kinematics".
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.linalg3 import (
    broadcast_constants,
    det3,
    fuse_outputs,
    inv3,
    matmul,
    matvec,
    sincos,
    tcross,
    tdot,
)
from ident.model.params import Params

__all__ = [
    "KinematicsResult",
    "rotation",
    "euler_rate_matrix",
    "platform_motion",
    "kinematics",
    "slider_positions",
    "joint_geometry",
]


class KinematicsResult(NamedTuple):
    """Inverse kinematics of both platforms for gait angles ``q`` of shape (..., 3).

    Attributes:
        R: (..., 3, 3) platform rotation (world <- platform), both platforms.
        omega: (..., 3) [rad/s] platform angular velocity, world frame.
        omega_dot: (..., 3) [rad/s^2] platform angular acceleration, world frame.
        G: (..., 3, 3) [1] map gait rates -> omega (omega = G qd).
        r: (..., 3, 3) [m] r_ji = R r_ai, row i = joint i (same for both platforms).
        L: (..., 2, 3) [m] slider displacements L_ji (platform j, leg i), eq. 2.
        Ld: (..., 3) [m/s] slider velocities (both platforms), eq. 3.
        Ldd: (..., 3) [m/s^2] slider accelerations (both platforms), eq. 5.
        J: (..., 3, 3) [m] Jacobian Ld = J omega, eq. 3 (J = J_a^-1 J_b).
        e_lever: (..., 3, 3) [1] unit lever vectors e_ji from b_ji to a_ji, row i.
        omega_lever: (..., 3, 3) [rad/s] lever angular velocities (spin-free), row i, eq. 4.
        omega_lever_dot: (..., 3, 3) [rad/s^2] lever angular accelerations, row i, eq. 6.
        v_lever: (..., 3, 3) [m/s] lever centre velocities, row i, eq. 4.
        a_lever: (..., 3, 3) [m/s^2] lever centre accelerations, row i, eq. 6.
        radicand: (..., 3) [m^2] l^2 - horizontal distance^2 under the square root of eq. 2;
            negative means the pose is outside the workspace.
        det_Ja: (...,) [1] det J_a = prod_i e_ji . e_i (zero: a lever horizontal).
        det_Jb: (...,) [m^3] det J_b = det[r_ji x e_ji] (zero: lever projections through the
            centre, the un-offset home pose).
    """

    R: jax.Array
    omega: jax.Array
    omega_dot: jax.Array
    G: jax.Array
    r: jax.Array
    L: jax.Array
    Ld: jax.Array
    Ldd: jax.Array
    J: jax.Array
    e_lever: jax.Array
    omega_lever: jax.Array
    omega_lever_dot: jax.Array
    v_lever: jax.Array
    a_lever: jax.Array
    radicand: jax.Array
    det_Ja: jax.Array
    det_Jb: jax.Array


def _rz(c, s):
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack(
        [jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1), jnp.stack([z, z, o], -1)], -2
    )


def _ry(c, s):
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack(
        [jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1), jnp.stack([-s, z, c], -1)], -2
    )


def _rx(c, s):
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack(
        [jnp.stack([o, z, z], -1), jnp.stack([z, c, -s], -1), jnp.stack([z, s, c], -1)], -2
    )


def _offset_matrix(params: Params):
    off = np.deg2rad(params.conv.home_offset_deg)
    return jnp.asarray(
        [[np.cos(off), -np.sin(off), 0.0], [np.sin(off), np.cos(off), 0.0], [0.0, 0.0, 1.0]]
    )


def _signs(params: Params):
    return jnp.asarray(params.conv.gait_signs, dtype=jnp.float64)


def joint_geometry(params: Params):
    """Base points c_i (3, 3) [m] and platform-frame joint vectors r_ai (3, 3) [m], row i."""
    phi = np.deg2rad(np.asarray(params.conv.joint_angles_deg))
    unit = jnp.asarray(np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=-1))
    return params.base_radius * unit, params.platform_radius * unit


def rotation(params: Params, q):
    """Platform rotation R (..., 3, 3) for gait angles q (..., 3) [rad] (FE, AA, IER)."""
    eul = q * _signs(params)
    a, b, g = eul[..., 0], eul[..., 1], eul[..., 2]
    rot = matmul(_rz(jnp.cos(g), jnp.sin(g)), matmul(_ry(jnp.cos(b), jnp.sin(b)),
                                                   _rx(jnp.cos(a), jnp.sin(a))))
    return matmul(_offset_matrix(params), rot)


def euler_rate_matrix(params: Params, q):
    """G(q) (..., 3, 3) with omega = G(q) qd (world frame), from the ZYX Euler-rate map."""
    eul = q * _signs(params)
    b, g = eul[..., 1], eul[..., 2]
    cb, sb, cg, sg = jnp.cos(b), jnp.sin(b), jnp.cos(g), jnp.sin(g)
    z, o = jnp.zeros_like(b), jnp.ones_like(b)
    cols = jnp.stack(
        [jnp.stack([cb * cg, cb * sg, -sb], -1), jnp.stack([-sg, cg, z], -1),
         jnp.stack([z, z, o], -1)],
        axis=-1,
    )
    return matmul(_offset_matrix(params), cols) * _signs(params)


def platform_motion(params: Params, q, qd, qdd):
    """Rotation, angular velocity and angular acceleration of the platforms.

    Args:
        params: manipulator parameters.
        q, qd, qdd: (..., 3) gait angles [rad], rates [rad/s], accelerations [rad/s^2].

    Returns:
        (R (..., 3, 3), omega (..., 3), omega_dot (..., 3), G (..., 3, 3)), world frame.
    """
    R = rotation(params, q)
    G = euler_rate_matrix(params, q)
    eul = q * _signs(params)
    eud = qd * _signs(params)
    b, g = eul[..., 1], eul[..., 2]
    bd, gd = eud[..., 1], eud[..., 2]
    cb, sb, cg, sg = jnp.cos(b), jnp.sin(b), jnp.cos(g), jnp.sin(g)
    z = jnp.zeros_like(b)
    # time derivative of the Euler-rate columns, contracted with the Euler rates
    dcol_x = jnp.stack([-sb * cg * bd - cb * sg * gd, -sb * sg * bd + cb * cg * gd, -cb * bd], -1)
    dcol_y = jnp.stack([-cg * gd, -sg * gd, z], -1)
    gdot_qd = dcol_x * eud[..., 0:1] + dcol_y * eud[..., 1:2]
    gdot_qd = matvec(_offset_matrix(params), gdot_qd)
    omega = matvec(G, qd)
    omega_dot = matvec(G, qdd) + gdot_qd
    return R, omega, omega_dot, G


def slider_positions(params: Params, q):
    """Slider displacements L (..., 2, 3) [m] of eq. 2 and the radicand (..., 3) [m^2]."""
    R = rotation(params, q)
    c, ra = joint_geometry(params)
    r = jnp.sum(R[..., None, :, :] * ra[:, None, :], axis=-1)
    dx = r[..., 0] - c[:, 0]
    dy = r[..., 1] - c[:, 1]
    rad = params.lever_length**2 - dx**2 - dy**2
    s = jnp.sqrt(jnp.maximum(rad, 0.0))
    L = params.heights[:, None] + r[..., None, :, 2] - s[..., None, :]
    return L, rad


class _Leg(NamedTuple):
    """Kinematics of leg i in component form (each field a tuple of batch arrays or one array).

    Same quantities as the rows of :class:`KinematicsResult`; ``s`` [m] is the clamped square
    root of eq. 2, ``inv_ez`` [1] = 1 / e_z = l / s, ``rxe`` [m] = r x e.
    """

    r: tuple
    rad: jax.Array
    s: jax.Array
    inv_ez: jax.Array
    e: tuple
    rxe: tuple
    J: tuple
    Ld: jax.Array
    Ldd: jax.Array
    e_dot: tuple
    e_ddot: tuple
    omega_l: tuple
    omega_l_dot: tuple


class _KinC(NamedTuple):
    """Component-form kinematics: R[i][j], G[i][j], omega, omega_dot tuples, three legs."""

    R: tuple
    G: tuple
    omega: tuple
    omega_dot: tuple
    legs: tuple


def _leg_position(geo, R, i: int):
    """r_i = R r_ai (components), its horizontal offsets from c_i and the radicand of eq. 2.

    ``geo``: the batch-broadcast constants of :func:`_geometry_constants`.
    """
    rax, ray, cx, cy = geo["ra"][i][0], geo["ra"][i][1], geo["c"][i][0], geo["c"][i][1]
    r = tuple(R[k][0] * rax + R[k][1] * ray for k in range(3))  # r_ai has no z part
    dx = r[0] - cx
    dy = r[1] - cy
    return r, dx, dy, geo["l2"] - dx * dx - dy * dy


def _geometry_constants(params: Params, shape):
    """Geometry scalars of the hot path broadcast to the batch (see broadcast_constants)."""
    phi = np.deg2rad(np.asarray(params.conv.joint_angles_deg))
    e, E, ell = params.platform_radius, params.base_radius, params.lever_length
    per_leg = []
    for p in phi:
        cp, sp = float(np.cos(p)), float(np.sin(p))
        per_leg += [e * cp, e * sp, E * cp, E * sp]
    b = broadcast_constants(shape, ell, 1.0 / ell, ell**2, *per_leg)
    return {"l": b[0], "inv_l": b[1], "l2": b[2],
            "ra": [(b[3 + 4 * i], b[4 + 4 * i]) for i in range(3)],
            "c": [(b[5 + 4 * i], b[6 + 4 * i]) for i in range(3)]}


def component_kinematics_traced(params: Params, q, qd, qdd) -> _KinC:
    """Inverse kinematics (eqs. 2-6) in component form, no checks (the hot path).

    Two groups of values are materialised once with :func:`fuse_outputs` because every
    later loop reads them: the six sines/cosines of the Euler angles (with the Euler rates
    and accelerations, de-interleaved), and per leg the square root s of eq. 2, 1 / e_z and
    the horizontal joint coordinates (XLA:CPU would otherwise recompute them, with the
    rotation, in each consumer loop).
    """
    conv = params.conv
    sg = conv.gait_signs
    off = np.deg2rad(conv.home_offset_deg)
    co, so = float(np.cos(off)), float(np.sin(off))
    a, b, g = (sg[k] * q[..., k] for k in range(3))
    ad, bd, gd = (sg[k] * qd[..., k] for k in range(3))
    add, bdd, gdd = (sg[k] * qdd[..., k] for k in range(3))
    sa, ca = sincos(a)
    sb, cb = sincos(b)
    sgm, cgm = sincos(g)
    # one loop computes the sines/cosines and de-interleaves the rates from the (..., 3)
    # inputs (later loops then read contiguous arrays instead of strided ones)
    stage = fuse_outputs(sa, ca, sb, cb, sgm, cgm, ad, bd, gd, add, bdd, gdd)
    sa, ca, sb, cb, sgm, cgm = stage[:6]
    ad, bd, gd, add, bdd, gdd = stage[6:]

    def offset(v):  # Rz(home offset) v
        return (co * v[0] - so * v[1], so * v[0] + co * v[1], v[2])

    # R = Rz(off) Rz(gamma) Ry(beta) Rx(alpha); columns of Rz Ry Rx:
    c0 = offset((cgm * cb, sgm * cb, -sb))
    c1 = offset((-sgm * ca + cgm * sb * sa, cgm * ca + sgm * sb * sa, cb * sa))
    c2 = offset((sgm * sa + cgm * sb * ca, -cgm * sa + sgm * sb * ca, cb * ca))
    R = tuple((c0[k], c1[k], c2[k]) for k in range(3))
    # ZYX Euler-rate map: omega = Rz(off) (colx ad + coly bd + z gd), colx/coly columns of G
    colx = (cb * cgm, cb * sgm, -sb)
    coly = (-sgm, cgm, jnp.zeros_like(sb))
    gx, gy = offset(colx), offset(coly)
    zero, one = jnp.zeros_like(sb), jnp.ones_like(sb)
    G = tuple((gx[k] * sg[0], gy[k] * sg[1], (zero, zero, one * sg[2])[k]) for k in range(3))
    omega = offset((colx[0] * ad + coly[0] * bd, colx[1] * ad + coly[1] * bd,
                    colx[2] * ad + gd))
    # d/dt of the columns contracted with the Euler rates
    omega_dot = offset((
        colx[0] * add + coly[0] * bdd + (-sb * cgm * bd - cb * sgm * gd) * ad - cgm * gd * bd,
        colx[1] * add + coly[1] * bdd + (-sb * sgm * bd + cb * cgm * gd) * ad - sgm * gd * bd,
        colx[2] * add + gdd - cb * bd * ad,
    ))

    geo = _geometry_constants(params, jnp.broadcast_shapes(
        jnp.shape(q)[:-1], jnp.shape(qd)[:-1], jnp.shape(qdd)[:-1]))
    ell, inv_l = geo["l"], geo["inv_l"]
    pos = [_leg_position(geo, R, i) for i in range(3)]
    rads = [jnp.maximum(p[3], 1e-300) for p in pos]
    # materialised in one loop: s = sqrt(rad) and 1/e_z = l / s (each expensive op with one
    # consumer) and the horizontal joint coordinates (read by both this loop and the next)
    stage = fuse_outputs(*(jnp.sqrt(x) for x in rads), *(ell / jnp.sqrt(x) for x in rads),
                         *(p[0][0] for p in pos), *(p[0][1] for p in pos))
    w, wd = omega, omega_dot
    legs = []
    for i in range(3):
        rad = pos[i][3]
        s, inv_ez, rx, ry = stage[i], stage[3 + i], stage[6 + i], stage[9 + i]
        r = (rx, ry, pos[i][0][2])
        dx, dy = rx - geo["c"][i][0], ry - geo["c"][i][1]
        e = (dx * inv_l, dy * inv_l, s * inv_l)  # unit lever b -> a
        rxe = tcross(r, e)
        J = tuple(c * inv_ez for c in rxe)  # row i of J = J_a^-1 J_b
        Ld = tdot(J, w)
        v_a = tcross(w, r)  # velocity of the spherical joint
        e_dot = (v_a[0] * inv_l, v_a[1] * inv_l, (v_a[2] - Ld) * inv_l)
        acc = tuple(x + y for x, y in zip(tcross(wd, r), tcross(w, v_a), strict=True))
        Ldd = (tdot(e, acc) + ell * tdot(e_dot, e_dot)) * inv_ez
        e_ddot = (acc[0] * inv_l, acc[1] * inv_l, (acc[2] - Ldd) * inv_l)
        legs.append(_Leg(
            r=r, rad=rad, s=s, inv_ez=inv_ez, e=e, rxe=rxe, J=J, Ld=Ld, Ldd=Ldd, e_dot=e_dot,
            e_ddot=e_ddot, omega_l=tcross(e, e_dot), omega_l_dot=tcross(e, e_ddot),
        ))
    return _KinC(R=R, G=G, omega=omega, omega_dot=omega_dot, legs=tuple(legs))


# jitted so that a program calling the kinematics many times (the plant's RK4 stages, the
# controllers, the sensors) traces its Python once per argument signature: the component form
# is thousands of scalar operations, a noticeable tracing cost per call otherwise. XLA inlines
# the call, so the compiled code is that of the unjitted function.
component_kinematics = jax.jit(component_kinematics_traced)


def _stack_rows(rows):
    """Tuple of 3 component-form vectors -> (..., 3, 3) array, row i = rows[i]."""
    return jnp.stack([jnp.stack(list(row), axis=-1) for row in rows], axis=-2)


def kinematics(params: Params, q, qd, qdd) -> KinematicsResult:
    """Full inverse kinematics (eqs. 2-6), no input checks (use inside jit).

    Outside the workspace the square root of eq. 2 is clamped at zero so that no NaN is
    produced; ``radicand`` < 0 flags such samples. The public, checked entry point is
    :func:`ident.inverse_kinematics`.
    """
    q, qd, qdd = (jnp.asarray(x) for x in (q, qd, qdd))
    k = component_kinematics(params, q, qd, qdd)
    legs = k.legs
    shape = jnp.broadcast_shapes(q.shape[:-1], qd.shape[:-1], qdd.shape[:-1])
    ell = params.lever_length

    def vec(v):
        return jnp.stack([jnp.broadcast_to(c, shape) for c in v], axis=-1)

    def rows(field):
        return _stack_rows([tuple(jnp.broadcast_to(c, shape) for c in getattr(lg, field))
                            for lg in legs])

    def per_leg(field):
        return jnp.stack([jnp.broadcast_to(getattr(lg, field), shape) for lg in legs], axis=-1)

    zhat = jnp.asarray([0.0, 0.0, 1.0])
    Ld, Ldd, e_dot, e_ddot = per_leg("Ld"), per_leg("Ldd"), rows("e_dot"), rows("e_ddot")
    rz = jnp.stack([jnp.broadcast_to(lg.r[2], shape) for lg in legs], axis=-1)
    s = per_leg("s")
    ez = jnp.stack([jnp.broadcast_to(lg.e[2], shape) for lg in legs], axis=-1)
    rxe = rows("rxe")
    return KinematicsResult(
        R=_stack_rows([tuple(jnp.broadcast_to(c, shape) for c in row) for row in k.R]),
        omega=vec(k.omega), omega_dot=vec(k.omega_dot),
        G=_stack_rows([tuple(jnp.broadcast_to(c, shape) for c in row) for row in k.G]),
        r=rows("r"), L=params.heights[:, None] + rz[..., None, :] - s[..., None, :], Ld=Ld,
        Ldd=Ldd, J=rows("J"), e_lever=rows("e"), omega_lever=rows("omega_l"),
        omega_lever_dot=rows("omega_l_dot"),
        v_lever=Ld[..., None] * zhat + 0.5 * ell * e_dot,
        a_lever=Ldd[..., None] * zhat + 0.5 * ell * e_ddot,
        radicand=per_leg("rad"), det_Ja=jnp.prod(ez, axis=-1), det_Jb=det3(rxe),
    )


def jacobian_q(params: Params, q):
    """dL/dq (..., 3, 3) [m/rad]: slider velocity per gait-angle rate (J G)."""
    k = kinematics(params, q, jnp.zeros_like(q), jnp.zeros_like(q))
    return matmul(k.J, k.G)


def inverse_jacobian_q(params: Params, q):
    """(dL/dq)^-1 (..., 3, 3) [rad/m] by explicit 3x3 inversion."""
    return inv3(jacobian_q(params, q))
