"""Tracking metrics and the controller comparison on the simulated rig.

May import ``ident``, ``ctrl.rig`` and ``ctrl.control``.
"""

from ctrl.compare.comparison import ComparisonResult as ComparisonResult
from ctrl.compare.comparison import UncertaintySpread as UncertaintySpread
from ctrl.compare.comparison import run_comparison as run_comparison
from ctrl.compare.draws import draws_from_covariance as draws_from_covariance
from ctrl.compare.draws import draws_from_fit as draws_from_fit
from ctrl.compare.draws import load_identified as load_identified
from ctrl.compare.draws import parameter_draws as parameter_draws
from ctrl.compare.metrics import TrackingMetrics as TrackingMetrics
from ctrl.compare.metrics import metrics_from_sim as metrics_from_sim
from ctrl.compare.metrics import tracking_metrics as tracking_metrics
from ctrl.compare.summary import comparison_table as comparison_table
from ctrl.compare.summary import format_comparison as format_comparison
from ctrl.compare.summary import headline as headline
from ctrl.compare.variants import DEFAULT_VARIANTS as DEFAULT_VARIANTS
from ctrl.compare.variants import TARGETS as TARGETS
from ctrl.compare.variants import VARIANTS as VARIANTS
