"""From a run log to fitted models: derivatives, cutoff choice, torque gains, the library path.

May import ``ident.core``, ``ident.model``, ``ident.logs`` and ``ident.fit``.
"""

from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "IdentifyRun": "ident.workflow.identify_run",
    "identify_log": "ident.workflow.identify_run",
    "PrepConfig": "ident.workflow.prepare",
    "prepare_data": "ident.workflow.prepare",
    "ident_data_from_log": "ident.workflow.signal",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ident.workflow", globals(), _EXPORTS)
