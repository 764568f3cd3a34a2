"""Tracking metrics and the controller comparison on the simulated rig.

May import ``ident``, ``ctrl.rig`` and ``ctrl.control``.
"""

from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "ComparisonResult": "ctrl.compare.comparison",
    "UncertaintySpread": "ctrl.compare.comparison",
    "run_comparison": "ctrl.compare.comparison",
    "warm_comparison": "ctrl.compare.comparison",
    "program_design": "ctrl.compare.comparison",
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
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ctrl.compare", globals(), _EXPORTS)
