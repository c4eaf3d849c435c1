"""The project's import graph: one package ``puma560``, no import cycles (issue 14, item 4).

Every ``import`` and ``from ... import`` in the package's folders counts, at module level or
inside a function (a lazy import hides a cycle from the interpreter, not from a reader).  The
folders are mapped as pyproject.toml maps them: ``envs/`` -> ``puma560.envs`` and so on.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = {"puma560": "puma560", "puma560.envs": "envs", "puma560.controllers": "controllers",
           "puma560.benchmarks": "benchmarks"}
OLD_TOP_LEVEL = ("envs", "controllers", "benchmarks", "models")


def modules(root: Path, folders: dict[str, str]) -> dict[str, Path]:
    """Module name -> file of every ``.py`` under the mapped folders."""
    out = {}
    for pkg, folder in folders.items():
        for f in sorted((root / folder).rglob("*.py")):
            parts = list(f.relative_to(root / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            if pkg == "puma560" and parts and parts[0] in OLD_TOP_LEVEL:
                continue
            out[".".join([pkg] + parts)] = f
    return out


def import_edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the project's modules it imports (a name that is not a module: its module)."""

    def owner(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        base = m.split(".") if f.name == "__init__.py" else m.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                if node.level:
                    mod = ".".join(base[: len(base) - node.level + 1] + ([mod] if mod else []))
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod for a in node.names]
            for t in targets:
                t = owner(t) if t.startswith("puma560") else None
                if t and t != m:
                    edges[m].add(t)
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan 1972), iteratively."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in edges:
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def test_the_project_has_no_import_cycles():
    mods = modules(ROOT, FOLDERS)
    assert {"puma560.envs.puma560_env", "puma560.controllers.afismc_do", "puma560.benchmarks.cli"} <= set(mods)
    assert cycles(import_edges(mods)) == []


def test_the_cycle_finder_finds_a_lazy_cycle(tmp_path):
    # counter-test: a cycle through a function-level import, and one through a relative import
    pkg = tmp_path / "benchmarks"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("def f():\n    from puma560.benchmarks.a import g\n")
    (pkg / "c.py").write_text("from .a import x\n")
    found = cycles(import_edges(modules(tmp_path, {"puma560.benchmarks": "benchmarks"})))
    assert found == [["puma560.benchmarks.a", "puma560.benchmarks.b"]]


def test_no_module_imports_the_old_top_level_names():
    # envs, controllers, benchmarks are names of other PyPI packages (issue 14, item 5)
    bad = []
    for m, f in modules(ROOT, FOLDERS).items():
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            bad += [(m, n) for n in names if n.split(".")[0] in OLD_TOP_LEVEL]
    assert bad == []
