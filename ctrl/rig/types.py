"""Shared types of the closed loop: what sensors give, what the reference is, a controller.

A controller is a pair of pure functions (the optax pattern):

- ``init(ref0: Reference, meas0: Measurement) -> state`` (a pytree), and
- ``update(state, t, meas: Measurement, ref: Reference) -> (tau (3,) [N m], state)``,

run at the control rate inside the closed-loop ``lax.scan``. A controller sees only
:class:`Measurement` (never the true plant state) and the :class:`Reference`.
Variants are composed from small pieces (see ``ctrl.control.controllers``), not flags.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax

__all__ = ["Measurement", "Reference", "Controller"]


class Measurement(NamedTuple):
    """One sample of what the rig's sensors give the controller.

    Attributes:
        theta: (3,) [rad] screw angles from the motor encoders (quantised).
        attitude: (2, 3) [rad] FE, AA, IER of platform 1 and 2 from the AHRS (noise, drift).
        load: () [N] axial load from the load cell.
        tau: (3,) [N m] motor torque measured through the drive current (for logging).
    """

    theta: jax.Array
    attitude: jax.Array
    load: jax.Array
    tau: jax.Array


class Reference(NamedTuple):
    """The reference at one sample: gait angles and their rates, and the load.

    Attributes:
        q, qd, qdd: (3,) [rad, rad/s, rad/s^2] reference FE, AA, IER.
        load: () [N] reference axial load of the profile.
    """

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    load: jax.Array


class Controller(NamedTuple):
    """A controller as two pure functions; ``name`` is a label for reports."""

    init: Callable[[Reference, Measurement], Any]
    update: Callable[[Any, jax.Array, Measurement, Reference], tuple[jax.Array, Any]]
    name: str = "controller"
