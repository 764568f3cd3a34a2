"""hipsim.ctrl: the simulated rig, controllers, gain design, closed-loop simulation, comparison.

Builds on ``ident``, never imported by it. Sub-packages, each importing only those before it:
``rig``, ``control``, ``compare``; ``sysid`` (output-error identification through the
closed loop) imports only ``rig``.
"""

import ident  # noqa: F401  (hipsim's JAX settings before anything computes)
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
from ctrl.control.adaptive import augmented_adaptive as augmented_adaptive
from ctrl.control.adaptive import augmented_drift_oracle as augmented_drift_oracle
from ctrl.control.controllers import augmented_friction as augmented_friction
from ctrl.control.controllers import augmented_oracle as augmented_oracle
from ctrl.control.controllers import augmented_pd as augmented_pd
from ctrl.control.controllers import augmented_rigid as augmented_rigid
from ctrl.control.controllers import computed_torque_friction as computed_torque_friction
from ctrl.control.controllers import computed_torque_oracle as computed_torque_oracle
from ctrl.control.controllers import computed_torque_rigid as computed_torque_rigid
from ctrl.control.controllers import controller_bank as controller_bank
from ctrl.control.controllers import plain_pd as plain_pd
from ctrl.control.controllers import plain_workspace_pd as plain_workspace_pd
from ctrl.control.gains import GainDesign as GainDesign
from ctrl.control.gains import design_gains as design_gains
from ctrl.rig.closed_loop import SimResult as SimResult
from ctrl.rig.closed_loop import simulate as simulate
from ctrl.rig.closed_loop import simulate_batch as simulate_batch
from ctrl.rig.closed_loop import to_runlog as to_runlog
from ctrl.rig.drift import DriftConfig as DriftConfig
from ctrl.rig.drift import drift_preset as drift_preset
from ctrl.rig.generate import check_profile_workspace as check_profile_workspace
from ctrl.rig.generate import generate_log as generate_log
from ctrl.rig.plant import PlantConfig as PlantConfig
from ctrl.rig.sensors import SensorConfig as SensorConfig
from ctrl.rig.true_rig import default_collector as default_collector
from ctrl.rig.true_rig import default_plant_config as default_plant_config
from ctrl.rig.true_rig import default_true_params as default_true_params
from ctrl.rig.types import Controller as Controller
from ctrl.rig.types import Measurement as Measurement
from ctrl.rig.types import Reference as Reference
from ctrl.sysid.output_error import OE_STRUCTURES as OE_STRUCTURES
from ctrl.sysid.output_error import fit_output_error as fit_output_error
from ctrl.sysid.reversal import ReversalRun as ReversalRun
from ctrl.sysid.reversal import identify_reversals as identify_reversals
from ctrl.sysid.reversal import simulate_validation as simulate_validation
