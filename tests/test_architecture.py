"""The package layout as a specification: who may import whom, and no import cycles.

Module-level imports (not those inside functions, which run later) are read from the
source with ``ast``, so this checks the code as written, not what happens to be loaded.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("solid", "foam_case", "orchestrator")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_imports(path: Path, module: str, modules: set[str]) -> set[str]:
    """Project modules imported at module level (``if TYPE_CHECKING:`` blocks excluded);
    ``from package import name`` depends on the submodule ``name`` if there is one, else
    on the package."""
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in modules else base)
    return {m for m in found if m.split(".")[0] in PACKAGES}


def import_graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph = {}
    for module, path in files.items():
        deps = _top_level_imports(path, module, set(files))
        graph[module] = {m for m in deps if m in files and m != module}
    return graph


def test_solid_and_foam_case_know_nothing_of_each_other_or_of_the_orchestrator():
    for module, deps in import_graph().items():
        top = module.split(".")[0]
        if top == "solid":
            assert not {d for d in deps if d.split(".")[0] != "solid"}, (module, deps)
        if top == "foam_case":
            assert not {d for d in deps if d.split(".")[0] != "foam_case"}, (module, deps)


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    state: dict[str, int] = {}  # 1 on the stack, 2 done

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph[node]):
            if dep.endswith("__main__"):
                continue
            if state.get(dep) == 1:
                cycle = stack[stack.index(dep) :] + [dep] if dep in stack else [node, dep]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, stack + [dep])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


#: What each orchestrator subpackage may import (besides itself): the data flow
#: problem -> coupling / outputs -> models -> workflows, never upwards.
LAYERS = {
    "problem": set(),
    "coupling": {"problem"},
    "outputs": {"problem"},
    "models": {"problem", "coupling", "outputs"},
    "workflows": {"problem", "coupling", "outputs", "models"},
}


def test_orchestrator_subpackages_depend_only_downstream():
    """problem/ (a scene can be read without any solver) is upstream of everything;
    models/ never import workflows/."""
    for module, deps in import_graph().items():
        parts = module.split(".")
        if parts[0] != "orchestrator" or len(parts) < 3:
            continue
        allowed = LAYERS[parts[1]] | {parts[1]}
        bad = {d for d in deps if d.startswith("orchestrator.") and d.split(".")[1] not in allowed}
        assert not bad, (module, bad)


def test_the_public_api_names_resolve():
    """Every name in orchestrator.__all__ is importable (they load on first use)."""
    import orchestrator

    for name in orchestrator.__all__:
        assert getattr(orchestrator, name) is not None, name
