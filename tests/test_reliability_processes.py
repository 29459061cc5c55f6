"""Signals, dying workers and Dask workers (reliability round three: D1, D5, D15-D18,
D35), each through real processes.  The drivers of one test run side by side."""

from __future__ import annotations

import os
import signal
import textwrap
import time

import pytest

from mtcontrol.cli.app import main
from mtcontrol.exceptions import InvalidInputError
from mtcontrol.sweeps._dask import check_address
from mtcontrol.sweeps.runner import read_rows
from test_reliability import _children, _descendants, assert_one_line_error, start

#: Two fits that run for minutes (64 starts, 20000 iterations): long enough that every
#: signal below arrives while both workers fit.
LONG_SWEEP = ["reproduce", "fig3", "--sets", "1", "--orders", "7", "8", "--restarts", "64",
              "--maxiter", "20000", "--no-bound", "--workers", "2", "--no-plots",
              "--no-progress"]


def _default_sigint():
    # A shell starts background jobs with SIGINT ignored and children inherit that;
    # restore the default, as a terminal user's command has it.  A session of its own
    # lets the test signal the whole process group, as Ctrl-C does.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    os.setsid()


def _pool_started(proc, count=4):
    """Wait until ``proc`` has its resource tracker, fork server and two workers."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if len(_descendants(proc.pid)) >= count:
            return _descendants(proc.pid)
        time.sleep(0.1)
    raise AssertionError("the pool did not start")


def _wait_for_bar(proc):
    """Read ``proc``'s stderr until its optimizer's progress bar is drawn."""
    seen = b""
    while b"]" not in seen.rpartition(b"\r")[2]:
        chunk = os.read(proc.stderr.fileno(), 1)
        assert chunk, "the fit ended before its bar was drawn"
        seen += chunk


def _reap(procs):
    """SIGKILL whatever of ``procs`` (pids) is still alive; return how many were."""
    left = set(_children()) & set(procs)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    return len(left)


def test_d1_d16_d17_d18_signals_stop_the_sweep_at_once_with_one_line(tmp_path):
    # D1: two SIGINTs 0.5 s apart hung the driver for ever (the workers, which ignore
    # SIGINT now, kept fitting); D17: Ctrl-C to the process group printed a worker
    # traceback; D18: one SIGINT waited for the running fits, then dropped them; D16:
    # SIGTERM/SIGHUP killed the driver without a word and leaked semaphores.
    cases = {  # name: (signals, to the whole group, exit code)
        "ctrl-c-twice": ([signal.SIGINT, signal.SIGINT], True, 130),
        "term": ([signal.SIGTERM], False, 143),
    }
    procs = {name: start([*LONG_SWEEP, "--out", str(tmp_path / name)], tmp_path,
                         preexec_fn=_default_sigint) for name in cases}
    # SIGHUP (a closed terminal) ends any command the same way; here a long fit.
    fit = start(["fit", "--random", "6", "-N", "4", "--maxiter", "100000", "--progress"],
                tmp_path, preexec_fn=_default_sigint)
    family = {name: _pool_started(p) for name, p in procs.items()}
    _wait_for_bar(fit)
    fit.send_signal(signal.SIGHUP)
    sent = {}
    for name, (signals, group, _) in cases.items():
        for k, signum in enumerate(signals):
            if k:
                time.sleep(0.5)
            (os.killpg if group else os.kill)(procs[name].pid, signum)
        sent[name] = time.monotonic()
    try:
        for name, (signals, _, code) in cases.items():
            out, err = procs[name].communicate(timeout=30)
            stopped = time.monotonic() - sent[name]
            err = err.decode()
            how = "" if signals[0] == signal.SIGINT else \
                f" by {signal.Signals(signals[0]).name}"
            assert procs[name].returncode == code, (name, err)
            assert err == (f"mtcontrol reproduce: interrupted{how}; finished fits are saved "
                           f"in {tmp_path / name / 'results.jsonl'}; run the same command "
                           "again to resume\n"), (name, err)  # no traceback, no leak warning
            assert out == b""
            # Not after the fits (minutes): the workers were stopped, not waited for.
            assert stopped < 10, (name, stopped)
        _, err = fit.communicate(timeout=30)
        assert fit.returncode == 129, err
        assert err.decode().split("\r")[-1].strip().splitlines()[-1] == \
            "mtcontrol fit: interrupted by SIGHUP"
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(set(_children()) & f for f in family.values()):
            time.sleep(0.1)
    finally:
        for p in [*procs.values(), fit]:
            if p.poll() is None:
                p.kill()
        left = sum(_reap(f) for f in family.values())
    assert left == 0, f"{left} processes outlived their driver"


def test_d15_a_killed_worker_is_replaced_and_the_sweep_completes(tmp_path):
    # Each fit takes a few seconds: the worker is killed in the middle of its fit.
    proc = start(["reproduce", "fig3", "--sets", "1", "--orders", "2", "3", "--restarts", "4",
                  "--maxiter", "1500", "--no-bound", "--workers", "2", "--no-plots",
                  "--no-progress", "--out", "out"], tmp_path)
    family = _pool_started(proc)
    table = _children()
    workers = sorted(pid for pid in family if table.get(pid) in family)
    os.kill(workers[0], signal.SIGKILL)
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        _reap(family)
    assert proc.returncode == 0, err.decode()
    assert err.decode() == ("mtcontrol reproduce: warning: a worker process was killed by "
                            "SIGKILL; running the 2 unfinished fits again in new workers "
                            "(replacement 1 of 3)\n")
    assert len(read_rows(tmp_path / "out")) == 2
    assert b"2 fits in" in out


@pytest.mark.parametrize("address", ["tls://127.0.0.1:8786", "inproc://127.0.0.1",
                                     "http://127.0.0.1:8786", "ws://h:1"])
def test_d5_only_tcp_scheduler_addresses_pass_the_check(address, capsys, tmp_path):
    with pytest.raises(InvalidInputError, match="is not supported; give tcp://HOST:PORT"):
        check_address(address)
    rc = main(["reproduce", "fig3", "--quick", "--scheduler", address,
               "--out", str(tmp_path / "r")])
    captured = capsys.readouterr()
    assert_one_line_error((rc, captured.out, captured.err), "reproduce",
                          f"scheduler address {address!r}: the protocol")
    assert check_address("tcp://127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    assert check_address("127.0.0.1:8786") == "127.0.0.1:8786"
    assert not (tmp_path / "r").exists()


BLOCK_MTCONTROL = textwrap.dedent("""
    # A Dask worker preload: this worker's environment cannot import mtcontrol.
    import sys

    class Block:
        def find_spec(self, name, path=None, target=None):
            if name == "mtcontrol" or name.startswith("mtcontrol."):
                raise ModuleNotFoundError(f"No module named {name!r}")

    sys.meta_path.insert(0, Block())
    for name in [n for n in sys.modules if n.split(".")[0] == "mtcontrol"]:
        del sys.modules[name]
""")


def test_d35_a_worker_that_cannot_import_mtcontrol_is_named(tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    preload = tmp_path / "block_mtcontrol.py"
    preload.write_text(BLOCK_MTCONTROL)
    # A real worker process (a nanny's child) with the preload.
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None,
                                       preload=[str(preload)], silence_logs=50)
    try:
        rc = main(["reproduce", "fig3", "--sets", "1", "--orders", "1", "--no-plots",
                   "--scheduler", cluster.scheduler_address, "--dask-timeout", "5",
                   "--out", str(tmp_path / "out")])
        captured = capsys.readouterr()
        assert_one_line_error((rc, captured.out, captured.err), "reproduce",
                              "cannot import mtcontrol (ModuleNotFoundError: No module named "
                              "'mtcontrol')")
        assert "nothing was run" in captured.err
        # The worker is still alive: it was asked, never given a fit.
        assert len(cluster.scheduler_info["workers"]) == 1
    finally:
        cluster.close()
    assert not (tmp_path / "out").exists()
