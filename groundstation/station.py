"""The ground station's I/O shell: the MAVLink link, forwarding, the tlog, commands.

One thread owns all of it (``Station.run``); other threads only hand in command lines
through ``submit``. A ``.tlog`` is pymavlink's format: every frame as received, prefixed
with its arrival time as an 8-byte big-endian count of µs since 1970.
"""

from __future__ import annotations

import queue
import struct
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from groundstation.commands import parse_command
from groundstation.monitor import LogEvent, Monitor
from protocol import mavlink as mp
from protocol.transport.mavlink_link import Link, open_link, send_command

HEARTBEAT_PERIOD_S = 1.0
GREET = ("appeared", "back")  # the events that send a heartbeat out of turn


class Station:
    """Listen to the robots, keep a Monitor, forward, record, and send commands."""

    def __init__(
        self,
        listen: str,
        key: bytes,
        outs: Sequence[str] = (),
        tlog: str | Path | None = None,
        link_id: int = 0,
    ) -> None:
        self.monitor = Monitor()
        self.link: Link = open_link(listen, mp.GCS_SYSID, mp.GCS_COMPID, key,
                                    accept_unsigned=True, link_id=link_id)  # fmt: skip
        try:
            self.outs = [mavutil.mavlink_connection(url, source_system=mp.GCS_SYSID)
                         for url in outs]  # fmt: skip
            self.tlog = open(tlog, "wb") if tlog is not None else None  # noqa: SIM115
        except BaseException:
            self.link.close()
            raise
        self._lines: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.stop = threading.Event()

    def submit(self, line: str) -> None:
        """Queue one command line (thread-safe); ``quit`` stops the station."""
        if line.strip().lower() in ("quit", "exit"):
            self.stop.set()
        elif line.strip():
            self._lines.put(line)

    def run(
        self,
        on_event: Callable[[LogEvent], None],
        on_loop: Callable[[float, bool], None] = lambda t, beat: None,
        duration: float | None = None,
        poll_s: float = 0.05,
    ) -> None:
        """Run until ``stop`` is set or ``duration`` s have passed.

        ``on_event`` gets every logged event; ``on_loop(t, beat)`` runs after each poll,
        ``beat`` True once a second (after the GCS heartbeat and the link check).
        """
        end = None if duration is None else time.monotonic() + duration
        next_beat = 0.0
        while not self.stop.is_set() and (end is None or time.monotonic() < end):
            frame = self.link.recv(poll_s)
            t = time.time()
            events: list[LogEvent] = []
            if frame is not None:
                self._record(t, frame.msg.get_msgbuf())
                events += self.monitor.feed(t, frame.msg, frame.signature)
            while not self._lines.empty():
                events.append(self._command(t, self._lines.get()))
            beat = t >= next_beat
            # a robot just heard (or heard again) hears the station at once, not up to a
            # second later: its ground-station failsafe only arms once it has
            if beat or any(ev.kind in GREET for ev in events):
                self.link.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                             mav.MAV_STATE_ACTIVE)  # fmt: skip
            if beat:
                next_beat = t + HEARTBEAT_PERIOD_S
                events += self.monitor.tick(t)
                if self.tlog:
                    self.tlog.flush()
            for ev in events:
                on_event(ev)
            on_loop(t, beat)

    def _record(self, t: float, buf: bytes) -> None:
        for out in self.outs:
            out.write(buf)
        if self.tlog:
            self.tlog.write(struct.pack(">Q", int(t * 1e6)) + bytes(buf))

    def _command(self, t: float, line: str) -> LogEvent:
        try:
            cmd = parse_command(line)
        except ValueError as exc:
            return self.monitor.note(t, 0, "error", str(exc))
        send_command(self.link, cmd.target, cmd.command, *cmd.params)
        who = "all" if cmd.target == 0 else str(cmd.target)
        return self.monitor.note(t, cmd.target, "command", f"{cmd.verb} {who}",
                                 verb=cmd.verb, command=cmd.command)  # fmt: skip

    def close(self) -> None:
        if self.tlog:
            self.tlog.close()
        for out in self.outs:
            out.close()
        self.link.close()
