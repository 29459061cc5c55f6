"""The documentation's form (issue 23): API summaries that end where their sentence
ends, code blocks that fit the page, and the pages the build executes."""

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

import mtcontrol

# The docs extra (pip install ".[docs]"); without it these checks are skipped, as the
# Dask test is without its extra.
pytest.importorskip("docutils")
sphinx_autosummary = pytest.importorskip("sphinx.ext.autosummary")
from docutils.frontend import get_default_settings  # noqa: E402
from docutils.parsers.rst import Parser  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"

#: The widest line a code block may have: wider ones are cut at the page's edge.
WIDTH = 80


def documented_modules():
    """The modules of the API reference: every public one (``docs/conf.py`` walks the
    package the same way)."""
    return [info.name for info in pkgutil.walk_packages(mtcontrol.__path__, "mtcontrol.")
            if not any(part.startswith("_") for part in info.name.split(".")[1:])]


def summarized():
    """``(name, object)`` of everything the API reference shows a summary of: the
    package's names, the documented modules, their public functions and classes, and
    the classes' public methods and properties."""
    out = {f"mtcontrol.{n}": getattr(mtcontrol, n) for n in mtcontrol.__all__}
    for m in documented_modules():
        module = importlib.import_module(m)
        out[module.__name__] = module
        for n in getattr(module, "__all__", []):
            obj = getattr(module, n)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                out[f"{module.__name__}.{n}"] = obj
            if inspect.isclass(obj):
                for attr, value in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    if isinstance(value, (classmethod, staticmethod)):
                        value = value.__func__
                    if inspect.isfunction(value) or isinstance(value, property):
                        out[f"{module.__name__}.{n}.{attr}"] = value
    return sorted(out.items())


SETTINGS = get_default_settings(Parser)


@pytest.mark.parametrize("name, obj", summarized(), ids=[n for n, _ in summarized()])
def test_api_summaries_end_where_their_sentence_ends(name, obj):
    # Before: "Multi-task cost ``J`` (paper eq." and "The loop of Fig." (autosummary
    # takes the first sentence, and a period after an abbreviation ends it).
    doc = inspect.getdoc(obj) or ""
    if not doc:
        return
    summary = sphinx_autosummary.extract_summary(doc.splitlines(), SETTINGS)
    assert summary.count("(") == summary.count(")"), summary
    assert summary.count("``") % 2 == 0, summary
    assert not re.search(r"\b(eq|Eq|Fig|Figs|Sec|Thm|cf|resp|approx)\.$", summary), summary


@pytest.mark.parametrize("name, obj", summarized(), ids=[n for n, _ in summarized()])
def test_api_summaries_are_one_line(name, obj):
    # The first paragraph of a docstring is its summary: one line, as python-control's
    # (the rest of the docstring says the details; measurements are in
    # benchmarks/RESULTS.md, not here).
    doc = inspect.getdoc(obj) or ""
    if not doc:
        return
    summary = doc.split("\n\n")[0]
    assert "\n" not in summary, summary


def rst_code_lines(path):
    """``(line number, text)`` of every line of the code blocks of an rst page: literal
    blocks (after ``::``), ``code-block`` directives and the lines ``literalinclude``
    shows (with ``start-after``, ``end-before``, ``lines`` and ``dedent``)."""
    lines = path.read_text().splitlines()
    out = []
    k = 0
    while k < len(lines):
        line = lines[k]
        stripped = line.strip()
        directive = re.match(r"\s*\.\. (code-block|literalinclude)::\s*(.*)", line)
        if directive or (stripped.endswith("::") and not stripped.startswith("..")):
            indent = len(line) - len(line.lstrip())
            k += 1
            options = {}
            while k < len(lines) and re.match(r"\s+:(\S+):\s*(.*)", lines[k]):
                key, value = re.match(r"\s+:(\S+):\s*(.*)", lines[k]).groups()
                options[key] = value
                k += 1
            if directive and directive.group(1) == "literalinclude":
                out += included(path, directive.group(2), options)
                continue
            body = []
            while k < len(lines) and (not lines[k].strip()
                                      or len(lines[k]) - len(lines[k].lstrip()) > indent):
                body.append((k + 1, lines[k]))
                k += 1
            block = [(n, t) for n, t in body if t.strip()]
            if block:
                cut = min(len(t) - len(t.lstrip()) for _, t in block)
                out += [(n, t[cut:]) for n, t in block]
            continue
        k += 1
    return out


def included(page, target, options):
    source = (page.parent / target).resolve()
    if not source.exists():          # generated output, before the docs are built
        return []
    text = source.read_text().splitlines()
    if "start-after" in options:
        start = next(i for i, t in enumerate(text) if options["start-after"] in t)
        text = text[start + 1:]
    if "end-before" in options:
        text = text[:next(i for i, t in enumerate(text) if options["end-before"] in t)]
    if "lines" in options:
        first = int(options["lines"].split("-")[0])
        text = text[first - 1:]
    dedent = int(options.get("dedent", 0))
    return [(f"{target}", t[dedent:] if t[:dedent].strip() == "" else t) for t in text]


PAGES = sorted(p for p in DOCS.rglob("*.rst") if "_build" not in p.parts
               and "generated" not in p.parts)


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(DOCS)) for p in PAGES])
def test_code_blocks_fit_the_page(page):
    # Before: the tutorial's code was cut at the right edge (lines up to 96 wide).
    wide = [(n, len(t)) for n, t in rst_code_lines(page) if len(t) > WIDTH]
    assert not wide, f"{page.name}: lines wider than {WIDTH}: {wide[:5]}"


def test_the_parser_finds_code_blocks(tmp_path):
    page = tmp_path / "p.rst"
    (tmp_path / "s.py").write_text("a\n# --- step: x\n    wide\n    b\n# --- end\n")
    page.write_text("Text::\n\n    code\n      more\n\nafter\n\n.. code-block:: python\n"
                    "   :caption: c\n\n   x = 1\n\n.. literalinclude:: s.py\n"
                    "   :start-after: # --- step: x\n   :end-before: # --- end\n"
                    "   :dedent: 4\n")
    assert [t for _, t in rst_code_lines(page)] == ["code", "  more", "x = 1", "wide", "b"]


def test_the_own_plants_page_is_executed_by_the_build():
    conf = (DOCS / "conf.py").read_text()
    assert '"own_plants.py"' in conf
    page = (DOCS / "guide" / "own_plants.rst").read_text()
    for step in re.findall(r"# --- step: (\w+)", (DOCS / "own_plants.py").read_text()):
        assert f"# --- step: {step}" in page, step
    assert "own_plants" in (DOCS / "guide" / "index.rst").read_text()
    assert "releases/index" in (DOCS / "index.rst").read_text()
