"""LuGre friction compensation: a bristle-state observer and its feedforward controller.

In the manner of Canudas de Wit, Olsson, Astrom and Lischinsky (1995), "A new model for
control of systems with friction", IEEE TAC 40(3): an observer of the LuGre bristle state
z of each screw, driven by a screw speed, gives the friction estimate
F_hat = sigma0 z_hat + sigma1 dz_hat/dt + sigma2 v (averaged over the period the torque is
held) that is added to the rigid-body (and non-screw friction) feedforward.
``docs/controllers.md`` (section "LuGre observer compensation") gives the equations, the
speed choice, the initial state and the measured effect.

This module may not import :mod:`ctrl.control.controllers` (which builds the named LuGre
variants from it); the reference preview is therefore written out here, the same Taylor
series as :func:`ctrl.control.controllers.preview`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ctrl.control.estimators import AlphaBetaGains, alpha_beta
from ctrl.rig.plant import PlantConfig
from ctrl.rig.types import Controller, Measurement, Reference
from ident.model import friction as fr
from ident.model.dynamics import torque
from ident.model.params import Params
from ident.model.transmission import screw_state

__all__ = [
    "SPEEDS",
    "LuGreModel",
    "lugre_params_of",
    "lugre_model_of_plant",
    "screw_friction_free",
    "lugre_g",
    "lugre_steady_state",
    "lugre_bristle_update",
    "lugre_hold_mean",
    "lugre_feedforward",
]

SPEEDS = ("reference", "measured")
"""The speeds that may drive the observer (see :func:`lugre_feedforward`)."""


class LuGreModel(NamedTuple):
    """The LuGre dynamic parameters of the three screws that :class:`Params` does not hold.

    The static ones come from a :class:`Params` (:func:`lugre_params_of`): Coulomb level
    ``screw_coulomb``, static level ``screw_coulomb + screw_stribeck``, Stribeck velocity
    ``screw_stribeck_velocity``, viscous coefficient sigma2 = ``screw_viscous``.

    Attributes:
        sigma0: (3,) [N m/rad] bristle stiffness per screw (> 0).
        sigma1: (3,) [N m s/rad] bristle damping per screw (>= 0).
    """

    sigma0: jax.Array
    sigma1: jax.Array


def lugre_params_of(params: Params, model: LuGreModel) -> fr.LuGreParams:
    """The per-screw :class:`ident.model.friction.LuGreParams` of ``params`` and ``model``.

    Args:
        params: static screw friction: ``screw_coulomb`` (3,) [N m], ``screw_stribeck``
            (3,) [N m] (breakaway excess), ``screw_stribeck_velocity`` () [rad/s],
            ``screw_viscous`` (3,) [N m s/rad].
        model: sigma0 (3,) [N m/rad], sigma1 (3,) [N m s/rad].

    Returns:
        LuGreParams with sigma0, sigma1, fc = screw_coulomb, fs = screw_coulomb +
        screw_stribeck, vs = screw_stribeck_velocity, b = screw_viscous (screw units), the
        same mapping as the ``"lugre"`` plant (``docs/true-rig.md``).
    """
    fc = params.screw_coulomb
    return fr.LuGreParams(sigma0=jnp.asarray(model.sigma0, jnp.float64),
                          sigma1=jnp.asarray(model.sigma1, jnp.float64), fc=fc,
                          fs=fc + params.screw_stribeck, vs=params.screw_stribeck_velocity,
                          b=params.screw_viscous)


def lugre_model_of_plant(plant_cfg: PlantConfig) -> LuGreModel:
    """The plant's true LuGre dynamic parameters: (``lugre_sigma0``, ``lugre_sigma1``) (3,).

    The plant uses them only when ``plant_cfg.friction_law == "lugre"``; this function does
    not check the law (:func:`ctrl.control.controllers.augmented_lugre_oracle` does).
    """
    return LuGreModel(sigma0=jnp.asarray(plant_cfg.lugre_sigma0, jnp.float64),
                      sigma1=jnp.asarray(plant_cfg.lugre_sigma1, jnp.float64))


def screw_friction_free(params: Params) -> Params:
    """A copy of ``params`` with ``screw_coulomb``, ``screw_stribeck``, ``screw_viscous`` zero.

    The rest of the model (rigid body, slider, joint and eq. 16 friction) is kept: with a
    LuGre screw term those three are the LuGre model's static part and must not be counted
    twice (the same split as :func:`ctrl.rig.plant.model_params` for ``"lugre"``).
    """
    z = jnp.zeros(3)
    return params.replace(screw_coulomb=z, screw_stribeck=z, screw_viscous=z)


def lugre_g(v, lp: fr.LuGreParams):
    """Stribeck level g(v) = fc + (fs - fc) exp(-(v / vs)^2) [N m], v [rad/s], shape of v."""
    return lp.fc + (lp.fs - lp.fc) * jnp.exp(-((v / lp.vs) ** 2))


def _lugre_rate(v, lp: fr.LuGreParams):
    # a = sigma0 |v| / g(v) [1/s]: dz/dt = v - a z
    return lp.sigma0 * jnp.abs(v) / lugre_g(v, lp)


def lugre_steady_state(v, lp: fr.LuGreParams):
    """Steady bristle state at constant speed: z_ss = g(v) sign(v) / sigma0 [rad].

    Args:
        v: (3,) [rad/s] screw speed (0 gives z_ss = 0).
        lp: per-screw LuGre parameters.
    """
    return lugre_g(v, lp) * jnp.sign(v) / lp.sigma0


def lugre_bristle_update(z, v, lp: fr.LuGreParams, h):
    """Exact bristle update over h [s] at constant speed v [rad/s].

    dz/dt = v - a z with a = sigma0 |v| / g(v) (``ident.model.friction.lugre_state_derivative``)
    is linear in z at constant v, so z(h) = z e^(-a h) + v (1 - e^(-a h)) / a; for a h <
    1e-12 the factor (1 - e^(-a h)) / a is taken as h (its limit; the relative error is
    below 1e-12). The same formula as the ``"lugre"`` plant's bristle update.

    Args:
        z: (3,) [rad] bristle state at the start.
        v: (3,) [rad/s] screw speed, held over the step.
        lp: per-screw LuGre parameters.
        h: () [s] step length (>= 0).

    Returns:
        (3,) [rad] bristle state after h.
    """
    a = _lugre_rate(v, lp)
    small = a * h < 1e-12
    a_safe = jnp.where(small, 1.0, a)
    phi = jnp.where(small, h, -jnp.expm1(-a_safe * h) / a_safe)  # (1 - e^(-a h)) / a
    return z * jnp.exp(-a * h) + v * phi


def lugre_hold_mean(z, v, lp: fr.LuGreParams, h):
    """The mean LuGre force over a hold of h [s] at constant speed v, from the state z.

    With a = sigma0 |v| / g(v) and x = a h, the exact solution z(t) = z + (v - a z)
    (1 - e^(-a t)) / a gives the means over [0, h]

        <z>     = z + (v - a z) h m(x),   m(x) = (x - 1 + e^(-x)) / x^2  (-> 1/2 at x = 0),
        <dz/dt> = (v - a z) (1 - e^(-x)) / x,
        <F>     = sigma0 <z> + sigma1 <dz/dt> + sigma2 v,

    m by a 5-term series below x = 1e-2 (truncation below 5e-14 relative), where the
    closed form cancels. In steady sliding (z = z_ss(v)) <F> is the static Stribeck curve.

    Args:
        z: (3,) [rad] bristle state at the start of the hold.
        v: (3,) [rad/s] screw speed, held.
        lp: per-screw LuGre parameters.
        h: () [s] hold length (> 0).

    Returns:
        (<F> (3,) [N m], z (3,) [rad] at the end of the hold, :func:`lugre_bristle_update`).
    """
    a = _lugre_rate(v, lp)
    x = a * h
    small = x < 1e-2
    xs = jnp.where(small, 1.0, x)
    m = jnp.where(small, 0.5 - x / 6 + x**2 / 24 - x**3 / 120 + x**4 / 720,
                  (xs + jnp.expm1(-xs)) / xs**2)
    tiny = x < 1e-12
    xt = jnp.where(tiny, 1.0, x)
    ratio = jnp.where(tiny, 1.0, -jnp.expm1(-xt) / xt)  # (1 - e^(-x)) / x
    slip = v - a * z  # dz/dt at the start
    f = lp.sigma0 * (z + slip * h * m) + lp.sigma1 * slip * ratio + lp.b * v
    return f, lugre_bristle_update(z, v, lp, h)


def _preview(ref: Reference, jerk, h) -> Reference:
    # the Taylor series of ctrl.control.controllers.preview (not importable here: a circle)
    return Reference(q=ref.q + h * ref.qd + h**2 / 2 * ref.qdd + h**3 / 6 * jerk,
                     qd=ref.qd + h * ref.qdd + h**2 / 2 * jerk, qdd=ref.qdd + h * jerk,
                     load=ref.load)


def lugre_feedforward(params_model: Params, lugre_model: LuGreModel, lead_time: float = 0.0,
                      dt: float = 1e-3, speed: str = "reference",
                      est: AlphaBetaGains | None = None,
                      name: str = "lugre-feedforward") -> Controller:
    """Model feedforward with the screw friction from a LuGre bristle observer.

    tau_k = torque(screw_friction_free(params_model), r.q, r.qd, r.qdd, F) + F_hat_k, with r
    the reference previewed by ``lead_time`` [s] and F the previewed load-cell reading,
    exactly as :func:`ctrl.control.controllers.feedforward`. The torque of sample k is held
    over one control period (with the named variants' lead (d + 1/2) dt, the period whose
    middle r describes), so F_hat_k is the LuGre force averaged over that hold: per screw,
    with the speed v_k [rad/s] held over it and z_hat_k [rad] the bristle state at its start
    (:func:`lugre_hold_mean`),

        F_hat_k     = sigma0 <z_hat> + sigma1 <dz_hat/dt> + sigma2 v_k,
        z_hat_(k+1) = z_hat_k e^(-a_k dt) + v_k (1 - e^(-a_k dt)) / a_k,
        a_k = sigma0 |v_k| / g(v_k)                         (:func:`lugre_bristle_update`),

    the observer of Canudas de Wit et al. (1995) without output-error injection, advanced
    once per control sample by the exact constant-speed update. The speed v_k (3,):

    - ``"reference"``: the screw rate of the previewed reference,
      ``ident.model.transmission.screw_state(params_model, r.q, r.qd)[1]`` (no sensor
      noise, aligned with the middle of the hold);
    - ``"measured"``: the alpha-beta rate estimate (``est``, :func:`ctrl.control.estimators.
      alpha_beta`) of the encoder angles ``meas.theta`` at sample k: what the rig's screws do,
      but lagging the middle of the hold by ``lead_time`` plus the filter's delay
      (dt (alpha / beta - 1/2) at low frequency), with the encoder noise through the filter.

    Initial state: z_hat_0 = :func:`lugre_steady_state` of the initial speed, g(v0) sign(v0)
    / sigma0 (steady sliding; v0 the screw rate of ``ref0`` previewed with zero jerk, and
    the ``"measured"`` filter starts on meas0.theta with that rate: the rig starts on its
    reference).

    State: ``{"qdd_prev", "load_prev"`` (as :func:`ctrl.control.controllers.feedforward`),
    ``"z"`` (3,) [rad] the bristle state at the start of the next hold, ``"f_hat"`` (3,)
    [N m] F_hat of the last update, and for ``"measured"`` ``"est"`` (the filter state)``}``.

    Args:
        params_model: model parameters; its ``screw_coulomb``, ``screw_stribeck``,
            ``screw_stribeck_velocity``, ``screw_viscous`` are the LuGre static part, its
            other fields the rest of the feedforward.
        lugre_model: sigma0 (3,) [N m/rad], sigma1 (3,) [N m s/rad].
        lead_time: [s] reference preview (the named variants use (d + 1/2) dt).
        dt: [s] control period (the hold, the observer step and the jerk's difference).
        speed: ``"reference"`` or ``"measured"`` (static).
        est: alpha-beta gains of the ``"measured"`` rate estimate (required there).
        name: label.

    Raises:
        ValueError: unknown ``speed``, or ``"measured"`` without ``est``.
    """
    if speed not in SPEEDS:
        raise ValueError(f"lugre_feedforward: speed must be one of {SPEEDS}, got {speed!r}")
    if speed == "measured" and est is None:
        raise ValueError("lugre_feedforward: speed='measured' needs est (the alpha-beta "
                         "gains of the encoder rate estimate)")
    rest = screw_friction_free(params_model)
    lp = lugre_params_of(params_model, lugre_model)
    f = alpha_beta(est) if speed == "measured" else None

    def init(ref0: Reference, meas0: Measurement):
        r0 = _preview(ref0, jnp.zeros_like(ref0.qdd), lead_time)
        v0 = screw_state(params_model, r0.q, r0.qd)[1]
        z0 = lugre_steady_state(v0, lp)
        state = {"qdd_prev": ref0.qdd, "load_prev": ref0.load, "z": z0,
                 "f_hat": lugre_hold_mean(z0, v0, lp, dt)[0]}
        if f is not None:
            state["est"] = f.init(meas0.theta, v0)
        return state

    def update(state, t, meas: Measurement, ref: Reference):
        r = _preview(ref, (ref.qdd - state["qdd_prev"]) / dt, lead_time)
        load = meas.load + lead_time * (ref.load - state["load_prev"]) / dt
        tau = torque(rest, r.q, r.qd, r.qdd, load)
        new = {"qdd_prev": ref.qdd, "load_prev": ref.load}
        if f is None:
            v = screw_state(params_model, r.q, r.qd)[1]
        else:
            s = f.update(state["est"], meas.theta)
            v = s.v
            new["est"] = s
        f_hat, z = lugre_hold_mean(state["z"], v, lp, dt)
        new.update(z=z, f_hat=f_hat)
        return tau + f_hat, new

    return Controller(init=init, update=update, name=name)
