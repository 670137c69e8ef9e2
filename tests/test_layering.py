"""The layers of the suite and the imports between them, read from the source with ``ast``.

The library packages stand on one another in one direction (utils under everything; drivers
and calibration on utils; triangulation on calibration; modeling on utils), and none imports
the application; in the application, configuration imports no workflow, and only the command
imports the command. No module imports another that imports it back, at import time.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.helpers.source_tree import source_modules

LIBRARY = {
    "utils": {"utils"},
    "drivers": {"utils", "drivers"},
    "calibration": {"utils", "calibration"},
    "triangulation": {"utils", "calibration", "triangulation"},
    "modeling": {"utils", "modeling"},
}
LIBRARY_ROOMS = set(LIBRARY)
APPLICATION = {
    "config": LIBRARY_ROOMS | {"config"},
    "simulator": LIBRARY_ROOMS | {"config", "simulator"},
    "report": LIBRARY_ROOMS | {"config", "report", "workflows"},
    "workflows": LIBRARY_ROOMS | {"config", "report", "workflows"},
    "interop": LIBRARY_ROOMS | {"config", "workflows", "interop"},
    "cli": LIBRARY_ROOMS | {"config", "report", "workflows", "interop", "simulator", "cli"},
}


def _room(module: str) -> str | None:
    """The room of a dotted module name: ``stripescan.drivers.boards.x`` is in ``drivers``."""
    parts = module.split(".")
    if parts[0] != "stripescan" or len(parts) < 2:
        return None
    return parts[1]


def _imports(path: Path, module: str, *, top_level_only: bool) -> set[str]:
    """The stripescan modules ``module`` (at ``path``) imports; only those run at import time
    (not inside functions, not for type checkers) when ``top_level_only``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    for node in nodes:
        if isinstance(node, ast.If) and top_level_only:
            continue  # `if TYPE_CHECKING:` (the only conditional imports here)
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                base = f"{base}.{node.module}" if node.module else base
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    known = source_modules()
    return {name for name in found if name in known and name != module}


@pytest.mark.parametrize("module", sorted(source_modules()))
def test_each_module_imports_only_the_layers_below_it(module):
    room = _room(module)
    if room is None or room == "__main__":
        return
    allowed = LIBRARY.get(room) or APPLICATION.get(room)
    assert allowed is not None, f"{module}: room {room!r} is in no layer of this test"
    path = source_modules()[module]
    for imported in _imports(path, module, top_level_only=False):
        other = _room(imported)
        if other is not None:
            assert other in allowed, f"{module} imports {imported}"


def test_no_module_imports_itself_back_at_import_time():
    graph = {
        module: _imports(path, module, top_level_only=True)
        for module, path in source_modules().items()
    }
    done: set[str] = set()

    def visit(module: str, trail: list[str]) -> None:
        if module in trail:
            cycle = trail[trail.index(module) :] + [module]
            pytest.fail(f"import cycle: {' -> '.join(cycle)}")
        if module in done:
            return
        for imported in graph.get(module, ()):
            # Importing a submodule runs its package's __init__ first; that is not a cycle.
            if not module.startswith(f"{imported}."):
                visit(imported, [*trail, module])
        done.add(module)

    for module in graph:
        visit(module, [])
