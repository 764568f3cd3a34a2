"""Fitting identification data: IdentData, identifiability, solvers, results, export.

May import ``ident.core`` and ``ident.model``.
"""

from ident.core.lazy import lazy_facade as _lazy_facade

_EXPORTS = {  # exported name: the module that defines it (imported on first use)
    "IdentCode": "ident.fit.codes",
    "IdentData": "ident.fit.data",
    "identify": "ident.fit.driver",
    "export_fit": "ident.fit.export",
    "load_fit": "ident.fit.export",
    "feedforward_table": "ident.fit.feedforward",
    "FitResult": "ident.fit.result",
    "Prior": "ident.fit.result",
    "SOLVERS": "ident.fit.solvers",
    "Adam": "ident.fit.solvers",
    "LeastSquares": "ident.fit.solvers",
    "LevenbergMarquardt": "ident.fit.solvers",
    "Solver": "ident.fit.solvers",
    "WeightedLeastSquares": "ident.fit.solvers",
    "solver_from_name": "ident.fit.solvers",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = _lazy_facade("ident.fit", globals(), _EXPORTS)
