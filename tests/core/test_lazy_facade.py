"""The package facades are lazy (``ident.core.lazy``): each exported name is its module's
object, importing a facade imports nothing it does not need, and a wrong name is an error."""

import importlib
import subprocess
import sys

import pytest

FACADES = ("ident", "ident.fit", "ident.logs", "ident.model", "ident.workflow", "ctrl",
           "ctrl.rig", "ctrl.control", "ctrl.compare", "ctrl.sysid")


@pytest.mark.parametrize("facade", FACADES)
def test_every_exported_name_is_its_modules_object(facade):
    pkg = importlib.import_module(facade)
    assert pkg.__all__, facade
    for name in pkg.__all__:
        module = pkg._EXPORTS[name]
        assert getattr(pkg, name) is getattr(importlib.import_module(module), name), name
        assert name in dir(pkg)
    with pytest.raises(AttributeError, match=f"module '{facade}' has no attribute 'nope'"):
        pkg.nope  # noqa: B018


def test_sub_packages_and_modules_are_attributes_as_before():
    import ident

    assert ident.model.params.Params is ident.Params
    from ident import read_log  # noqa: F401  (the from-import form)


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    return set(out.split())


def test_importing_a_facade_imports_no_sub_package_it_does_not_need():
    mods = _loaded_after("import ident")
    assert {m for m in mods if m.startswith("ident.")} <= {
        "ident.core", "ident.core.runtime", "ident.core.xla_options", "ident.core.lazy"}
    # the track path: no solvers, no design optimiser, no filterpy (only the reference
    # implementations use it), no controllers
    mods = _loaded_after("import ident.track.stream")
    for heavy in ("filterpy", "optax", "optimistix", "ident.design", "ident.fit.driver", "ctrl"):
        assert heavy not in mods, heavy
