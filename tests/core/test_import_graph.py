"""The import graph of ``src/blindkit`` has no cycle (issue 12), lazy imports included.

Every ``import`` / ``from ... import`` statement of every module is walked, those inside
functions too (a lazy import still ties two rooms together). ``from a.b import c`` is an edge
to the module ``a.b.c`` when that is a module, else to ``a.b``; ``import a.b.c`` is an edge to
``a.b.c``. The implicit import of a package's ``__init__`` when one of its sub-modules is
imported is not an edge of its own (it is how Python loads packages, not a dependency
between rooms); a package ``__init__`` named explicitly is.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"


def modules() -> dict[str, Path]:
    out = {}
    for f in sorted((SRC / "blindkit").rglob("*.py")):
        parts = f.relative_to(SRC).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def imports(name: str, file: Path, known: dict[str, Path]) -> set[str]:
    """The blindkit modules that ``file`` (module ``name``) imports anywhere."""
    out: set[str] = set()
    package = name if file.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(file.read_text(), str(file))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = package
                for _ in range(node.level - 1):
                    pkg = pkg.rsplit(".", 1)[0]
                base = f"{pkg}.{base}" if base else pkg
            for a in node.names:
                out.add(f"{base}.{a.name}" if f"{base}.{a.name}" in known else base)
    return {m for m in out if m in known and m != name}


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(name, f, known) for name, f in known.items()}


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for root in g:
        if root in index:
            continue
        work = [(root, iter(sorted(g[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(g[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def test_the_walker_finds_a_cycle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_lazy_imports_are_edges(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from blindkit.registry import REGISTRY\n")
    assert imports("blindkit.x", f, {"blindkit.registry": f, "blindkit.x": f}) == {
        "blindkit.registry"
    }


def test_no_import_cycle_in_src() -> None:
    found = cycles(graph())
    if found:
        pytest.fail("import cycles: " + "; ".join(" <-> ".join(c) for c in found))


def test_the_registry_imports_only_the_error_base() -> None:
    g = graph()
    assert g["blindkit.registry"] <= {"blindkit.errors"}
    assert g["blindkit.errors"] == set()


def test_every_blindkit_error_shares_one_base() -> None:
    """Each error class blindkit raises on purpose is a BlindkitError and keeps its old base."""
    import importlib
    import inspect

    from blindkit.errors import BlindkitError

    found = {}
    for name in modules():
        if name.endswith("__main__"):
            continue  # runs the command line
        module = importlib.import_module(name)
        for obj in vars(module).values():
            if (
                inspect.isclass(obj)
                and issubclass(obj, Exception)
                and obj.__module__ == name
                and obj.__name__.endswith("Error")
            ):
                found[f"{name}.{obj.__name__}"] = obj
    assert len(found) >= 15, sorted(found)
    outside = [n for n, cls in found.items() if not issubclass(cls, BlindkitError)]
    assert outside == [], outside
    from blindkit.data.errors import MaskError
    from blindkit.recipe import RecipeError

    assert issubclass(MaskError, ValueError) and issubclass(RecipeError, ValueError)
