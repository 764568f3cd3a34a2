"""The layering rule: ``ident`` never imports ``ctrl``; neither imports ``experiments``.

Checked on the source (every import statement, including function-local ones), so a
deferred import cannot hide a violation.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {"ident": {"ctrl", "experiments"}, "ctrl": {"experiments"}}


def _imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_respects_the_layering(package):
    files = sorted((ROOT / package).glob("*.py"))
    assert files, f"no sources found for {package}"
    bad = [(f.name, sorted(_imported_packages(f) & FORBIDDEN[package])) for f in files]
    bad = [b for b in bad if b[1]]
    assert not bad, f"{package} imports a higher layer: {bad}"


def test_the_check_sees_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def g():\n    from ctrl.rig.plant import PlantConfig\n    import experiments.cli\n")
    assert _imported_packages(f) == {"ctrl", "experiments"}
