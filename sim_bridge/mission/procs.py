"""Process plumbing that the launcher, the benchmarks and the tests share: a free port on
loopback for a process about to listen, and one way to stop a set of processes."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import time
from collections.abc import Sequence

STOP_GRACE_S = 10.0
ABORT_S = 3.0  # for the stack dump to reach the log before SIGKILL


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port free on 127.0.0.1 now (TCP by default) for a process about to listen on it."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_processes(procs: Sequence[subprocess.Popen], grace_s: float = STOP_GRACE_S) -> None:
    """SIGTERM each in the order given, then wait up to ``grace_s`` for them all. Whoever
    outstays is sent SIGABRT, which ``asr-swarm``'s faulthandler turns into every thread's
    stack in its log (why it hung is then on record), and ``ABORT_S`` later SIGKILL, with
    its process group when it leads one (as the launcher's do)."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            _abort(p)


def _abort(p: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        p.send_signal(signal.SIGABRT)
    try:
        p.wait(timeout=ABORT_S)
        return
    except subprocess.TimeoutExpired:
        pass
    with contextlib.suppress(ProcessLookupError):
        if os.getpgid(p.pid) == p.pid:
            os.killpg(p.pid, signal.SIGKILL)
        else:
            p.kill()
    p.wait()
