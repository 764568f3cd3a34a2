"""From a run log to fitted models: derivatives, cutoff choice, torque gains, the library path.

May import ``ident.core``, ``ident.model``, ``ident.logs`` and ``ident.fit``.
"""

from ident.workflow.identify_run import IdentifyRun as IdentifyRun
from ident.workflow.identify_run import identify_log as identify_log
from ident.workflow.prepare import PrepConfig as PrepConfig
from ident.workflow.prepare import prepare_data as prepare_data
from ident.workflow.signal import (
    ident_data_from_log as ident_data_from_log,
)
