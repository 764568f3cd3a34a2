"""The version of the installed hipsim, without importing JAX (``hipsim --version``).

``ident.core.version.software_version`` gives the same string, but importing ``ident`` starts
JAX; the CLI's parser and ``experiments.__version__`` must stay light, so even
``importlib.metadata`` (tens of ms) is imported only when the version is asked for.
"""

from __future__ import annotations

import functools

__all__ = ["version"]  # and __version__, through the module __getattr__ below


@functools.cache
def version() -> str:
    """Installed hipsim version (``importlib.metadata``), or ``"0+unknown"`` in a bare checkout."""
    import importlib.metadata

    try:
        return importlib.metadata.version("hipsim")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - bare checkout
        return "0+unknown"


def __getattr__(name: str):
    if name == "__version__":  # computed on first access (PEP 562)
        return version()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
