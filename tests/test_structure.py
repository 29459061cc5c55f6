"""The package's static structure, read from the source with ``ast``.

* no module imports an underscore name from another mtcontrol module (``from .x import _y``);
* mtcontrol modules are imported at module level only (no imports inside functions),
  but for the deferred imports of the entry points (:data:`DEFERRED`);
* the module-level import graph between mtcontrol modules has no cycle;
* :mod:`mtcontrol.optimize` imports nothing from the package (it is generic numerics);
* no module is longer than :data:`MAX_LINES` lines.
"""

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "mtcontrol"
MAX_LINES = 620


def module_name(path):
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
TREES = {name: ast.parse(path.read_text(encoding="utf-8"), str(path))
         for name, path in MODULES.items()}


def is_package(name):
    return MODULES[name].name == "__init__.py"


def resolve(importer, node):
    """The absolute module an ``ImportFrom`` names (``from ..x import y`` in a.b.c -> a.x)."""
    if node.level == 0:
        return node.module
    base = importer.split(".")
    if not is_package(importer):
        base.pop()
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_statements(tree):
    """``(node, at module level)`` for every import statement of ``tree``; module level
    includes module-level ``if``/``try`` blocks, but not function or class bodies."""
    parents = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node

    def top_level(node):
        while node in parents:
            node = parents[node]
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                return False
        return True

    return [(node, top_level(node)) for node in ast.walk(tree)
            if isinstance(node, (ast.Import, ast.ImportFrom))]


def imports(name, tree):
    """``(node, imported mtcontrol modules, imported names, at module level)`` per import
    of an mtcontrol module in ``tree``.  ``from pkg import x`` counts as importing the
    module ``pkg.x`` when that is a module, and ``pkg`` otherwise."""
    out = []
    for node, top in import_statements(tree):
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names if a.name.split(".")[0] == "mtcontrol"]
            if mods:
                out.append((node, mods, [], top))
        else:
            target = resolve(name, node)
            if target is None or target.split(".")[0] != "mtcontrol":
                continue
            mods, names = [], []
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in MODULES:
                    mods.append(sub)
                else:
                    mods.append(target)
                    names.append(alias.name)
            out.append((node, sorted(set(mods)), names, top))
    return out


IMPORTS = {name: imports(name, tree) for name, tree in TREES.items()}

#: Imports inside a function that are the point of the function: the command line's
#: entry answers ``--version`` before it imports the commands (and with them NumPy,
#: SciPy and python-control).  They count in the import graph all the same.
DEFERRED = {("mtcontrol.cli", "mtcontrol.cli.app")}


def test_the_source_tree_is_found():
    assert {"mtcontrol", "mtcontrol.optimize", "mtcontrol.cli"} <= set(MODULES)


def test_no_private_name_is_imported_from_another_module():
    # A leading underscore means "this module's own"; shared helpers live in the
    # underscore *modules* (_serialize, _validation, ...) under public names.
    # Dunders such as __version__ are public by convention.
    bad = [f"{name}:{node.lineno} imports {n} from {mods[0]}"
           for name, found in IMPORTS.items() for node, mods, names, _ in found
           for n in names if n.startswith("_") and not (n.startswith("__") and n.endswith("__"))]
    assert not bad, "\n".join(bad)


def test_mtcontrol_modules_are_imported_at_module_level_only():
    # A function-level import hides a dependency (and often a cycle) from the graph.
    bad = [f"{name}:{node.lineno} imports {', '.join(mods)} inside a function or class"
           for name, found in IMPORTS.items() for node, mods, _, top in found
           if not top and not all((name, m) in DEFERRED for m in mods)]
    assert not bad, "\n".join(bad)


def graph():
    edges = {name: {m for _, mods, _, top in found for m in mods if m != name}
             for name, found in IMPORTS.items()}
    # The package binds its names on first use (mtcontrol._HOMES), not by import
    # statements.
    import mtcontrol
    edges["mtcontrol"] |= {f"mtcontrol.{m}" for m in mtcontrol._HOMES}
    return edges


def find_cycle(edges):
    """One cycle of the directed graph as a list of nodes, or None (depth-first search)."""
    state, stack = {}, []

    def visit(u):
        state[u] = "open"
        stack.append(u)
        for v in sorted(edges.get(u, ())):
            if state.get(v) == "open":
                return stack[stack.index(v):] + [v]
            if v not in state:
                found = visit(v)
                if found:
                    return found
        stack.pop()
        state[u] = "done"
        return None

    for u in sorted(edges):
        if u not in state:
            found = visit(u)
            if found:
                return found
    return None


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_module_import_graph_has_no_cycle():
    # Modules form layers: each one can be imported (and understood) after the ones it
    # imports.  A cycle would make the import order, hence the behaviour, fragile.
    cycle = find_cycle(graph())
    assert cycle is None, " -> ".join(cycle)


def test_optimize_imports_nothing_from_the_package():
    # The optimizers are problem-agnostic: optimize and its helpers _trust_region and
    # _subproblems (split off for length) import nothing from the package but each
    # other, one way.
    allowed = {"mtcontrol.optimize": {"mtcontrol._trust_region", "mtcontrol._subproblems"},
               "mtcontrol._trust_region": {"mtcontrol._subproblems"},
               "mtcontrol._subproblems": set()}
    for name, ok in allowed.items():
        found = [(node.lineno, mods) for node, mods, _, _ in IMPORTS[name] if set(mods) - ok]
        assert not found, (name, found)
        relative = [n.lineno for n in ast.walk(TREES[name])
                    if isinstance(n, ast.ImportFrom) and n.level]
        assert not relative, (name, relative)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_is_longer_than_the_limit(name):
    n = len(MODULES[name].read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{MODULES[name]} has {n} lines"


def test_no_module_imports_fcntl_at_module_level():
    # fcntl is POSIX only; the package must load where it is missing (sweep.py takes its
    # lock with a function-level import).
    bad = [f"{name}:{node.lineno}" for name, tree in TREES.items()
           for node, top in import_statements(tree)
           if top and "fcntl" in [a.name for a in node.names] + [getattr(node, "module", None)]]
    assert not bad, bad


def test_the_package_binds_exactly_its_public_names():
    import mtcontrol
    homes = [n for names in mtcontrol._HOMES.values() for n in names]
    assert sorted(homes) == sorted(mtcontrol.__all__) and len(set(homes)) == len(homes)
    for module, names in mtcontrol._HOMES.items():
        home = importlib.import_module(f"mtcontrol.{module}")
        assert all(getattr(mtcontrol, name) is getattr(home, name) for name in names)


def test_import_and_version_load_nothing_heavy():
    # `import mtcontrol` and `mtcontrol --version` (the console script's entry) import
    # neither NumPy, SciPy nor python-control: 2 s of CPU before (issue 23).
    code = ("import sys, mtcontrol, mtcontrol.cli\n"
            "assert mtcontrol.cli.main(['--version']) == 0\n"
            "heavy = [m for m in ('numpy', 'scipy', 'control', 'matplotlib') if m in sys.modules]\n"
            "print(heavy)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [f"mtcontrol {mtcontrol_version()}", "[]"]


def test_a_submodule_import_keeps_the_function_named_loops():
    code = ("import mtcontrol.simulation, mtcontrol\n"
            "print(callable(mtcontrol.loops), mtcontrol.loops.__module__)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.stdout.split() == ["True", "mtcontrol.loops"], done.stderr


def mtcontrol_version():
    import mtcontrol
    return mtcontrol.__version__
