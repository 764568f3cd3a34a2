"""Lazy package facades (PEP 562): ``ident.X`` imports X's module on first use.

A facade such as ``ident`` re-exports names from its sub-packages. Importing them all
eagerly made every ``import ident`` pay for every sub-package (the design optimiser,
filterpy through the derivative smoothers, the solvers): 3.2 s on the 2-core machine, of
which a command like ``hipsim track`` needs about half. :func:`lazy_facade` gives a
package's ``__getattr__`` and ``__dir__`` that import a name's module when the name is
first looked up (``ident.read_log``, ``from ident import read_log``) and cache it in the
package, and that import a sub-package on ``ident.model`` as eager imports used to make
available. Importing a module inside the package (``import ident.track.stream``) runs the
facade's module body only, which imports nothing but what it names eagerly.
"""

from __future__ import annotations

import importlib
import importlib.util

__all__ = ["lazy_facade"]


def lazy_facade(package: str, namespace: dict, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for the package ``package`` whose module globals are
    ``namespace``.

    Args:
        package: the package's name (``"ident"``).
        namespace: its ``globals()`` (resolved names are stored there, so the second
            lookup is a plain attribute).
        exports: {exported name: module that defines it}. Any other name that is a module
            or sub-package of ``package`` is imported on attribute access (``ident.model``,
            ``ident.model.params``), as the eager imports used to make it available.

    Returns:
        The two functions to assign to the package's ``__getattr__`` and ``__dir__``.
    """
    def __getattr__(name: str):
        module = exports.get(name)
        if module is not None:
            value = getattr(importlib.import_module(module), name)
        elif not name.startswith("__") and importlib.util.find_spec(f"{package}.{name}"):
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
