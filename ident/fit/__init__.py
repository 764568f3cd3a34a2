"""Fitting identification data: IdentData, identifiability, solvers, results, export.

May import ``ident.core`` and ``ident.model``.
"""

from ident.fit.codes import IdentCode as IdentCode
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
from ident.fit.result import FitResult as FitResult
from ident.fit.result import Prior as Prior
from ident.fit.solvers import SOLVERS as SOLVERS
from ident.fit.solvers import Adam as Adam
from ident.fit.solvers import LeastSquares as LeastSquares
from ident.fit.solvers import LevenbergMarquardt as LevenbergMarquardt
from ident.fit.solvers import Solver as Solver
from ident.fit.solvers import WeightedLeastSquares as WeightedLeastSquares
from ident.fit.solvers import solver_from_name as solver_from_name
