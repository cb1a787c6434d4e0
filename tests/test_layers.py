"""The package's layers import one way: geometry <- usd <- pipeline <- validate/report <- cli.

Every import in every module counts, including those inside functions (the lazy ones
are most of them), so an arrow pointing up fails here however it is spelt.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "refit_pipeline"

# what each part may import from the package (itself always); "refit_pipeline" is the
# package's __init__, which re-exports the engine
MAY_IMPORT = {
    "errors": set(),
    "faults": set(),
    "text": set(),
    "files": {"errors"},
    "geometry": {"errors", "text"},
    "refit_pipeline": {"geometry"},
    "render": {"geometry", "errors"},
    "usd": {"errors", "faults", "files", "text", "geometry", "refit_pipeline"},
    "pipeline": {"errors", "faults", "files", "text", "geometry", "refit_pipeline", "usd"},
    "validate": {"errors", "faults", "files", "text", "geometry", "refit_pipeline", "usd", "pipeline"},
    # the report shows validate's gates; validate never draws
    "report": {"errors", "faults", "files", "text", "geometry", "refit_pipeline", "render", "usd", "pipeline", "validate"},
    "cli": {"errors", "faults", "files", "text", "geometry", "refit_pipeline", "usd", "pipeline", "validate", "report"},
    "__main__": {"cli"},
}
NO_PXR = {"errors", "faults", "files", "text", "geometry", "refit_pipeline", "render"}


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _module(path: Path, root: Path = PACKAGE.parent) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, imported module) for every import statement in the file, relative ones resolved."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((node.lineno, name))
    return out


def arrows_up(path: Path, module: str) -> list[str]:
    """One line per import of ``path`` (the module ``module``) that points up the layers."""
    part = _part(module)
    assert part in MAY_IMPORT, f"{path}: a new part of the package; give it its place in MAY_IMPORT"
    problems = []
    for line, name in imports(path, module):
        if name == "pxr" or name.startswith("pxr."):
            if part in NO_PXR:
                problems.append(f"{module}:{line}: {part} imports pxr")
        elif name == "refit_pipeline" or name.startswith("refit_pipeline."):
            target = _part(name)
            if target != part and target not in MAY_IMPORT[part]:
                problems.append(f"{module}:{line}: {part} imports {name}")
    return problems


def test_layer_arrows_point_one_way():
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 40
    assert [p for f in files for p in arrows_up(f, _module(f))] == []


def test_the_check_sees_lazy_and_relative_imports(tmp_path):
    # a geometry module importing pxr inside a function and usd through a relative import
    probe = tmp_path / "probe.py"
    probe.write_text("import numpy\nfrom . import mesh\n\ndef f():\n    from pxr import Usd\n"
                     "    from ..usd import mesh as m\n    return Usd, m\n")
    assert arrows_up(probe, "refit_pipeline.geometry.probe") == [
        "refit_pipeline.geometry.probe:5: geometry imports pxr",
        "refit_pipeline.geometry.probe:6: geometry imports refit_pipeline.usd"]
    assert arrows_up(probe, "refit_pipeline.cli") == []  # the CLI may import anything


def test_executors_know_nothing_of_the_work_they_run():
    # the back ends are generic (no import of the runner, jobs or plans), so no cycle can form
    # between the runner and any back end
    for path in sorted((PACKAGE / "pipeline" / "executors").glob("*.py")):
        module = _module(path)
        used = {name for _, name in imports(path, module) if name.startswith("refit_pipeline.")}
        assert used <= {"refit_pipeline.errors", "refit_pipeline.pipeline.executors",
                        "refit_pipeline.pipeline.executors.dask", "refit_pipeline.pipeline.executors.local",
                        "refit_pipeline.pipeline.threads", "refit_pipeline.pipeline.logs", "refit_pipeline.text"}, (module, used)


def module_graph(files: list[Path], root: Path = PACKAGE.parent) -> dict[str, set[str]]:
    """{module: the package's modules it imports}, lazy imports included. ``from a import b``
    counts as an import of module ``a.b`` when there is one; a package's ``__init__``
    importing its own submodules (re-exports, a lazy factory) is not an edge: that is how
    a package presents its parts, and a submodule importing its package's names back is
    then no cycle."""
    modules = {_module(f, root): f for f in files}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for m, f in modules.items():
        package = m if f.name == "__init__.py" else m.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    head = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(head + ([node.module] if node.module else []))
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            for name in names:
                own_part = f.name == "__init__.py" and name.startswith(m + ".")
                if name in modules and name != m and not own_part:
                    graph[m].add(name)
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycle_inside_a_package_either():
    graph = module_graph(sorted(PACKAGE.rglob("*.py")))
    assert len(graph) > 40 and graph["refit_pipeline.cli"]
    assert import_cycles(graph) == []


def test_the_cycle_check_sees_a_lazy_cycle(tmp_path):
    pkg = tmp_path / "refit_pipeline" / "usd"
    pkg.mkdir(parents=True)
    (pkg.parent / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from .a import f\n")  # a re-export: not an edge
    (pkg / "a.py").write_text("def f():\n    from refit_pipeline.usd.b import g\n    return g\n")
    (pkg / "b.py").write_text("from refit_pipeline.usd import a\n\ndef g():\n    return a\n")
    graph = module_graph(sorted((tmp_path / "refit_pipeline").rglob("*.py")), tmp_path)
    assert graph["refit_pipeline.usd"] == set()
    assert import_cycles(graph) == [["refit_pipeline.usd.a", "refit_pipeline.usd.b"]]
