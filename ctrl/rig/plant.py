"""The simulated rig ("plant"): the true machine, integrated at a sub-step of the control period.

Rigid-body dynamics with the true parameters, a drive-train friction law (``"smooth"``,
``"stribeck"``, ``"lugre"``), saturated and delayed actuators and a hydraulic loading system,
advanced by RK4 with adaptive sub-steps; ``docs/true-rig.md`` gives the models and why.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from ctrl.rig.config_dict import check_keys
from ctrl.rig.drift import DriftConfig, drifted_params
from ident.core.linalg3 import solve3
from ident.model import friction as fr
from ident.model.dynamics import torque
from ident.model.leg_kinematics import kinematics
from ident.model.params import Params
from ident.model.transmission import lead_per_radian, screw_angles, screw_state

__all__ = [
    "FRICTION_LAWS",
    "PlantConfig",
    "PlantState",
    "PlantSample",
    "static_params",
    "plant_init",
    "plant_step",
    "plant_accel",
    "plant_integrate",
    "plant_substeps",
    "plant_readout",
    "model_params",
    "plant_at",
]

FRICTION_LAWS = ("smooth", "stribeck", "lugre")

_RK4_C = (0.0, 0.5, 0.5, 1.0)  # stage abscissae
_RK4_W = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)  # stage weights


@dataclass(frozen=True)
class PlantConfig:
    """Configuration of the simulated rig (a pytree: array leaves plus static structure).

    Attributes:
        params: the true rig's parameters (may differ from the paper's).
        sign_width: () [rad/s] Coulomb smooth-sign width on the screw rate for the
            ``"stribeck"`` and ``"lugre"`` laws (slider: ``sign_width p / 2 pi`` [m/s]).
        lugre_sigma0: (3,) [N m/rad] LuGre bristle stiffness per screw (``"lugre"`` only).
        lugre_sigma1: (3,) [N m s/rad] LuGre bristle damping per screw (``"lugre"`` only).
        torque_limit: () [N m] actuator saturation |tau| <= torque_limit.
        hydraulic_tau: () [s] time constant of the loading system's first-order lag (> 0).
        hydraulic_noise: () [N] stationary standard deviation of the load's deviation from
            the lagged reference.
        coarse_speed: () [rad/s] a period is "calm" (integrated with ``coarse_substeps``)
            when at its start every screw turns at least this fast (see
            :func:`plant_substeps`).
        coarse_omega: () [rad/s] ... and the platforms' angular speed |omega| is at least this.
        friction_law: ``"smooth"`` | ``"stribeck"`` | ``"lugre"`` (static), see docs/true-rig.md.
        delay: control delay [samples] >= 0 (static): the command computed at sample k is
            applied over [t_(k+delay), t_(k+delay+1)).
        substeps: RK4 sub-steps per control period >= 1 (static), used near reversals
            (every period when ``coarse_substeps`` is 0).
        coarse_substeps: RK4 sub-steps of a calm period, 1 <= coarse_substeps <= substeps,
            or 0: every period gets ``substeps`` (static; must be 0 for ``"lugre"``).
        drift: None (the default: friction constant, the plant exactly as without this
            field) or a :class:`ctrl.rig.drift.DriftConfig`: the friction of ``params``
            drifts with the plant's clock (``PlantState.t``), held over each period.
    """

    params: Params
    sign_width: jax.Array
    lugre_sigma0: jax.Array
    lugre_sigma1: jax.Array
    torque_limit: jax.Array
    hydraulic_tau: jax.Array
    hydraulic_noise: jax.Array
    coarse_speed: jax.Array = 5.0  # noqa: RUF009 (a float leaf; converted by replace)
    coarse_omega: jax.Array = 0.3  # noqa: RUF009
    friction_law: str = "stribeck"
    delay: int = 1
    substeps: int = 6
    coarse_substeps: int = 0
    drift: DriftConfig | None = None

    def __post_init__(self):
        if self.friction_law not in FRICTION_LAWS:
            raise ValueError(
                f"PlantConfig.friction_law: expected one of {FRICTION_LAWS}, got "
                f"{self.friction_law!r}")
        if not (isinstance(self.delay, int) and self.delay >= 0):
            raise ValueError(f"PlantConfig.delay: expected an integer >= 0, got {self.delay!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(
                f"PlantConfig.substeps: expected an integer >= 1, got {self.substeps!r}")
        cs = self.coarse_substeps
        if not (isinstance(cs, int) and 0 <= cs <= self.substeps):
            raise ValueError(f"PlantConfig.coarse_substeps: expected an integer in 0.."
                             f"{self.substeps} (substeps), got {cs!r}")
        if cs and self.friction_law == "lugre":
            raise ValueError("PlantConfig.coarse_substeps: must be 0 with friction_law "
                             "'lugre' (the bristle mode is stiff at every speed)")
        if self.drift is not None and not isinstance(self.drift, DriftConfig):
            raise ValueError(f"PlantConfig.drift: expected None or a ctrl.rig.drift."
                             f"DriftConfig, got {type(self.drift).__name__}")

    def replace(self, **changes) -> PlantConfig:
        """A copy with fields changed; numeric fields are converted to float64 arrays."""
        static = {"params", "friction_law", "delay", "substeps", "coarse_substeps", "drift"}
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"PlantConfig.replace: unknown field(s) {sorted(unknown)}")
        conv = {k: (v if k in static else jnp.asarray(v, dtype=jnp.float64))
                for k, v in changes.items()}
        return dataclasses.replace(self, **conv)

    def to_dict(self) -> dict:
        """Plain-JSON description (without ``params``, stored separately as true_params).

        ``drift`` appears only when set (``DriftConfig.to_dict``), so a rig without drift
        has the description it always had."""
        out = {}
        for f in dataclasses.fields(self):
            if f.name == "params":
                continue
            if f.name == "drift":
                if self.drift is not None:
                    out["drift"] = self.drift.to_dict()
                continue
            v = getattr(self, f.name)
            out[f.name] = v if isinstance(v, int | str) else jnp.asarray(v).tolist()
        return out

    @classmethod
    def from_dict(cls, d, params: Params) -> PlantConfig:
        """The inverse of :meth:`to_dict` (e.g. a log sidecar's ``extra.plant``).

        Args:
            d: mapping with every key :meth:`to_dict` writes: ``friction_law`` (str),
                ``delay``, ``substeps``, ``coarse_substeps`` (int), the others numbers
                (``lugre_sigma0``, ``lugre_sigma1``: lists of 3 numbers) in SI units;
                optionally ``drift`` (:meth:`ctrl.rig.drift.DriftConfig.from_dict`).
            params: the rig's parameters (not part of ``d``).

        Returns:
            The :class:`PlantConfig` (numeric fields as float64 arrays).

        Raises:
            ValueError: ``d`` is not a mapping, a key is missing or unknown, or a value has
                the wrong type or shape (the message names the key).
        """
        names = [f.name for f in dataclasses.fields(cls) if f.name not in ("params", "drift")]
        check_keys("PlantConfig.from_dict", d, names, optional=("drift",))
        values = {}
        for n in names:
            v = d[n]
            if n == "friction_law":
                if not isinstance(v, str):
                    raise ValueError(f"PlantConfig.from_dict: key 'friction_law': expected a "
                                     f"string, got {v!r}")
            elif n in _PLANT_INT_FIELDS:
                if isinstance(v, bool) or not isinstance(v, int):
                    raise ValueError(f"PlantConfig.from_dict: key {n!r}: expected an integer, "
                                     f"got {v!r}")
            else:
                shape = _PLANT_SHAPES.get(n, ())
                what = "a number" if shape == () else f"a list of {shape[0]} numbers"
                flat = v if isinstance(v, list) else [v]
                ok = (isinstance(v, list) == bool(shape) and len(flat) == (shape or (1,))[0]
                      and all(isinstance(x, int | float) and not isinstance(x, bool)
                              for x in flat))
                if not ok:
                    raise ValueError(f"PlantConfig.from_dict: key {n!r}: expected {what}, got "
                                     f"{v!r}")
                v = jnp.asarray(v, dtype=jnp.float64)
            values[n] = v
        drift = None
        if d.get("drift") is not None:
            try:
                drift = DriftConfig.from_dict(d["drift"])
            except ValueError as err:
                raise ValueError(f"PlantConfig.from_dict: key 'drift': {err}") from None
        return cls(params=params, **values, drift=drift)


_PLANT_INT_FIELDS = ("delay", "substeps", "coarse_substeps")
_PLANT_SHAPES = {"lugre_sigma0": (3,), "lugre_sigma1": (3,)}


jax.tree_util.register_dataclass(
    PlantConfig,
    data_fields=["params", "sign_width", "lugre_sigma0", "lugre_sigma1", "torque_limit",
                 "hydraulic_tau", "hydraulic_noise", "coarse_speed", "coarse_omega", "drift"],
    meta_fields=["friction_law", "delay", "substeps", "coarse_substeps"],
)


class PlantState(NamedTuple):
    """State of the simulated rig at a control sample.

    Attributes:
        q: (3,) [rad] gait angles FE, AA, IER.
        qd: (3,) [rad/s] gait rates.
        z: (3,) [rad] LuGre bristle deflection per screw (zero and unused unless ``"lugre"``).
        load: () [N] axial load the cylinder applies over the coming control period.
        pending: (delay, 3) [N m] saturated commands not yet applied, oldest first.
        t: () [s] the plant's clock (test time at the period's start) when the plant has a
            drift; None otherwise (no leaf: the state of a rig without drift is unchanged).
    """

    q: jax.Array
    qd: jax.Array
    z: jax.Array
    load: jax.Array
    pending: jax.Array
    t: jax.Array | None = None


class PlantSample(NamedTuple):
    """The truth of one control period [t_k, t_k+1) (see docs/true-rig.md).

    Attributes:
        q, qd: (3,) [rad, rad/s] state at t_k.
        qdd: (3,) [rad/s^2] acceleration at t_k+ under the applied torque and load.
        load: () [N] axial load applied over the period.
        tau: (3,) [N m] motor torque applied over the period (saturated, delayed).
        z: (3,) [rad] LuGre bristle state at t_k.
    """

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    load: jax.Array
    tau: jax.Array
    z: jax.Array


def _lugre_params(params: Params, cfg: PlantConfig) -> fr.LuGreParams:
    fc = params.screw_coulomb
    return fr.LuGreParams(
        sigma0=cfg.lugre_sigma0, sigma1=cfg.lugre_sigma1, fc=fc, fs=fc + params.screw_stribeck,
        vs=params.screw_stribeck_velocity, b=params.screw_viscous)


def model_params(cfg: PlantConfig) -> Params:
    """The Params whose ``ident.model.dynamics`` torque is the plant's, LuGre term aside."""
    p = cfg.params
    if cfg.friction_law == "smooth":
        return p
    sharp = dict(screw_width=cfg.sign_width,
                 slider_width=cfg.sign_width * lead_per_radian(p))
    if cfg.friction_law == "lugre":
        z3 = jnp.zeros(3)
        sharp.update(screw_coulomb=z3, screw_stribeck=z3, screw_viscous=z3)
    return p.replace(**sharp)


def static_params(cfg: PlantConfig) -> Params:
    """The Params of the plant's static friction as it acts: its true parameters with the
    sharp sign widths of the ``"stribeck"`` and ``"lugre"`` laws (for ``"lugre"``, the
    steady-state Stribeck curve of its bristles). What a static-feedforward oracle uses: the
    parameters' own ``screw_width`` (the smooth default 0.5 rad/s) is not the plant's law."""
    p = cfg.params
    if cfg.friction_law == "smooth":
        return p
    return p.replace(screw_width=cfg.sign_width,
                     slider_width=cfg.sign_width * lead_per_radian(p))


def plant_accel(cfg: PlantConfig, q, qd, z, tau, load):
    """Plant accelerations qdd (3,) [rad/s^2] and screw rates (3,) [rad/s].

    Solves A(q) qdd = tau - b(q, qd, load) - f_lugre(z, theta-dot) with A = d tau / d qdd
    and b = tau at qdd = 0, both from one forward-mode pass through ``ident.model.dynamics.torque``
    (three tangents; the torque is affine in qdd, so A and b are exact), then a 3x3 solve
    on scalars (``ident.core.linalg3.solve3``). Differentiable.
    The screw rates are returned for the LuGre law only (zeros otherwise: they cost a second
    kinematics evaluation).

    Args:
        cfg: plant configuration.
        q, qd: (3,) gait state [rad, rad/s].
        z: (3,) [rad] LuGre bristle state (ignored unless ``"lugre"``).
        tau: (3,) [N m] applied motor torques.
        load: () [N] axial load.
    """
    pm = model_params(cfg)
    thd = jnp.zeros(3)
    if cfg.friction_law == "lugre":
        _, thd = screw_state(cfg.params, q, qd)
        tau = tau - fr.lugre_force(z, thd, _lugre_params(cfg.params, cfg))

    def tau_of(a):
        t = torque(pm, q, qd, a, load)
        return t, t

    A, b = jax.jacfwd(tau_of, has_aux=True)(jnp.zeros(3))
    return solve3(A, tau - b), thd


def _lugre_update(z, v, lp: fr.LuGreParams, h):
    """Exact bristle update over h at constant v: z+ = z e^(-a h) + v (1 - e^(-a h)) / a."""
    g = lp.fc + (lp.fs - lp.fc) * jnp.exp(-((v / lp.vs) ** 2))
    a = lp.sigma0 * jnp.abs(v) / g
    small = a * h < 1e-12
    a_safe = jnp.where(small, 1.0, a)
    phi = jnp.where(small, h, -jnp.expm1(-a_safe * h) / a_safe)  # (1 - e^(-a h)) / a
    return z * jnp.exp(-a * h) + v * phi


def plant_integrate(cfg: PlantConfig, q, qd, z, tau, load, dt, n_sub, dep=None):
    """Advance (q, qd, z) over dt with torque and load held; RK4 with n_sub sub-steps.

    One loop over the 4 n_sub stage evaluations (a single copy of the dynamics in the
    compiled program); ``n_sub`` may be a traced integer. ``dep``: None, or () an exact
    zero added to the loop's zero-initialised carries: one that depends on what a caller
    differentiates (``ctrl.sysid.output_error.rollout``) makes those carries dependent from
    the first pass, so forward mode transforms the loop body once instead of once more per
    round of its fixpoint (the output error's Jacobian traced in 1.03-1.21 s instead of
    1.33-1.40 s on a 5-cycle log's windows; the values identical bit for bit).

    Returns:
        (q, qd, z) at t + dt, and qdd (3,) [rad/s^2] at the start (the first stage).
    """
    h = dt / n_sub
    c = jnp.asarray(_RK4_C)
    w = jnp.asarray(_RK4_W)
    lugre = cfg.friction_law == "lugre"
    lp = _lugre_params(cfg.params, cfg) if lugre else None

    def body(j, carry):
        # y0: (2, 3) state (q, qd) at the sub-step start, ye: the stage's evaluation point,
        # acc: the weighted sum of the stage slopes (one array each: fewer small kernels)
        y0, ye, acc, z, v0, qdd0 = carry
        s = j % 4
        qdd, thd = plant_accel(cfg, ye[0], ye[1], z, tau, load)
        k = jnp.stack([ye[1], qdd])
        acc = acc + w[s] * k
        qdd0 = jnp.where(j == 0, qdd, qdd0)
        v0 = jnp.where(s == 0, thd, v0)
        last = s == 3
        y0 = jnp.where(last, y0 + h * acc, y0)
        ye = jnp.where(last, y0, y0 + (c[(s + 1) % 4] * h) * k)
        acc = jnp.where(last, 0.0, acc)
        if lugre:
            z = jnp.where(last, _lugre_update(z, v0, lp, h), z)
        return y0, ye, acc, z, v0, qdd0

    zero, acc0 = jnp.zeros(3), jnp.zeros((2, 3))
    if dep is not None:
        zero, acc0 = zero + dep, acc0 + dep
    y = jnp.stack([q, qd])
    init = (y, y, acc0, z, zero, zero)
    y1, _, _, z1, _, qdd0 = lax.fori_loop(0, 4 * n_sub, body, init)
    q1, qd1 = y1[0], y1[1]
    return q1, qd1, z1, qdd0


def plant_substeps(cfg: PlantConfig, q, qd):
    """RK4 sub-steps () int for the period starting at (q, qd): adaptive sub-stepping.

    The plant is stiff only near reversals: the regularised Coulomb terms have slope
    fc / width at zero speed and practically none beyond a few widths (tanh' (4) = 1.3e-3).
    A period is *calm* when at its start every screw rate satisfies
    |theta-dot_i| >= ``coarse_speed`` and the platforms' angular speed |omega| >=
    ``coarse_omega``; a calm period is integrated with ``coarse_substeps`` sub-steps, any
    other with ``substeps``. With ``coarse_substeps`` = 0 every period gets ``substeps``.

    The thresholds of :func:`ctrl.rig.true_rig.default_plant_config` and the accuracy they give
    are in ``docs/true-rig.md`` (section Sub-steps).
    """
    return plant_readout(cfg, q, qd)[1]


def plant_readout(cfg: PlantConfig, q, qd):
    """Screw angles (3,) [rad] at q and the sub-step count of :func:`plant_substeps`.

    One kinematics evaluation serves both (the encoders read the screw angles at the start of
    the period whose sub-steps are being chosen).
    """
    k = kinematics(cfg.params, q, qd, jnp.zeros_like(q))
    theta, thd = screw_angles(cfg.params, k.L[..., 0, :]), screw_angles(cfg.params, k.Ld)
    if cfg.coarse_substeps == 0:
        return theta, jnp.asarray(cfg.substeps, dtype=jnp.int32)
    calm = (jnp.min(jnp.abs(thd)) >= cfg.coarse_speed) & (
        jnp.sqrt(jnp.sum(k.omega**2)) >= cfg.coarse_omega)
    return theta, jnp.where(calm, cfg.coarse_substeps, cfg.substeps).astype(jnp.int32)


def plant_init(cfg: PlantConfig, q0, qd0, load0) -> PlantState:
    """Plant state at a reference start (q0, qd0): the rig is already running the cycle.

    Args:
        cfg: plant configuration.
        q0, qd0: (3,) initial gait angles [rad] and rates [rad/s].
        load0: () [N] initial axial load.

    Returns:
        :class:`PlantState` with the LuGre bristles in their steady state for the initial
        screw rates (zero otherwise) and no pending command (zeros: the first ``delay``
        periods apply zero torque).
    """
    q0 = jnp.asarray(q0, dtype=jnp.float64)
    qd0 = jnp.asarray(qd0, dtype=jnp.float64)
    z = jnp.zeros(3)
    if cfg.friction_law == "lugre":
        lp = _lugre_params(cfg.params, cfg)
        _, thd = screw_state(cfg.params, q0, qd0)
        g = lp.fc + (lp.fs - lp.fc) * jnp.exp(-((thd / lp.vs) ** 2))
        z = jnp.tanh(thd / cfg.sign_width) * g / lp.sigma0
    t0 = None if cfg.drift is None else jnp.asarray(0.0, dtype=jnp.float64)
    return PlantState(q=q0, qd=qd0, z=z, load=jnp.asarray(load0, dtype=jnp.float64),
                      pending=jnp.zeros((cfg.delay, 3)), t=t0)


def plant_at(cfg: PlantConfig, t) -> PlantConfig:
    """The rig at test time t () [s]: ``cfg`` with its friction drifted
    (:func:`ctrl.rig.drift.drifted_params`) and no drift of its own; ``cfg`` itself when it
    has no drift."""
    if cfg.drift is None:
        return cfg
    return dataclasses.replace(cfg, params=drifted_params(cfg.params, cfg.drift, t), drift=None)


def plant_step(cfg: PlantConfig, state: PlantState, tau_cmd, load_ref, xi, dt, n_sub=None):
    """Advance the rig by one control period dt [s] with the command tau_cmd (3,) [N m].

    Args:
        cfg: plant configuration.
        state: plant state at t_k.
        tau_cmd: (3,) [N m] controller command computed at t_k.
        load_ref: () [N] the profile's load at t_k (the loading system's set point).
        xi: () standard-normal draw of this period (the hydraulic noise), drawn by the
            caller so that a run can draw all its periods at once.
        dt: [s] control period.
        n_sub: () int, the period's sub-steps if already known (:func:`plant_readout`);
            None: :func:`plant_substeps` of the state.

    Returns:
        (state at t_k+1, :class:`PlantSample` of the period).

    With ``cfg.drift`` the period is integrated with the friction of :func:`plant_at` at
    ``state.t`` and the clock advances by dt.
    """
    t1 = None
    if cfg.drift is not None:
        t1 = state.t + dt
        cfg = plant_at(cfg, state.t)
    cmd = jnp.clip(tau_cmd, -cfg.torque_limit, cfg.torque_limit)
    if cfg.delay == 0:
        tau, pending = cmd, state.pending
    else:
        tau = state.pending[0]
        pending = jnp.concatenate([state.pending[1:], cmd[None]], axis=0)
    if n_sub is None:
        n_sub = plant_substeps(cfg, state.q, state.qd)
    q1, qd1, z1, qdd0 = plant_integrate(
        cfg, state.q, state.qd, state.z, tau, state.load, dt, n_sub)
    decay = jnp.exp(-dt / cfg.hydraulic_tau)
    kick = cfg.hydraulic_noise * jnp.sqrt(-jnp.expm1(-2 * dt / cfg.hydraulic_tau))
    load1 = load_ref + (state.load - load_ref) * decay + kick * xi
    load1 = jnp.maximum(load1, 0.0)
    sample = PlantSample(q=state.q, qd=state.qd, qdd=qdd0, load=state.load, tau=tau, z=state.z)
    return PlantState(q=q1, qd=qd1, z=z1, load=load1, pending=pending, t=t1), sample
