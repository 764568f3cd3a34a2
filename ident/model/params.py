"""The one parameter pytree of the 2(3PUS+S) manipulator.

:class:`Params` (SI array leaves, paper Tables 1 and 2) and its static :class:`Conventions`,
shared by ``ident`` and ``ctrl``. See docs/model.md, section "ident.model.params".
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Conventions",
    "Params",
    "default_params",
    "FIELD_DOCS",
    "ASSUMED_FIELDS",
]


@dataclass(frozen=True)
class Conventions:
    """Static conventions (hashable; part of the pytree's structure, not its leaves).

    Attributes:
        joint_angles_deg: angles phi_i [deg] of the base joints A_i and of the platform
            joints a_ji (same angles in the platform frame), shape (3,).
        home_offset_deg: rotation about world Z [deg] applied before the gait rotation,
            R = Rz(offset) Rz(gamma) Ry(beta) Rx(alpha). 30 deg as in the paper; 0 deg is the
            singular pose.
        gait_signs: signs (s_FE, s_AA, s_IER) mapping gait angles to (alpha, beta, gamma):
            alpha = s_FE FE, beta = s_AA AA, gamma = s_IER IER. Default (-1, +1, +1).
        lever_model: "spin_free_mean": the lever has no spin about its own axis and its
            transverse inertia is the mean of I_xx and I_yy (an energy-consistent rigid body;
            the paper's I_xx != I_yy with no spin is not). The only model implemented.
    """

    joint_angles_deg: tuple[float, float, float] = (-60.0, 60.0, 180.0)
    home_offset_deg: float = 30.0
    gait_signs: tuple[float, float, float] = (-1.0, 1.0, 1.0)
    lever_model: str = "spin_free_mean"

    def __post_init__(self):
        if self.lever_model != "spin_free_mean":
            raise ValueError(
                f"Conventions.lever_model: expected 'spin_free_mean', got {self.lever_model!r}"
            )
        if len(self.joint_angles_deg) != 3 or len(self.gait_signs) != 3:
            raise ValueError("Conventions: joint_angles_deg and gait_signs need 3 entries each")


# name -> (unit, shape, doc). The single source of truth for docs, JSON units and validation.
FIELD_DOCS: dict[str, tuple[str, tuple[int, ...], str]] = {
    # geometry (Table 1)
    "lever_length": ("m", (), "joint lever length l (U-joint centre to S-joint centre)"),
    "platform_radius": ("m", (), "radius e of the platform joint circle"),
    "base_radius": ("m", (), "radius E of the base joint (lead screw) circle"),
    "heights": ("m", (2,), "heights h_j of the platform rotation centres o_j, (upper, lower)"),
    "screw_lead": ("m", (), "lead p of the lead screws (slider travel per screw revolution)"),
    "gravity": ("m/s^2", (), "gravitational acceleration g (acts along -Z)"),
    # inertia (Table 2)
    "lever_mass": ("kg", (), "mass m_l of one joint lever, centre of mass at mid-length"),
    "lever_inertia": (
        "kg m^2",
        (3,),
        "principal inertia (I_xx, I_yy, I_zz) of one lever about its centre, z along the lever",
    ),
    "slider_mass": ("kg", (), "mass m_L of one slider (U-joint included)"),
    "screw_inertia": ("kg m^2", (), "rotor + lead-screw inertia I_L about the screw axis"),
    "platform_inertia": (
        "kg m^2",
        (3,),
        "principal inertia (I_xx, I_yy, I_zz) of one moving platform about its rotation centre,"
        " platform frame",
    ),
    "platform_mass": (
        "kg",
        (),
        "mass m_m of one moving platform (ASSUMED: not given in the paper). Its centre of mass is"
        " at the rotation centre, so it acts only through the thrust-bearing friction of eq. 16",
    ),
    # eq. 16 friction
    "hip_radius": ("m", (), "radius r_h of the artificial hip joint head"),
    "hip_mu": ("1", (), "friction factor mu_h of the hip joint"),
    "thrust_radius": ("m", (), "radius r_t of the thrust ball bearing"),
    "thrust_mu": ("1", (), "friction factor mu_t of the thrust ball bearing"),
    "omega_width": (
        "rad/s",
        (),
        "smoothing width w of the unit direction omega/sqrt(|omega|^2 + w^2) used for eq. 16 and"
        " the spherical/universal joint Coulomb moments",
    ),
    # joint friction the paper declares but does not quantify (zero in its configuration)
    "spherical_coulomb": ("N m", (), "Coulomb moment of each spherical joint a_ji"),
    "spherical_viscous": ("N m s/rad", (), "viscous coefficient of each spherical joint a_ji"),
    "universal_coulomb": ("N m", (), "Coulomb moment of each universal joint b_ji"),
    "universal_viscous": ("N m s/rad", (), "viscous coefficient of each universal joint b_ji"),
    "slider_coulomb": ("N", (3,), "Coulomb force of the two sliders on screw i together"),
    "slider_viscous": ("N s/m", (3,), "viscous coefficient of the two sliders on screw i together"),
    "slider_width": ("m/s", (), "smooth-sign width v_s of the slider Coulomb law tanh(v/v_s)"),
    "screw_coulomb": ("N m", (3,), "Coulomb torque of screw i (nut, bearings), motor side"),
    "screw_viscous": ("N m s/rad", (3,), "viscous coefficient of screw i, motor side"),
    "screw_width": ("rad/s", (), "smooth-sign width w_s of the screw Coulomb law tanh(w/w_s)"),
    "screw_stribeck": (
        "N m",
        (3,),
        "static breakaway torque of screw i above its Coulomb level (Stribeck; plant only)",
    ),
    "screw_stribeck_velocity": ("rad/s", (), "Stribeck characteristic velocity of the screws"),
}

ASSUMED_FIELDS = ("platform_mass",)


def _leaf(default):
    return field(default=default)


@dataclass(frozen=True)
class Params:
    """Parameters of the 2(3PUS+S) manipulator (SI units; see ``FIELD_DOCS`` for each field).

    Every field below is a float64 JAX array leaf with the unit and shape given in
    :data:`FIELD_DOCS`; ``conv`` is static metadata. Build with :func:`default_params` and
    change with :meth:`replace`.
    """

    lever_length: jax.Array
    platform_radius: jax.Array
    base_radius: jax.Array
    heights: jax.Array
    screw_lead: jax.Array
    gravity: jax.Array
    lever_mass: jax.Array
    lever_inertia: jax.Array
    slider_mass: jax.Array
    screw_inertia: jax.Array
    platform_inertia: jax.Array
    platform_mass: jax.Array
    hip_radius: jax.Array
    hip_mu: jax.Array
    thrust_radius: jax.Array
    thrust_mu: jax.Array
    omega_width: jax.Array
    spherical_coulomb: jax.Array
    spherical_viscous: jax.Array
    universal_coulomb: jax.Array
    universal_viscous: jax.Array
    slider_coulomb: jax.Array
    slider_viscous: jax.Array
    slider_width: jax.Array
    screw_coulomb: jax.Array
    screw_viscous: jax.Array
    screw_width: jax.Array
    screw_stribeck: jax.Array
    screw_stribeck_velocity: jax.Array
    conv: Conventions = dataclasses.field(default=Conventions(), metadata={"static": True})

    def replace(self, **changes) -> Params:
        """Return a copy with some fields changed (values converted to float64 arrays)."""
        unknown = set(changes) - set(FIELD_DOCS) - {"conv"}
        if unknown:
            raise ValueError(f"Params.replace: unknown field(s) {sorted(unknown)}")
        conv = {k: v for k, v in changes.items() if k == "conv"}
        leaves = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in changes.items() if k != "conv"}
        return dataclasses.replace(self, **leaves, **conv)

    def to_dict(self) -> dict[str, np.ndarray]:
        """Leaves as numpy arrays, keyed by field name."""
        return {k: np.asarray(getattr(self, k)) for k in FIELD_DOCS}

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(FIELD_DOCS)


jax.tree_util.register_dataclass(
    Params, data_fields=list(FIELD_DOCS), meta_fields=["conv"]
)


# The paper's values (Tables 1 and 2), converted to SI.
PAPER_VALUES: dict[str, object] = {
    "lever_length": 0.328,
    "platform_radius": 0.144,
    "base_radius": 0.265,
    "heights": [0.899, 0.490],
    "screw_lead": 0.010,
    "gravity": 9.8,
    "lever_mass": 1.43,
    "lever_inertia": [26395.81e-6, 26339.29e-6, 480.07e-6],
    "slider_mass": 3.00,
    "screw_inertia": 54.91e-6,
    "platform_inertia": [248030.50e-6, 249940.25e-6, 386502.35e-6],
    "platform_mass": 20.0,
    "hip_radius": 0.015,
    "hip_mu": 0.095,
    "thrust_radius": 0.064,
    "thrust_mu": 0.025,
    "omega_width": 1e-2,
    "spherical_coulomb": 0.0,
    "spherical_viscous": 0.0,
    "universal_coulomb": 0.0,
    "universal_viscous": 0.0,
    "slider_coulomb": [0.0, 0.0, 0.0],
    "slider_viscous": [0.0, 0.0, 0.0],
    "slider_width": 1e-3,
    "screw_coulomb": [0.0, 0.0, 0.0],
    "screw_viscous": [0.0, 0.0, 0.0],
    "screw_width": 0.5,
    "screw_stribeck": [0.0, 0.0, 0.0],
    "screw_stribeck_velocity": 5.0,
}


def default_params(conv: Conventions | None = None) -> Params:
    """The paper's configuration in SI units.

    Only eq. 16 friction (hip joint + thrust bearing) is active; the spherical, universal,
    slider and screw friction the paper declares are present and zero. ``platform_mass`` is
    an assumption (20 kg), see :data:`ASSUMED_FIELDS`.

    Smooth-sign widths (documented choices, not paper values): ``omega_width`` 0.01 rad/s
    (0.6 deg/s, far below the ~1 rad/s platform rates of the ISO cycle), ``screw_width``
    0.5 rad/s on the screw angle rate (0.8 mm/s of slider travel against peak rates of
    ~270 mm/s), ``slider_width`` 1 mm/s.

    >>> p = default_params()
    >>> float(p.lever_length)
    0.328
    """
    leaves = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in PAPER_VALUES.items()}
    return Params(**leaves, conv=conv or Conventions())
