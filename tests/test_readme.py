"""The README's Python snippets run as they stand, each in a fresh namespace."""

import re
from pathlib import Path

import matplotlib
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


def test_the_readme_has_its_two_snippets():
    assert len(BLOCKS) == 2
    assert all(block.startswith("import mtcontrol") for block in BLOCKS)


def run(block, tmp_path, monkeypatch):
    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)         # the first snippet saves result.json
    exec(compile(block, str(README), "exec"), {"__name__": "readme"})


def test_the_first_snippet_runs(tmp_path, monkeypatch):
    run(BLOCKS[0], tmp_path, monkeypatch)
    assert (tmp_path / "result.json").exists()


@pytest.mark.slow
def test_the_second_snippet_runs(tmp_path, monkeypatch):
    run(BLOCKS[1], tmp_path, monkeypatch)
