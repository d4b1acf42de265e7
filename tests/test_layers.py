"""Layers that hold (issue 13): a lower layer never imports a higher one, corral's modules import
one another without a cycle, no private name crosses modules, and the README and the package
docstring state the one order below.

Every ``import``/``from ... import`` of every module of ``src/corral`` counts, wherever it is:
at module level, inside a function, under ``if TYPE_CHECKING:`` (a type a lower layer names is a
dependency too). Relative imports are resolved. ``corral/__init__.py`` is the top facade: its
``_LAZY`` table is a table of strings (names imported on first use), so it is exempt as an
importer; the test checks instead that it imports only the leaves when it runs, so that importing
the root package (e.g. ``from corral import __version__``) costs a lower layer nothing, and that
no module reaches a higher layer through it (a name of ``_LAZY``).
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "corral"

#: The layers, bottom up: the first names corral's top-level modules and packages; one layer may
#: import any lower layer and, without a cycle, itself. The one statement of the order: the
#: README's "Layers" paragraph and the package docstring must name the same modules in it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "tolerance", "limits", "archive", "fileio", "exports"),
    ("geometry",),
    ("table",),
    ("maps",),
    ("scenario",),
    ("cspace",),
    ("planning",),
    ("policy",),
    ("control",),
    ("sim",),
    ("robots",),
    ("runtime",),
    ("verify", "certify"),
    ("pipeline", "jobs"),
    ("viz",),
    ("cli",),
)
#: ``python -m corral`` is the command line.
EXTRA = {"__main__": "cli"}
FACADE = "corral"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(SRC.rglob("*.py"))}
#: The C extension modules (setup.py's ext_modules, one ``_name.c`` source each): modules of
#: their package's layer that import no corral module.
EXTENSIONS: dict[str, Path] = {_module_name(p): p for p in sorted(SRC.rglob("_*.c"))}
TOP = sorted({m.split(".")[1] for m in MODULES if m != FACADE})


def layer_of(module: str) -> int:
    top = module.split(".")[1]
    top = EXTRA.get(top, top)
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise KeyError(module)


@dataclass(frozen=True)
class Imp:
    importer: str
    target: str  # a corral module (a submodule when ``from pkg import sub`` names one)
    names: tuple[str, ...]  # for ``from X import a, b``; () for ``import X``
    line: int

    def __str__(self) -> str:
        what = f" ({', '.join(self.names)})" if self.names else ""
        return f"{self.importer}:{self.line} imports {self.target}{what}"


def _imports(module: str, path: Path) -> Iterator[Imp]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):  # every node: module level, functions, TYPE_CHECKING blocks
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == FACADE or alias.name.startswith(FACADE + "."):
                    yield Imp(module, alias.name, (), node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target != FACADE and not target.startswith(FACADE + "."):
                continue
            names = tuple(a.name for a in node.names)
            subs = [n for n in names if f"{target}.{n}" in MODULES]
            for n in subs:  # ``from . import files``: the submodule itself
                yield Imp(module, f"{target}.{n}", (), node.lineno)
            rest = tuple(n for n in names if n not in subs)
            if rest or not subs:
                yield Imp(module, target, rest, node.lineno)


ALL: list[Imp] = [i for m, p in MODULES.items() for i in _imports(m, p)]
#: Every import but the facade's (exempt as an importer: see the module docstring).
EDGES: list[Imp] = [i for i in ALL if i.importer != FACADE]


def _lazy_names() -> set[str]:
    tree = ast.parse(MODULES[FACADE].read_text(encoding="utf-8"))
    for node in tree.body:
        if (isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_LAZY"
                                                 for t in node.targets)):
            return set(ast.literal_eval(node.value))
    raise AssertionError("corral/__init__.py has no _LAZY table")


def test_every_module_has_a_layer():
    placed = {n for names in LAYERS for n in names} | set(EXTRA)
    assert not set(TOP) - placed, f"modules in no layer: {sorted(set(TOP) - placed)}"


def test_no_lower_layer_imports_a_higher_one():
    bad = [str(i) for i in EDGES
           if i.target != FACADE and layer_of(i.target) > layer_of(i.importer)]
    assert not bad, "imports from a lower layer into a higher one:\n" + "\n".join(bad)


def test_the_facade_imports_only_the_leaves_when_it_runs():
    """Anything may import the root package (``__version__``): it pulls in the leaves only, and
    no module gets a name of a higher layer through ``_LAZY``."""
    tree = ast.parse(MODULES[FACADE].read_text(encoding="utf-8"))
    runtime = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    targets = {i.target for i in ALL if i.importer == FACADE
               and i.line in {n.lineno for n in runtime}}
    assert targets and all(layer_of(t) == 0 for t in targets), sorted(targets)
    lazy = _lazy_names()
    bad = [str(i) for i in EDGES if i.target == FACADE and set(i.names) & lazy]
    assert not bad, "names of the lazy table imported inside corral:\n" + "\n".join(bad)


def _cycles(edges: list[Imp]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), and self-imports."""
    graph: dict[str, set[str]] = {m: set() for m in [*MODULES, *EXTENSIONS]}
    for i in edges:
        graph[i.importer].add(i.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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
            if len(comp) > 1 or v in graph[v]:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    """No cycle, across layers or within one. A package ``__init__`` importing its own
    submodules (a re-export) is an edge like any other; a cycle needs a submodule importing its
    package back, which is refused too."""
    cycles = _cycles([i for i in EDGES if i.target != FACADE])
    lines = []
    for comp in cycles:
        inside = set(comp)
        lines.append(" <-> ".join(comp) + "\n    " + "\n    ".join(
            str(i) for i in EDGES if i.importer in inside and i.target in inside))
    assert not cycles, "import cycles:\n" + "\n".join(lines)


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_private_name_crosses_modules():
    bad = [f"{i.importer}:{i.line} imports {', '.join(filter(_private, i.names))} from {i.target}"
           for i in ALL if i.target != i.importer and any(map(_private, i.names))]
    assert not bad, "private names imported from another module:\n" + "\n".join(bad)


def _in_order(names: list[str]) -> list[str]:
    """The names of corral's top-level modules among ``names``, first mentions, in order."""
    seen: list[str] = []
    for n in names:
        if n in TOP and n not in seen and n not in EXTRA:
            seen.append(n)
    return seen


EXPECTED = [n for names in LAYERS for n in names if n in TOP]


def test_readme_states_the_order():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.find("Layers (lower never import higher)")
    assert start >= 0, "README.md has no 'Layers (lower never import higher)' paragraph"
    para = text[start:].split("\n\n", 1)[0]
    assert _in_order(re.findall(r"`corral\.(\w+)", para)) == EXPECTED


def test_package_docstring_states_the_order():
    doc = ast.get_docstring(ast.parse(MODULES[FACADE].read_text(encoding="utf-8"))) or ""
    assert _in_order(re.findall(r":mod:`corral\.(\w+)", doc)) == EXPECTED
