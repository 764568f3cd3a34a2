"""The simulated rig: plant, sensors, data-collection PD, closed-loop simulation, true rig.

May import ``ident``.
"""

from ctrl.rig.closed_loop import SimResult as SimResult
from ctrl.rig.closed_loop import simulate as simulate
from ctrl.rig.closed_loop import simulate_batch as simulate_batch
from ctrl.rig.closed_loop import to_runlog as to_runlog
from ctrl.rig.generate import generate_log as generate_log
from ctrl.rig.plant import PlantConfig as PlantConfig
from ctrl.rig.sensors import SensorConfig as SensorConfig
from ctrl.rig.true_rig import default_collector as default_collector
from ctrl.rig.true_rig import default_plant_config as default_plant_config
from ctrl.rig.true_rig import default_true_params as default_true_params
from ctrl.rig.types import Controller as Controller
from ctrl.rig.types import Measurement as Measurement
from ctrl.rig.types import Reference as Reference
