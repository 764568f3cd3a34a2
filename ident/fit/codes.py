"""Result codes of a fit: one :class:`IdentCode` member per outcome, each with its message.

The integer values are what the solvers return from compiled code and what exports store.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["IdentCode"]


class IdentCode(IntEnum):
    """Result code of :func:`ident.fit.driver.identify`; ``code.message`` says it in words."""

    SUCCESS = (0, "converged")
    MAX_STEPS = (1, "iteration limit reached before the stopping rule was met")
    DIVERGED = (2, "diverged (non-finite or exploding loss); a finite iterate is returned, "
                   "not NaN")
    NONPHYSICAL = (3, "estimate is not physical (a mass, inertia or friction value < 0)")
    FAILED = (4, "solver failure")

    def __new__(cls, value: int, message: str):
        obj = int.__new__(cls, value)
        obj._value_ = value
        obj.message = message
        return obj
