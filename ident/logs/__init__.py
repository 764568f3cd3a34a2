"""Run logs: the format (CSV/Parquet + JSON sidecar), its validation, and TDMS import.

May import ``ident.core``.
"""

from ident.logs.runlog import RunLog as RunLog
from ident.logs.runlog import make_meta as make_meta
from ident.logs.runlog import read_log as read_log
from ident.logs.runlog import validate_log as validate_log
from ident.logs.runlog import write_log as write_log
from ident.logs.tdms import (
    import_tdms as import_tdms,
)
from ident.logs.validate import LogFormatError as LogFormatError
from ident.logs.validate import ValidationLimits as ValidationLimits
