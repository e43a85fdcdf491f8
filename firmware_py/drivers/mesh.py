"""The agent's side of the Zenoh mesh: its ticks (each with its sensor readings) and its
modem, buffered.

Zenoh calls back on its own threads; each callback only decodes and queues (a deque is
thread-safe for append/popleft), so the agent's loops read at their own pace. Frames
that do not decode are counted, never raised. Only topics in ``AGENT_READABLE`` are
subscribed: an agent never reads truth.
"""

from __future__ import annotations

import queue
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import zenoh

from protocol import messages as m
from protocol import topics as T


class Mesh:
    def __init__(self, session: Any, robot_id: int) -> None:
        self.session = session
        self.id = robot_id
        # (wall time it arrived, a tick and its readings): lateness then counts the time a
        # tick waited here
        self.ticks: queue.SimpleQueue[tuple[float, m.Readings]] = queue.SimpleQueue()
        self.rx: deque[m.AcousticRx] = deque()
        self.rejected: Counter[str] = Counter()
        self.modem_frames = 0  # acoustic frames handed to the modem so far
        self.rx_through = -1.0  # lockstep: the emulator has delivered everything up to here
        subs: list[tuple[T.Topic, Callable[[Any], object]]] = [
            (T.SENSORS, lambda r: self.ticks.put((time.monotonic(), r))),
            (T.ACOUSTIC_RX, self._on_rx),
        ]
        assert all(t in T.AGENT_READABLE for t, _ in subs)
        self._subs = [
            t.subscribe(session, sink, robot_id=robot_id, rejected=self.rejected)
            for t, sink in subs
        ]

        # block rather than drop under congestion: a lost ack holds the lockstep up until the
        # sim drops this robot, a lost modem frame is no outcome of the channel's, and the
        # last status is the report's
        def pub(key: str) -> Any:
            return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)

        self._tx = pub(T.ACOUSTIC_TX.key(robot_id))
        self._ack = pub(T.CLOCK_ACK.key(robot_id))
        self._status = pub(T.AGENT_STATUS.key(robot_id))

    def _on_rx(self, msg: m.AcousticRx) -> None:
        if msg.frame:
            self.rx.append(msg)
        self.rx_through = max(self.rx_through, msg.t)  # an empty frame only marks the time

    def take_rx(self) -> list[bytes]:
        frames = []
        while self.rx:
            frames.append(self.rx.popleft().frame)
        return frames

    def send_frame(self, t: float, frame: bytes) -> None:
        self._tx.put(T.ACOUSTIC_TX.encode(m.AcousticTx(t, self.id, frame)))
        self.modem_frames += 1

    def ack(self, tick: int, can_frames: int, modem_read_tick: int) -> None:
        self._ack.put(
            T.CLOCK_ACK.encode(
                m.ClockAck(self.id, tick, can_frames, self.modem_frames, modem_read_tick)
            )
        )

    def publish_status(self, status: m.AgentStatus) -> None:
        self._status.put(T.AGENT_STATUS.encode(status))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in (self._tx, self._ack, self._status):
            p.undeclare()
