"""Run logs: the format (CSV/Parquet + JSON sidecar), its validation, and TDMS import.

May import ``ident.core``.
"""

from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "RunLog": "ident.logs.runlog",
    "make_meta": "ident.logs.runlog",
    "read_log": "ident.logs.runlog",
    "validate_log": "ident.logs.runlog",
    "write_log": "ident.logs.runlog",
    "import_tdms": "ident.logs.tdms",
    "LogFormatError": "ident.logs.validate",
    "ValidationLimits": "ident.logs.validate",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ident.logs", globals(), _EXPORTS)
