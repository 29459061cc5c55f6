"""Files and paths (reliability round three: D6, D7, D9, D12-D14, D19-D23, D33): results
saved before anything is printed, nothing a user owns clobbered, no read that never
ends.  The real processes of one test run side by side."""

from __future__ import annotations

import json
import os
import resource
import signal
import stat
import subprocess
import sys
import textwrap

import pytest

import mtcontrol
from mtcontrol import _serialize
from mtcontrol._serialize import MAX_JSON_BYTES, atomic_write_text, check_output_file
from mtcontrol.cli.app import main
from mtcontrol.exceptions import InvalidInputError
from mtcontrol.model.io import load_targets, save_targets
from mtcontrol.paper.experiments import Task
from mtcontrol.paper.plots import box_plot
from mtcontrol.sweeps.runner import read_rows, run_sweep
from test_reliability import ENV, FAST_FIT, assert_one_line_error, start


def _finish(proc, timeout=120):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, (out or b"").decode(), err.decode()


def _limit_file_size(size):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))
    return limit


def _delete_cwd():
    os.rmdir(os.getcwd())


class _Alarm:
    """Fail (rather than hang) a read that does not end within ``seconds``."""

    def __init__(self, seconds):
        self.seconds = seconds

    def __enter__(self):
        def fail(signum, frame):
            raise TimeoutError(f"still reading after {self.seconds} s")
        self.old = signal.signal(signal.SIGALRM, fail)
        signal.alarm(self.seconds)

    def __exit__(self, *exc):
        signal.alarm(0)
        signal.signal(signal.SIGALRM, self.old)


def test_d7_d19_d23_in_real_processes(tmp_path):
    (tmp_path / "gone").mkdir()
    procs = {
        # D7: the result is saved before the report is printed.
        "dev-full": start(["fit", *FAST_FIT, "--out", "r1.json"], tmp_path,
                          stdout=open("/dev/full", "w")),
        "closed-pipe": start(["fit", *FAST_FIT, "--out", "r2.json"], tmp_path),
        # D19: a file size limit (as a full disk) names the file and the resume.
        "fsize-sweep": start(["reproduce", "fig3", "--sets", "1", "--orders", "1", "2",
                              "--restarts", "2", "--maxiter", "20", "--no-bound",
                              "--workers", "0", "--no-plots", "--out", "limited"], tmp_path,
                             preexec_fn=_limit_file_size(400)),
        # D23: from a deleted working directory.
        "no-cwd": start(["fit", *FAST_FIT, "--out", "r4.json"], tmp_path / "gone",
                        preexec_fn=_delete_cwd),
    }
    procs["closed-pipe"].stdout.close()  # a reader that went away, as `| true`
    results = {name: _finish(p) for name, p in procs.items() if name != "closed-pipe"}
    procs["closed-pipe"].wait(timeout=120)
    rc, _, err = results["dev-full"]
    assert rc == 2 and err == ("mtcontrol fit: error: cannot write to standard output (No "
                               "space left on device); saved " f"{tmp_path / 'r1.json'} before\n")
    assert mtcontrol.FitResult.load(tmp_path / "r1.json").M == 2
    assert procs["closed-pipe"].returncode == 128 + signal.SIGPIPE
    assert procs["closed-pipe"].stderr.read() == b""   # quiet, as a Unix tool on SIGPIPE
    assert mtcontrol.FitResult.load(tmp_path / "r2.json").M == 2
    assert_one_line_error(results["fsize-sweep"], "reproduce",
                          "limited/results.jsonl: File too large; the 1 "
                          "fits finished before are saved in it: make room and run the same "
                          "command again to resume")
    (row,) = read_rows(tmp_path / "limited")          # a whole row, no half line
    assert (tmp_path / "limited" / "results.jsonl").read_bytes().endswith(b"}\n")
    assert row["N"] in (1, 2)
    assert_one_line_error(results["no-cwd"], "fit", "the current directory no longer exists")


#: Runs the commands of its arguments (JSON) through the entry point, one after the
#: other, in a process whose memory is limited: a read of /dev/zero would fill it.
NEVER_READ = textwrap.dedent("""
    import json, resource, signal, sys
    from mtcontrol.cli.app import main
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
    signal.alarm(60)  # a blocking open of a FIFO would wait for ever
    for args in json.loads(sys.argv[1]):
        print(main(args), flush=True)
""")


def test_d9_a_device_or_fifo_is_never_read(tmp_path):
    (tmp_path / "sweep").mkdir()
    os.mkfifo(tmp_path / "sweep" / "results.jsonl")
    (tmp_path / "full").mkdir()
    os.symlink("/dev/full", tmp_path / "full" / "results.jsonl")
    sweep = ["reproduce", "fig3", "--sets", "1", "--orders", "1", "--workers", "0",
             "--no-plots", "--out"]
    cases = [(["fit", "/dev/zero", "--order", "1"],
              "fit: error: targets file /dev/zero is a character device, not a regular file"),
             ([*sweep, str(tmp_path / "sweep")],
              f"reproduce: error: --out: {tmp_path / 'sweep' / 'results.jsonl'} exists and is "
              "a FIFO"),
             ([*sweep, str(tmp_path / "full")],
              f"reproduce: error: --out: {tmp_path / 'full' / 'results.jsonl'} exists and is "
              "a character device")]
    done = subprocess.run([sys.executable, "-c", NEVER_READ, json.dumps([c for c, _ in cases])],
                          cwd=tmp_path, env=ENV, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    assert done.stdout == b"2\n2\n2\n"
    lines = done.stderr.decode().splitlines()
    assert len(lines) == 3, lines
    for line, (_, match) in zip(lines, cases):
        assert line.startswith("mtcontrol " + match), line
    assert stat.S_ISFIFO(os.stat(tmp_path / "sweep" / "results.jsonl").st_mode)


def test_d6_names_too_long_are_refused_before_work_and_long_ones_save(tmp_path, capsys,
                                                                      monkeypatch):
    monkeypatch.chdir(tmp_path)
    too_long = "r" * 251 + ".json"                    # 256 bytes: over NAME_MAX
    rc = main(["fit", *FAST_FIT, "--out", too_long])
    captured = capsys.readouterr()
    assert_one_line_error((rc, captured.out, captured.err), "fit", "file name too long")
    # 250 bytes: the file system takes it, and the temporary name (which used to be
    # ".NAME.XXXXXXXX.tmp", 264 bytes) now fits as well.
    longest = "r" * 245 + ".json"
    assert main(["fit", *FAST_FIT, "--out", longest]) == 0
    assert mtcontrol.FitResult.load(tmp_path / longest).M == 2
    assert sorted(os.listdir(tmp_path)) == [longest]


def test_d12_d14_files_inside_out_are_checked_before_work(tmp_path, capsys):
    demo = tmp_path / "demo"
    (demo / "switching.png").mkdir(parents=True)      # a folder where a file goes
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    os.mkfifo(sweep / "fig3.png")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "results.csv").write_text("my numbers")
    (mine / "results.csv").chmod(0o444)                # read-only: not to be replaced
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / "fig3.png").write_bytes(b"my figure")
    (plots / "fig3.png").chmod(0o444)
    cases = [
        (["demo", "--out", str(demo)], "demo", f"{demo / 'switching.png'} is a directory"),
        (["reproduce", "fig3", "--quick", "--out", str(sweep)], "reproduce",
         f"{sweep / 'fig3.png'} exists and is a FIFO, not a regular file"),
        (["reproduce", "fig3", "--quick", "--out", str(mine)], "reproduce",
         f"{mine / 'results.csv'} is read-only; not replacing it"),
        (["reproduce", "fig3", "--quick", "--out", str(plots)], "reproduce",
         f"{plots / 'fig3.png'} is read-only; not replacing it"),
    ]
    for args, command, match in cases:
        rc = main(args)
        captured = capsys.readouterr()
        assert_one_line_error((rc, captured.out, captured.err), command, match)
    assert (mine / "results.csv").read_text() == "my numbers"
    assert (plots / "fig3.png").read_bytes() == b"my figure"
    assert sorted(os.listdir(mine)) == ["results.csv"] and os.listdir(demo) == ["switching.png"]
    # The plots themselves are written as every file: atomically, never into a FIFO.
    with pytest.raises(InvalidInputError, match="is a FIFO, not a regular file"):
        box_plot({1: [1.0, 2.0]}, xlabel="N", reference={1: 1.5}, path=sweep / "fig3.png")
    box_plot({1: [1.0, 2.0]}, xlabel="N", reference={1: 1.5}, path=tmp_path / "box.png")
    assert (tmp_path / "box.png").read_bytes()[:4] == b"\x89PNG"


def test_d14_an_output_that_is_an_input_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["fit", *FAST_FIT, "--out", "R.json"]) == 0
    save_targets("T.json", mtcontrol.random_targets(1, 2, seed=1))
    os.link("T.json", "T-link.json")                  # the same file by another name
    before = {name: (tmp_path / name).read_bytes() for name in ("R.json", "T.json")}
    capsys.readouterr()
    cases = [
        (["adapt", "R.json", "T.json", "--out", "R.json", "--no-joint"], "adapt",
         "--out: R.json is the input RESULT.json (R.json)"),
        (["adapt", "R.json", "T.json", "--out", "T-link.json", "--no-joint"], "adapt",
         "--out: T-link.json is the input TARGET.json (T.json)"),
        (["bounds", "T.json", "--order", "1", "--json", "T.json"], "bounds",
         "--json: T.json is the input TARGETS.json"),
        (["fit", "T.json", "--order", "1", "--out", "T-link.json"], "fit",
         "--out: T-link.json is the input TARGETS.json"),
    ]
    for args, command, match in cases:
        rc = main(args)
        captured = capsys.readouterr()
        assert_one_line_error((rc, captured.out, captured.err), command, match)
    assert {name: (tmp_path / name).read_bytes() for name in before} == before


def test_d14_a_read_only_file_is_never_replaced(tmp_path):
    path = tmp_path / "r.json"
    path.write_text("mine")
    path.chmod(0o444)
    for call in (lambda: atomic_write_text(path, "new"),
                 lambda: check_output_file(path, "--out")):
        with pytest.raises(InvalidInputError, match="is read-only; not replacing it"):
            call()
    assert path.read_text() == "mine" and os.listdir(tmp_path) == ["r.json"]


def test_d20_a_symbolic_link_loop_is_named(tmp_path, capsys):
    os.symlink("loop", tmp_path / "loop")
    cases = [(["fit", *FAST_FIT, "--out", str(tmp_path / "loop")], "fit"),
             (["demo", "--out", str(tmp_path / "loop")], "demo"),
             (["reproduce", "fig3", "--quick", "--out", str(tmp_path / "loop")], "reproduce")]
    for args, command in cases:
        rc = main(args)
        captured = capsys.readouterr()
        assert_one_line_error((rc, captured.out, captured.err), command,
                              "is a symbolic link loop")
    with pytest.raises(InvalidInputError, match="symbolic link loop"):
        atomic_write_text(tmp_path / "loop", "x")
    assert os.path.islink(tmp_path / "loop")          # still the user's link


def test_d21_a_replaced_file_keeps_its_owner_mode_and_hard_links(tmp_path, monkeypatch):
    path = tmp_path / "theirs.json"
    path.write_text("old")
    path.chmod(0o600)
    if os.geteuid() == 0:
        os.chown(path, 1234, 1234)                     # another user's file
    owner = os.stat(path)
    atomic_write_text(path, "new")
    now = os.stat(path)
    assert path.read_text() == "new"
    assert (now.st_uid, now.st_gid, stat.S_IMODE(now.st_mode)) == \
        (owner.st_uid, owner.st_gid, 0o600)
    # A hard link: the file is overwritten in place, so both names see the new content.
    os.link(path, tmp_path / "other-name.json")
    inode = os.stat(path).st_ino
    atomic_write_text(path, "newer")
    assert (tmp_path / "other-name.json").read_text() == "newer"
    assert os.stat(path).st_ino == inode
    # An owner that cannot be given to a new file (what a non-root user meets): in place.
    (tmp_path / "other-name.json").unlink()

    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(_serialize.os, "chown", refuse)
    real_stat = os.stat

    def other_owner(p, *args, **kwargs):  # the new file would get another uid
        st = real_stat(p, *args, **kwargs)
        if ".tmp" in os.fspath(p):
            fields = list(st)
            fields[stat.ST_UID] = owner.st_uid + 1
            return os.stat_result(fields)
        return st
    monkeypatch.setattr(_serialize.os, "stat", other_owner)
    inode = real_stat(path).st_ino
    atomic_write_text(path, "newest")
    assert path.read_text() == "newest" and real_stat(path).st_ino == inode
    assert sorted(os.listdir(tmp_path)) == ["theirs.json"]   # no temporary file left


def test_d22_a_trailing_slash_names_a_directory(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for args, command, option in ((["fit", *FAST_FIT, "--out", "newdir/"], "fit", "--out"),
                                  (["bounds", "--random", "2", "-N", "1", "--json",
                                    "newdir/"], "bounds", "--json")):
        rc = main(args)
        captured = capsys.readouterr()
        assert_one_line_error((rc, captured.out, captured.err), command,
                              f"{option}: newdir/ names a directory (it ends with '/')")
    with pytest.raises(InvalidInputError, match="names a directory"):
        atomic_write_text("newdir/", "x")
    assert os.listdir(tmp_path) == []


def test_d33_a_huge_targets_file_is_refused_before_it_is_read(tmp_path, capsys):
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:                       # sparse: nothing is written
        fh.truncate(MAX_JSON_BYTES + 1)
    rc = main(["fit", str(big), "--order", "1"])
    captured = capsys.readouterr()
    assert_one_line_error((rc, captured.out, captured.err), "fit",
                          f"targets file {big} is 64 MiB, more than the 64 MiB mtcontrol reads")
    # Many targets, the last one unstable: the memory guard refuses the fit from the
    # sizes alone, before the 20000 targets are built and checked one by one.
    stable = {"A": [[-1.0, 0.0], [0.0, -2.0]], "B": [[1.0], [1.0]], "C": [[1.0, 1.0]]}
    unstable = {"A": [[1.0, 0.0], [0.0, -2.0]], "B": [[1.0], [1.0]], "C": [[1.0, 1.0]]}
    many = tmp_path / "many.json"
    many.write_text(json.dumps([stable] * 19999 + [unstable]))
    for args, command, match in (
            (["fit", str(many), "--order", "2"], "fit", "this fit (M = 20000, N = 2"),
            (["bounds", str(many), "--order", "2"], "bounds",
             "the bounds of these 20000 targets (a parallel system of order 40000)")):
        rc = main(args)
        captured = capsys.readouterr()
        assert_one_line_error((rc, captured.out, captured.err), command, match)


def test_d9_sweep_store_files_must_be_regular(tmp_path):
    # A FIFO (a device such as /dev/full would fill the memory of this process if the
    # check regressed; the command-line test above covers it in a limited process).
    os.mkfifo(tmp_path / "results.jsonl")
    task = Task("t", 0, 1, 1, set_seed=0, seed=0, restarts=1, maxiter=2, bound=False)
    with _Alarm(20):
        with pytest.raises(InvalidInputError, match="results.jsonl exists and is a FIFO"):
            run_sweep([task], tmp_path, workers=0)
        with pytest.raises(InvalidInputError, match="results.jsonl is not a regular file"):
            read_rows(tmp_path)
    assert stat.S_ISFIFO(os.stat(tmp_path / "results.jsonl").st_mode)


def test_d19_a_full_disk_names_the_file(tmp_path, monkeypatch, capsys):
    # (A file size limit on a sweep runs in a real process above.)
    def full(fd, data):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(_serialize.os, "write", full)
    with pytest.raises(OSError) as info:
        atomic_write_text(tmp_path / "r.json", "x")
    assert info.value.filename == str(tmp_path / "r.json")
    assert info.value.strerror == "No space left on device"
    rc = main(["fit", *FAST_FIT, "--out", str(tmp_path / "r.json")])
    captured = capsys.readouterr()
    assert rc == 2 and captured.err == (f"mtcontrol fit: error: {tmp_path / 'r.json'}: No "
                                        "space left on device\n")
    assert os.listdir(tmp_path) == []


def test_reading_a_fifo_does_not_wait_for_a_writer(tmp_path):
    os.mkfifo(tmp_path / "t.json")
    with _Alarm(20):  # a blocking open would wait for a writer for ever
        with pytest.raises(InvalidInputError, match="is a FIFO, not a regular file"):
            load_targets(tmp_path / "t.json")
        with pytest.raises(InvalidInputError, match="is a FIFO, not a regular file"):
            mtcontrol.FitResult.load(tmp_path / "t.json")
