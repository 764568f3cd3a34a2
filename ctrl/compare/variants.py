"""The controller variants of the comparison, the headline's targets and platform.

Each variant builds a controller from the identified parameters, the true ones (the
oracles) and one :class:`ctrl.control.gains.GainDesign` shared by every variant; the LuGre
variants (:data:`VARIANT_INPUTS`) take further keyword inputs, and :func:`build_variant`
passes each builder what it takes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ctrl.control import controllers as C
from ctrl.control.adaptive import augmented_adaptive, augmented_drift_oracle
from ctrl.control.friction_observer import LuGreModel
from ctrl.control.gains import GainDesign
from ctrl.rig.plant import PlantConfig
from ident.model.params import Params

__all__ = ["VARIANTS", "VARIANT_INPUTS", "DEFAULT_VARIANTS", "IDENTIFIED", "TARGETS",
           "PLATFORM", "build_variant", "check_variant_inputs"]

# name -> builder(identified, true_params, design, **inputs): (a), (b), (c) and extra
# baselines; ``inputs`` are the keywords of VARIANT_INPUTS[name] (none for most)
VARIANTS: dict[str, Callable[..., Any]] = {
    "plain-pd": lambda p, t, d: C.plain_pd(p, d),
    "workspace-pd": lambda p, t, d: C.plain_workspace_pd(p, d),
    "augmented-rigid": lambda p, t, d: C.augmented_rigid(p, d),  # (a)
    "augmented-friction": lambda p, t, d: C.augmented_friction(p, d),  # (b)
    "augmented-oracle": lambda p, t, d: C.augmented_oracle(t, d),  # (c)
    "computed-torque-friction": lambda p, t, d: C.computed_torque_friction(p, d),
    "computed-torque-rigid": lambda p, t, d: C.computed_torque_rigid(p, d),
    "computed-torque-oracle": lambda p, t, d: C.computed_torque_oracle(t, d),
    "augmented-lugre": lambda p, t, d, *, identified_lugre: C.augmented_lugre(
        p, identified_lugre, d),
    "augmented-lugre-oracle": lambda p, t, d, *, true_plant: C.augmented_lugre_oracle(
        true_plant, d),
    # the drifting rig (hipsim compare --drift): online estimates, and the drifting truth
    "augmented-adaptive": lambda p, t, d: augmented_adaptive(p, d),
    "augmented-drift-oracle": lambda p, t, d, *, drift_plant: augmented_drift_oracle(
        drift_plant, d),
}
VARIANT_INPUTS: dict[str, tuple[str, ...]] = {
    "augmented-lugre": ("identified_lugre",),
    "augmented-lugre-oracle": ("true_plant",),
    "augmented-drift-oracle": ("drift_plant",),
}
"""The keyword inputs a builder takes beyond (identified, true_params, design):
``identified_lugre`` (a :class:`ctrl.control.friction_observer.LuGreModel`, the identified
sigma0, sigma1) and ``true_plant`` (the rig's :class:`ctrl.rig.plant.PlantConfig`, whose
``friction_law`` must be ``"lugre"``: its true sigma0, sigma1 and ``params``) and
``drift_plant`` (the rig's :class:`ctrl.rig.plant.PlantConfig`, any law, with or without a
``drift``: the truth the drifting oracle follows)."""
DEFAULT_VARIANTS = ("plain-pd", "workspace-pd", "augmented-rigid", "augmented-friction",
                    "augmented-oracle", "computed-torque-friction")
IDENTIFIED = "augmented-friction"
TARGETS = {"plain_over_identified": 5.0, "rigid_over_identified": 2.0,
           "identified_over_oracle": 1.2}
"""The targets: plain / (b) >= 5, (a) / (b) >= 2, (b) / (c) <= 1.2 (RMS error)."""
PLATFORM = 1  # the controlled platform m2 (paper); its row gives the headline


def check_variant_inputs(variants, *, identified_lugre: LuGreModel | None,
                         friction_law: str | None) -> None:
    """Check that every variant in ``variants`` has the inputs it needs.

    Args:
        variants: names from :data:`VARIANTS`.
        identified_lugre: the identified LuGre model, or None.
        friction_law: the rig's ``PlantConfig.friction_law`` (None: not checked).

    Raises:
        ValueError: ``"augmented-lugre"`` without ``identified_lugre``, or
            ``"augmented-lugre-oracle"`` on a rig whose friction law is not ``"lugre"``.
    """
    for v in variants:
        need = VARIANT_INPUTS.get(v, ())
        if "identified_lugre" in need and identified_lugre is None:
            raise ValueError(f"variant {v!r} needs identified_lugre (a ctrl.control."
                             "friction_observer.LuGreModel of the identified sigma0, sigma1)")
        if "true_plant" in need and friction_law not in (None, "lugre"):
            raise ValueError(f"variant {v!r} needs a rig with friction_law 'lugre' (its true "
                             f"LuGre model); this rig's friction_law is {friction_law!r}")


def build_variant(name: str, identified: Params, true_params: Params, design: GainDesign, *,
                  identified_lugre: LuGreModel | None = None,
                  true_plant: PlantConfig | None = None):
    """The controller of variant ``name``, each builder given the inputs it takes.

    Args:
        name: a key of :data:`VARIANTS`.
        identified: the identified parameters.
        true_params: the rig's true parameters (the static oracles).
        design: the gains of every variant.
        identified_lugre: for ``"augmented-lugre"``.
        true_plant: for ``"augmented-lugre-oracle"`` (friction law ``"lugre"``) and
            ``"augmented-drift-oracle"`` (its drift).

    Returns:
        The :class:`ctrl.rig.types.Controller`; a variant without :data:`VARIANT_INPUTS` is
        exactly ``VARIANTS[name](identified, true_params, design)``.

    Raises:
        ValueError: an unknown name or a missing input (:func:`check_variant_inputs`).
    """
    if name not in VARIANTS:
        raise ValueError(f"build_variant: unknown variant {name!r}; expected one of "
                         f"{sorted(VARIANTS)}")
    need = VARIANT_INPUTS.get(name, ())
    if ("true_plant" in need or "drift_plant" in need) and true_plant is None:
        raise ValueError(f"variant {name!r} needs true_plant (the rig's PlantConfig)")
    check_variant_inputs((name,), identified_lugre=identified_lugre,
                         friction_law=None if true_plant is None else true_plant.friction_law)
    inputs = {"identified_lugre": identified_lugre, "true_plant": true_plant,
              "drift_plant": true_plant}
    return VARIANTS[name](identified, true_params, design, **{k: inputs[k] for k in need})
