"""The dependency order of the sub-packages, read from the source (every import statement).

Function-local imports count too, so a deferred import cannot hide a violation or a circle.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROJECT = ("ident", "ctrl", "experiments")

# Each sub-package and the sub-packages it may import (besides itself). A package's own
# ``__init__`` (the facade) may import its sub-packages; nothing inside a sub-package may
# import a facade of its own top-level package.
ALLOWED = {
    "ident.core": set(),
    "ident.model": {"ident.core"},
    "ident.logs": {"ident.core"},
    "ident.fit": {"ident.core", "ident.model"},
    "ident.workflow": {"ident.core", "ident.model", "ident.logs", "ident.fit"},
    "ident.design": {"ident.core", "ident.model", "ident.fit"},
    "ident.track": {"ident.core", "ident.model", "ident.logs", "ident.fit", "ident.workflow"},
    "ctrl.rig": {"ident"},
    "ctrl.control": {"ident", "ctrl.rig"},  # ident includes ident.track (online estimates)
    "ctrl.compare": {"ident", "ctrl.rig", "ctrl.control"},
    "ctrl.sysid": {"ident", "ctrl.rig"},
    "experiments.sweep": {"ident", "ctrl"},
    "experiments.cli": {"ident", "ctrl", "experiments.sweep"},
    "experiments.studies": {"ident", "ctrl", "experiments.cli", "experiments.sweep"},
}
FACADES = {"ident": {"ident"}, "ctrl": {"ident", "ctrl"}, "experiments": {"experiments"}}


def _modules() -> dict[str, Path]:
    out = {}
    for top in PROJECT:
        for f in sorted((ROOT / top).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


MODULES = _modules()


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, imported names) of every absolute import of a project module in ``path``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names if a.name.split(".")[0] in PROJECT]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import of {node.module!r}"
            if node.module and node.module.split(".")[0] in PROJECT:
                out.append((node.module, [a.name for a in node.names]))
    return out


def _targets(module: str, names: list[str]) -> set[str]:
    """The project modules an import statement loads (``from pkg import mod`` loads mod)."""
    out = {module}
    out |= {f"{module}.{n}" for n in names if f"{module}.{n}" in MODULES}
    return out


def _layer(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else parts[0]


def _allowed(importer: str, target: str) -> bool:
    src, dst = _layer(importer), _layer(target)
    if src == dst:
        return True
    if src in FACADES:  # a top-level __init__
        return dst.split(".")[0] in FACADES[src]
    allowed = ALLOWED[src]
    return dst in allowed or dst.split(".")[0] in allowed and dst not in FACADES


def test_every_sub_package_has_a_rule():
    layers = {_layer(m) for m in MODULES}
    assert layers == set(ALLOWED) | set(FACADES), layers ^ (set(ALLOWED) | set(FACADES))


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_imports_follow_the_dependency_order(layer):
    bad = []
    for mod, path in MODULES.items():
        if _layer(mod) != layer:
            continue
        for module, names in _imports(path):
            bad += [(mod, t) for t in _targets(module, names) if not _allowed(mod, t)]
    assert not bad, f"{layer} imports upward or sideways: {sorted(set(bad))}"


def _parent(module: str, k: int) -> str:
    return ".".join(module.split(".")[:k])


def _graph() -> dict[str, set[str]]:
    g = {}
    for mod, path in MODULES.items():
        deps = set()
        for module, names in _imports(path):
            deps |= {t for t in _targets(module, names) if t in MODULES and t != mod}
        # importing a.b.c also runs a and a.b first
        g[mod] = deps | {_parent(d, k) for d in deps for k in range(1, d.count(".") + 1)}
        g[mod] -= {mod} | {_parent(mod, k) for k in range(1, mod.count(".") + 1)}
    return g


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles():
    # facades import their sub-packages by design; a circle through a facade is a module
    # importing its own package's facade, which the order test already forbids
    g = {m: {d for d in deps if d not in FACADES} for m, deps in _graph().items()
         if m not in FACADES}
    assert _cycles(g) == []


def test_the_circle_check_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_private_names():
    bad = [(mod, module, n) for mod, path in MODULES.items()
           for module, names in _imports(path) for n in names
           if n.startswith("_") and not n.startswith("__")]
    assert not bad, f"private names imported across modules: {bad}"


def test_no_exported_name_shadows_a_module():
    bad = []
    for mod, path in MODULES.items():
        if path.name != "__init__.py":
            continue
        subs = {p.stem for p in path.parent.glob("*.py")} | {
            p.name for p in path.parent.iterdir() if (p / "__init__.py").exists()}
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ImportFrom):
                for a in node.names:
                    name = a.asname or a.name
                    if name in subs and f"{node.module}.{a.name}" != f"{mod}.{name}":
                        bad.append((mod, name))
    assert not bad, f"names that shadow a module of their package: {bad}"


def test_facades_re_export_explicitly():
    """Every name a package ``__init__`` imports from a module is re-exported ``X as X``."""
    bad = []
    for mod, path in MODULES.items():
        if path.name != "__init__.py":
            continue
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ImportFrom) and node.module.startswith(mod + "."):
                bad += [(mod, a.name) for a in node.names
                        if a.asname != a.name and not a.name.startswith("_")
                        and (a.asname or "").lstrip("_") == (a.asname or "")]
    assert not bad, f"re-exports not written 'X as X': {bad}"


def test_the_order_check_sees_a_violation(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def g():\n    from ctrl.rig.plant import PlantConfig\n"
                 "    import experiments.cli\n")
    assert {m for m, _ in _imports(f)} == {"ctrl.rig.plant", "experiments.cli"}
    assert not _allowed("ident.model.dynamics", "ctrl.rig.plant")
    assert not _allowed("ident.fit.driver", "ident.workflow.signal")
    assert not _allowed("ident.model.dynamics", "ident")  # a sub-package must not use the facade
    assert _allowed("ctrl.control.gains", "ident.model.dynamics")
    assert _allowed("ident", "ident.fit.driver")
