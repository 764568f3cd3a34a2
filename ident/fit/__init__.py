"""Fitting identification data: IdentData, identifiability, solvers, results, export.

May import ``ident.core`` and ``ident.model``.
"""

from ident.fit.data import (
    IdentData as IdentData,
)
from ident.fit.driver import (
    identify as identify,
)
from ident.fit.export import export_fit as export_fit
from ident.fit.export import load_fit as load_fit
from ident.fit.feedforward import (
    feedforward_table as feedforward_table,
)
from ident.fit.result import (
    FitResult as FitResult,
)
