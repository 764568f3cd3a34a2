"""The running hipsim's version, as written into every file it produces."""

import functools
import importlib.metadata


@functools.cache
def software_version() -> str:
    """Installed hipsim version (``importlib.metadata``), or ``"0+unknown"`` in a bare checkout."""
    try:
        return importlib.metadata.version("hipsim")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - bare checkout
        return "0+unknown"


def software_info() -> dict:
    """``{"name": "hipsim", "version": ...}``: the ``software`` entry of sidecars and exports."""
    return {"name": "hipsim", "version": software_version()}
