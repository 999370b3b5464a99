"""The package layout: imports flow one way through the wings, no circles, no god modules.

The import graph is built from the source with :mod:`ast` (imports under
``if TYPE_CHECKING:`` left out; imports inside functions count), so the test
sees what a reader sees, not what happens to be imported at run time.
See ``docs/architecture.md`` for the wings and the flow.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "magopt"
MAX_LINES = 600

#: Rank of each wing in the data flow; an import may only go to an equal or lower rank.
RANKS = {
    "magopt.errors": 0,
    "magopt.rng": 0,
    "magopt._validate": 0,
    "magopt._atomic": 0,
    "magopt._signals": 0,
    "magopt._resources": 0,
    "magopt._aot": 0,
    "magopt.maps": 1,
    "magopt.estimation": 2,
    "magopt.guidance": 3,
    "magopt.sim": 4,
    "magopt.plot": 5,
    "magopt.testing": 5,
    "magopt": 5,  # the package's public face re-exports the wings up to sim
    "magopt.__main__": 7,
    "magopt.experiments": 6,
    "magopt.cli": 7,
}


def _modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(mod: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.dump(node.test):
            skip |= {id(x) for stmt in node.body for x in ast.walk(stmt)}
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
                for _ in range(node.level - 1):
                    pkg = pkg.rpartition(".")[0]
                base = f"{pkg}.{base}" if base else pkg
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        else:
            continue
        for n in names:
            if n.split(".")[0] != "magopt":
                continue
            target = _resolve(n)
            if target and target != mod:
                found.add(target)
    return found


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _rank(mod: str) -> int:
    best = None
    for prefix, r in RANKS.items():
        if (mod == prefix or mod.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, r)
    if best is None:
        raise AssertionError(f"module {mod} belongs to no wing; add it to RANKS and docs/architecture.md")
    return best[1]


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                comps.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return comps


def test_the_graph_sees_the_package() -> None:
    assert "magopt.maps.grid" in MODULES and "magopt.cli" in MODULES
    assert "magopt.maps.grid" in GRAPH["magopt"] or any("magopt.maps" in t for t in GRAPH["magopt"])


def test_no_import_circle() -> None:
    assert _cycles(GRAPH) == []


def test_cycle_finder_finds_a_circle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_imports_flow_down_the_wings() -> None:
    bad = [
        f"{m} (rank {_rank(m)}) imports {t} (rank {_rank(t)})"
        for m, ts in sorted(GRAPH.items())
        for t in sorted(ts)
        if _rank(t) > _rank(m)
    ]
    assert bad == []


def test_nothing_outside_the_cli_imports_it() -> None:
    bad = [
        f"{m} imports {t}"
        for m, ts in sorted(GRAPH.items())
        for t in ts
        if (t == "magopt.cli" or t.startswith("magopt.cli."))
        and not (m.startswith("magopt.cli") or m == "magopt.__main__")
    ]
    assert bad == []


@pytest.mark.parametrize("mod", sorted(MODULES))
def test_module_is_small(mod: str) -> None:
    lines = MODULES[mod].read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_LINES, f"{mod} has {lines} lines (at most {MAX_LINES}): split it by what it does"


def test_no_pointer_outside_the_repository() -> None:
    bad = [str(p.relative_to(PKG.parent)) for p in MODULES.values() if "DESIGN.md" in p.read_text(encoding="utf-8")]
    bad += [
        str(p.relative_to(PKG.parent))
        for p in (PKG.parent / "maps").glob("*")
        if p.suffix in (".md", ".py") and "DESIGN.md" in p.read_text(encoding="utf-8")
    ]
    assert bad == []


def test_every_package_is_installed() -> None:
    """A sub-package missing from pyproject's explicit package list would be left out of a wheel."""
    import tomllib

    listed = set(tomllib.loads((PKG.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(PKG.parent).parts) for p in PKG.rglob("__init__.py")}
    assert found - listed == set()
