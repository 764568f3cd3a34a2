"""PD gain design with python-control on the linearised rig (host side, outside jit).

Decoupled per-screw pole placement on the reflected inertia, verified on the sampled loop
(ZOH, delay, rate filter) and on the coupled loop over a profile; ``docs/controllers.md``
gives the plant, the design and its checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ctrl.control.estimators import AlphaBetaGains, alpha_beta_gains, alpha_beta_matrices
from ident.core.aot import exported_jit
from ident.core.linalg3 import inv3, matmul
from ident.model.dynamics import torque_matrix
from ident.model.params import Params
from ident.model.profiles import Profile
from ident.model.transmission import screw_jacobian

if TYPE_CHECKING:  # python-control is imported where it is used (seconds to import)
    import control


class JointGains(NamedTuple):
    """Screw-space PD gains: ``kp`` (3,) [N m/rad], ``kd`` (3,) [N m s/rad]."""

    kp: jax.Array
    kd: jax.Array


class WorkspaceGains(NamedTuple):
    """Gait-space PD gains: ``kp`` (3, 3) [N m/rad], ``kd`` (3, 3) [N m s/rad]."""

    kp: jax.Array
    kd: jax.Array


class AccelGains(NamedTuple):
    """Computed-torque gains per gait axis: ``kp`` (3,) [1/s^2], ``kd`` (3,) [1/s]."""

    kp: jax.Array
    kd: jax.Array


__all__ = [
    "GainDesign",
    "design_gains",
    "reflected_inertia",
    "target_poles",
    "continuous_loop",
    "discrete_loop",
    "discrete_mimo_poles",
]


@dataclass(frozen=True)
class GainDesign:
    """A PD design and its verification (numpy arrays; per-screw arrays are (3,)).

    Attributes:
        kp: (3,) [N m/rad] proportional gain per screw.
        kd: (3,) [N m s/rad] derivative gain per screw.
        bandwidth_hz: [Hz] design natural frequency f_n of the closed loop.
        damping: [1] design damping ratio.
        dt: [s] control period.
        delay_samples: computation/actuation delay d [samples].
        estimator: alpha-beta gains of the rate estimator.
        estimator_bandwidth_hz, estimator_damping: its design [Hz], [1].
        q0: (3,) [rad] design pose (FE, AA, IER).
        inertia: (3, 3) [kg m^2] reflected inertia M_theta at q0.
        target_poles: (2,) complex [rad/s] stated continuous closed-loop poles.
        poles_continuous: (3, 2) complex [rad/s] poles of the designed continuous loops.
        poles_discrete: (3, n) complex [1] poles of the sampled loops (z-plane).
        equivalent_hz, equivalent_damping: (3,) natural frequency [Hz] and damping [1] of the
            dominant sampled pole pair mapped by s = ln(z) / dt.
        gain_margin_db: (3,) [dB]; phase_margin_deg: (3,) [deg];
        gain_crossover_hz, phase_crossover_hz: (3,) [Hz].
        mimo_poles: (6,) complex [rad/s] coupled continuous loop at q0.
        mimo_radius_max: [1] largest |z| of the coupled sampled loop over the checked poses
            (q0 and the profile samples, if any); < 1 means stable.
        inertia_diag_range: (2, 3) [kg m^2] min and max of diag(M_theta) over those poses.
    """

    kp: np.ndarray
    kd: np.ndarray
    bandwidth_hz: float
    damping: float
    dt: float
    delay_samples: int
    estimator: AlphaBetaGains
    estimator_bandwidth_hz: float
    estimator_damping: float
    q0: np.ndarray
    inertia: np.ndarray
    target_poles: np.ndarray
    poles_continuous: np.ndarray
    poles_discrete: np.ndarray
    equivalent_hz: np.ndarray
    equivalent_damping: np.ndarray
    gain_margin_db: np.ndarray
    phase_margin_deg: np.ndarray
    gain_crossover_hz: np.ndarray
    phase_crossover_hz: np.ndarray
    mimo_poles: np.ndarray
    mimo_radius_max: float
    inertia_diag_range: np.ndarray

    @property
    def stable(self) -> bool:
        """All sampled loops (SISO and coupled) have every pole strictly inside |z| = 1."""
        return bool(np.all(np.abs(self.poles_discrete) < 1) and self.mimo_radius_max < 1)

    def joint_gains(self) -> JointGains:
        """Screw-space gains as JAX arrays."""
        return JointGains(kp=jnp.asarray(self.kp), kd=jnp.asarray(self.kd))

    def accel_gains(self) -> AccelGains:
        """Computed-torque gains per gait axis: K_p = w_n^2 [1/s^2], K_d = 2 zeta w_n [1/s]."""
        w = 2 * math.pi * self.bandwidth_hz
        return AccelGains(kp=jnp.full(3, w**2), kd=jnp.full(3, 2 * self.damping * w))

    def summary(self) -> str:
        """A plain-text report (gains, poles, margins) in SI units."""
        f = np.array2string
        lines = [
            f"PD gain design: f_n {self.bandwidth_hz:g} Hz, zeta {self.damping:g}, "
            f"dt {self.dt * 1e3:g} ms, delay {self.delay_samples} sample(s), rate filter "
            f"{self.estimator_bandwidth_hz:g} Hz / zeta {self.estimator_damping:g} "
            f"(alpha {self.estimator.alpha:.4f}, beta {self.estimator.beta:.4f})",
            f"pose q0 [deg] {f(np.rad2deg(self.q0), precision=2)}",
            f"reflected inertia diag [1e-6 kg m^2] {f(np.diag(self.inertia) * 1e6, precision=1)};"
            f" over checked poses {f(self.inertia_diag_range[0] * 1e6, precision=1)} .. "
            f"{f(self.inertia_diag_range[1] * 1e6, precision=1)}",
            f"Kp [N m/rad]   {f(self.kp, precision=4)}",
            f"Kd [N m s/rad] {f(self.kd, precision=5)}",
            f"target poles [rad/s] {f(self.target_poles, precision=3)}",
            f"sampled loop: equivalent f_n [Hz] {f(self.equivalent_hz, precision=2)}, zeta "
            f"{f(self.equivalent_damping, precision=3)}, max |z| "
            f"{np.abs(self.poles_discrete).max():.4f}",
            f"gain margin [dB] {f(self.gain_margin_db, precision=2)} at "
            f"{f(self.phase_crossover_hz, precision=1)} Hz",
            f"phase margin [deg] {f(self.phase_margin_deg, precision=1)} at "
            f"{f(self.gain_crossover_hz, precision=1)} Hz",
            f"coupled continuous loop at q0: f_n [Hz] "
            f"{f(np.sort(np.abs(self.mimo_poles))[::2] / (2 * np.pi), precision=2)}; coupled "
            f"sampled loop max |z| {self.mimo_radius_max:.4f} over checked poses",
            "stable" if self.stable else "UNSTABLE",
        ]
        return "\n".join(lines)


@exported_jit
def _reflected_inertia(params, q):
    return matmul(torque_matrix(params, q), inv3(screw_jacobian(params, q)))


def reflected_inertia(params: Params, q) -> np.ndarray:
    """M_theta = A J_theta^-1 (..., 3, 3) [kg m^2] at gait angles q (..., 3) [rad] (numpy).

    Evaluated pose by pose with one compiled single-pose program (host loop), so batches of
    any size share it.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (3,):
        raise ValueError(f"reflected_inertia: q must have shape (..., 3), got {q.shape}")
    flat = q.reshape(-1, 3)
    out = np.stack([np.asarray(_reflected_inertia(params, jnp.asarray(x))) for x in flat])
    return out.reshape(q.shape + (3,))


def warm_design(params: Params, prefetch: bool = False) -> bool:
    """Compile the single-pose program of :func:`reflected_inertia` (the compile of
    :func:`design_gains`' first call: 2.5 s beside the comparison's compiles in a cold
    ``hipsim pipeline``) for ``params``' structure, without running it; for a warm-up
    thread (``ident.core.aot``'s ``warm``; ``prefetch``: also load it where an earlier
    process compiled it). Returns whether it compiled (or loaded) here."""
    w = _reflected_inertia.prefetch if prefetch else _reflected_inertia.warm
    return w(params, jnp.asarray(np.zeros(3)))


def target_poles(bandwidth_hz: float, damping: float) -> np.ndarray:
    """The stated continuous poles -zeta w_n +- j w_n sqrt(1 - zeta^2) (2,) [rad/s]."""
    w = 2 * math.pi * bandwidth_hz
    wd = w * math.sqrt(1 - damping**2)
    return np.array([-damping * w + 1j * wd, -damping * w - 1j * wd])


def continuous_loop(m: float, kp: float, kd: float) -> control.TransferFunction:
    """Continuous loop C(s) P(s) = (K_d s + K_p) / (m s^2)."""
    import control  # python-control (it loads scipy.signal) takes seconds: imported on use
    return control.tf([kd, kp], [m, 0.0, 0.0])


def _rate_filter_tf(est: AlphaBetaGains) -> control.TransferFunction:
    import control
    F, G, C, D = alpha_beta_matrices(est)
    return control.tf(control.ss(F, G, C, D, est.dt))


def discrete_loop(m: float, kp: float, kd: float, est: AlphaBetaGains,
                  delay_samples: int) -> control.TransferFunction:
    """Sampled loop L(z) = (K_p + K_d H_v(z)) P_d(z) z^-d, P_d the ZOH model of 1/(m s^2)."""
    import control
    dt = est.dt
    plant = control.c2d(control.tf([1.0], [m, 0.0, 0.0]), dt, "zoh")
    delay = control.tf([1.0], [1.0] + [0.0] * delay_samples, dt)
    return (kp + kd * _rate_filter_tf(est)) * plant * delay


def discrete_mimo_poles(inertia, kp, kd, est: AlphaBetaGains, delay_samples: int) -> np.ndarray:
    """z-plane poles of the coupled sampled loop (numpy state space, no python-control).

    State z_k = (theta_k, theta-dot_k, filter state s_{k-1}, u_{k-1}, ..., u_{k-d}); per
    sample: s_k = F s_{k-1} + G theta_k, u_k = -K_p theta_k - K_d v_k, and the plant
    M_theta theta-ddot = u_{k-d} integrated exactly over the sample (ZOH).

    Args:
        inertia: (3, 3) [kg m^2] M_theta.
        kp, kd: (3,) gains; est: rate filter; delay_samples: d >= 0.

    Returns:
        (12 + 3 d,) complex eigenvalues of the closed-loop transition matrix.
    """
    dt = est.dt
    minv = np.linalg.inv(np.asarray(inertia, float))
    F, G, _, _ = alpha_beta_matrices(est)
    kp, kd = np.asarray(kp, float), np.asarray(kd, float)
    d = int(delay_samples)
    n = 12 + 3 * d

    def step(z):
        th, thd, s = z[0:3], z[3:6], z[6:12].reshape(2, 3)
        buf = z[12:].reshape(d, 3)
        s_new = F @ s + G @ th[None, :]
        u = -kp * th - kd * s_new[1]
        u_app = buf[-1] if d > 0 else u
        acc = minv @ u_app
        th_new = th + dt * thd + 0.5 * dt**2 * acc
        thd_new = thd + dt * acc
        buf_new = np.concatenate([u[None, :], buf[:-1]]) if d > 0 else buf
        return np.concatenate([th_new, thd_new, s_new.reshape(-1), buf_new.reshape(-1)])

    A = np.stack([step(e) for e in np.eye(n)], axis=1)
    return np.linalg.eigvals(A)


def _check_design_args(bandwidth_hz, damping, dt, delay_samples):
    if not bandwidth_hz > 0:
        raise ValueError(f"design_gains: bandwidth_hz must be > 0, got {bandwidth_hz}")
    if not 0 < damping < 1:
        raise ValueError(f"design_gains: damping must lie in (0, 1), got {damping}")
    if not dt > 0:
        raise ValueError(f"design_gains: dt must be > 0 s, got {dt}")
    if bandwidth_hz >= 0.5 / dt:
        raise ValueError(
            f"design_gains: bandwidth_hz {bandwidth_hz} is not below the Nyquist rate {0.5 / dt}")
    if int(delay_samples) != delay_samples or delay_samples < 0:
        raise ValueError(f"design_gains: delay_samples must be an integer >= 0, got "
                         f"{delay_samples}")


def design_gains(params: Params, q0=None, bandwidth_hz: float = 20.0, damping: float = 0.7,
                 dt: float = 1e-3, delay_samples: int = 1, estimator_bandwidth_hz: float = 200.0,
                 estimator_damping: float = 0.7, profile: Profile | None = None,
                 n_profile: int = 50) -> GainDesign:
    """Design the screw PD gains and verify them on the sampled, delayed loop.

    Args:
        params: nominal parameters (inertia for the reflected inertia).
        q0: (3,) [rad] design pose; the home pose (zeros) if None.
        bandwidth_hz: closed-loop natural frequency f_n [Hz].
        damping: closed-loop damping ratio zeta, in (0, 1).
        dt: control period [s] (1 kHz: 1e-3).
        delay_samples: computation/actuation delay d [samples] in the sampled loop.
        estimator_bandwidth_hz, estimator_damping: the alpha-beta rate filter.
        profile: if given, the coupled sampled loop is also checked at ``n_profile`` poses
            over one cycle of it.
        n_profile: number of profile poses checked.

    Returns:
        :class:`GainDesign`.

    Raises:
        ValueError: arguments out of range.
    """
    import control

    _check_design_args(bandwidth_hz, damping, dt, delay_samples)
    delay_samples = int(delay_samples)
    q0 = np.zeros(3) if q0 is None else np.asarray(q0, dtype=float)
    if q0.shape != (3,):
        raise ValueError(f"design_gains: q0 must have shape (3,), got {q0.shape}")
    est = alpha_beta_gains(estimator_bandwidth_hz, estimator_damping, dt)
    poses = [q0[None, :]]
    if profile is not None:
        poses.append(np.asarray(profile.angles(profile.sample(n_profile))[0]))
    inertias = reflected_inertia(params, np.concatenate(poses))  # one batched call
    inertia = inertias[0]
    target = target_poles(bandwidth_hz, damping)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    kp, kd = np.zeros(3), np.zeros(3)
    pc, pd_list, eq_hz, eq_z = [], [], [], []
    gm, pm, wgc, wpc = (np.zeros(3) for _ in range(4))
    for i in range(3):
        m = float(inertia[i, i])
        K = np.asarray(control.place(A, np.array([[0.0], [1.0 / m]]), target))
        kp[i], kd[i] = K[0, 0], K[0, 1]
        pc.append(np.sort_complex(control.feedback(continuous_loop(m, kp[i], kd[i]), 1).poles()))
        loop = discrete_loop(m, kp[i], kd[i], est, delay_samples)
        zp = control.feedback(loop, 1).poles()
        pd_list.append(zp)
        s = np.log(zp.astype(complex)) / dt
        dom = s[np.argmin(np.abs(s - target[0]))]
        eq_hz.append(abs(dom) / (2 * np.pi))
        eq_z.append(-dom.real / abs(dom))
        g, p, _, w_pc, w_gc, _ = control.stability_margins(loop, method="poly")
        gm[i], pm[i], wpc[i], wgc[i] = 20 * np.log10(g), p, w_pc / (2 * np.pi), w_gc / (2 * np.pi)
    n_d = max(len(p) for p in pd_list)
    poles_d = np.full((3, n_d), np.nan + 0j)
    for i, p in enumerate(pd_list):
        poles_d[i, : len(p)] = p
    mimo_a = np.block([[np.zeros((3, 3)), np.eye(3)],
                       [-np.linalg.solve(inertia, np.diag(kp)), -np.linalg.solve(inertia,
                                                                                 np.diag(kd))]])
    radius = max(np.abs(discrete_mimo_poles(mi, kp, kd, est, delay_samples)).max()
                 for mi in inertias)
    diag = np.diagonal(inertias, axis1=-2, axis2=-1)
    return GainDesign(
        kp=kp, kd=kd, bandwidth_hz=float(bandwidth_hz), damping=float(damping), dt=float(dt),
        delay_samples=delay_samples, estimator=est,
        estimator_bandwidth_hz=float(estimator_bandwidth_hz),
        estimator_damping=float(estimator_damping), q0=q0, inertia=inertia, target_poles=target,
        poles_continuous=np.stack(pc), poles_discrete=poles_d, equivalent_hz=np.asarray(eq_hz),
        equivalent_damping=np.asarray(eq_z), gain_margin_db=gm, phase_margin_deg=pm,
        gain_crossover_hz=wgc, phase_crossover_hz=wpc, mimo_poles=np.linalg.eigvals(mimo_a),
        mimo_radius_max=float(radius), inertia_diag_range=np.stack([diag.min(0), diag.max(0)]),
    )
