"""The study's channels: what a run needs of one, and the simple in-process one.

``SimpleChannel`` broadcasts to every other robot with a delay and a loss rate, ideal by
default (delivered at the next step). Pure and seeded; the acoustic channel model
(``sim_bridge.acoustic.channel.AcousticChannel``) replaces it where a scenario names a
modem profile. Both are a ``Channel``.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping
from typing import Protocol

import numpy as np

Vec3 = tuple[float, float, float]


class Channel(Protocol):
    """The broadcast channel among a run's robots, called with non-decreasing sim times."""

    sent: int  # frames handed to send()
    delivered: int  # (frame, receiver) pairs handed out by receive()
    lost: int  # (frame, receiver) pairs not delivered
    bytes_sent: dict[int, int]  # per sender

    def set_positions(self, t: float, positions: Mapping[int, Vec3]) -> None:
        """The robots' true positions from time t on (a channel with no geometry ignores them)."""
        ...

    def send(self, t: float, src: int, frame: bytes) -> None:
        """Broadcast ``frame`` from robot ``src`` at time t."""
        ...

    def receive(self, t: float) -> dict[int, list[bytes]]:
        """Frames delivered by time t, per receiver, in arrival order."""
        ...


class SimpleChannel:
    def __init__(
        self, ids: list[int], delay_s: float = 0.0, loss: float = 0.0, seed: int = 0
    ) -> None:
        self.ids = list(ids)
        self.delay_s = delay_s
        self.loss = loss
        self.rng = np.random.default_rng(seed)
        self._queue: list[tuple[float, int, int, bytes]] = []
        self._n = 0
        self.sent = 0
        self.delivered = 0
        self.lost = 0
        self.bytes_sent: dict[int, int] = dict.fromkeys(self.ids, 0)

    def set_positions(self, t: float, positions: Mapping[int, Vec3]) -> None:
        """Nothing: delay and loss do not depend on where the robots are."""

    def send(self, t: float, src: int, frame: bytes) -> None:
        self.sent += 1
        self.bytes_sent[src] += len(frame)
        for dst in self.ids:
            if dst == src:
                continue
            if self.loss and self.rng.random() < self.loss:
                self.lost += 1
                continue
            self._n += 1
            heapq.heappush(self._queue, (t + self.delay_s, self._n, dst, frame))

    def receive(self, t: float) -> dict[int, list[bytes]]:
        """Frames due by time t, per receiver, in the order they were sent."""
        out: dict[int, list[bytes]] = {}
        while self._queue and self._queue[0][0] <= t:
            _, _, dst, frame = heapq.heappop(self._queue)
            out.setdefault(dst, []).append(frame)
            self.delivered += 1
        return out
