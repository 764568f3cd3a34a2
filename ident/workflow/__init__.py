"""From a run log to fitted models: derivatives, cutoff choice, torque gains, the library path.

May import ``ident.core``, ``ident.model``, ``ident.logs`` and ``ident.fit``.
"""

from ident.workflow.signal import (
    ident_data_from_log as ident_data_from_log,
)
