"""Sphinx configuration of the mtcontrol documentation.

``python -m sphinx -W -b html docs docs/_build/html`` from the repository root builds it.
What the pages show is written here, before the build, so that it never goes stale:

* ``api.rst``: the API reference, one autosummary entry per name in
  ``mtcontrol.__all__`` and one page per public module, found by walking the package
  (:func:`public_modules`: a name or a module added to the package appears without
  editing any page);
* the output of the scripts the pages quote (``_generated/``): ``docs/tutorial.py``
  and ``docs/own_plants.py`` are executed when their output is missing or older than
  the script or the package;
* the examples gallery (``examples/index.rst``): every script of ``docs/examples`` is
  executed the same way, its printed output and its matplotlib figures kept, and the
  page lists them with the code.
"""

import ast
import importlib.util
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "src"))

import mtcontrol  # noqa: E402

project = "mtcontrol"
author = "mtcontrol contributors"
copyright = "2025-2026, mtcontrol contributors"
release = version = mtcontrol.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.intersphinx",
    "sphinx.ext.viewcode",
    "numpydoc",
]
# MathJax from the docs extra, so that the pages' equations render without a network;
# without it Sphinx loads MathJax from its CDN.
if importlib.util.find_spec("sphinx-mathjax-offline") is not None:
    extensions.append("sphinx-mathjax-offline")

autosummary_generate = True
# A module page documents what the module defines (a module re-exports nothing).
autodoc_default_options = {"members": True, "ignore-module-all": True}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
default_role = "literal"
intersphinx_mapping = {}
templates_path = []
exclude_patterns = ["_build", "_generated/*.txt", "_generated/**/*.txt"]
html_theme = "alabaster"
html_static_path = []
html_theme_options = {"description": "One neural controller, many linear tasks",
                      "fixed_sidebar": True, "page_width": "1100px"}

def public_modules() -> list:
    """The package's public modules and folders (no name component starts with an
    underscore), the folders before their modules, in the order of the import walk."""
    return [info.name for info in pkgutil.walk_packages(mtcontrol.__path__, "mtcontrol.")
            if not any(part.startswith("_") for part in info.name.split(".")[1:])]


def write_api_page():
    """``api.rst`` from ``mtcontrol.__all__`` (and the submodules' pages)."""
    lines = [
        "API reference",
        "=============",
        "",
        "Every name that ``import mtcontrol`` exports (``mtcontrol.__all__``), generated",
        "from the docstrings.  Each page lists the parameters, returns and examples.",
        "",
        ".. currentmodule:: mtcontrol",
        "",
        ".. autosummary::",
        "   :toctree: generated",
        "",
    ]
    lines += [f"   {name}" for name in mtcontrol.__all__]
    lines += [
        "",
        "Modules",
        "-------",
        "",
        "The package's folders, each a chapter of the user guide, and their modules, each",
        "one idea (the list is the package's, walked when the documentation is built); their",
        "pages describe the module and list what it holds, names not exported at the top",
        "level included.  :doc:`develop` describes the layout.",
        "",
        ".. autosummary::",
        "   :toctree: generated",
        "",
    ]
    lines += [f"   {m.removeprefix('mtcontrol.')}" for m in public_modules()]
    text = "\n".join(lines) + "\n"
    page = HERE / "api.rst"
    if not page.exists() or page.read_text() != text:
        page.write_text(text)


def _stale(output, script):
    """Whether ``output`` is missing or older than ``script`` or the package."""
    sources = [script, *sorted((ROOT / "src" / "mtcontrol").rglob("*.py"))]
    return not output.exists() or output.stat().st_mtime < max(p.stat().st_mtime
                                                                 for p in sources)


def _run(argv):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep
               + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, *argv], env=env, cwd=ROOT, capture_output=True,
                          text=True)
    if done.returncode:
        raise RuntimeError(f"{' '.join(argv)} failed:\n{done.stderr}")
    return done.stdout


def run_scripts():
    """Execute ``tutorial.py`` and ``own_plants.py`` if their output is missing or stale
    (each writes its own output under ``_generated/``)."""
    for script, output in (("tutorial.py", "tutorial_output.txt"),
                           ("own_plants.py", "own_plants/switching.txt")):
        if _stale(HERE / "_generated" / output, HERE / script):
            _run([str(HERE / script)])


#: How the gallery runs an example: the script as ``__main__``, then every open
#: matplotlib figure saved as ``<prefix>_<k>.png``.
GALLERY_RUNNER = """
import runpy, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
runpy.run_path(sys.argv[1], run_name="__main__")
for k, number in enumerate(plt.get_fignums()):
    plt.figure(number).savefig(f"{sys.argv[2]}_{k}.png", dpi=100)
"""


def build_gallery():
    """``examples/index.rst``: per script of ``examples/`` its docstring (title and
    description), its figures, its output and its code (run when stale)."""
    out = HERE / "_generated" / "examples"
    out.mkdir(parents=True, exist_ok=True)
    lines = ["Examples", "========", "",
             "Short scripts, each executed by every documentation build that finds its",
             "output older than the script or the package: what each page shows is",
             "what the code printed and drew.  Copy one and change it.", "",
             ".. contents::", "   :local:", ""]
    for script in sorted((HERE / "examples").glob("*.py")):
        name, text = script.stem, out / f"{script.stem}.txt"
        if _stale(text, script):
            for old in out.glob(f"{name}_*.png"):
                old.unlink()
            text.write_text(_run(["-c", GALLERY_RUNNER, str(script), str(out / name)]))
        tree = ast.parse(script.read_text())
        title, _, body = ast.get_docstring(tree).partition("\n")
        code_start = tree.body[0].end_lineno + 2
        lines += [title.strip().rstrip("."), "-" * len(title.strip().rstrip(".")), "",
                  body.strip(), ""]
        lines += [line for png in sorted(out.glob(f"{name}_*.png"))
                  for line in (f".. image:: ../_generated/examples/{png.name}",
                               f"   :alt: the figure of {script.name}", "")]
        lines += [f"What ``{script.name}`` prints:", "",
                  f".. literalinclude:: ../_generated/examples/{name}.txt",
                  "   :language: text", "",
                  f"The script (``docs/examples/{script.name}``):", "",
                  f".. literalinclude:: {script.name}", "   :language: python",
                  f"   :lines: {code_start}-", ""]
    page = HERE / "examples" / "index.rst"
    text = "\n".join(lines)
    if not page.exists() or page.read_text() != text:
        page.write_text(text)


write_api_page()
run_scripts()
build_gallery()
