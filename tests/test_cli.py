import json

import pytest

from mtcontrol.cli import COMMANDS, main
from mtcontrol.results import FitResult
from mtcontrol.io import load_targets, save_targets
from mtcontrol.targets import random_targets


def test_fit_command_prints_the_table_and_saves(tmp_path, capsys):
    out = tmp_path / "r.json"
    code = main(["fit", "--random", "3", "--order", "2", "--seed", "1", "--restarts", "2",
                 "--maxiter", "100", "--no-progress", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "total cost J" in text and "H2 error^2" in text
    res = FitResult.load(out)
    assert res.M == 3 and res.N == 2
    assert f"{res.cost:.6g}" in text


def test_fit_command_reads_a_targets_file(tmp_path, capsys):
    path = save_targets(tmp_path / "t.json", random_targets(2, seed=3))
    assert len(load_targets(path)) == 2
    assert main(["fit", str(path), "--order", "2", "--maxiter", "50", "--restarts", "1",
                 "--no-progress"]) == 0
    assert "total cost J" in capsys.readouterr().out


@pytest.mark.parametrize("content, pattern", [
    ("{oops", "not valid JSON"),
    (json.dumps([{"A": [[1.0]], "B": [[1.0]], "C": [[1.0]]}]), "target 0 is not stable"),
    (json.dumps({"x": 1}), "expected a list"),
])
def test_bad_targets_file_gives_a_clear_error(tmp_path, capsys, content, pattern):
    path = tmp_path / "t.json"
    path.write_text(content)
    assert main(["fit", str(path), "--order", "2"]) == 2
    assert pattern in capsys.readouterr().err


def test_missing_file_and_conflicting_arguments(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "nope.json"), "--order", "2"]) == 2
    assert "cannot read targets file" in capsys.readouterr().err
    assert main(["fit", "--order", "2"]) == 2
    assert "exactly one" in capsys.readouterr().err


def test_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert all(name in text for name in COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_a_help_text(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: mtcontrol " + command)
    assert len(text.splitlines()) > 5
