"""hipsim.ctrl: the simulated rig, controllers, gain design, closed-loop simulation, comparison.

Builds on ``ident``, never imported by it. Sub-packages, each importing only those before it:
``rig``, ``control``, ``compare``; ``sysid`` (output-error identification through the
closed loop) imports only ``rig``.
"""

import ident  # noqa: F401  (hipsim's JAX settings before anything computes)
from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "ComparisonResult": "ctrl.compare.comparison",
    "UncertaintySpread": "ctrl.compare.comparison",
    "run_comparison": "ctrl.compare.comparison",
    "draws_from_covariance": "ctrl.compare.draws",
    "draws_from_fit": "ctrl.compare.draws",
    "load_identified": "ctrl.compare.draws",
    "parameter_draws": "ctrl.compare.draws",
    "TrackingMetrics": "ctrl.compare.metrics",
    "metrics_from_sim": "ctrl.compare.metrics",
    "tracking_metrics": "ctrl.compare.metrics",
    "comparison_table": "ctrl.compare.summary",
    "format_comparison": "ctrl.compare.summary",
    "headline": "ctrl.compare.summary",
    "DEFAULT_VARIANTS": "ctrl.compare.variants",
    "TARGETS": "ctrl.compare.variants",
    "VARIANTS": "ctrl.compare.variants",
    "augmented_adaptive": "ctrl.control.adaptive",
    "augmented_drift_oracle": "ctrl.control.adaptive",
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
    "SimResult": "ctrl.rig.closed_loop",
    "simulate": "ctrl.rig.closed_loop",
    "simulate_batch": "ctrl.rig.closed_loop",
    "to_runlog": "ctrl.rig.closed_loop",
    "DriftConfig": "ctrl.rig.drift",
    "drift_preset": "ctrl.rig.drift",
    "check_profile_workspace": "ctrl.rig.generate",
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
    "OE_STRUCTURES": "ctrl.sysid.output_error",
    "fit_output_error": "ctrl.sysid.output_error",
    "ReversalRun": "ctrl.sysid.reversal",
    "identify_reversals": "ctrl.sysid.reversal",
    "simulate_validation": "ctrl.sysid.reversal",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ctrl", globals(), _EXPORTS)
