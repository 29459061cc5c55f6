"""The package's static structure, read from the source with ``ast``.

The package is a stack of folders, each a chapter of the user guide, on the ground
utilities at the top level (:data:`FOLDERS`, bottom first).  Its rules:

* every folder has its own layering rule (:data:`RULES`): the folders it may import;
  together they say that no import goes back up the stack, and ``optimize`` imports
  nothing from the package;
* ``paper`` is imported only by the package itself (``mtcontrol.__init__``) and the
  command line, the command line only by ``mtcontrol.__main__``;
* the module-level import graph has no cycle and is at most :data:`MAX_DEPTH` modules
  deep;
* a folder's ``__init__`` imports nothing: importing one module runs only what it
  imports;
* no module is imported only for one constant from another folder (shared constants
  live in ``_defaults``; ``optimize``, which imports nothing, keeps its own);
* every import of a package name names the module that defines it, and ``__all__``
  lists only names a module defines: each name has one home;
* no module name is hidden by a public name, nor shares its name with one (but the
  command line's, named for their commands);
* no module imports an underscore name from another module, and mtcontrol modules
  are imported at module level only (but for :data:`DEFERRED`).
"""

import ast
import importlib
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "mtcontrol"

#: The folders bottom first; "" is the ground (the top-level modules).  A module may
#: import modules of its own folder and of the folders its rule names.
FOLDERS = ["", "optimize", "model", "objective", "bounds", "fitting", "family", "nonlinear",
           "sweeps", "paper", "cli", "mtcontrol", "__main__"]

#: One layering rule per folder: the folders its modules may import (besides their own).
RULES = {
    "": set(),                                   # ground utilities: ground only
    "optimize": set(),                           # generic numerics: nothing of the package
    "model": {""},
    "objective": {"", "model"},
    "bounds": {"", "model", "objective"},
    "fitting": {"", "optimize", "model", "objective", "bounds"},
    "family": {"", "optimize", "model", "objective", "fitting"},
    "nonlinear": {"", "model"},
    "sweeps": {""},
    "paper": {"", "model", "objective", "bounds", "fitting", "nonlinear", "sweeps"},
    "cli": {"", "model", "bounds", "fitting", "nonlinear", "sweeps", "paper"},
    "mtcontrol": set(FOLDERS[:-3]) | {"paper"},  # the package: its public names
    "__main__": {"", "cli"},
}

#: The longest chain of module-level imports, in modules (``mtcontrol.__main__`` on top).
MAX_DEPTH = 11


def module_name(path):
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
TREES = {name: ast.parse(path.read_text(encoding="utf-8"), str(path))
         for name, path in MODULES.items()}


def folder(name):
    """The folder of a module: "" for the ground, "mtcontrol" and "__main__" for the
    package itself and its entry."""
    parts = name.split(".")
    if name == "mtcontrol":
        return "mtcontrol"
    if len(parts) == 2 and (PACKAGE / parts[1]).is_dir():
        return parts[1]                  # a folder's __init__
    if len(parts) == 2:
        return "__main__" if parts[1] == "__main__" else ""
    return parts[1]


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
DEFERRED = {("mtcontrol.__main__", "mtcontrol.cli.app")}


def defined_names(tree):
    """The names a module's own top-level statements define (imports excluded)."""
    out = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Assign):
            out |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out.add(node.target.id)
    return out - {"__all__"}


DEFINED = {name: defined_names(tree) for name, tree in TREES.items()}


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


def longest_chain(edges):
    """The longest path of the acyclic graph ``edges``, as a list of nodes (top first)."""
    @cache
    def chain(u):
        below = [chain(v) for v in edges.get(u, ()) if v in edges]
        return (u,) + max(below, key=len, default=())

    return list(max((chain(u) for u in sorted(edges)), key=len))


def test_the_source_tree_is_found():
    assert {"mtcontrol", "mtcontrol.optimize.drivers", "mtcontrol.cli.app"} <= set(MODULES)
    assert set(map(folder, MODULES)) == set(FOLDERS) == set(RULES)


def test_the_graph_helpers_work():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None
    assert longest_chain({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == ["a", "b", "c"]


def test_the_module_import_graph_has_no_cycle():
    # Modules form layers: each one can be imported (and understood) after the ones it
    # imports.  A cycle would make the import order, hence the behaviour, fragile.
    cycle = find_cycle(graph())
    assert cycle is None, " -> ".join(cycle)


def test_the_rules_say_that_no_import_goes_back_up():
    # Each rule names only folders below its own: the folders are a stack.
    for f, allowed in RULES.items():
        assert all(FOLDERS.index(a) < FOLDERS.index(f) for a in allowed), f


@pytest.mark.parametrize("name", FOLDERS)
def test_every_folder_keeps_its_layering_rule(name):
    allowed = RULES[name] | {name}
    bad = [f"{importer} imports {m}" for importer, targets in graph().items()
           if folder(importer) == name for m in targets if folder(m) not in allowed]
    assert not bad, "\n".join(bad)


def test_paper_and_the_command_line_are_imported_only_from_the_top():
    for importer, targets in graph().items():
        for m in targets:
            if folder(m) == "paper":
                assert folder(importer) in {"paper", "cli", "mtcontrol"}, (importer, m)
            if folder(m) == "cli":
                assert folder(importer) in {"cli", "__main__"}, (importer, m)


def test_optimize_imports_nothing_from_the_package():
    # Problem-agnostic numerics: absolute imports of its own modules only.
    for name in MODULES:
        if folder(name) != "optimize":
            continue
        found = [(node.lineno, mods) for node, mods, _, _ in IMPORTS[name]
                 if any(folder(m) != "optimize" for m in mods)]
        assert not found, (name, found)
        relative = [n.lineno for n in ast.walk(TREES[name])
                    if isinstance(n, ast.ImportFrom) and n.level]
        assert not relative, (name, relative)


def test_the_import_graph_is_at_most_MAX_DEPTH_modules_deep():
    chain = longest_chain(graph())
    assert len(chain) <= MAX_DEPTH, " -> ".join(chain)


def test_folder_packages_import_nothing():
    # Importing mtcontrol.model.targets runs mtcontrol/model/__init__.py first; it is a
    # docstring, so the import graph is the whole story.
    for name in MODULES:
        if is_package(name) and name not in ("mtcontrol", "mtcontrol.cli"):
            assert not [n for n, _ in import_statements(TREES[name])], name
    assert not [n for n, _ in import_statements(TREES["mtcontrol.cli"])]


def test_no_module_is_imported_only_for_one_constant():
    # A module imported for one constant alone is a floor for a single name: such
    # constants live in _defaults (optimize, which imports nothing, keeps its own).
    bad = []
    for name, found in IMPORTS.items():
        names = {}
        for _node, mods, imported, top in found:
            if top and len(mods) == 1 and imported:
                names.setdefault(mods[0], set()).update(imported)
        for target, imported in names.items():
            if (len(imported) == 1 and next(iter(imported)).isupper()
                    and folder(target) != folder(name)
                    and target != "mtcontrol._defaults" and folder(target) != "optimize"):
                bad.append(f"{name} imports {target} only for {imported}")
    assert not bad, "\n".join(bad)


def test_every_name_has_one_home():
    # An import names the module that defines the name, and __all__ lists only what a
    # module defines (no re-exports below the package itself).
    bad = []
    for name, found in IMPORTS.items():
        for node, mods, imported, _ in found:
            for n in imported:
                target = mods[0]
                if target != "mtcontrol" and n not in DEFINED[target]:
                    bad.append(f"{name}:{node.lineno} imports {n} from {target}, "
                               "which does not define it")
    for name, tree in TREES.items():
        for node in tree.body:
            if (isinstance(node, ast.Assign) and name != "mtcontrol"
                    and any(getattr(t, "id", None) == "__all__" for t in node.targets)):
                foreign = [e.value for e in node.value.elts if e.value not in DEFINED[name]]
                if foreign:
                    bad.append(f"{name}.__all__ lists {foreign}, defined elsewhere")
    assert not bad, "\n".join(bad)


def test_no_module_name_is_a_public_name():
    # mtcontrol.loops is the function; no module may be called loops (nor anything else
    # the package exports), so that no import can hide a name or a name a module.  The
    # command line's modules are named for their commands (mtcontrol fit, ...).
    import mtcontrol
    public = set(mtcontrol.__all__)
    clash = [name for name in MODULES
             if name.rsplit(".", 1)[-1] in public and folder(name) != "cli"]
    assert not clash, clash
    for name in MODULES:
        importlib.import_module(name)
    assert all(not isinstance(getattr(mtcontrol, n), type(mtcontrol)) for n in public)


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


def test_no_module_imports_fcntl_at_module_level():
    # fcntl is POSIX only; the package must load where it is missing (the sweep store
    # takes its lock with a function-level import).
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
        assert all(name in DEFINED[f"mtcontrol.{module}"] for name in names), module


def test_import_and_version_load_nothing_heavy():
    # `import mtcontrol` and `mtcontrol --version` (the console script's entry) import
    # neither NumPy, SciPy nor python-control: 2 s of CPU before (issue 23).
    code = ("import sys, mtcontrol, mtcontrol.__main__\n"
            "assert mtcontrol.__main__.main(['--version']) == 0\n"
            "heavy = [m for m in ('numpy', 'scipy', 'control', 'matplotlib') if m in sys.modules]\n"
            "print(heavy)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [f"mtcontrol {mtcontrol_version()}", "[]"]


def mtcontrol_version():
    import mtcontrol
    return mtcontrol.__version__


def test_the_readme_layout_table_states_the_rules():
    # The README's "Layout of the package" table says what each folder imports; it is
    # the rules above, so that it cannot drift from the code.
    readme = (SRC.parent / "README.md").read_text(encoding="utf-8")
    rows = {}
    for line in readme.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].startswith("`") and cells[0].split("`")[1].endswith("/"):
            name = cells[0].split("`")[1].rstrip("/")
            said = cells[1].split(";")[0]
            rows[name] = set() if said == "nothing" else {
                "" if w.strip() == "ground" else w.strip() for w in said.split(",")}
    assert set(rows) == set(FOLDERS[1:-2]), sorted(rows)
    for name, said in rows.items():  # (the ground may go unsaid)
        assert said - {""} == RULES[name] - {""}, (name, said, RULES[name])
