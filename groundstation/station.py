"""The ground station's I/O shell: the MAVLink link, forwarding, the tlog, commands.

One thread owns all of it (``Station.run``); other threads only hand in command lines
through ``submit``. A ``.tlog`` is pymavlink's format: every frame, prefixed with its
time as an 8-byte big-endian count of µs since 1970: both directions, what the robots
sent, what the station sent (heartbeats, commands) and what it forwarded to them.

Forwarding is two-way. Every frame from the robots goes to each ``--out`` (MAVProxy, QGC);
what a GCS there sends goes to the robots unchanged if it is signed with the mission key
(MAVProxy: ``signing key <passphrase>``, protocol/mission_key.py), so a robot checks the
signature and the sender itself and answers that GCS. An unsigned command goes too: the
robot refuses it with COMMAND_ACK DENIED and a STATUSTEXT ``refused: unsigned``, which
come back to that GCS as the robot's (a GCS shows a vehicle's answers, not a router's:
MAVProxy ignored the station's own). Anything else unsigned stays here, counted, noted
in the station's log and told to the GCS in a STATUSTEXT (at most one per
``REFUSED_TEXT_PERIOD_S`` per out), since a GCS whose requests vanish cannot tell a
refusal from a lost link.
"""

from __future__ import annotations

import queue
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from groundstation.commands import parse_command
from groundstation.monitor import LogEvent, Monitor
from protocol import mavlink as mp
from protocol.transport.mavlink_link import Frame, Link, open_link, send_command

HEARTBEAT_PERIOD_S = 1.0
GREET = ("appeared", "back")  # the events that send a heartbeat out of turn
REFUSED_TEXT_PERIOD_S = 10.0
REFUSED_TEXT = "asr-swarm gcs: sign with the mission key"  # <= 50 characters
QUIET = frozenset({"HEARTBEAT", "RADIO_STATUS"})  # unsigned, but nothing to refuse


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
        self.tlog = None
        # router: a robot's answer to a GCS on an out is for that GCS's component
        self.link: Link = open_link(listen, mp.GCS_SYSID, mp.GCS_COMPID, key,
                                    accept_unsigned=True, link_id=link_id, router=True)  # fmt: skip
        self.outs: list[Link] = []
        try:
            for url in outs:  # each signs what the station itself says there
                out = open_link(url, mp.GCS_SYSID, mp.GCS_COMPID, key, accept_unsigned=True,
                                link_id=link_id, router=True)  # fmt: skip
                self.outs.append(out)
            self.tlog = open(tlog, "wb") if tlog is not None else None  # noqa: SIM115
        except BaseException:
            self.close()
            raise
        self.link.mav.set_send_callback(self._sent)
        self.forwarded: Counter[str] = Counter()  # from the outs: "forwarded", "refused: ..."
        self._texted: dict[int, float] = {}  # out index -> when it was last told why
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
            frame = self.link.recv(poll_s if not self.outs else min(poll_s, 0.01))
            t = time.time()
            events: list[LogEvent] = []
            if frame is not None:
                self._record(t, frame.msg.get_msgbuf())
                events += self.monitor.feed(t, frame.msg, frame.signature)
            for i, out in enumerate(self.outs):
                while (f := out.recv(0.0)) is not None:
                    events += self._from_out(t, i, out, f)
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
        """A robot's frame: to every out, and to the tlog."""
        for out in self.outs:
            out.conn.write(buf)
        self._log(t, buf)

    def _log(self, t: float, buf: bytes) -> None:
        if self.tlog:
            self.tlog.write(struct.pack(">Q", int(t * 1e6)) + bytes(buf))

    def _sent(self, msg: mav.MAVLink_message) -> None:
        self._log(time.time(), msg.get_msgbuf())  # the station's own frames

    def _from_out(self, t: float, i: int, out: Link, frame: Frame) -> list[LogEvent]:
        """A frame from the GCS on out ``i``: to the robots if the mission key signed it."""
        msg = frame.msg
        kind = msg.get_type()
        buf = msg.get_msgbuf()
        if frame.trusted or kind in mp.COMMAND_MESSAGES:  # a robot refuses it, answering
            self.link.conn.write(buf)
            self._log(t, buf)
            self.forwarded["forwarded" if frame.trusted else "forwarded, unsigned"] += 1
            return []
        self.forwarded[f"refused: {frame.signature.value}"] += 1
        if kind in QUIET:
            return []
        if t - self._texted.get(i, -REFUSED_TEXT_PERIOD_S) < REFUSED_TEXT_PERIOD_S:
            return []
        self._texted[i] = t
        out.mav.statustext_send(mav.MAV_SEVERITY_WARNING, REFUSED_TEXT.encode())
        why = frame.signature.value
        return [self.monitor.note(t, 0, "forward_refused", f"{kind} from out {i} not forwarded: "
                                  f"{why}", out=i, message=kind, signature=why)]  # fmt: skip

    def _command(self, t: float, line: str) -> LogEvent:
        try:
            cmd = parse_command(line)
        except ValueError as exc:
            return self.monitor.note(t, 0, "error", str(exc))
        known = self.monitor.robots
        if cmd.target and cmd.target not in known:  # never heard: the station has no address
            heard = ", ".join(map(str, sorted(known))) or "none yet"
            return self.monitor.note(t, 0, "error", f"{cmd.verb}: no robot {cmd.target} heard "
                                     f"(robots: {heard}); not sent")  # fmt: skip
        send_command(self.link, cmd.target, cmd.command, *cmd.params)
        self.monitor.expect_ack(t, cmd.target, cmd.command)
        who = "all" if cmd.target == 0 else str(cmd.target)
        return self.monitor.note(t, cmd.target, "command", f"{cmd.verb} {who}",
                                 verb=cmd.verb, command=cmd.command)  # fmt: skip

    def close(self) -> None:
        if self.tlog:
            self.tlog.close()
        for out in self.outs:
            out.close()
        self.link.close()
