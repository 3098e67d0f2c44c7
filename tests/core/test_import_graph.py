"""No import cycles, between modules or between packages, and the core imports no body and no skill (issue 25).

The graph is read from the source with :mod:`ast`; nothing is imported. Its nodes are the modules of the
project's packages, found in the tree: the core (``isac_arch/``), the bodies (``sim/*/``, ``bodies/*/*/``,
or a root folder that is a package itself, named as its ``pyproject.toml`` maps it) and the skills
(``skills/*/*/``). A package is a distribution-level unit: the core, one body, one skill.

An edge ``a -> b``: module ``a`` has an import statement naming module ``b``, at the top or inside a function
or a class (it runs when the function does, and a cycle held open by one is still a cycle), but not under
``if TYPE_CHECKING:`` (it never runs). ``from p import x`` is an edge to ``p.x`` when that is a module of the
project, else to ``p``; relative imports are resolved against ``a``'s package. The parent packages Python
initialises on the way (``import p.q`` runs ``p/__init__``) are not edges: they run before the importer's
body, as every import-graph tool counts them.
"""

from __future__ import annotations

import ast
import re
import tomllib
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CORE = "isac_arch"
#: where packages live: the core, the bodies, the skills
PACKAGE_ROOTS = ("isac_arch", "sim", "bodies/*", "skills/*")
#: names the core must never import, installed here or not
BODY_OR_SKILL = re.compile(r"^(isac_sim|isac_body_\w+|isac_skill_\w+)$")
#: the handwriting library the digits and letters skills build on (a library: it registers no skill)
LIBRARY = "isac_handwriting"
SKILL = re.compile(r"^isac_skill_\w+$")



@dataclass(frozen=True)
class Import:
    importer: str  # module
    target: str  # module of the project, or the absolute name imported when it is not one
    path: Path
    line: int
    type_checking: bool  # under `if TYPE_CHECKING:`

    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def _package_dir_names(root: Path) -> dict[Path, str]:
    # a folder that is itself a package is named by a pyproject's [tool.setuptools] package-dir (sim/ was isac_sim)
    names: dict[Path, str] = {}
    for pyproject in (root / "pyproject.toml", ROOT / "pyproject.toml"):
        if pyproject.is_file():
            mapping = tomllib.loads(pyproject.read_text()).get("tool", {}).get("setuptools", {}).get("package-dir", {})
            for name, folder in mapping.items():
                if name and "." not in name:
                    names.setdefault((pyproject.parent / folder).resolve(), name)
    return names


def top_packages() -> dict[str, Path]:
    """Every top-level package of the tree: its import name -> its folder."""
    found: dict[str, Path] = {}
    for pattern in PACKAGE_ROOTS:
        for root in sorted(ROOT.glob(pattern)):
            if not root.is_dir():
                continue
            if (root / "__init__.py").is_file():
                candidates = [(_package_dir_names(root).get(root.resolve(), root.name), root)]
            else:
                candidates = [(d.name, d) for d in sorted(root.iterdir()) if (d / "__init__.py").is_file()]
            for name, folder in candidates:
                assert name not in found, f"two packages named {name}: {found[name]} and {folder}"
                found[name] = folder
    return found


def modules(packages: dict[str, Path]) -> dict[str, Path]:
    """module name -> file, for every module reachable through ``__init__.py`` folders."""
    out: dict[str, Path] = {}

    def walk(name: str, folder: Path) -> None:
        out[name] = folder / "__init__.py"
        for f in sorted(folder.iterdir()):
            if f.is_dir() and (f / "__init__.py").is_file():
                walk(f"{name}.{f.name}", f)
            elif f.suffix == ".py" and f.name != "__init__.py":
                out[f"{name}.{f.stem}"] = f

    for name, folder in packages.items():
        walk(name, folder)
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_of(module: str, path: Path, known: set[str], source: str | None = None) -> list[Import]:
    """Every import statement of ``module`` (the file at ``path``, or ``source``), resolved: relative ones
    against its package, ``from p import x`` to ``p.x`` when that is a module of the project."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: list[Import] = []

    def add(target: str, node: ast.stmt, tc: bool) -> None:
        out.append(Import(module, target, path, node.lineno, tc))

    def visit(node: ast.AST, tc: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, True)
            for child in node.orelse:
                visit(child, tc)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node, tc)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                if node.level - 1 >= len(parts):
                    raise AssertionError(f"{path}:{node.lineno}: a relative import above the top package")
                base = ".".join(parts[:len(parts) - (node.level - 1)])
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module or ""
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                add(sub if sub in known else base, node, tc)
        for child in ast.iter_child_nodes(node):
            visit(child, tc)

    visit(ast.parse(path.read_text() if source is None else source, filename=str(path)), False)
    return out


def package_of(module: str) -> str:
    return module.partition(".")[0]


@pytest.fixture(scope="module")
def graph() -> dict[str, list[Import]]:
    """module -> its imports (all of them, TYPE_CHECKING ones flagged)."""
    mods = modules(top_packages())
    known = set(mods)
    return {m: imports_of(m, p, known) for m, p in mods.items()}


def _components(edges: dict[str, dict[str, Import | None]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan): each holds a cycle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def strongconnect(v: str) -> None:  # recursion depth: the longest import chain, a few dozen
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, {}):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            strongconnect(v)
    return sorted(components)


def _cycles(edges: dict[str, dict[str, Import | None]]) -> list[list[str]]:
    """One shortest cycle through each strongly connected component (a BFS from each of its nodes)."""
    cycles = []
    for comp in _components(edges):
        inside = set(comp)
        best: list[str] | None = None
        for start in comp:  # the shortest cycle through any member
            prev: dict[str, str] = {}
            todo = deque([start])
            while todo:
                v = todo.popleft()
                if start in edges.get(v, {}) and v in inside:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    cyc = [*reversed(path), start]
                    if best is None or len(cyc) < len(best):
                        best = cyc
                    break
                for w in sorted(edges.get(v, {})):
                    if w in inside and w not in prev and w != start:
                        prev[w] = v
                        todo.append(w)
        assert best is not None
        cycles.append(best)
    return cycles


def _describe(edges: dict[str, dict[str, Import | None]]) -> str:
    lines = []
    for cyc, comp in zip(_cycles(edges), _components(edges)):
        lines.append(" → ".join(cyc))
        if len(comp) > len(cyc) - 1:
            lines.append(f"    (one cycle of a ring of {len(comp)}: {', '.join(comp)})")
        for a, b in zip(cyc, cyc[1:]):
            imp = edges[a][b]
            if imp is not None:
                lines.append(f"    {a} → {b}: {imp.where()}")
    return "\n".join(lines)


def module_edges(graph: dict[str, list[Import]]) -> dict[str, dict[str, Import | None]]:
    edges: dict[str, dict[str, Import | None]] = {m: {} for m in graph}
    for m, imps in graph.items():
        for imp in imps:
            if not imp.type_checking and imp.target in graph and imp.target != m:
                edges[m].setdefault(imp.target, imp)
    return edges


def test_the_tree_is_found(graph):
    """The discovery sees the core, a body and the skills, and the import statements inside functions."""
    packages = {package_of(m) for m in graph}
    assert CORE in packages and {LIBRARY, "isac_skill_writing", "isac_skill_letters", "isac_skill_gesture"} <= packages
    assert any(BODY_OR_SKILL.match(p) and not p.startswith("isac_skill_") for p in packages), packages
    assert "isac_arch.agent" in graph and "isac_handwriting.reading._reader_features" in graph
    # `from . import keys as K` in the blackboard: a submodule, resolved as one
    assert "isac_arch.keys" in {i.target for i in graph["isac_arch.blackboard"]}


def test_a_cycle_is_found_and_named():
    """The detector on a made-up graph: a ring through an import inside a function is named with its lines."""
    here = Path(__file__)
    imp = Import("a", "b", here, 1, False)
    edges = {"a": {"b": imp}, "b": {"c": imp, "a": imp}, "c": {"a": imp}, "d": {"a": imp}}
    assert _cycles(edges) == [["a", "b", "a"]]
    assert _cycles({"a": {"b": None}, "b": {}}) == []
    source = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .x import y\nelse:\n    import q\n"
              "def f():\n    from ..z import w\n    from . import sub, name\n")
    imps = imports_of("isac_arch.agents.made_up", ROOT / "isac_arch" / "agents" / "made_up.py",
                      {"isac_arch.agents.sub"}, source)
    assert [(i.target, i.type_checking) for i in imps if i.target != "typing"] == [
        ("isac_arch.agents.x", True), ("q", False), ("isac_arch.z", False),
        ("isac_arch.agents.sub", False), ("isac_arch.agents", False)]


def test_no_module_import_cycle(graph):
    edges = module_edges(graph)
    cycles = _cycles(edges)
    assert not cycles, ("import cycles between modules (break each: move the function to the module it "
                        "belongs to, or inject it):\n" + _describe(edges))


def test_no_package_import_cycle(graph):
    """Between distributions (the core, each body, each skill) imports go one way."""
    edges: dict[str, dict[str, Import | None]] = {package_of(m): {} for m in graph}
    for m, imps in graph.items():
        for imp in imps:
            if not imp.type_checking and imp.target in graph and package_of(imp.target) != package_of(m):
                edges[package_of(m)].setdefault(package_of(imp.target), imp)
    cycles = _cycles(edges)
    assert not cycles, "import cycles between packages:\n" + _describe(edges)


def test_the_core_imports_no_body_and_no_skill(graph):
    """Anywhere in ``isac_arch``, even under TYPE_CHECKING: a body or a skill plugs in through entry points."""
    others = {package_of(m) for m in graph} - {CORE}
    bad = [f"{imp.where()}: {imp.target}"
           for m, imps in sorted(graph.items()) if package_of(m) == CORE
           for imp in imps if package_of(imp.target) in others or BODY_OR_SKILL.match(package_of(imp.target))]
    assert not bad, "the core imports a body or a skill:\n" + "\n".join(bad)


def test_no_skill_imports_another_skill(graph):
    """A skill builds on the core's, the library's and the bodies' public API, never on another skill's modules
    (the letters skill reached into the digits skill's for 34 names, issue 25); nor does the library import a
    skill. Under TYPE_CHECKING too."""
    bad = [f"{imp.where()}: {imp.target}"
           for m, imps in sorted(graph.items()) if SKILL.match(package_of(m)) or package_of(m) == LIBRARY
           for imp in imps
           if SKILL.match(package_of(imp.target)) and package_of(imp.target) != package_of(m)]
    assert not bad, "a skill (or the library) imports a skill's modules:\n" + "\n".join(bad)


def _private_library_names(module: str, path: Path, source: str | None = None) -> list[str]:
    """The library's private names (a ``_`` module on the way, or a ``_`` name) that ``module`` imports."""
    out = []
    for node in ast.walk(ast.parse(path.read_text() if source is None else source, filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            targets = [(node.module or "", [a.name for a in node.names])]
        else:
            continue
        for mod, names in targets:
            parts = mod.split(".")
            if parts[0] != LIBRARY:
                continue
            private = [p for p in parts[1:] if p.startswith("_")] + [n for n in names if n.startswith("_")]
            if private:
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}: {mod} {', '.join(private)}")
    return out


def test_no_skill_imports_a_private_name_of_the_library():
    """A skill takes from the library only what its modules' ``__all__`` offer: no ``_`` module, no ``_`` name."""
    mods = modules(top_packages())
    bad = [b for m, path in sorted(mods.items()) if SKILL.match(package_of(m))
           for b in _private_library_names(m, path)]
    assert not bad, "a skill imports a private name of the library:\n" + "\n".join(bad)
    # the check itself, on a made-up skill module
    here = ROOT / "skills" / "letters" / "isac_skill_letters" / "made_up.py"
    assert len(_private_library_names("isac_skill_letters.made_up", here, (
        "from isac_handwriting.skill import _KM\nfrom isac_handwriting.models._dmp import DMP\n"
        "import isac_handwriting._x\nfrom isac_handwriting.skill import HandwritingSkill\n"))) == 3


def test_the_library_s_public_modules_declare_all():
    """Each public module of the library says what it offers (an explicit ``__all__``)."""
    mods = modules(top_packages())
    lacking = [str(path.relative_to(ROOT)) for m, path in sorted(mods.items())
               if package_of(m) == LIBRARY and not any(p.startswith("_") for p in m.split(".")[1:])
               and path.read_text().strip() and "__all__" not in path.read_text()
               and not (path.name == "__init__.py" and "import" not in path.read_text())]
    assert not lacking, "public modules of the library without __all__:\n" + "\n".join(lacking)

