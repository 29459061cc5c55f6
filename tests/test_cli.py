import json
import subprocess
import sys

import pytest

from mtcontrol.cli.app import MODULES, main
from mtcontrol.fitting.results import FitResult
from mtcontrol.model.io import load_targets, save_targets
from mtcontrol.model.targets import random_targets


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
    assert all(name in text for name in list(MODULES))


@pytest.mark.parametrize("command", list(MODULES))
def test_every_command_has_a_help_text(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: mtcontrol " + command)
    assert len(text.splitlines()) > 5


@pytest.mark.slow
def test_help_exits_0_in_a_real_process():
    # `python -m mtcontrol` as a user runs it: the entry point, argparse and every
    # subcommand's module import.  The processes run side by side.
    argvs = [["--help"]] + [[command, "--help"] for command in list(MODULES)]
    procs = [subprocess.Popen([sys.executable, "-m", "mtcontrol", *argv], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for argv in argvs]
    for argv, proc in zip(argvs, procs):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, (argv, err)
        assert out.startswith("usage: mtcontrol"), (argv, out[:200])


def test_the_package_loads_without_fcntl():
    # fcntl is POSIX only, so mtcontrol must not need it at import time.  (It is in
    # sys.modules after `import mtcontrol` on Linux all the same: the standard library's
    # subprocess imports it, and scipy, control and matplotlib import subprocess.  So
    # this blocks it, as on a platform without it, and imports every entry point.)
    code = ("import sys; sys.modules['fcntl'] = None\n"
            "import mtcontrol, mtcontrol.cli, mtcontrol.cli.reproduce, mtcontrol.sweeps.runner\n"
            "assert sys.modules['fcntl'] is None\n"
            "print('ok')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
