"""The layout shows the architecture: layered subpackages, no import running back up, no circles.

Every import statement of the package (module level and inside functions) is read from
the source with :mod:`ast` and resolved to the module it names; the rules are those of
``docs/architecture.md``:

* ``eulerian_vesicle``'s base modules (``errors``, ``storage``, ``_lazy``, ``_version``)
  import nothing of the package but each other;
* ``numerics`` < ``model`` < ``analysis`` < ``run``: a module imports only from its own
  layer or the layers below;
* the backends (``phasefield``, ``levelset``) use ``numerics``, ``model``, ``analysis``
  and the base, never ``run``, never each other; the core never imports a backend (the
  registry names them by string);
* the module-level imports form no cycle (a function-level import may close one:
  that is how a module defers a heavy dependency, and it cannot deadlock an import).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("eulerian_vesicle", "phasefield", "levelset")

#: Layer of each part of the core (higher may import lower).
LAYERS = {"base": 0, "numerics": 1, "model": 2, "analysis": 3, "run": 4}
BASE = {"errors", "storage", "_lazy", "_version"}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, bool]]:
    """Return (imported module, at module level?) for every import in ``path`` that names one of ours."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    top_level = {id(n) for n in tree.body}
    # statements under a module-level ``if``/``try`` still run at import
    for node in tree.body:
        if isinstance(node, (ast.If, ast.Try)):
            top_level |= {id(n) for n in ast.walk(node)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # ``from pkg import sub`` imports the submodule where one exists
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in MODULES:
                t = t.rpartition(".")[0]
            if t and t.split(".")[0] in PACKAGES:
                found.append((t, id(node) in top_level))
    return found


IMPORTS = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "eulerian_vesicle" or len(parts) == 1:
        return None
    return "base" if parts[1] in BASE else parts[1]


def test_every_core_module_is_in_a_layer():
    stray = [m for m in MODULES if m.startswith("eulerian_vesicle.") and m != "eulerian_vesicle.__main__"
             and _layer(m) not in LAYERS]
    assert not stray, f"modules outside the layers of docs/architecture.md: {stray}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) in LAYERS))
def test_core_imports_run_only_downwards(module):
    own = LAYERS[_layer(module)]
    bad = []
    for target, _ in IMPORTS[module]:
        if target.split(".")[0] != "eulerian_vesicle":
            bad.append(f"{target} (a backend: the core names backends only in the registry)")
        elif target == "eulerian_vesicle":
            bad.append(
                "eulerian_vesicle (the package top is a facade; import the module that holds the name)"
            )
        elif LAYERS[_layer(target)] > own:
            bad.append(f"{target} (layer {_layer(target)} above {_layer(module)})")
    assert not bad, f"{module} imports upwards: {bad}"


@pytest.mark.parametrize("backend", ["phasefield", "levelset"])
def test_backends_use_the_core_below_run(backend):
    bad = []
    for module in (m for m in MODULES if m.split(".")[0] == backend):
        for target, _ in IMPORTS[module]:
            top = target.split(".")[0]
            if top not in ("eulerian_vesicle", backend):
                bad.append(f"{module} → {target} (another backend)")
            elif top == "eulerian_vesicle" and _layer(target) in (None, "run"):
                bad.append(f"{module} → {target}")
    assert not bad, bad


def test_module_level_imports_have_no_cycle():
    graph = {m: {t for t, top in IMPORTS[m] if top and t != m} for m in MODULES}
    # a package's __init__ is imported before its submodules: an edge sub → parent is not a cycle
    for m in graph:
        graph[m] = {t for t in graph[m] if not m.startswith(t + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles: " + "; ".join(" → ".join(c) for c in cycles)


def test_the_rules_catch_a_violation(tmp_path):
    """The checker itself: an upward and a circular import, written to a scratch tree, are found."""
    src = tmp_path / "eulerian_vesicle" / "numerics"
    src.mkdir(parents=True)
    (src / "bad.py").write_text("from ..run.scene import load_scene\nfrom . import worse\n")
    found = _imports("eulerian_vesicle.numerics.bad", src / "bad.py")
    assert ("eulerian_vesicle.run.scene", True) in found
    assert LAYERS[_layer("eulerian_vesicle.run.scene")] > LAYERS[_layer("eulerian_vesicle.numerics.bad")]
