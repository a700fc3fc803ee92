"""The import layers of ARCHITECTURE.md hold: a package imports only from its own layer or the layers below.

Every module of ``sysid`` is read with :mod:`ast` (never imported), and every ``import`` / ``from ... import``
in it counts, those inside functions included: a deferred import is still a dependency. The one exception is
an import under ``if TYPE_CHECKING:`` (annotations only, never run): it may reach any layer. A ``__main__`` module
is a command (layer 6). Then the cycles: none among the modules through their module-level imports (the ones run
at import time), and none through the deferred ones either.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sysid"

#: the layer table of ARCHITECTURE.md: package (or base module) -> layer, lowest first (``sysid.design``, the
#: loop-trained recipes, sits between the recipes and the search)
LAYERS: dict[str, float] = {
    "sysid._errors": 0,
    "sysid._io": 0,
    "sysid._cli": 0,
    "sysid.formats": 0,
    "sysid.metrics": 0,
    "sysid.report": 0,
    "sysid.data": 1,
    "sysid.datasets": 1,
    "sysid.models": 2,
    "sysid.identification": 3,
    "sysid.train": 3,
    "sysid.networks": 4,
    "sysid.control": 4,
    "sysid.design": 5,
    "sysid.search": 6,
    "sysid.artefacts": 7,
    "sysid.fit": 7,
    "sysid.predict": 7,
    "sysid.evaluate": 7,
    "sysid.export": 7,
}
#: the package's own ``__init__`` (version, error classes): it imports only layer 0
TOP = "sysid"
#: a ``__main__`` module is a command-line entry point, in the commands' layer whatever its package
#: (``python -m sysid.datasets build`` gives the dataset builder its damper model)
COMMANDS = 7


def module_name(path: Path, root: Path = ROOT) -> str:
    """``sysid/train/lm.py`` -> ``sysid.train.lm``; a package's ``__init__.py`` -> the package."""
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> str | None:
    """The entry of :data:`LAYERS` that ``module`` belongs to (the longest matching prefix), or None."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        key = ".".join(parts[:n])
        if key in LAYERS:
            return key
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports(path: Path, root: Path = ROOT) -> list[tuple[int, str, bool, bool]]:
    """The ``sysid`` imports of one file: (line, imported module, at module level, under TYPE_CHECKING).

    A relative import is resolved against the file's package; ``from a import b`` names ``a.b`` (``b`` may be a
    module), which falls in the same layer as ``a``.
    """
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: list[tuple[int, str, bool, bool]] = []

    def visit(node: ast.AST, top: bool, typing_only: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                out.extend((child.lineno, a.name, top, typing_only) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    up = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join([*up, *([base] if base else [])])
                out.extend((child.lineno, f"{base}.{a.name}" if a.name != "*" else base, top, typing_only)
                           for a in child.names)
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for stmt in child.body:
                    visit(ast.Module(body=[stmt], type_ignores=[]), top, True)
                for stmt in child.orelse:
                    visit(ast.Module(body=[stmt], type_ignores=[]), top, typing_only)
            else:
                nested = isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
                visit(child, top and not nested, typing_only)

    visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)), True, False)
    return [(line, name, top, tc) for line, name, top, tc in out if name == TOP or name.startswith(TOP + ".")]


SOURCES = sorted(PACKAGE.rglob("*.py"))


def test_the_table_covers_every_package():
    """Every module of sysid is in a layer of the table (a new package needs its row here and in ARCHITECTURE.md)."""
    missing = [module_name(p) for p in SOURCES if module_name(p) != TOP and layer_of(module_name(p)) is None]
    assert not missing, f"modules in no layer of LAYERS (add their package to ARCHITECTURE.md and here): {missing}"


def architecture_layers() -> dict[str, int]:
    """Package -> layer number as the table of ARCHITECTURE.md states them (rows ``| 3 estimators | `sysid.x` ...``)."""
    found: dict[str, int] = {}
    for line in (ROOT / "ARCHITECTURE.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        if len(cells) < 3 or not re.match(r"^\d+ ", cells[0]):
            continue
        for name in re.findall(r"`(sysid(?:\.\w+)?)`", cells[1]):
            found[name] = int(cells[0].split(" ")[0])
    return found


def test_the_table_matches_architecture_md():
    """LAYERS is the table of ARCHITECTURE.md: the same packages in the same layers, ``sysid.design`` strictly
    between the recipes (``sysid.control``) and the search."""
    doc = architecture_layers()
    assert {k: doc.get(k) for k in LAYERS} == LAYERS, "LAYERS and the layer table of ARCHITECTURE.md differ"
    assert doc["sysid.control"] < doc["sysid.design"] < doc["sysid.search"], doc


def level(module: str) -> float | None:
    """The layer of a module: its package's row of :data:`LAYERS`, :data:`COMMANDS` for a ``__main__``, 0 for
    ``sysid`` itself, None for a name of no layer."""
    if module.endswith(".__main__"):
        return COMMANDS
    if module == TOP:
        return 0
    key = layer_of(module)
    return None if key is None else LAYERS[key]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_only_from_layers_below(path):
    me = module_name(path)
    mine = level(me)
    bad = [(line, name, level(name)) for line, name, _, tc in imports(path)
           if not tc and (level(name) or 0) > mine]
    assert not bad, "\n".join(
        f"{path.relative_to(ROOT)}:{line}: {me} (layer {mine:g}) imports {name} (layer {lv:g}); a package "
        "imports only from its own layer or below (ARCHITECTURE.md)" for line, name, lv in bad)


def _resolve(name: str, modules: set[str]) -> str | None:
    """The module an imported name lives in (``sysid.a.b`` is module ``sysid.a.b`` or an attribute of ``sysid.a``)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def module_graph(deferred: bool = False) -> dict[str, set[str]]:
    """Module -> the sysid modules it imports at module level (import time); with ``deferred``, in functions too.

    The edge from a module to its own package (``sysid.train.lm`` importing ``sysid.train``) is left out: a
    package's ``__init__`` re-exporting its modules is the one allowed loop.
    """
    modules = {module_name(p) for p in SOURCES}
    graph: dict[str, set[str]] = {}
    for p in SOURCES:
        me = module_name(p)
        deps = {_resolve(name, modules) for _, name, top, tc in imports(p) if (top or deferred) and not tc}
        graph[me] = {d for d in deps if d and d != me and not me.startswith(d + ".")}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (the modules in order, the first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(u: str) -> list[str] | None:
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1:
                return [*stack[stack.index(v):], v]
            if v not in state and (c := dfs(v)):
                return c
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state and (c := dfs(u)):
            return c
    return None


def test_no_import_cycles():
    """No module imports itself through others at import time."""
    cycle = find_cycle(module_graph())
    assert cycle is None, "import cycle among sysid modules: " + " -> ".join(cycle or [])


def test_no_import_cycles_through_deferred_imports():
    """Nor through an import deferred into a function: two modules that need each other are one idea, or share a
    piece that belongs in a third module."""
    cycle = find_cycle(module_graph(deferred=True))
    assert cycle is None, "import cycle among sysid modules (counting imports inside functions): " + " -> ".join(
        cycle or [])


def test_the_cycle_finder_finds_a_cycle():
    """The checker itself: a planted two-module cycle is found, a chain is not."""
    assert find_cycle({"a": {"b"}, "b": {"a"}}) == ["a", "b", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_import_reader_sees_deferred_and_typing_imports(tmp_path):
    """The reader: a function-level import counts (not at module level), a TYPE_CHECKING one is flagged."""
    probe = tmp_path / "sysid" / "models" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text("from typing import TYPE_CHECKING\n\nfrom . import activations\nif TYPE_CHECKING:\n"
                     "    from sysid.fit import main\ndef f():\n    from sysid.search import study\n")
    found = [(name, top, tc) for _, name, top, tc in imports(probe, tmp_path)]
    assert found == [("sysid.models.activations", True, False), ("sysid.fit.main", True, True),
                     ("sysid.search.study", False, False)]
