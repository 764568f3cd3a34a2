"""System identification through the closed loop: output error on the simulated rig model.

``ctrl.sysid`` sits on ``ctrl.rig`` because an output-error fit simulates the model under the
controller that collected the log (the collection PD of ``ctrl.rig.collect``) with the rig's
integrator (``ctrl.rig.plant``); the inverse-model fits stay in ``ident.fit``. See
docs/identification.md, "Output error at the reversals".
"""

from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "OE_STRUCTURES": "ctrl.sysid.output_error",
    "CollectorInfo": "ctrl.sysid.output_error",
    "OEData": "ctrl.sysid.output_error",
    "OEFit": "ctrl.sysid.output_error",
    "OEStructure": "ctrl.sysid.output_error",
    "collector_info": "ctrl.sysid.output_error",
    "fit_output_error": "ctrl.sysid.output_error",
    "oe_data_from_log": "ctrl.sysid.output_error",
    "reversal_windows": "ctrl.sysid.output_error",
    "rollout": "ctrl.sysid.output_error",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ctrl.sysid", globals(), _EXPORTS)
