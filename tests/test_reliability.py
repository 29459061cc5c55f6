"""Process, file and terminal failures, each through a real ``mtcontrol`` process.

Orphaned workers after a SIGKILL, output paths checked before any work, saves through
symbolic links and refusals of non-regular files, concurrent saves from two processes,
progress bars only on a terminal, Dask faults and Ctrl-C.  The subprocesses of one
test run side by side (importing python-control takes seconds on a loaded machine).
"""

from __future__ import annotations

import json
import os
import pty
import signal
import socket
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import mtcontrol
from mtcontrol.cli.app import main
from mtcontrol.exceptions import InvalidInputError
from mtcontrol.model.io import save_targets

SRC = str(Path(mtcontrol.__file__).resolve().parents[1])
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(
    [SRC, *filter(None, [os.environ.get("PYTHONPATH")])]), "OPENBLAS_NUM_THREADS": "1"}
FAST_FIT = ["--random", "2", "-N", "1", "--restarts", "2", "--maxiter", "5"]


def start(args, cwd, **kwargs):
    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen([sys.executable, "-m", "mtcontrol", *args], cwd=cwd, env=ENV,
                            **kwargs)


def run_all(commands, cwd, timeout=120):
    """Run ``mtcontrol`` commands side by side; ``(rc, stdout, stderr)`` of each."""
    procs = [start(args, cwd) for args in commands]
    out = []
    for p in procs:
        o, e = p.communicate(timeout=timeout)
        out.append((p.returncode, o.decode(), e.decode()))
    return out


def assert_one_line_error(result, command, match):
    rc, out, err = result
    assert rc == 2, (rc, out, err)
    assert out == "", out  # nothing ran: no report was printed
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"mtcontrol {command}: error: "), err
    assert match in lines[0], lines[0]


def _children():
    """``{pid: ppid}`` of every process, read from /proc."""
    table = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", "rb") as fh:
                    fields = fh.read().rsplit(b")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != b"Z":
                table[int(entry)] = int(fields[1])
    return table


def _descendants(pid):
    table, found, frontier = _children(), set(), {pid}
    while frontier:
        frontier = {c for c, p in table.items() if p in frontier} - found
        found |= frontier
    return found


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc")
def test_1_workers_die_within_seconds_of_a_sigkill_of_their_driver(tmp_path):
    driver = start(["reproduce", "fig3", "--sets", "1", "--orders", "7", "8", "--workers",
                    "2", "--no-plots", "--no-progress", "--out", str(tmp_path / "out")],
                   tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    procs = set()
    # The resource tracker, the fork server and its two workers.
    while len(procs) < 4 and time.monotonic() < deadline and driver.poll() is None:
        time.sleep(0.2)
        procs = _descendants(driver.pid)
    assert len(procs) >= 4, "the pool did not start"
    time.sleep(0.5)
    procs = _descendants(driver.pid)
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    killed = time.monotonic()
    while time.monotonic() - killed < 10 and set(_children()) & procs:
        time.sleep(0.1)
    left = set(_children()) & procs
    for pid in left:  # a failing run must not leave its orphans on the test machine
        os.kill(pid, signal.SIGKILL)
    assert not left, f"{len(left)} processes outlived their driver"
    assert time.monotonic() - killed < 5


def _read_only_dir(tmp_path):
    """A directory no file can be created in (for root: a read-only file system)."""
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        return ro
    try:
        Path("/sys/.mtcontrol-probe").touch()
    except OSError:
        return Path("/sys")
    pytest.skip("no read-only directory available to root")  # pragma: no cover


def _path_cases(tmp_path):
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("mine")
    os.mkfifo(tmp_path / "fifo")
    ro = _read_only_dir(tmp_path)
    d, f = str(tmp_path / "adir"), str(tmp_path / "afile")
    return [
        (["fit", *FAST_FIT, "--out", d], "fit", "is a directory"),
        (["fit", *FAST_FIT, "--out", f + "/x.json"], "fit", "is not a directory"),
        (["fit", *FAST_FIT, "--out", "/dev/full"], "fit", "not a regular file"),
        (["fit", *FAST_FIT, "--out", str(ro / "x.json")], "fit", "cannot write in"),
        (["fit", *FAST_FIT, "--out", str(tmp_path / "fifo")], "fit", "not a regular file"),
        (["adapt", "missing.json", "missing.json", "--out", d], "adapt", "is a directory"),
        (["adapt", "missing.json", "missing.json", "--out", str(ro / "a.json")], "adapt",
         "cannot write in"),
        (["bounds", "--random", "2", "-N", "1", "--json", d], "bounds", "is a directory"),
        (["bounds", "--random", "2", "-N", "1", "--json", f + "/x"], "bounds",
         "is not a directory"),
        (["demo", "--out", f], "demo", "exists and is not a directory"),
        (["demo", "--out", str(ro / "demo")], "demo", "cannot write in"),
        (["reproduce", "fig3", "--quick", "--out", f], "reproduce",
         "exists and is not a directory"),
        (["reproduce", "fig3", "--quick", "--out", str(ro / "r")], "reproduce",
         "cannot write in"),
    ]


def _listing(tmp_path):
    return sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))


def test_2_3_bad_output_paths_fail_before_any_work(tmp_path, capsys, monkeypatch):
    cases = _path_cases(tmp_path)
    before = _listing(tmp_path)
    # Three in real processes (a directory, a path under a file, a device), every
    # command and every kind of path through the same entry point in this one.
    for (_, command, match), result in zip(cases, run_all([c for c, _, _ in cases[:3]],
                                                           tmp_path)):
        assert_one_line_error(result, command, match)
    monkeypatch.chdir(tmp_path)
    for args, command, match in cases:
        rc = main(args)
        captured = capsys.readouterr()
        assert_one_line_error((rc, captured.out, captured.err), command, match)
    assert _listing(tmp_path) == before  # nothing created, no temporary file left
    assert (tmp_path / "afile").read_text() == "mine"
    assert stat.S_ISFIFO(os.stat(tmp_path / "fifo").st_mode)


def test_3_saves_write_through_symbolic_links(tmp_path, monkeypatch, capsys):
    (tmp_path / "real.json").write_text("{}")
    os.symlink("real.json", tmp_path / "link.json")
    os.symlink("new.json", tmp_path / "dangling.json")
    (result,) = run_all([["fit", *FAST_FIT, "--out", "link.json"]], tmp_path)
    assert result[0] == 0, result
    assert os.path.islink(tmp_path / "link.json")
    assert mtcontrol.FitResult.load(tmp_path / "real.json").M == 2
    monkeypatch.chdir(tmp_path)
    assert main(["bounds", "--random", "2", "-N", "1", "--json", "dangling.json"]) == 0
    assert os.path.islink(tmp_path / "dangling.json")
    assert json.loads((tmp_path / "new.json").read_text())["M"] == 2
    assert sorted(os.listdir(tmp_path)) == ["dangling.json", "link.json", "new.json",
                                            "real.json"]


WRITER = textwrap.dedent("""
    import sys
    from mtcontrol._serialize import atomic_write_text
    path, tag, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    for i in range(n):
        atomic_write_text(path, '{"writer": "%s", "i": %d, "pad": "%s"}' % (tag, i, "x" * 20000))
""")


def test_4_concurrent_saves_from_two_processes_do_not_collide(tmp_path):
    path = tmp_path / "result.json"
    n = 150
    other = subprocess.Popen([sys.executable, "-c", WRITER, str(path), "other", str(n)],
                             env=ENV, stderr=subprocess.PIPE)
    from mtcontrol._serialize import atomic_write_text
    reads = 0
    for i in range(n):
        atomic_write_text(path, json.dumps({"writer": "me", "i": i, "pad": "y" * 20000}))
        for _ in range(2):
            data = json.loads(path.read_text())  # never half a file
            assert data["writer"] in ("me", "other")
            reads += 1
    _, err = other.communicate(timeout=60)
    assert other.returncode == 0, err.decode()
    assert reads == 2 * n
    assert os.listdir(tmp_path) == ["result.json"]  # no temporary file left


def test_5_progress_bars_only_on_a_terminal(tmp_path, capsys):
    fit = ["fit", "--random", "2", "-N", "2", "--restarts", "2", "--maxiter", "60"]
    # Not on a terminal (a pipe, as with "> log 2>&1"): no bar, in a real process ...
    leader, follower = pty.openpty()
    on_tty = start(fit, tmp_path, stderr=follower)
    (plain,) = run_all([fit], tmp_path)
    assert plain[0] == 0 and "\r" not in plain[2] and plain[2] == ""
    # ... and in every command (stderr is captured here, so it is not a terminal).
    for args in (fit, ["bounds", "--random", "2", "-N", "1", "--fit", "--maxiter", "30"],
                 ["reproduce", "fig3", "--sets", "1", "--orders", "1", "--workers", "0",
                  "--no-plots", "--out", str(tmp_path / "r")]):
        assert main(args) == 0
        assert "\r" not in capsys.readouterr().err
    assert main([*fit, "--progress"]) == 0  # forced
    assert "\r" in capsys.readouterr().err
    # On a terminal (a pseudo-terminal as stderr) the bar shows without --progress.
    os.close(follower)
    chunks = []
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    on_tty.communicate(timeout=60)
    os.close(leader)
    assert on_tty.returncode == 0
    assert b"\r" in b"".join(chunks)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(condition, seconds):
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.1)
    return condition()


def _listening(port):
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_9_dask_faults_are_one_line_and_leave_nothing(tmp_path, monkeypatch, capsys):
    distributed = pytest.importorskip("distributed")
    port = _free_port()
    # A scheduler without workers, in this process (a thread), so that it can be stopped.
    scheduler = distributed.LocalCluster(n_workers=0, processes=False, host="127.0.0.1",
                                         scheduler_port=port, dashboard_address=None)
    quick = ["reproduce", "fig3", "--quick", "--no-plots", "--dask-timeout"]
    here = f"tcp://127.0.0.1:{port}"
    try:
        # The faults that need a cluster, in real processes, side by side ...
        clients = [start([*quick, "2", "--scheduler", here, "--out", "c"], tmp_path),
                   start([*quick, "60", "--scheduler", here, "--out", "d"], tmp_path)]
        # ... while the ones that need none run here (the same entry point).
        monkeypatch.chdir(tmp_path)
        t0 = time.monotonic()
        for address, out, match in (("tcp://127.0.0.1:1", "a", "cannot reach the Dask "
                                     "scheduler at tcp://127.0.0.1:1 within 2 s"),
                                    ("tcp://127.0.0.1:99999", "b",
                                     "port must be an integer in 1..65535")):
            rc = main([*quick, "2", "--scheduler", address, "--out", out])
            captured = capsys.readouterr()
            assert_one_line_error((rc, captured.out, captured.err), "reproduce", match)
        assert time.monotonic() - t0 < 10  # a few seconds, not distributed's 30
        assert _wait_for(lambda: _listening(port), 30)
        c = clients[0].communicate(timeout=60)
        # The last client is connected (its store is open): now the scheduler dies.
        assert _wait_for(lambda: (tmp_path / "d" / "results.jsonl").exists(), 30)
    finally:
        scheduler.close()
    d = clients[1].communicate(timeout=60)
    c, d = [(p.returncode, o.decode(), e.decode()) for p, (o, e) in zip(clients, (c, d))]
    assert_one_line_error(c, "reproduce", "has had no worker for 2 s")
    assert_one_line_error(d, "reproduce", "lost the connection to the Dask scheduler")
    assert sorted(os.listdir(tmp_path)) == []  # nothing left behind in any --out


def test_10_ctrl_c_in_fit_is_one_line_and_exit_130(tmp_path):
    # A shell starts background jobs with SIGINT ignored, and children inherit that:
    # restore the default so that the child sees Ctrl-C as a terminal user's fit would.
    proc = start(["fit", "--random", "6", "-N", "4", "--maxiter", "100000", "--progress"],
                 tmp_path, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen = b""
    while b"]" not in seen.rpartition(b"\r")[2]:  # the optimizer runs: its bar is drawn
        seen += os.read(proc.stderr.fileno(), 1)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert (seen + err).decode().split("\r")[-1].strip().splitlines()[-1] == \
        "mtcontrol fit: interrupted"
    assert b"Traceback" not in seen + err
    assert out == b""


def test_10_debug_shows_the_traceback(capsys):
    assert main(["fit", *FAST_FIT, "--seed", "-1"]) == 2
    assert capsys.readouterr().err == \
        "mtcontrol fit: error: --seed must be a nonnegative integer, got -1\n"
    with pytest.raises(InvalidInputError, match="--seed"):
        main(["--debug", "fit", *FAST_FIT, "--seed", "-1"])
    with pytest.raises(InvalidInputError, match="--seed"):
        main(["fit", *FAST_FIT, "--seed", "-1", "--debug"])


def test_10_adapt_given_a_targets_file_is_one_line(tmp_path, capsys):
    save_targets(tmp_path / "targets.json", mtcontrol.random_targets(2, 2, seed=0))
    save_targets(tmp_path / "new.json", mtcontrol.random_targets(1, 2, seed=1))
    rc = main(["adapt", str(tmp_path / "targets.json"), str(tmp_path / "new.json")])
    captured = capsys.readouterr()
    assert_one_line_error((rc, captured.out, captured.err), "adapt",
                          "not an mtcontrol.FitResult but a JSON list (a targets file?)")
