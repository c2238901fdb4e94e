"""The layers of tsnr_cli (README "Architecture"): every import, function-level imports
included, points down the layers or stays inside its own, and the import graph has no
cycle. A module that reached up (a controller reading the config loader, a figure running a
simulation) would make this fail.

The package root (``tsnr_cli/__init__.py``) is the public API and sits at the top: a module
inside the package that imports it (``from tsnr_cli import __version__``) imports upward.
``importlib.import_module("tsnr_cli....")`` counts as an import when its name is a literal
or taken from a module-level constant; one whose name the walk cannot read fails the test,
so that no import hides from it."""

import ast
from pathlib import Path

import tsnr_cli

PKG = Path(tsnr_cli.__file__).resolve().parent
ROOT = "tsnr_cli"

#: bottom to top; a module belongs to the first entry that is it or a package containing it
#: (the root, ``tsnr_cli`` itself, is only the package's own ``__init__.py``, not its modules)
LAYERS = [
    ("tsnr_cli.errors", "tsnr_cli.kernel_cache", "tsnr_cli.kernel_helpers", "tsnr_cli.build_hook",
     "tsnr_cli.io.schema", "tsnr_cli.about", "tsnr_cli.jsonable"),
    ("tsnr_cli.config.schema",),
    ("tsnr_cli.model",),
    ("tsnr_cli.plants",),
    ("tsnr_cli.control",),
    ("tsnr_cli.kernel_compile",),  # compiles the kernels of model/, plants/ and control/
    ("tsnr_cli.config",),          # loading and the whole-scenario checks use the domain
    ("tsnr_cli.sim",),
    ("tsnr_cli.io",),
    ("tsnr_cli.analysis",),
    ("tsnr_cli.experiments",),
    ("tsnr_cli.report",),
    ("tsnr_cli.api", "tsnr_cli.cli", ROOT),
]


def layer_of(module: str) -> int:
    for n, names in enumerate(LAYERS):
        if any(module == p or (p != ROOT and module.startswith(p + ".")) for p in names):
            return n
    raise AssertionError(f"{module} is in no layer: add it to LAYERS")


def _module(path: Path, pkg: Path) -> str:
    parts = path.relative_to(pkg.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _constants(tree: ast.Module) -> dict[str, ast.expr]:
    """Module-level ``NAME = value`` (and annotated) assignments: name -> value."""
    found = {}
    for node in tree.body:
        if isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    found[target.id] = node.value
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
            found[node.target.id] = node.value
    return found


def _strings(node: ast.expr, constants: dict[str, ast.expr]) -> list[str] | None:
    """The module names an ``import_module`` argument can take: a literal, a module-level
    constant, or an item of one (every string value of a constant dict, tuple or list);
    None when the walk cannot tell."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.Subscript):
        node = node.value
    if isinstance(node, ast.Name) and node.id in constants:
        value = constants[node.id]
        if isinstance(value, ast.Dict):
            items = value.values
        elif isinstance(value, (ast.Tuple, ast.List, ast.Set)):
            items = value.elts
        else:
            items = [value]
        if items and all(isinstance(i, ast.Constant) and isinstance(i.value, str) for i in items):
            return [i.value for i in items]
    return None


def _dynamic_import(node: ast.AST) -> bool:
    """``importlib.import_module(...)``, ``import_module(...)`` or ``__import__(...)``."""
    if not isinstance(node, ast.Call):
        return False
    f = node.func
    return ((isinstance(f, ast.Attribute) and f.attr == "import_module")
            or (isinstance(f, ast.Name) and f.id in ("import_module", "__import__")))


def import_graph(pkg: Path = PKG, unresolved: list[str] | None = None) -> dict[str, set[str]]:
    """module -> the modules of ``pkg`` it imports anywhere in its body (resolved to modules);
    ``unresolved`` collects the dynamic imports whose name the walk cannot read."""
    modules = {_module(p, pkg): p for p in pkg.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        deps = set()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        tree = ast.parse(path.read_text(), str(path))
        constants = _constants(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                # "from pkg import mod" imports the module pkg.mod when there is one
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            elif _dynamic_import(node):
                targets = _strings(node.args[0], constants) if node.args else None
                if targets is None:
                    if unresolved is not None:
                        unresolved.append(f"{path.relative_to(pkg.parent).as_posix()}:{node.lineno}")
                    continue
            else:
                continue
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name:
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


def test_the_walk_sees_the_root_and_dynamic_imports(tmp_path):
    pkg = tmp_path / "tsnr_cli"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("def f():\n    from tsnr_cli import sub\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text(
        "import importlib\nfrom importlib import import_module\n"
        "NAMES = {'b': 'tsnr_cli.sub.b'}\nC = 'tsnr_cli.sub.c'\n"
        "def g(k, n):\n    from tsnr_cli import __version__\n    importlib.import_module(NAMES[k])\n"
        "    import_module(C)\n    importlib.import_module('tsnr_cli.sub.d')\n    importlib.import_module(n)\n")
    for m in "bcd":
        (pkg / "sub" / f"{m}.py").write_text("")
    unresolved = []
    graph = import_graph(pkg, unresolved)
    assert graph["tsnr_cli"] == {"tsnr_cli.sub"}
    assert graph["tsnr_cli.sub.a"] == {"tsnr_cli", "tsnr_cli.sub.b", "tsnr_cli.sub.c", "tsnr_cli.sub.d"}
    assert unresolved == ["tsnr_cli/sub/a.py:10"]


def test_no_import_cycle_in_tsnr_cli():
    graph = import_graph()
    assert "tsnr_cli.analysis.metrics" in graph["tsnr_cli.report.figures"]   # the walk sees imports
    assert "tsnr_cli.api" in graph["tsnr_cli"]                                 # the root's too
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_every_dynamic_import_names_its_module():
    unresolved = []
    import_graph(unresolved=unresolved)
    assert not unresolved, "importlib.import_module with a name the walk cannot read: " + ", ".join(unresolved)


def test_imports_point_down_the_layers():
    upward = [f"{m} (layer {layer_of(m)}) imports {d} (layer {layer_of(d)})"
              for m, deps in sorted(import_graph().items()) for d in sorted(deps) if layer_of(d) > layer_of(m)]
    assert not upward, "\n".join(upward)
