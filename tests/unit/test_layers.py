"""The layers of tsnr_cli (README "Architecture"): every import, function-level imports
included, points down the layers or stays inside its own, and the import graph has no
cycle. A module that reached up (a controller reading the config loader, a figure running a
simulation) would make this fail."""

import ast
from pathlib import Path

import tsnr_cli

PKG = Path(tsnr_cli.__file__).resolve().parent

#: bottom to top; a module belongs to the first entry that is it or a package containing it
LAYERS = [
    ("tsnr_cli.errors", "tsnr_cli.kernel_cache", "tsnr_cli.kernel_helpers", "tsnr_cli.kernel_compile",
     "tsnr_cli.build_hook", "tsnr_cli.io.schema", "tsnr_cli.about", "tsnr_cli.jsonable"),
    ("tsnr_cli.config.schema",),
    ("tsnr_cli.model",),
    ("tsnr_cli.plants",),
    ("tsnr_cli.control",),
    ("tsnr_cli.config",),          # loading and the whole-scenario checks use the domain
    ("tsnr_cli.sim",),
    ("tsnr_cli.io",),
    ("tsnr_cli.analysis",),
    ("tsnr_cli.experiments",),
    ("tsnr_cli.report",),
    ("tsnr_cli.api", "tsnr_cli.cli", "tsnr_cli"),
]

def layer_of(module: str) -> int:
    for n, names in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in names if p != "tsnr_cli"):
            return n
    assert module == "tsnr_cli", f"{module} is in no layer: add it to LAYERS"
    return len(LAYERS) - 1


def _module(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """module -> the tsnr_cli modules it imports anywhere in its body (resolved to modules)."""
    modules = {_module(p): p for p in PKG.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        deps = set()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                # "from pkg import mod" imports the module pkg.mod when there is one
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name and t != "tsnr_cli":
                    deps.add(t)
        graph[name] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for d in sorted(graph.get(n, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (found := visit(d)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_cycle_in_tsnr_cli():
    graph = import_graph()
    assert "tsnr_cli.analysis.metrics" in graph["tsnr_cli.report.figures"]   # the walk sees imports
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_imports_point_down_the_layers():
    upward = [f"{m} (layer {layer_of(m)}) imports {d} (layer {layer_of(d)})"
              for m, deps in import_graph().items() for d in deps if layer_of(d) > layer_of(m)]
    assert not upward, "\n".join(upward)
