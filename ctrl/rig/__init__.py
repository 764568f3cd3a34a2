"""The simulated rig: plant, sensors, data-collection PD, closed-loop simulation, true rig.

May import ``ident``.
"""

from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "SimResult": "ctrl.rig.closed_loop",
    "simulate": "ctrl.rig.closed_loop",
    "simulate_batch": "ctrl.rig.closed_loop",
    "to_runlog": "ctrl.rig.closed_loop",
    "generate_log": "ctrl.rig.generate",
    "generate_logs": "ctrl.rig.generate",
    "PlantConfig": "ctrl.rig.plant",
    "SensorConfig": "ctrl.rig.sensors",
    "default_collector": "ctrl.rig.true_rig",
    "default_plant_config": "ctrl.rig.true_rig",
    "default_true_params": "ctrl.rig.true_rig",
    "Controller": "ctrl.rig.types",
    "Measurement": "ctrl.rig.types",
    "Reference": "ctrl.rig.types",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ctrl.rig", globals(), _EXPORTS)
