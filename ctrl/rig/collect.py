"""The data-collection controller: a joint-space PD on the screw angles.

Tracks the screw angles of the reference's inverse kinematics with a filtered encoder rate;
:func:`collect_gains` sets the gains from the mean reflected inertia (``docs/true-rig.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ctrl.rig.types import Controller, Measurement, Reference
from ident.core.aot import exported_jit
from ident.core.linalg3 import inv3, matmul
from ident.model.dynamics import mass_matrix
from ident.model.leg_kinematics import jacobian_q
from ident.model.params import FIELD_DOCS, Params
from ident.model.profiles import Profile
from ident.model.transmission import lead_per_radian, screw_state

__all__ = ["CollectState", "collect_pd", "collect_pd_step", "collect_gains", "collect_pd_info",
           "collect_pd_from_info", "collector_fields", "reflected_inertia"]


class CollectState(NamedTuple):
    """State of the data-collection PD.

    Attributes:
        theta_prev: (3,) [rad] encoder reading of the previous sample.
        vel: (3,) [rad/s] filtered screw-rate estimate.
    """

    theta_prev: jax.Array
    vel: jax.Array


def reflected_inertia(params: Params, q):
    """Diagonal of the mass matrix in screw coordinates (..., 3) [kg m^2] at poses q (..., 3).

    M_theta = J_theta^-T M(q) J_theta^-1 with J_theta = (2 pi / p) J G (includes the screw,
    slider, lever and platform inertia reflected to each motor).
    """
    M = mass_matrix(params, q)
    Jinv = inv3(jacobian_q(params, q)) * lead_per_radian(params)
    Mt = matmul(jnp.swapaxes(Jinv, -1, -2), matmul(M, Jinv))
    return jnp.diagonal(Mt, axis1=-2, axis2=-1)


_reflected_inertia_jit = exported_jit(reflected_inertia)


def collect_gains(params: Params, profile: Profile, bandwidth_hz: float = 20.0,
                  damping: float = 0.9, n_samples: int = 100):
    """PD gains per screw from the mean reflected inertia over one cycle (host function).

    Args:
        params: the nominal parameters the controller designer knows.
        profile: the motion profile.
        bandwidth_hz: [Hz] closed-loop bandwidth f_bw (> 0).
        damping: [1] damping ratio zeta (> 0).
        n_samples: poses sampled over one cycle.

    Returns:
        (kp (3,) [N m/rad], kd (3,) [N m s/rad]) as numpy arrays.
    """
    if not (bandwidth_hz > 0 and damping > 0):
        raise ValueError(f"collect_gains: bandwidth_hz and damping must be > 0, got "
                         f"{bandwidth_hz}, {damping}")
    q, _, _ = profile.angles(profile.sample(n_samples))
    inertia = np.asarray(_reflected_inertia_jit(params, q)).mean(axis=0)
    w = 2 * np.pi * bandwidth_hz
    return inertia * w**2, 2 * damping * inertia * w


def _freeze(params: Params) -> tuple:
    return tuple((k, tuple(np.asarray(getattr(params, k), dtype=np.float64).ravel().tolist()))
                 for k in FIELD_DOCS) + (params.conv,)


def _thaw(frozen: tuple) -> Params:
    *leaves, conv = frozen
    vals = {k: jnp.asarray(v, dtype=jnp.float64).reshape(FIELD_DOCS[k][1]) for k, v in leaves}
    return Params(**vals, conv=conv)


def collect_pd_step(kp, kd, alpha, dt, state: CollectState, theta, th_ref, thd_ref):
    """One sample of the data-collection PD: the command and the next state.

    tau = kp (th_ref - theta) + kd (thd_ref - v), with v the first-order filtered backward
    difference of the encoder, v_k = alpha v_(k-1) + (1 - alpha) (theta_k - theta_(k-1)) / dt.
    The controller of :func:`collect_pd` and the output-error models of ``ctrl.sysid`` (which
    replay a logged run of it) both call this.

    Args:
        kp, kd: (3,) [N m/rad], [N m s/rad] gains.
        alpha: () [1] velocity filter pole; dt: () [s] control period.
        state: :class:`CollectState` of the previous sample.
        theta: (3,) [rad] encoder reading now.
        th_ref, thd_ref: (3,) [rad], [rad/s] reference screw angles and rates now.

    Returns:
        (tau (3,) [N m], next :class:`CollectState`).
    """
    raw = (theta - state.theta_prev) / dt
    vel = alpha * state.vel + (1.0 - alpha) * raw
    tau = kp * (th_ref - theta) + kd * (thd_ref - vel)
    return tau, CollectState(theta_prev=theta, vel=vel)


@dataclass(frozen=True)
class _CollectPD:
    """Value-hashable implementation (see :func:`collect_pd`)."""

    kp: tuple
    kd: tuple
    alpha: float
    dt: float
    frozen_params: tuple

    def _reference(self, ref: Reference):
        th, thd = screw_state(_thaw(self.frozen_params), ref.q, ref.qd)
        return th, thd

    def init(self, ref0: Reference, meas0: Measurement) -> CollectState:
        _, thd = self._reference(ref0)
        return CollectState(theta_prev=jnp.asarray(meas0.theta), vel=thd)

    def update(self, state: CollectState, t, meas: Measurement, ref: Reference):
        th_ref, thd_ref = self._reference(ref)
        return collect_pd_step(jnp.asarray(self.kp), jnp.asarray(self.kd), self.alpha, self.dt,
                               state, meas.theta, th_ref, thd_ref)


@dataclass(frozen=True)
class _Init:
    """``Controller.init`` as a value-comparable callable (bound methods compare by id)."""

    pd: _CollectPD

    def __call__(self, ref0, meas0):
        return self.pd.init(ref0, meas0)


@dataclass(frozen=True)
class _Update:
    """``Controller.update`` as a value-comparable callable."""

    pd: _CollectPD

    def __call__(self, state, t, meas, ref):
        return self.pd.update(state, t, meas, ref)


def collect_pd(params: Params, kp, kd, velocity_cutoff_hz: float = 200.0,
               control_rate_hz: float = 1000.0) -> Controller:
    """The joint-space PD on the screw angles (docs/true-rig.md) as a Controller.

    Args:
        params: nominal parameters for the inverse kinematics of the reference.
        kp: (3,) [N m/rad] proportional gains per screw (>= 0).
        kd: (3,) [N m s/rad] derivative gains per screw (>= 0).
        velocity_cutoff_hz: [Hz] cutoff f_v of the velocity filter (> 0).
        control_rate_hz: [Hz] control rate (the filter's and difference's sample rate).

    Returns:
        :class:`ctrl.rig.types.Controller` named ``"collect-pd"``; the initial rate estimate is
        the reference's screw rate (the rig is already running the cycle).
    """
    kp = np.broadcast_to(np.asarray(kp, dtype=np.float64), (3,))
    kd = np.broadcast_to(np.asarray(kd, dtype=np.float64), (3,))
    if (kp < 0).any() or (kd < 0).any() or not np.isfinite(np.r_[kp, kd]).all():
        raise ValueError(f"collect_pd: gains must be finite and >= 0, got kp={kp}, kd={kd}")
    if not (velocity_cutoff_hz > 0 and control_rate_hz > 0):
        raise ValueError("collect_pd: velocity_cutoff_hz and control_rate_hz must be > 0")
    dt = 1.0 / float(control_rate_hz)
    alpha = float(np.exp(-2 * np.pi * velocity_cutoff_hz * dt))
    impl = _CollectPD(kp=tuple(kp.tolist()), kd=tuple(kd.tolist()), alpha=alpha, dt=dt,
                      frozen_params=_freeze(params))
    return Controller(init=_Init(impl), update=_Update(impl), name="collect-pd")


def collector_fields(info: dict, source: str = "collector"):
    """The gains and filter that :func:`collect_pd_info` wrote (a log's sidecar
    ``extra.collector``), checked: (kp (3,) [N m/rad], kd (3,) [N m s/rad], alpha [1],
    dt [s]) as float64, the same bits (JSON keeps every float exactly).

    Raises:
        ValueError: a missing or malformed field (named with ``source``).
    """
    keys = ("kp_Nm_per_rad", "kd_Nms_per_rad", "velocity_filter_alpha", "control_period_s")
    missing = [k for k in keys if k not in info]
    if missing:
        raise ValueError(f"{source}: missing field(s) {missing} (expected the collect_pd_info "
                         "of a collect_pd controller)")
    try:
        kp = np.asarray(info["kp_Nm_per_rad"], dtype=np.float64)
        kd = np.asarray(info["kd_Nms_per_rad"], dtype=np.float64)
        alpha, dt = float(info["velocity_filter_alpha"]), float(info["control_period_s"])
    except (TypeError, ValueError):
        raise ValueError(f"{source}: expected numbers in {list(keys)}, got "
                         f"{ {k: info[k] for k in keys} }") from None
    for key, g in (("kp_Nm_per_rad", kp), ("kd_Nms_per_rad", kd)):
        if g.shape != (3,) or not (np.isfinite(g).all() and (g >= 0).all()):
            raise ValueError(f"{source}: {key}: expected 3 finite gains >= 0, got {g.tolist()}")
    if not (0.0 <= alpha < 1.0 and dt > 0 and math.isfinite(dt)):
        raise ValueError(f"{source}: expected 0 <= velocity_filter_alpha < 1 and "
                         f"control_period_s > 0, got {alpha!r} and {dt!r}")
    return kp, kd, alpha, dt


def collect_pd_from_info(params: Params, info: dict, source: str = "collector") -> Controller:
    """The :func:`collect_pd` controller that :func:`collect_pd_info` described (a log's
    sidecar ``extra.collector``): the same gains, velocity-filter pole and period, bit for
    bit (:func:`collector_fields`), with ``params`` for the inverse kinematics of the
    reference (the nominal parameters, as :func:`ctrl.rig.true_rig.default_collector` uses).

    Raises:
        ValueError: a missing or malformed field (named with ``source``).
    """
    kp, kd, alpha, dt = collector_fields(info, source)
    impl = _CollectPD(kp=tuple(kp.tolist()), kd=tuple(kd.tolist()), alpha=alpha, dt=dt,
                      frozen_params=_freeze(params))
    return Controller(init=_Init(impl), update=_Update(impl), name="collect-pd")


def collect_pd_info(controller: Controller) -> dict:
    """Gains and filter of a :func:`collect_pd` controller as plain JSON values.

    Raises:
        TypeError: ``controller`` was not made by :func:`collect_pd`.
    """
    if not isinstance(controller.update, _Update):
        raise TypeError(f"collect_pd_info: {controller.name!r} is not a collect_pd controller")
    pd = controller.update.pd
    return {"name": controller.name, "kind": "joint-space PD on screw angles",
            "kp_Nm_per_rad": list(pd.kp), "kd_Nms_per_rad": list(pd.kd),
            "velocity_filter_alpha": pd.alpha, "control_period_s": pd.dt}
