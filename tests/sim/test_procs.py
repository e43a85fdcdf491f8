"""Stopping a set of processes: SIGTERM, then a stack dump for whoever outstays, then SIGKILL."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from sim_bridge.mission import procs

# a process that will not stop on SIGTERM, waiting in a function named for the test to find
STUBBORN = """
import faulthandler, signal, sys, time
faulthandler.enable()
signal.signal(signal.SIGTERM, signal.SIG_IGN)
{extra}
def waiting_forever():
    time.sleep(60)
print("ready", flush=True)
waiting_forever()
"""


def _start(tmp_path, extra: str = "") -> tuple[subprocess.Popen, object]:
    log = open(tmp_path / "log", "w")  # noqa: SIM115 (closed by the test)
    p = subprocess.Popen([sys.executable, "-c", STUBBORN.format(extra=extra)],
                         stdout=subprocess.PIPE, stderr=log, text=True)  # fmt: skip
    assert p.stdout.readline() == "ready\n"
    return p, log


def test_a_process_that_stops_on_sigterm_exits_in_its_own_time():
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    t0 = time.monotonic()
    procs.stop_processes([p], grace_s=5.0)
    assert p.returncode == -signal.SIGTERM and time.monotonic() - t0 < 5.0


def test_one_that_outstays_the_grace_leaves_its_stack_and_is_aborted(tmp_path):
    p, log = _start(tmp_path)
    procs.stop_processes([p], grace_s=0.3)
    log.close()
    assert p.returncode == -signal.SIGABRT
    dump = (tmp_path / "log").read_text()
    assert "waiting_forever" in dump, dump


def test_one_deaf_to_the_abort_too_is_killed(tmp_path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(procs, "ABORT_S", 0.3)
    p, log = _start(tmp_path, extra="signal.signal(signal.SIGABRT, signal.SIG_IGN)")
    procs.stop_processes([p], grace_s=0.3)
    log.close()
    assert p.returncode == -signal.SIGKILL
