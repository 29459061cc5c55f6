"""The command line's outputs (issue 23, trap 5): ``-`` for standard output, ``--json``
for fit, adapt and bounds, the closed-loop fit from files, a fast ``--version`` and
help texts that show each default once."""

import argparse
import json
import subprocess
import sys
import time

import control
import numpy as np
import pytest

from mtcontrol.cli.app import MODULES, build_parser, main
from mtcontrol.fitting.results import AdaptResult, FitResult
from mtcontrol.model.io import save_targets
from mtcontrol.model.targets import random_targets

FAST = ["--restarts", "2", "--maxiter", "20", "--no-progress"]


def lqg(P):
    K, _, _ = control.lqr(P, np.eye(2), 1)
    L, _, _ = control.lqe(P.A, np.eye(2), P.C, np.eye(2), 0.01)
    return control.ss(P.A - P.B @ K - L @ P.C, L, K, 0)


def test_out_and_json_dash_write_json_to_standard_output(tmp_path, capsys, monkeypatch):
    # Before: a file named "-" was created, and no command printed JSON.
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "--random", "2", "--order", "2", *FAST, "--out", "-"]) == 0
    out = capsys.readouterr().out
    result = FitResult.from_dict(json.loads(out))
    assert result.M == 2 and not (tmp_path / "-").exists()
    assert main(["fit", "--random", "2", "--order", "2", *FAST, "--json", "-",
                 "--out", "r.json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["cost"] == pytest.approx(FitResult.load(tmp_path / "r.json").cost)
    assert [r["task"] for r in record["tasks"]] == [0, 1] and record["status"] in (0, 1)
    assert main(["fit", "--random", "2", "--order", "2", *FAST, "--json", "-",
                 "--out", "-"]) == 2
    assert "--out and --json are all '-'" in capsys.readouterr().err
    assert main(["demo", "--out", "-"]) == 2
    assert "writes a directory" in capsys.readouterr().err


def test_adapt_and_bounds_print_json(tmp_path, capsys):
    targets = save_targets(tmp_path / "t.json", random_targets(3, seed=1))
    new = save_targets(tmp_path / "new.json", random_targets(1, seed=7))
    assert main(["fit", str(targets), "--order", "2", *FAST, "--out",
                 str(tmp_path / "r.json")]) == 0
    capsys.readouterr()
    assert main(["adapt", str(tmp_path / "r.json"), str(new), "--restarts", "2",
                 "--no-joint", "--no-progress", "--json", "-",
                 "--out", str(tmp_path / "a.json")]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["h2_error"] == pytest.approx(AdaptResult.load(tmp_path / "a.json").h2_error)
    assert len(record["neurons"]) == 2 and record["joint_h2_error"] is None
    assert main(["bounds", str(targets), "--order", "2", "--json", "-"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["M"] == 3 and record["theorem4_J2_lower_bound"] >= 0


def test_fit_with_plants_is_the_closed_loop_fit(tmp_path, capsys):
    plants = [control.ss([[0, 1], [0, -2]], [[0], [4]], [[1, 0]], 0),
              control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], 0)]
    save_targets(tmp_path / "K.json", [lqg(P) for P in plants])
    (tmp_path / "P.json").write_text(json.dumps(
        [{"A": np.asarray(P.A).tolist(), "B": np.asarray(P.B).tolist(),
          "C": np.asarray(P.C).tolist()} for P in plants]))   # unstable plants
    argv = ["fit", str(tmp_path / "K.json"), "--plants", str(tmp_path / "P.json"),
            "--order", "2", "--restarts", "2", "--maxiter", "20", "--no-progress"]
    assert main(argv) == 2
    assert "pass sign=-1" in capsys.readouterr().err
    assert main([*argv, "--sign", "-1", "--json", "-"]) == 0
    captured = capsys.readouterr()
    record = json.loads(captured.out)
    assert record["method"] == "closed-loop" and record["closed_loop"]["sign"] == -1
    assert record["closed_loop"]["stable"] and record["message"] in captured.out
    assert captured.err == ""                # the message is in the record, not a warning
    assert main([*argv, "--sign", "-1"]) == 0
    assert "closed loops (sign -1)" in capsys.readouterr().out
    assert main(["fit", "--random", "2", "--order", "2", "--sign", "-1"]) == 2
    assert "--sign applies to the closed-loop fit" in capsys.readouterr().err


def test_version_is_fast_and_imports_nothing_heavy():
    # Before: the whole stack was imported (about 2.5 s of CPU).
    start = time.process_time()
    done = subprocess.run([sys.executable, "-X", "importtime", "-m", "mtcontrol",
                           "--version"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.startswith("mtcontrol ")
    imported = {line.split("|")[-1].strip() for line in done.stderr.splitlines()
                if line.startswith("import time:")}
    assert "mtcontrol" in imported
    assert not imported & {"numpy", "scipy", "control", "matplotlib"}
    assert time.process_time() - start < 5        # (the child's CPU is not counted)


def _actions(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _actions(sub)
        else:
            yield parser, action


def test_help_shows_each_default_once_and_never_none():
    # Before: "(default: None)" and "(default 2, as in the paper) (default: 2)".
    for parser, action in _actions(build_parser()):
        if not action.help or action.help == argparse.SUPPRESS:
            continue
        text = parser._get_formatter()._expand_help(action)
        assert "(default: None)" not in text, (parser.prog, action.dest)
        assert "default: False" not in text, (parser.prog, action.dest)
        assert text.count("default") <= 1, (parser.prog, action.dest, text)
    assert list(MODULES) == ["fit", "adapt", "reproduce", "bounds", "demo"]


@pytest.mark.parametrize("command", list(MODULES))
def test_rendered_help_has_no_none_default(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: None)" not in text and "(default: False)" not in text
    assert "%(default" not in text
