"""How every process stops: SIGINT and SIGTERM set its stop Event.

Not from a Python signal handler. Such a handler runs in the main thread between two
bytecodes, which may be inside ``stop.wait()`` while it holds the Event's lock, and
``stop.set()`` then waits on that lock for ever: a sim stopped by Ctrl-C hung in CI, and a
loop of short waits hung on 3 of 300 SIGINTs here. Instead the interpreter's C handler
writes the signal's number to a socket (``signal.set_wakeup_fd``), and a thread that reads
it sets the Event.
"""

from __future__ import annotations

import signal
import socket
import threading
from collections.abc import Iterable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def stop_on_signals(stop: threading.Event, signals: Iterable[int] = STOP_SIGNALS) -> None:
    """From now on, any of ``signals`` sets ``stop``. Call from the main thread, once."""
    wanted = {int(s) for s in signals}
    reader, writer = socket.socketpair()
    writer.setblocking(False)  # the C handler must never block
    signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    for s in wanted:
        # the wakeup socket is written only for a signal with a Python handler: a no-op
        signal.signal(s, lambda *_: None)

    def watch(reader: socket.socket, _writer: socket.socket) -> None:
        while True:
            if wanted.intersection(reader.recv(64)):
                stop.set()

    # the thread holds both sockets, so they live as long as the process
    args = (reader, writer)
    threading.Thread(target=watch, args=args, name="stop-signals", daemon=True).start()
