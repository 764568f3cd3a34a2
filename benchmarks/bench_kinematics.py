"""Benchmark: inverse kinematics (L, Ld, Ldd, J) in vectorised numpy vs the jitted library.

Both run in this process on the same ISO 14242-1 samples (N = 1e3 .. 1e6, gait angles at N
random times of the cycle). The numpy baseline below is written from the equations (paper
eqs. 2-5, ``docs/conventions.md``), independently of ``ident.model.leg_kinematics``; it is checked
against the library (max abs difference < 1e-12 in SI units) before timing. JAX compile time
is excluded from the throughput and reported separately (for the full ``KinematicsResult``);
every JAX timing ends with ``block_until_ready``. A second JAX column jits a wrapper that
returns only (L, Ld, Ldd, J), so XLA drops the lever motion and margins the baseline does not
compute. Each number is the best of ``--repeat`` runs.

Run: ``python benchmarks/bench_kinematics.py [--sizes 1e3 1e4 1e5 1e6] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import ident
from ident.model.params import Params


def numpy_kinematics(params: Params, q, qd, qdd):
    """Vectorised numpy inverse kinematics.

    Args:
        params: manipulator parameters (concrete).
        q, qd, qdd: (N, 3) gait angles [rad], rates [rad/s], accelerations [rad/s^2].

    Returns:
        (L (N, 2, 3) [m], Ld (N, 3) [m/s], Ldd (N, 3) [m/s^2], J (N, 3, 3) [m]).
    """
    conv = params.conv
    s = np.asarray(conv.gait_signs)
    eul, eud, eudd = q * s, qd * s, qdd * s
    a, b, g = eul[:, 0], eul[:, 1], eul[:, 2]
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    off = np.deg2rad(conv.home_offset_deg)
    Rz0 = np.array([[np.cos(off), -np.sin(off), 0], [np.sin(off), np.cos(off), 0], [0, 0, 1]])
    n = q.shape[0]
    R = np.empty((n, 3, 3))  # Rz(g) Ry(b) Rx(a), then the home offset
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sb, cb * sa, cb * ca
    R = Rz0 @ R
    # ZYX Euler rates -> world angular velocity: omega = a' x'' + b' y' + g' z
    col_x = np.stack([cb * cg, cb * sg, -sb], -1)
    col_y = np.stack([-sg, cg, np.zeros(n)], -1)
    col_z = np.broadcast_to([0.0, 0.0, 1.0], (n, 3))
    omega = col_x * eud[:, :1] + col_y * eud[:, 1:2] + col_z * eud[:, 2:]
    bd, gd = eud[:, 1], eud[:, 2]
    dcol_x = np.stack([-sb * cg * bd - cb * sg * gd, -sb * sg * bd + cb * cg * gd, -cb * bd], -1)
    dcol_y = np.stack([-cg * gd, -sg * gd, np.zeros(n)], -1)
    omega_dot = (col_x * eudd[:, :1] + col_y * eudd[:, 1:2] + col_z * eudd[:, 2:]
                 + dcol_x * eud[:, :1] + dcol_y * eud[:, 1:2])
    omega, omega_dot = omega @ Rz0.T, omega_dot @ Rz0.T

    phi = np.deg2rad(np.asarray(conv.joint_angles_deg))
    unit = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], -1)
    c = float(params.base_radius) * unit
    ra = float(params.platform_radius) * unit
    lev = float(params.lever_length)
    h = np.asarray(params.heights)
    r = np.einsum("nij,kj->nki", R, ra)  # (N, leg, xyz)
    d = r - c
    root = np.sqrt(lev**2 - d[..., 0] ** 2 - d[..., 1] ** 2)
    L = h[None, :, None] + r[:, None, :, 2] - root[:, None, :]
    e = np.concatenate([d[..., :2], root[..., None]], -1) / lev  # unit lever, slider -> joint
    J = np.cross(r, e) / e[..., 2:]  # Ld = J omega
    w, wd = omega[:, None, :], omega_dot[:, None, :]
    Ld = np.einsum("nkj,nj->nk", J, omega)
    v_a = np.cross(w, r)
    e_dot = (v_a - Ld[..., None] * np.array([0.0, 0.0, 1.0])) / lev
    acc_a = np.cross(wd, r) + np.cross(w, v_a)
    Ldd = (np.sum(e * acc_a, -1) + lev * np.sum(e_dot**2, -1)) / e[..., 2]
    return L, Ld, Ldd, J


def _best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e3, 1e4, 1e5, 1e6])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    params = ident.default_params()
    iso = ident.iso14242_walking()
    kin = jax.jit(ident.kinematics)

    @jax.jit
    def kin4(params, q, qd, qdd):  # only the four outputs compared: XLA drops the rest
        k = ident.kinematics(params, q, qd, qdd)
        return k.L, k.Ld, k.Ldd, k.J

    angles = jax.jit(iso.angles)
    rng = np.random.default_rng(args.seed)

    print(f"jax {jax.__version__}, backend {jax.default_backend()}, "
          f"device {jax.devices()[0].device_kind}, numpy {np.__version__}")
    print(f"{'N':>9} {'numpy [samples/s]':>18} {'jax [samples/s]':>16} {'jax/numpy':>10} "
          f"{'jax compile [s]':>16} {'jax L,Ld,Ldd,J only':>20} {'max |diff|':>11}")
    for size in args.sizes:
        n = int(size)
        t = rng.uniform(0.0, iso.period, n)
        q, qd, qdd = (np.asarray(x) for x in angles(t))

        t0 = time.perf_counter()
        compiled = kin.lower(params, q, qd, qdd).compile()
        t_compile = time.perf_counter() - t0

        def run_jax(compiled=compiled, q=q, qd=qd, qdd=qdd):
            k = compiled(params, q, qd, qdd)
            return jax.block_until_ready((k.L, k.Ld, k.Ldd, k.J))

        compiled4 = kin4.lower(params, q, qd, qdd).compile()

        def run_jax4(compiled4=compiled4, q=q, qd=qd, qdd=qdd):
            return jax.block_until_ready(compiled4(params, q, qd, qdd))

        out = run_jax()  # (L, Ld, Ldd, J)
        ref = numpy_kinematics(params, q, qd, qdd)
        diff = max(float(np.max(np.abs(np.asarray(a) - b)))
                   for a, b in zip(out + run_jax4(), ref + ref, strict=True))
        # SI values are <= ~5 (m/s^2); both are float64 evaluations of the same formulas
        assert diff < 1e-12, f"numpy baseline disagrees with ident.kinematics: {diff:.3e}"
        del out, ref

        t_np = _best(lambda q=q, qd=qd, qdd=qdd: numpy_kinematics(params, q, qd, qdd),
                     args.repeat)
        t_jx = _best(run_jax, args.repeat)
        t_j4 = _best(run_jax4, args.repeat)
        print(f"{n:>9d} {n / t_np:>18.3e} {n / t_jx:>16.3e} {t_np / t_jx:>10.2f} "
              f"{t_compile:>16.2f} {n / t_j4:>20.3e} {diff:>11.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
