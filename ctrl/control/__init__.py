"""Controllers as pure init/update pieces, rate estimators, and python-control gain design.

May import ``ident`` and ``ctrl.rig`` (its signal types).
"""

from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "augmented_friction": "ctrl.control.controllers",
    "augmented_oracle": "ctrl.control.controllers",
    "augmented_pd": "ctrl.control.controllers",
    "augmented_rigid": "ctrl.control.controllers",
    "computed_torque_friction": "ctrl.control.controllers",
    "computed_torque_oracle": "ctrl.control.controllers",
    "computed_torque_rigid": "ctrl.control.controllers",
    "controller_bank": "ctrl.control.controllers",
    "plain_pd": "ctrl.control.controllers",
    "plain_workspace_pd": "ctrl.control.controllers",
    "GainDesign": "ctrl.control.gains",
    "design_gains": "ctrl.control.gains",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ctrl.control", globals(), _EXPORTS)
