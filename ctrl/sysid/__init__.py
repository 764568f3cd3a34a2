"""System identification through the closed loop: output error on the simulated rig model.

``ctrl.sysid`` sits on ``ctrl.rig`` because an output-error fit simulates the model under the
controller that collected the log (the collection PD of ``ctrl.rig.collect``) with the rig's
integrator (``ctrl.rig.plant``); the inverse-model fits stay in ``ident.fit``. See
docs/identification.md, "Output error at the reversals".
"""

from ctrl.sysid.output_error import (
    OE_STRUCTURES as OE_STRUCTURES,
)
from ctrl.sysid.output_error import (
    CollectorInfo as CollectorInfo,
)
from ctrl.sysid.output_error import (
    OEData as OEData,
)
from ctrl.sysid.output_error import (
    OEFit as OEFit,
)
from ctrl.sysid.output_error import (
    OEStructure as OEStructure,
)
from ctrl.sysid.output_error import (
    collector_info as collector_info,
)
from ctrl.sysid.output_error import (
    fit_output_error as fit_output_error,
)
from ctrl.sysid.output_error import (
    oe_data_from_log as oe_data_from_log,
)
from ctrl.sysid.output_error import (
    reversal_windows as reversal_windows,
)
from ctrl.sysid.output_error import (
    rollout as rollout,
)

__all__ = [
    "OE_STRUCTURES",
    "CollectorInfo",
    "OEData",
    "OEFit",
    "OEStructure",
    "collector_info",
    "fit_output_error",
    "oe_data_from_log",
    "reversal_windows",
    "rollout",
]
