"""Controllers of the rig: small pure pieces (joint PD, workspace PD, feedforward, computed
torque) and their compositions (sums, a bank chosen by data, the named variants).

Each is a :class:`ctrl.rig.types.Controller` fed only measurements and the reference; rates
come from the alpha-beta filter on the tracking error. ``docs/controllers.md`` gives the laws.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ctrl.control.estimators import AlphaBetaGains, alpha_beta, encoder_pose
from ctrl.control.friction_observer import LuGreModel, lugre_feedforward, lugre_model_of_plant
from ctrl.control.gains import AccelGains, GainDesign, JointGains, WorkspaceGains
from ctrl.rig.plant import PlantConfig
from ctrl.rig.types import Controller, Measurement, Reference
from ident.core.linalg3 import matmul, matvec, solve3
from ident.model.dynamics import torque
from ident.model.params import Params
from ident.model.transmission import screw_jacobian, screw_state

__all__ = [
    "JointGains",
    "WorkspaceGains",
    "AccelGains",
    "FRICTION_FIELDS",
    "rigid_body_params",
    "reference_screw",
    "workspace_gains",
    "joint_pd",
    "workspace_pd",
    "preview",
    "feedforward",
    "computed_torque",
    "summed",
    "controller_bank",
    "select",
    "augmented_pd",
    "plain_pd",
    "plain_workspace_pd",
    "augmented_rigid",
    "augmented_friction",
    "augmented_oracle",
    "augmented_lugre",
    "augmented_lugre_oracle",
    "computed_torque_rigid",
    "computed_torque_friction",
    "computed_torque_oracle",
]


# Every friction field of Params, with the value that switches it off.
FRICTION_FIELDS = (
    "hip_mu", "thrust_mu", "spherical_coulomb", "spherical_viscous", "universal_coulomb",
    "universal_viscous", "slider_coulomb", "slider_viscous", "screw_coulomb", "screw_viscous",
    "screw_stribeck",
)


def rigid_body_params(params: Params) -> Params:
    """A copy of ``params`` with every friction coefficient zero (eq. 16 and joints)."""
    return params.replace(**{f: jnp.zeros_like(getattr(params, f)) for f in FRICTION_FIELDS})


def reference_screw(params: Params, ref: Reference):
    """Screw angle and rate of the reference: (theta_ref (3,) [rad], theta-dot_ref (3,) [rad/s])."""
    return screw_state(params, ref.q, ref.qd)


def workspace_gains(params: Params, gains: JointGains, q0) -> WorkspaceGains:
    """Gait-space gains with the joint PD's bandwidth: K_q = J_theta0^T diag(K_p) J_theta0.

    Args:
        params: geometry.
        gains: screw-space gains.
        q0: (3,) [rad] design pose.
    """
    jth = screw_jacobian(params, jnp.asarray(q0, jnp.float64))
    jt = jth.T
    return WorkspaceGains(kp=matmul(jt, gains.kp[:, None] * jth),
                          kd=matmul(jt, gains.kd[:, None] * jth))


def joint_pd(params: Params, gains: JointGains, est: AlphaBetaGains,
             name: str = "joint-pd") -> Controller:
    """PD on the encoder screw angles (docs/controllers.md).

    Args:
        params: geometry used to turn the reference into screw angles.
        gains: screw-space gains K_p, K_d (3,).
        est: alpha-beta filter gains for the screw-error rate.
        name: label.
    """
    f = alpha_beta(est)

    def init(ref0: Reference, meas0: Measurement):
        return {"est": f.init(reference_screw(params, ref0)[0] - meas0.theta, 0.0)}

    def update(state, t, meas: Measurement, ref: Reference):
        e = reference_screw(params, ref)[0] - meas.theta
        s = f.update(state["est"], e)
        return gains.kp * e + gains.kd * s.v, {"est": s}

    return Controller(init=init, update=update, name=name)


def workspace_pd(params: Params, gains: WorkspaceGains, est: AlphaBetaGains,
                 platform: int = 1, name: str = "workspace-pd") -> Controller:
    """PD on the AHRS attitude of one platform, mapped through J_theta^-T (docs/controllers.md).

    Args:
        params: geometry for the screw Jacobian.
        gains: gait-space gains K_q, K_qd (3, 3) (:func:`workspace_gains`).
        est: alpha-beta filter gains for the attitude-error rate.
        platform: AHRS row used (0 = m1, 1 = m2; the paper controls m2). Static.
        name: label.

    Raises:
        ValueError: ``platform`` not 0 or 1.
    """
    if platform not in (0, 1):
        raise ValueError(f"workspace_pd: platform must be 0 (m1) or 1 (m2), got {platform!r}")
    f = alpha_beta(est)

    def init(ref0: Reference, meas0: Measurement):
        return {"est": f.init(ref0.q - meas0.attitude[platform], 0.0)}

    def update(state, t, meas: Measurement, ref: Reference):
        q_m = meas.attitude[platform]
        e = ref.q - q_m
        s = f.update(state["est"], e)
        gen = matvec(gains.kp, e) + matvec(gains.kd, s.v)
        tau = solve3(screw_jacobian(params, q_m).T, gen)
        return tau, {"est": s}

    return Controller(init=init, update=update, name=name)


def preview(ref: Reference, jerk, lead_time) -> Reference:
    """The reference extrapolated ``lead_time`` [s] ahead by its Taylor series.

    Args:
        ref: reference at the current sample.
        jerk: (3,) [rad/s^3] reference jerk (e.g. a backward difference of ref.qdd).
        lead_time: [s].

    Returns:
        :class:`Reference` with q + lead qd + lead^2 qdd / 2 + lead^3 jerk / 6,
        qd + lead qdd + lead^2 jerk / 2, qdd + lead jerk; the load is kept.
    """
    h = lead_time
    return Reference(q=ref.q + h * ref.qd + h**2 / 2 * ref.qdd + h**3 / 6 * jerk,
                     qd=ref.qd + h * ref.qdd + h**2 / 2 * jerk, qdd=ref.qdd + h * jerk,
                     load=ref.load)


def feedforward(params_model: Params, lead_time: float = 0.0, dt: float = 1e-3,
                name: str = "feedforward") -> Controller:
    """Model torque of the reference with the measured load.

    tau = ``ident.model.dynamics.torque(params_model, r.q, r.qd, r.qdd, F)`` with r the reference
    previewed by ``lead_time`` [s] (:func:`preview`; the jerk is the backward difference of
    the reference acceleration over ``dt`` [s]) and F the load-cell reading previewed with
    the reference load's rate, F = meas.load + lead (ref.load_k - ref.load_k-1) / dt (the
    hydraulic load follows its reference; the noisy load cell is not differentiated). A
    torque computed at sample k acts over [t_k + d dt, t_k + (d + 1) dt) (d samples of delay,
    then the hold), so the named variants use lead_time = (d + 1/2) dt: the feedforward
    then matches the middle of the interval it acts on instead of lagging it by 1.5 ms. The
    preview uses reference information only (the profile is known in advance). The state is
    the previous reference acceleration and load. ``lead_time = 0`` gives exactly
    torque(ref.q, ref.qd, ref.qdd, meas.load).
    """

    def init(ref0: Reference, meas0):
        return {"qdd_prev": ref0.qdd, "load_prev": ref0.load}

    def update(state, t, meas: Measurement, ref: Reference):
        r = preview(ref, (ref.qdd - state["qdd_prev"]) / dt, lead_time)
        load = meas.load + lead_time * (ref.load - state["load_prev"]) / dt
        tau = torque(params_model, r.q, r.qd, r.qdd, load)
        return tau, {"qdd_prev": ref.qdd, "load_prev": ref.load}

    return Controller(init=init, update=update, name=name)


def computed_torque(params_model: Params, gains: AccelGains, est: AlphaBetaGains,
                    lead_time: float = 0.0, dt: float = 1e-3, n_fk_iter: int = 2,
                    name: str = "computed-torque") -> Controller:
    """Computed-torque control on the encoder pose (docs/controllers.md).

    Args:
        params_model: model (geometry for the forward kinematics; inertia and friction
            for A and b).
        gains: acceleration gains K_p [1/s^2], K_d [1/s] per gait axis (3,).
        est: alpha-beta filter gains for the gait-error rate.
        lead_time: [s] preview of q-ddot_ref (jerk from a backward difference over ``dt``
            [s]), as in :func:`feedforward`.
        dt: [s] control period (for that difference).
        n_fk_iter: warm-started Newton iterations per sample (static).
        name: label.
    """
    f = alpha_beta(est)
    fk_init, fk_update = encoder_pose(params_model, n_fk_iter)

    def init(ref0: Reference, meas0: Measurement):
        q0 = fk_init(meas0.theta, ref0.q)
        return {"q": q0, "est": f.init(ref0.q - q0, 0.0), "qdd_prev": ref0.qdd}

    def update(state, t, meas: Measurement, ref: Reference):
        q, _ = fk_update(state["q"], meas.theta)
        e = ref.q - q
        s = f.update(state["est"], e)
        qdd_ref = ref.qdd + lead_time * (ref.qdd - state["qdd_prev"]) / dt
        acc = qdd_ref + gains.kd * s.v + gains.kp * e
        tau = torque(params_model, q, ref.qd - s.v, acc, meas.load)
        return tau, {"q": q, "est": s, "qdd_prev": ref.qdd}

    return Controller(init=init, update=update, name=name)


def summed(*controllers: Controller, name: str | None = None) -> Controller:
    """A controller whose torque is the sum of the given controllers' torques.

    The state is the tuple of the parts' states. Raises ValueError when given none.
    """
    if not controllers:
        raise ValueError("summed: need at least one controller")
    parts = tuple(controllers)

    def init(ref0, meas0):
        return tuple(c.init(ref0, meas0) for c in parts)

    def update(state, t, meas, ref):
        taus, states = zip(*(c.update(s, t, meas, ref) for c, s in zip(parts, state, strict=True)),
                           strict=True)
        return sum(taus[1:], taus[0]), tuple(states)

    return Controller(init=init, update=update, name=name or "+".join(c.name for c in parts))


def controller_bank(*controllers: Controller, name: str = "bank") -> Controller:
    """One controller that runs any one of ``controllers``, chosen by data in its state.

    The state is ``{"index": () int32, "states": tuple of the parts' states}``; ``init``
    selects index 0, :func:`select` another. The update is ``lax.switch`` on the index, so
    one compiled closed loop (a jit with the controller as static argument) serves the whole
    family: set the index in the carry, e.g. ``carry._replace(ctrl=select(carry.ctrl, i))``
    with :func:`ctrl.rig.closed_loop.sim_init` / :func:`ctrl.rig.closed_loop.sim_run`. Under
    vmap over the index every branch is evaluated (``lax.switch`` becomes a select).

    Raises:
        ValueError: when given no controller.
    """
    if not controllers:
        raise ValueError("controller_bank: need at least one controller")
    parts = tuple(controllers)

    def init(ref0, meas0):
        return {"index": jnp.int32(0), "states": tuple(c.init(ref0, meas0) for c in parts)}

    def update(state, t, meas, ref):
        def branch(i):
            def run(states):
                tau, s_i = parts[i].update(states[i], t, meas, ref)
                return tau, states[:i] + (s_i,) + states[i + 1:]
            return run

        tau, states = jax.lax.switch(state["index"], [branch(i) for i in range(len(parts))],
                                     state["states"])
        return tau, {"index": state["index"], "states": states}

    return Controller(init=init, update=update, name=name)


def select(bank_state, index):
    """A :func:`controller_bank` state with the active controller set to ``index``."""
    return {"index": jnp.asarray(index, jnp.int32), "states": bank_state["states"]}


def augmented_pd(pd: Controller, ff: Controller, name: str | None = None) -> Controller:
    """The augmented PD of the paper's Figure 9: PD feedback plus model feedforward."""
    return summed(pd, ff, name=name or f"{pd.name}+{ff.name}")


# ---- named variants, all with the gains of one design -------------------------------------


def plain_pd(params_nominal: Params, design: GainDesign) -> Controller:
    """Joint-space PD with the design's gains and rate estimator."""
    return joint_pd(params_nominal, design.joint_gains(), design.estimator, name="plain-pd")


def plain_workspace_pd(params_nominal: Params, design: GainDesign,
                       platform: int = 1) -> Controller:
    """Workspace PD (eq. 15 read as a standard PD) with the design's gains mapped to gait space."""
    g = workspace_gains(params_nominal, design.joint_gains(), design.q0)
    return workspace_pd(params_nominal, g, design.estimator, platform, name="workspace-pd")


def _augmented(params_model, design, pd, name):
    pd = plain_pd(params_model, design) if pd is None else pd
    lead = (design.delay_samples + 0.5) * design.dt
    ff = feedforward(params_model, lead_time=lead, dt=design.dt)
    return augmented_pd(pd, ff, name=name)


def augmented_rigid(params_model: Params, design: GainDesign,
                    pd: Controller | None = None) -> Controller:
    """PD + rigid-body feedforward: ``params_model`` with every friction field zeroed.

    ``pd`` defaults to :func:`plain_pd` (same gains as every variant).
    """
    return _augmented(rigid_body_params(params_model), design, pd, "augmented-rigid")


def augmented_friction(params_identified: Params, design: GainDesign,
                       pd: Controller | None = None) -> Controller:
    """PD + feedforward of the identified model (rigid body + identified friction)."""
    return _augmented(params_identified, design, pd, "augmented-friction")


def augmented_oracle(true_params: Params, design: GainDesign,
                     pd: Controller | None = None) -> Controller:
    """PD + feedforward with the plant's true parameters (the best a feedforward can do)."""
    return _augmented(true_params, design, pd, "augmented-oracle")


def _augmented_lugre(params_model, lugre_model, design, pd, speed, name):
    pd = plain_pd(params_model, design) if pd is None else pd
    lead = (design.delay_samples + 0.5) * design.dt
    ff = lugre_feedforward(params_model, lugre_model, lead_time=lead, dt=design.dt,
                           speed=speed, est=design.estimator, name=f"lugre-feedforward-{speed}")
    return augmented_pd(pd, ff, name=name)


def augmented_lugre(params_identified: Params, lugre_model: LuGreModel, design: GainDesign,
                    pd: Controller | None = None, speed: str = "reference") -> Controller:
    """PD + feedforward with the screw friction from a LuGre observer (identified model).

    The feedforward is :func:`ctrl.control.friction_observer.lugre_feedforward` of
    ``params_identified`` (its screw Coulomb, Stribeck and viscous fields are the LuGre
    static part) and ``lugre_model`` (sigma0, sigma1 (3,)), with the lead time of every
    augmented variant, (d + 1/2) dt, and the design's rate filter for ``speed="measured"``.
    ``pd`` defaults to :func:`plain_pd`.
    """
    return _augmented_lugre(params_identified, lugre_model, design, pd, speed,
                            "augmented-lugre")


def augmented_lugre_oracle(plant_cfg: PlantConfig, design: GainDesign,
                           pd: Controller | None = None, speed: str = "reference") -> Controller:
    """PD + LuGre-observer feedforward with the plant's true parameters.

    The true static parameters ``plant_cfg.params`` (the same as :func:`augmented_oracle`'s)
    and the true sigma0, sigma1 (:func:`ctrl.control.friction_observer.lugre_model_of_plant`).

    Raises:
        ValueError: ``plant_cfg.friction_law`` is not ``"lugre"`` (the plant has no LuGre
            term, so there is no true LuGre model).
    """
    if plant_cfg.friction_law != "lugre":
        raise ValueError(f"augmented_lugre_oracle: the plant's friction_law is "
                         f"{plant_cfg.friction_law!r}, not 'lugre': it has no true LuGre model")
    return _augmented_lugre(plant_cfg.params, lugre_model_of_plant(plant_cfg), design, pd,
                            speed, "augmented-lugre-oracle")


def _ct(params_model, design, name):
    lead = (design.delay_samples + 0.5) * design.dt
    return computed_torque(params_model, design.accel_gains(), design.estimator,
                           lead_time=lead, dt=design.dt, name=name)


def computed_torque_rigid(params_model: Params, design: GainDesign) -> Controller:
    """Computed torque with the rigid-body model (friction fields zeroed)."""
    return _ct(rigid_body_params(params_model), design, "computed-torque-rigid")


def computed_torque_friction(params_identified: Params, design: GainDesign) -> Controller:
    """Computed torque with the identified model."""
    return _ct(params_identified, design, "computed-torque-friction")


def computed_torque_oracle(true_params: Params, design: GainDesign) -> Controller:
    """Computed torque with the plant's true parameters."""
    return _ct(true_params, design, "computed-torque-oracle")
