"""Tracking metrics and the controller comparison on the simulated rig.

May import ``ident``, ``ctrl.rig`` and ``ctrl.control``.
"""

from ctrl.compare.metrics import TrackingMetrics as TrackingMetrics
from ctrl.compare.metrics import metrics_from_sim as metrics_from_sim
from ctrl.compare.metrics import tracking_metrics as tracking_metrics
