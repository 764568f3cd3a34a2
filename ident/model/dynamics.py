"""Inverse and forward rigid-body dynamics of both platforms with joint friction.

Motor torques by virtual power (paper eqs. 7-13), split as in eq. 14 (physical signs) into
platform, lever, slider, screw and friction (eqs. 11, 13, 16) parts; tau = A(q) qdd + b.
See docs/model.md, section "ident.model.dynamics".
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.aot import exported_jit
from ident.core.linalg3 import broadcast_constants, det3, fuse_outputs, matmul, solve3, tcross, tdot
from ident.model.leg_kinematics import component_kinematics
from ident.model.params import Params
from ident.model.transmission import lead_per_radian, screw_jacobian, screw_ratio
from ident.model.workspace import WorkspaceError, is_concrete, workspace_report

__all__ = [
    "DynamicsResult",
    "inverse_dynamics",
    "inverse_dynamics_core",
    "torque",
    "torque_matrix",
    "mass_matrix",
    "bias_torque",
    "forward_dynamics",
    "forward_dynamics_core",
]


class DynamicsResult(NamedTuple):
    """Motor torques and their parts, all (..., 3) [N m] per screw, physical sign.

    ``tau = platform + lever + slider + screw + friction`` and
    ``friction = friction_hip + friction_joints + friction_slider + friction_screw``.
    """

    tau: jax.Array
    platform: jax.Array
    lever: jax.Array
    slider: jax.Array
    screw: jax.Array
    friction: jax.Array
    friction_hip: jax.Array
    friction_joints: jax.Array
    friction_slider: jax.Array
    friction_screw: jax.Array


def _vadd(*vs):
    """Sum of component-form vectors."""
    return tuple(sum(c[1:], c[0]) for c in zip(*vs, strict=True))


def _vscale(a, v):
    return (a * v[0], a * v[1], a * v[2])


def _moment_to_omega_space(M, leg, inv_l):
    """Generalised force in omega space of a moment M (component vector) on lever ``leg``.

    M . omega_lever = Q . omega for all omega, with omega_lever = e x e-dot and
    e-dot = (omega x r - Ld z) / l: Q = (r x (M x e) - (M x e)_z J) / l.
    """
    Mxe = tcross(M, leg.e)
    rM = tcross(leg.r, Mxe)
    return tuple((rM[c] - Mxe[2] * leg.J[c]) * inv_l for c in range(3))


def _force_to_omega_space(F, leg):
    """Generalised force of a force F at the lever centre (v_c = Ld z + l/2 e-dot)."""
    rF = tcross(leg.r, F)
    return tuple(0.5 * F[2] * leg.J[c] + 0.5 * rF[c] for c in range(3))


_PARTS = DynamicsResult._fields


def _constants(params: Params, shape):
    """Scalars of the per-sample loop (parameters and products of them), batch-broadcast.

    Computed once on the scalar leaves, then :func:`ident.core.linalg3.broadcast_constants`:
    free in the forward pass, and it keeps reverse mode compact (the per-sample cotangents
    of all of them come out of one loop before the sums over the batch).
    """
    p = params
    ell = p.lever_length
    p2pi = lead_per_radian(p)
    names_values = {
        "inv_l": 1.0 / ell, "half_l": 0.5 * ell, "p2pi": p2pi,
        "twopi_p": screw_ratio(p),
        "g": p.gravity, "Ip0": p.platform_inertia[0], "Ip1": p.platform_inertia[1],
        "Ip2": p.platform_inertia[2], "it": 0.5 * (p.lever_inertia[0] + p.lever_inertia[1]),
        "m_l": p.lever_mass, "cs": p.spherical_coulomb, "vs": p.spherical_viscous,
        "cu": p.universal_coulomb, "vu": p.universal_viscous, "ow2": p.omega_width**2,
        "a_h": p.hip_radius * p.hip_mu, "a_t": p.thrust_radius * p.thrust_mu,
        "mg": p.platform_mass * p.gravity, "c_slider": p2pi * 2.0 * p.slider_mass,
        "I_L": p.screw_inertia, "inv_w_sl": 1.0 / p.slider_width,
        "inv_w_sc": 1.0 / p.screw_width, "inv_v_str": 1.0 / p.screw_stribeck_velocity,
    }
    for i in range(3):
        names_values.update({
            f"fc_sl{i}": p.slider_coulomb[i], f"b_sl{i}": p.slider_viscous[i],
            f"fc_sc{i}": p.screw_coulomb[i], f"fs_sc{i}": p.screw_stribeck[i],
            f"b_sc{i}": p.screw_viscous[i],
        })
    return dict(zip(names_values, broadcast_constants(shape, *names_values.values()),
                    strict=True))


def _scaled_unit_c(coef, v, width2):
    """coef * :func:`ident.model.friction.smooth_unit` (v) in component form (width2 = width^2).

    coef multiplies the inverse norm before anything else reads it: each expensive op with
    a single consumer lets XLA fuse the whole computation into one loop.
    """
    k = coef / jnp.sqrt(tdot(v, v) + width2)
    return _vscale(k, v)


def _parts_c_traced(params: Params, q, qd, qdd, load):
    """Every field of :class:`DynamicsResult` as a tuple of 3 per-screw batch arrays."""
    k = component_kinematics(params, q, qd, qdd)
    c = _constants(params, _batch_shape(q, qd, qdd, load))
    legs = k.legs
    R, w, wd = k.R, k.omega, k.omega_dot
    inv_l, p2pi, g = c["inv_l"], c["p2pi"], c["g"]

    # J^-T = cof(J) / det J: row i is (J_{i+1} x J_{i+2}) / det J
    J = [lg.J for lg in legs]
    C = (tcross(J[1], J[2]), tcross(J[2], J[0]), tcross(J[0], J[1]))
    fac = p2pi * (1.0 / tdot(J[0], C[0]))  # one consumer for the divide (see _scaled_unit_c)

    def to_screws(Q):  # omega-space generalised force -> screw torques (p / 2 pi) J^-T Q
        return tuple(fac * tdot(C[i], Q) for i in range(3))

    # platforms (two, identical motion): inertia about the fixed centre, world frame;
    # I_w v = R (I_m * (R^T v)) for the diagonal platform inertia I_m
    Ip = (c["Ip0"], c["Ip1"], c["Ip2"])

    def iw(v):
        u = tuple(Ip[j] * (R[0][j] * v[0] + R[1][j] * v[1] + R[2][j] * v[2]) for j in range(3))
        return tuple(R[i][0] * u[0] + R[i][1] * u[1] + R[i][2] * u[2] for i in range(3))

    Q_plat = _vscale(2.0, _vadd(iw(wd), tcross(w, iw(w))))

    # levers (six; the two on screw i move identically): spin-free, transverse inertia
    # I_t = (I_xx + I_yy) / 2; the joints: spherical (lever relative to platform), universal
    Q_lev, Q_jnt = [], []
    for lg in legs:
        a_l = tuple(c["half_l"] * x for x in lg.e_ddot)  # lever centre acceleration
        F = (c["m_l"] * a_l[0], c["m_l"] * a_l[1], c["m_l"] * (lg.Ldd + a_l[2] + g))
        Q_lev.append(_vadd(_force_to_omega_space(F, lg),
                           _moment_to_omega_space(_vscale(c["it"], lg.omega_l_dot), lg, inv_l)))
        w_a = tuple(x - y for x, y in zip(lg.omega_l, w, strict=True))
        T_a = _vadd(_scaled_unit_c(c["cs"], w_a, c["ow2"]), _vscale(c["vs"], w_a))
        T_b = _vadd(_scaled_unit_c(c["cu"], lg.omega_l, c["ow2"]), _vscale(c["vu"], lg.omega_l))
        Q_m = _moment_to_omega_space(_vadd(T_a, T_b), lg, inv_l)
        Q_jnt.append(tuple(x - y for x, y in zip(Q_m, T_a, strict=True)))
    Q_lev = _vscale(2.0, _vadd(*Q_lev))
    Q_jnt = _vscale(2.0, _vadd(*Q_jnt))

    # eq. 16 on both platforms: a moment along omega of the load-dependent magnitude
    mag = c["a_h"] * jnp.abs(load) + c["a_t"] * jnp.abs(load + c["mg"])
    Q_hip = _scaled_unit_c(2.0 * mag, w, c["ow2"])

    out = dict(platform=to_screws(Q_plat), lever=to_screws(Q_lev),
               friction_hip=to_screws(Q_hip), friction_joints=to_screws(Q_jnt))
    Ld = [lg.Ld for lg in legs]
    thd = [c["twopi_p"] * x for x in Ld]  # screw rates
    out["slider"] = tuple(c["c_slider"] * (lg.Ldd + g) for lg in legs)
    out["screw"] = tuple(c["I_L"] * (c["twopi_p"] * lg.Ldd) for lg in legs)
    # the laws of ident.model.friction (coulomb + viscous, stribeck) with the reciprocal widths
    # precomputed: a float64 divide per sample costs several multiplies on CPU
    out["friction_slider"] = tuple(
        p2pi * (c[f"fc_sl{i}"] * jnp.tanh(Ld[i] * c["inv_w_sl"]) + c[f"b_sl{i}"] * Ld[i])
        for i in range(3))
    out["friction_screw"] = tuple(
        (c[f"fc_sc{i}"] + c[f"fs_sc{i}"] * jnp.exp(-((thd[i] * c["inv_v_str"]) ** 2)))
        * jnp.tanh(thd[i] * c["inv_w_sc"]) + c[f"b_sc{i}"] * thd[i] for i in range(3))
    out["friction"] = _vadd(out["friction_hip"], out["friction_joints"],
                            out["friction_slider"], out["friction_screw"])
    out["tau"] = _vadd(out["platform"], out["lever"], out["slider"], out["screw"],
                       out["friction"])
    return out



# traced once per argument signature (see ident.model.leg_kinematics.component_kinematics);
# XLA inlines it
_parts_c = jax.jit(_parts_c_traced)

def _screw_array(parts, shape):
    """Per-screw component tuples -> (..., 3) arrays."""
    return [jnp.stack([jnp.broadcast_to(x, shape) for x in v], axis=-1) for v in parts]


def _batch_shape(q, qd, qdd, load):
    return jnp.broadcast_shapes(jnp.shape(q)[:-1], jnp.shape(qd)[:-1], jnp.shape(qdd)[:-1],
                                jnp.shape(load))


def inverse_dynamics_core(params: Params, q, qd, qdd, load) -> DynamicsResult:
    """Unchecked inverse dynamics (jit/vmap/grad-able), see :func:`inverse_dynamics`."""
    q, qd, qdd, load = (jnp.asarray(x) for x in (q, qd, qdd, load))
    parts = _parts_c(params, q, qd, qdd, load)
    flat = fuse_outputs(*(x for name in _PARTS for x in parts[name]))
    arrays = _screw_array([flat[3 * i:3 * i + 3] for i in range(len(_PARTS))],
                          _batch_shape(q, qd, qdd, load))
    return DynamicsResult(*arrays)


# samples per step of the chunked loop of a long batch (see :func:`torque`)
TORQUE_CHUNK = 50000


def _torque_flat(params: Params, q, qd, qdd, load):
    tau = fuse_outputs(*_parts_c(params, q, qd, qdd, load)["tau"])
    return _screw_array([tau], _batch_shape(q, qd, qdd, load))[0]


def torque(params: Params, q, qd, qdd, load):
    """Total motor torque (..., 3) [N m], unchecked (the fast path).

    A batch of more than ``2 * TORQUE_CHUNK`` samples (q, qd, qdd (N, 3), load (N,)) is
    evaluated ``TORQUE_CHUNK`` samples at a time in one ``lax.map`` (padded with its last
    sample, the padding dropped): the fused loops' intermediates then stay in the cache,
    where at N = 1e6 in one pass they do not (``benchmarks/bench_dynamics.py`` on the
    2-core machine of 2026-12-23: 2.7e7 samples/s at N = 1e6 with chunks of 50,000, against
    1.0e7 in one pass; 1.5e7 with chunks of 100,000, 1.1e7 with 32,768). Chunking rounds
    differently: within 5e-14 of the one-pass torque, relative to its largest entry
    (1.7e-14 measured, tested).
    """
    q, qd, qdd, load = (jnp.asarray(x) for x in (q, qd, qdd, load))
    n = q.shape[0] if q.ndim == 2 else 0
    c = TORQUE_CHUNK
    if (n <= 2 * c or q.shape != (n, 3) or qd.shape != (n, 3) or qdd.shape != (n, 3)
            or load.shape != (n,)):
        return _torque_flat(params, q, qd, qdd, load)
    m = -(-n // c)
    pad = m * c - n

    def blocks(x):
        x = jnp.pad(x, [(0, pad)] + [(0, 0)] * (x.ndim - 1), mode="edge")
        return x.reshape((m, c) + x.shape[1:])

    out = jax.lax.map(lambda a: _torque_flat(params, *a), tuple(map(blocks, (q, qd, qdd, load))))
    return out.reshape((m * c, 3))[:n]


def torque_matrix(params: Params, q):
    """A(q) = d tau / d qdd (..., 3, 3) [N m s^2/rad] (independent of qd and load)."""
    def single(qs):
        z = jnp.zeros(3)
        return jax.jacfwd(lambda a: torque(params, qs, z, a, 0.0))(z)

    flat = q.reshape(-1, 3)
    return jax.vmap(single)(flat).reshape(q.shape + (3,))


def bias_torque(params: Params, q, qd, load):
    """b(q, qd, load) = tau at qdd = 0 (..., 3) [N m]: gravity, velocity terms, friction."""
    return torque(params, q, qd, jnp.zeros_like(q), load)


def mass_matrix(params: Params, q):
    """Symmetric positive definite mass matrix in gait-angle coordinates (..., 3, 3) [kg m^2].

    M = J_theta^T A with J_theta = (2 pi / p) J G; the reflected screw and slider inertia
    are included.
    """
    Jth = screw_jacobian(params, q)
    return matmul(jnp.swapaxes(Jth, -1, -2), torque_matrix(params, q))


def forward_dynamics_core(params: Params, q, qd, tau, load):
    """Unchecked forward dynamics: qdd (..., 3) [rad/s^2] with A qdd = tau - b."""
    return solve3(torque_matrix(params, q), tau - bias_torque(params, q, qd, load))


_id_jit = exported_jit(inverse_dynamics_core)
_fd_jit = exported_jit(forward_dynamics_core)


class _PoseMargins(NamedTuple):
    """The fields of :class:`ident.KinematicsResult` that the workspace report reads."""

    radicand: jax.Array  # (..., 3) [m^2]
    e_lever: jax.Array  # (..., 3, 3) [1]
    det_Jb: jax.Array  # (...,) [m^3]


@jax.jit
def _pose_margins(params: Params, q):
    """Workspace quantities of poses q (..., 3): a small program (the full kinematics, 17
    outputs, takes longer to compile for each new shape)."""
    z = jnp.zeros_like(q)
    legs = component_kinematics(params, q, z, z).legs
    shape = q.shape[:-1]

    def rows(field):
        return jnp.stack([jnp.stack([jnp.broadcast_to(c, shape) for c in getattr(lg, field)],
                                    axis=-1) for lg in legs], axis=-2)

    rad = jnp.stack([jnp.broadcast_to(lg.rad, shape) for lg in legs], axis=-1)
    return _PoseMargins(radicand=rad, e_lever=rows("e"), det_Jb=det3(rows("rxe")))


def _check_inputs(params, names_values, load, min_b_margin):
    """Host-side validation of concrete inputs; returns broadcast float64 arrays."""
    arrays = []
    for name, x in names_values:
        x = jnp.asarray(x, dtype=jnp.float64)
        if x.ndim == 0 or x.shape[-1] != 3:
            raise ValueError(f"{name}: expected shape (..., 3), got {x.shape}")
        arrays.append(x)
    load = jnp.asarray(load, dtype=jnp.float64)
    lead = jnp.broadcast_shapes(*(a.shape[:-1] for a in arrays))
    try:
        lead = jnp.broadcast_shapes(lead, load.shape)
    except ValueError:
        raise ValueError(
            f"load: shape {load.shape} does not broadcast with the states' leading shape {lead}"
        ) from None
    arrays = [jnp.broadcast_to(a, lead + (3,)) for a in arrays]
    load = jnp.broadcast_to(load, lead)
    if not is_concrete(*arrays, load):
        return arrays, load, None
    for (name, _), a in zip(names_values, arrays, strict=True):
        a = np.asarray(a)
        bad = ~np.isfinite(a)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"{name}: non-finite value {a[idx]} at index {idx}")
    ln = np.asarray(load)
    if (~np.isfinite(ln)).any():
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(ln))[0])
        raise ValueError(f"load: non-finite value {ln[idx]} at index {idx}")
    if (ln < 0).any():
        idx = tuple(int(i) for i in np.argwhere(ln < 0)[0])
        raise ValueError(
            f"load: negative axial load {ln[idx]} N at index {idx}; the hydraulic cylinder "
            "only pushes (F_e >= 0)"
        )
    rep = workspace_report(params, _pose_margins(params, arrays[0]), 0.0, min_b_margin)
    if not rep.ok:
        raise WorkspaceError(rep.message)
    return arrays, load, rep


def inverse_dynamics(params: Params, q, qd, qdd, load, min_b_margin: float = 1e-3):
    """Motor torques of the 2(3PUS+S) manipulator and their four-part split, checked.

    Args:
        params: manipulator parameters (geometry, inertia, friction).
        q, qd, qdd: (..., 3) gait angles FE, AA, IER [rad], rates [rad/s], accelerations
            [rad/s^2].
        load: (...,) axial load F_e [N], >= 0 (broadcast against the states).
        min_b_margin: reject concrete poses with |det J_b| / (e^2 l) below this (J^-T blows
            up at the J_b singularity).

    Returns:
        :class:`DynamicsResult`: ``tau`` and parts (..., 3) [N m], motor side.

    Raises:
        ValueError: wrong shapes, non-finite values, negative load.
        WorkspaceError: a sample outside the workspace or too close to a singularity.
        (Under jit/vmap tracing the checks are skipped: use :func:`inverse_dynamics_core`.)
    """
    (q, qd, qdd), load, rep = _check_inputs(
        params, [("q", q), ("qd", qd), ("qdd", qdd)], load, min_b_margin)
    if rep is None:
        return inverse_dynamics_core(params, q, qd, qdd, load)
    return _id_jit(params, q, qd, qdd, load)


def forward_dynamics(params: Params, q, qd, tau, load, min_b_margin: float = 1e-3):
    """Gait accelerations qdd (..., 3) [rad/s^2] produced by motor torques tau (..., 3) [N m].

    Solves A(q) qdd = tau - b(q, qd, load) with explicit 3x3 solves (docs/model.md);
    inputs are checked as in :func:`inverse_dynamics`.
    """
    (q, qd, tau), load, rep = _check_inputs(
        params, [("q", q), ("qd", qd), ("tau", tau)], load, min_b_margin)
    if rep is None:
        return forward_dynamics_core(params, q, qd, tau, load)
    return _fd_jit(params, q, qd, tau, load)
