"""The controller variants of the comparison, the headline's targets and platform.

Each variant builds a controller from the identified parameters, the true ones (the
oracles) and one :class:`ctrl.control.gains.GainDesign` shared by every variant.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ctrl.control import controllers as C
from ctrl.control.gains import GainDesign
from ident.model.params import Params

__all__ = ["VARIANTS", "DEFAULT_VARIANTS", "IDENTIFIED", "TARGETS", "PLATFORM"]

# name -> builder(identified, true_params, design): (a), (b), (c) and extra baselines
VARIANTS: dict[str, Callable[[Params, Params, GainDesign], Any]] = {
    "plain-pd": lambda p, t, d: C.plain_pd(p, d),
    "workspace-pd": lambda p, t, d: C.plain_workspace_pd(p, d),
    "augmented-rigid": lambda p, t, d: C.augmented_rigid(p, d),  # (a)
    "augmented-friction": lambda p, t, d: C.augmented_friction(p, d),  # (b)
    "augmented-oracle": lambda p, t, d: C.augmented_oracle(t, d),  # (c)
    "computed-torque-friction": lambda p, t, d: C.computed_torque_friction(p, d),
    "computed-torque-rigid": lambda p, t, d: C.computed_torque_rigid(p, d),
    "computed-torque-oracle": lambda p, t, d: C.computed_torque_oracle(t, d),
}
DEFAULT_VARIANTS = ("plain-pd", "workspace-pd", "augmented-rigid", "augmented-friction",
                    "augmented-oracle", "computed-torque-friction")
IDENTIFIED = "augmented-friction"
TARGETS = {"plain_over_identified": 5.0, "rigid_over_identified": 2.0,
           "identified_over_oracle": 1.2}
"""The targets: plain / (b) >= 5, (a) / (b) >= 2, (b) / (c) <= 1.2 (RMS error)."""
PLATFORM = 1  # the controlled platform m2 (paper); its row gives the headline
