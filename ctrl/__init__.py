"""hipsim.ctrl: the simulated rig, sensors, controllers, gain design and closed-loop simulation.

Builds on the model in ``ident``; never imported by it. Modules: ``types`` (Measurement,
Reference, Controller), ``plant`` and ``sensors`` (the simulated rig), ``true_rig`` (its
calibrated default parameters), ``collect`` (the data-collection PD), ``estimators`` (online
rate estimation), ``controllers`` (PD, augmented PD, computed torque), ``gains``
(python-control design), ``simulate`` (closed loop in ``lax.scan``), ``metrics``.
"""

import jax

import ident  # noqa: F401  (before any computation: hipsim's XLA options, ident.xla_options)

jax.config.update("jax_enable_x64", True)

from ctrl.controllers import (  # noqa: E402
    augmented_friction,
    augmented_oracle,
    augmented_pd,
    augmented_rigid,
    computed_torque_friction,
    computed_torque_oracle,
    computed_torque_rigid,
    controller_bank,
    plain_pd,
    plain_workspace_pd,
)
from ctrl.gains import GainDesign, design_gains  # noqa: E402
from ctrl.metrics import TrackingMetrics, metrics_from_sim, tracking_metrics  # noqa: E402
from ctrl.plant import PlantConfig  # noqa: E402
from ctrl.sensors import SensorConfig  # noqa: E402
from ctrl.simulate import SimResult, simulate, simulate_batch, to_runlog  # noqa: E402
from ctrl.true_rig import default_plant_config, default_true_params  # noqa: E402
from ctrl.types import Controller, Measurement, Reference  # noqa: E402

__all__ = [
    "Controller",
    "GainDesign",
    "Measurement",
    "PlantConfig",
    "Reference",
    "SensorConfig",
    "SimResult",
    "TrackingMetrics",
    "augmented_friction",
    "augmented_oracle",
    "augmented_pd",
    "augmented_rigid",
    "computed_torque_friction",
    "computed_torque_oracle",
    "computed_torque_rigid",
    "controller_bank",
    "default_plant_config",
    "default_true_params",
    "design_gains",
    "metrics_from_sim",
    "plain_pd",
    "plain_workspace_pd",
    "simulate",
    "simulate_batch",
    "to_runlog",
    "tracking_metrics",
]
