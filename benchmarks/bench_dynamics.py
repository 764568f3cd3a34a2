"""Inverse-dynamics throughput: a vectorised numpy baseline against the jitted library.

In one process, for N = 1e3 ... 1e6 samples of the ISO 14242-1 cycle (every friction law
active): samples/s of a full numpy implementation of the same model (written here, checked
to agree with the library to 1e-10 relative before any timing), samples/s of
``jax.jit(ident.model.dynamics.torque)`` and of
``jax.jit(ident.model.dynamics.inverse_dynamics_core)``
(all parts), their ratio to numpy, and the JIT compile time. float64 throughout. The
machine is shared: each figure is the best of several repeats, and the load average is
printed. Run:

    python benchmarks/bench_dynamics.py [--sizes 1000 10000 100000 1000000] [--seconds 1]

Targets (2 cores): >= 5e6 samples/s at N = 1e5, >= 20x numpy, compile < 2 s. XLA uses both
cores; numpy runs one thread (its elementwise kernels are single-threaded).

What the library's hot path does, and why (XLA:CPU, jax 0.10, float64; found by reading
``jax.jit(f).lower(...).compile().as_text()`` and the LLVM IR of ``--xla_dump_to``):

- Component form (every scalar an (N,) array, ``ident.core.linalg3.tcross``/``tdot``) instead of
  (..., 3, 3) intermediates: the old array form compiled to ~60 loop fusions, ~4e5 samples/s.
- XLA:CPU has no multi-output fusion and duplicates every "cheap" producer into each
  consumer loop; it counts float64 sin/cos as cheap although they cost ~5 ns CPU each, so
  the rotation was recomputed in dozens of loops. ``ident.core.linalg3.sincos`` (fdlibm
  kernels, vectorisable: 1.8 ns CPU per pair against 10 ns for jnp.sin + jnp.cos) replaces
  them, and ``ident.core.linalg3.fuse_outputs`` (the identity as one variadic reduce) makes XLA
  compute several values in one loop and write each once: the torque is 4 loops (sin/cos;
  sqrt and 1/e_z per leg; the dynamics; the (N, 3) output).
- An expensive op (divide, sqrt, tanh, exp) read by several consumers splits the loop
  (``Fusion rejected: producer is too expensive to duplicate``): each is given a single
  consumer (an inverse norm is multiplied by its coefficient first). The friction laws use
  precomputed reciprocal widths (a float64 divide costs ~5 multiply-adds): -12 % CPU time.
- A stacked (..., 3) output built inside the loop (a concatenate) is emitted with a
  branch per element and recomputes the whole loop per component (~100x slower).
- LLVM vectorises the dynamics loop (<4 x double>) with up to 5 outputs; with 6 or more
  it stays scalar (runtime alias checks), so ``inverse_dynamics_core`` (30 outputs) is
  ~6x slower per sample than ``torque`` (3 outputs); splitting it into loops of <= 5
  outputs recomputes the shared kinematics and gains nothing.
- Reverse mode: parameters enter as ``ident.core.linalg3.broadcast_constants`` (free forward;
  the transpose materialises all per-sample cotangents in one loop), else the backward pass
  is recomputed inside every parameter's batch sum (5x larger program).
- Chunking the batch with ``lax.map`` for cache locality was 3x slower (the loop body
  fuses worse); no documented XLA flag helped (``xla_cpu_use_fusion_emitters=false``,
  fast-math ones change results); ``optimization_barrier`` is expanded before fusion on CPU.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import ident
from ident.model.dynamics import inverse_dynamics_core, torque

# --- numpy baseline: the model of ident.dynamics in (N, 3) / (N, 3, 3) arrays -------------


def _cross(u, v):
    return np.stack([u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
                     u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
                     u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]], axis=-1)


def _rot(axis, c, s):
    o, z = np.ones_like(c), np.zeros_like(c)
    rows = {"z": [[c, -s, z], [s, c, z], [z, z, o]], "y": [[c, z, s], [z, o, z], [-s, z, c]],
            "x": [[o, z, z], [z, c, -s], [z, s, c]]}[axis]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def _unit(w, width):
    return w / np.sqrt(np.sum(w * w, -1, keepdims=True) + width**2)


def numpy_torque(p: dict, conv, q, qd, qdd, load):
    """Motor torques (N, 3) [N m] by the virtual-power model of ``MODEL.md`` in numpy.

    ``p``: :meth:`ident.Params.to_dict` (SI); ``conv``: the static conventions.
    """
    sg = np.asarray(conv.gait_signs)
    eul, eud, eudd = q * sg, qd * sg, qdd * sg
    a, b, g = eul[:, 0], eul[:, 1], eul[:, 2]
    off = np.deg2rad(conv.home_offset_deg)
    Roff = np.array([[np.cos(off), -np.sin(off), 0.0], [np.sin(off), np.cos(off), 0.0],
                     [0.0, 0.0, 1.0]])
    cb, sb, cg, sgm = np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    R = Roff @ _rot("z", cg, sgm) @ _rot("y", cb, sb) @ _rot("x", np.cos(a), np.sin(a))
    # omega = Roff (colx ad + coly bd + z gd) and its derivative (ZYX Euler rates)
    colx = np.stack([cb * cg, cb * sgm, -sb], -1)
    coly = np.stack([-sgm, cg, np.zeros_like(b)], -1)
    zhat = np.array([0.0, 0.0, 1.0])
    ad, bd, gd = eud[:, :1], eud[:, 1:2], eud[:, 2:]
    w0 = colx * ad + coly * bd + zhat * gd
    dcolx = np.stack([-sb * cg * bd[:, 0] - cb * sgm * gd[:, 0],
                      -sb * sgm * bd[:, 0] + cb * cg * gd[:, 0], -cb * bd[:, 0]], -1)
    dcoly = np.stack([-cg * gd[:, 0], -sgm * gd[:, 0], np.zeros_like(b)], -1)
    wd0 = colx * eudd[:, :1] + coly * eudd[:, 1:2] + zhat * eudd[:, 2:] + dcolx * ad + dcoly * bd
    w, wd = w0 @ Roff.T, wd0 @ Roff.T
    # legs, eq. 2-6: rows i = leg
    phi = np.deg2rad(np.asarray(conv.joint_angles_deg))
    unit = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], -1)
    c, ra = p["base_radius"] * unit, p["platform_radius"] * unit
    ell = float(p["lever_length"])
    r = np.einsum("nij,kj->nki", R, ra)
    dx, dy = r[..., 0] - c[:, 0], r[..., 1] - c[:, 1]
    s = np.sqrt(np.maximum(ell**2 - dx**2 - dy**2, 1e-300))
    e = np.stack([dx, dy, s], -1) / ell
    J = _cross(r, e) / e[..., 2:]
    W, WD = w[:, None, :], wd[:, None, :]
    Ld = np.sum(J * W, -1)
    v_a = _cross(W, r)
    e_dot = (v_a - Ld[..., None] * zhat) / ell
    acc = _cross(WD, r) + _cross(W, v_a)
    Ldd = (np.sum(e * acc, -1) + ell * np.sum(e_dot * e_dot, -1)) / e[..., 2]
    e_ddot = (acc - Ldd[..., None] * zhat) / ell
    w_l, w_ld = _cross(e, e_dot), _cross(e, e_ddot)
    a_l = Ldd[..., None] * zhat + 0.5 * ell * e_ddot
    # omega-space generalised forces
    Ip = p["platform_inertia"]

    def iw(v):
        return np.einsum("nij,nj->ni", R, Ip * np.einsum("nji,nj->ni", R, v))

    Q = 2.0 * (iw(wd) + _cross(w, iw(w)))
    gz = p["gravity"] * zhat

    def moment(M):  # Q with M . omega_lever = Q . omega
        Mxe = _cross(M, e)
        return (_cross(r, Mxe) - Mxe[..., 2:] * J) / ell

    F = p["lever_mass"] * (a_l + gz)
    it = 0.5 * (p["lever_inertia"][0] + p["lever_inertia"][1])
    Q = Q + 2.0 * np.sum(0.5 * F[..., 2:] * J + 0.5 * _cross(r, F) + moment(it * w_ld), 1)
    load = np.asarray(load)
    mag = (p["hip_radius"] * p["hip_mu"] * np.abs(load)
           + p["thrust_radius"] * p["thrust_mu"] * np.abs(load + p["platform_mass"] * p["gravity"]))
    Q = Q + 2.0 * _unit(w, p["omega_width"]) * mag[:, None]
    w_a = w_l - W
    T_a = p["spherical_coulomb"] * _unit(w_a, p["omega_width"]) + p["spherical_viscous"] * w_a
    T_b = p["universal_coulomb"] * _unit(w_l, p["omega_width"]) + p["universal_viscous"] * w_l
    Q = Q + 2.0 * np.sum(moment(T_a + T_b) - T_a, 1)
    # screws: (p / 2 pi) J^-T Q plus the per-screw terms
    p2pi = p["screw_lead"] / (2 * np.pi)
    tau = p2pi * np.linalg.solve(np.swapaxes(J, -1, -2), Q[..., None])[..., 0]
    thd = Ld / p2pi
    tau += p2pi * 2.0 * p["slider_mass"] * (Ldd + p["gravity"]) + p["screw_inertia"] * Ldd / p2pi
    tau += p2pi * (p["slider_coulomb"] * np.tanh(Ld / p["slider_width"])
                   + p["slider_viscous"] * Ld)
    tau += (p["screw_coulomb"] + p["screw_stribeck"]
            * np.exp(-((thd / p["screw_stribeck_velocity"]) ** 2))) * np.tanh(
        thd / p["screw_width"]) + p["screw_viscous"] * thd
    return tau


# --- timing ------------------------------------------------------------------------------


def _best(fn, args, seconds, min_repeats=3):
    """Best wall time and best process CPU time [s] of fn(*args) (>= min_repeats calls,
    ~``seconds`` in all). The CPU time (all threads) is less sensitive to other processes
    competing for the cores than the wall time."""
    walls, cpus = [], []
    t_end = time.perf_counter() + seconds
    while len(walls) < min_repeats or time.perf_counter() < t_end:
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn(*args))
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        if len(walls) >= 50:
            break
    return min(walls), min(cpus)


def bench_params():
    """Paper parameters with every friction law active (nonzero Stribeck too)."""
    return ident.default_params().replace(
        spherical_coulomb=0.01, spherical_viscous=1e-3, universal_coulomb=0.02,
        universal_viscous=2e-3, slider_coulomb=[5.0, 6.0, 7.0], slider_viscous=[10.0, 20.0, 30.0],
        screw_coulomb=[0.10, 0.12, 0.08], screw_viscous=[1e-3, 2e-3, 1.5e-3],
        screw_stribeck=[0.05, 0.04, 0.06],
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000, 1000000])
    ap.add_argument("--seconds", type=float, default=1.0, help="timing budget per entry [s]")
    args = ap.parse_args(argv)

    params = bench_params()
    pd, conv = params.to_dict(), params.conv
    iso = ident.iso14242_walking()
    print(f"jax {jax.__version__} on {jax.devices()[0].device_kind}, {os.cpu_count()} CPUs, "
          f"{platform.processor() or platform.machine()}; XLA_FLAGS="
          f"{os.environ.get('XLA_FLAGS', '')!r}; load average {os.getloadavg()[0]:.1f}")

    # correctness first: numpy baseline == library, 1e-10 of the torque scale
    t = iso.sample(2000, cycles=2.0)
    q, qd, qdd, load = (np.asarray(x) for x in iso(t))
    ref = np.asarray(jax.jit(torque)(params, q, qd, qdd, load))
    got = numpy_torque(pd, conv, q, qd, qdd, load)
    err = float(np.abs(got - ref).max() / np.abs(ref).max())
    print(f"numpy baseline vs library: max |diff| / max |tau| = {err:.1e} (must be < 1e-10)")
    if not err < 1e-10:
        raise SystemExit("numpy baseline disagrees with ident.model.dynamics.torque")

    print("samples/s from the best wall time; 'cpu ns' = process CPU time (both threads) per "
          "sample; 'x np' = wall-time ratio to numpy")
    print(f"{'N':>9} {'numpy':>10} {'torque':>10} {'x np':>6} {'cpu ns':>7} {'compile':>8} "
          f"{'core':>10} {'x np':>6} {'cpu ns':>7} {'compile':>8}")
    for n in args.sizes:
        t = iso.sample(n, cycles=max(1.0, n / 1000))
        q, qd, qdd, load = (np.asarray(x) for x in iso(t))
        jq, jqd, jqdd, jload = (jnp.asarray(x) for x in (q, qd, qdd, load))
        t_np, _ = _best(numpy_torque, (pd, conv, q, qd, qdd, load), args.seconds)
        cells = [f"{n:>9d}", f"{n / t_np:>10.3e}"]
        for fn in (torque, inverse_dynamics_core):
            t0 = time.perf_counter()
            compiled = jax.jit(fn).lower(params, jq, jqd, jqdd, jload).compile()
            t_compile = time.perf_counter() - t0
            jax.block_until_ready(compiled(params, jq, jqd, jqdd, jload))  # warm
            t_jax, c_jax = _best(compiled, (params, jq, jqd, jqdd, jload), args.seconds)
            cells += [f"{n / t_jax:>10.3e}", f"{t_np / t_jax:>6.1f}", f"{c_jax / n * 1e9:>7.1f}",
                      f"{t_compile:>7.2f}s"]
        print(" ".join(cells), flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.1f} (2 cores shared: compare ratios, "
          "rerun when noisy)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
