"""Sphinx configuration of the mtcontrol documentation.

``python -m sphinx -W -b html docs docs/_build/html`` from the repository root builds it.
Two pages are written here, before the build, so that they never go stale:

* ``api.rst``: the API reference, one autosummary entry per name in
  ``mtcontrol.__all__`` (a name added to the package appears without editing any page);
* the tutorial's output (``_generated/``): ``docs/tutorial.py`` is executed when its
  output is missing or older than the script or the package.
"""

import importlib.util
import os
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
# A module page documents what the module defines; names it re-exports are documented
# where they are defined (and at the top level).
autodoc_default_options = {"members": True, "ignore-module-all": True,
                           # re-exported by mtcontrol.objective, documented at the top
                           "exclude-members": "NotHurwitzError"}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
default_role = "literal"
intersphinx_mapping = {}
templates_path = []
exclude_patterns = ["_build", "_generated/*.txt"]
html_theme = "alabaster"
html_static_path = []
html_theme_options = {"description": "One neural controller, many linear tasks",
                      "fixed_sidebar": True, "page_width": "1100px"}

# The submodules documented beside the top-level names (their own __all__).
MODULES = ["activation", "lti", "h2", "targets", "io", "controller", "coordinates", "objective",
           "multitask_objective", "optimize", "bounds", "l1_bound", "results", "starts",
           "loops", "closed_loop_objective", "closed_loop_fit", "fitting", "adaptation",
           "simulation", "plants", "sweep", "experiments", "plots", "demo"]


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
        "The package's modules, each one idea; their pages describe the module and list",
        "what it holds (names not exported at the top level included).",
        "",
        ".. autosummary::",
        "   :toctree: generated",
        "",
    ]
    lines += [f"   {m}" for m in MODULES]      # relative to the current module, mtcontrol
    text = "\n".join(lines) + "\n"
    page = HERE / "api.rst"
    if not page.exists() or page.read_text() != text:
        page.write_text(text)


def run_tutorial():
    """Execute ``tutorial.py`` if its output is missing or stale."""
    script = HERE / "tutorial.py"
    out = HERE / "_generated" / "tutorial_output.txt"
    sources = [script, *sorted((ROOT / "src" / "mtcontrol").rglob("*.py"))]
    if out.exists() and out.stat().st_mtime >= max(p.stat().st_mtime for p in sources):
        return
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep
               + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    subprocess.run([sys.executable, str(script)], check=True, env=env, cwd=ROOT)


write_api_page()
run_tutorial()
