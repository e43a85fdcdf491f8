"""A stop signal sets the stop Event wherever the main thread is, even inside
``stop.wait``, which holds the Event's lock around its waits."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

import pytest

# The handler runs in the main thread while it holds the Event's lock, as when a signal
# lands inside ``Event.wait``. With the handler ``lambda *_: stop.set()`` this hangs for
# good (a sim stopped by SIGINT hung so in CI); here the Event must be set once the lock
# is let go.
PROGRAM = textwrap.dedent(
    """
    import faulthandler, signal, sys, threading
    from protocol.shutdown import stop_on_signals

    faulthandler.dump_traceback_later(20, exit=True)
    stop = threading.Event()
    stop_on_signals(stop)
    with stop._cond:
        signal.raise_signal(int(sys.argv[1]))  # its handlers have run when this returns
        assert not stop.is_set()
    print("stopped" if stop.wait(10) else "not stopped")
    """
)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_inside_the_events_lock_still_stops(sig):
    r = subprocess.run([sys.executable, "-c", PROGRAM, str(int(sig))],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "stopped"
