"""The acoustic emulator process: the water between the modems, on the mesh.

Each robot's modem hands frames to ``asr/acoustic/tx/<id>``; the emulator places them
with the robots' true positions (``asr/sim/<id>/truth``) in the channel model
(``channel.py``) and, on each sim clock tick, hands out on ``asr/acoustic/rx/<id>``
every frame whose reception has ended by then. Every frame at every receiver gets one
outcome, counted per link and published on ``asr/acoustic/stats`` each sim second.

Real time (and speed-up): between ticks the emulator runs on the wall at the sim's speed
(the agents' ``TickClock``) and hands each frame out at its due time, not at the next
tick; ``lateness`` keeps how late each went out.

Lockstep: what happens in the water must not depend on which message won a race. An
agent's ClockAck says which tick it finished and how many frames it has handed to its
modem in all. Before tick k the emulator waits (up to ``wait_s``) until every agent in
step has acknowledged tick k-1 and every frame so counted has come; it then puts in the
water only the frames stamped before tick k (those of tick k may or may not have come
yet: they wait for tick k+1), in order of time and robot. An agent that missed a wait
(dropped from the lockstep, or gone) is out of step until it acknowledges again. After a
tick it sends a robot an empty frame stamped with the tick's time, which says
"everything due by now has been delivered", so the agent knows when it may read: on the
first tick, then only on ticks from the one its last ack names as its next read (its
modem task runs one tick in ten at the sim's default 50 Hz), which spares nine in ten of
these puts here and of their takes in the agents.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import numpy as np

from protocol import messages as m
from protocol import topics as T
from protocol.clock import AckCheck, ClockError, TickClock
from protocol.scenario import Scenario, check_fault
from sim_bridge.acoustic.channel import AcousticChannel, Delivery
from sim_bridge.acoustic.faults import from_fault

# An agent's modem task runs at 5 Hz and hands over a few frames a run: sixteen a tick is
# more than any brain sends. Acks may come before the tick they answer reaches us.
MAX_MODEM_FRAMES_PER_TICK = 16
ACK_LEAD_TICKS = 64
# An agent reads its modem at 5 Hz: a next read further off than this is no agent's
MODEM_READ_LEAD_TICKS = 1024

log = logging.getLogger("asr.acoustic")


class AcousticEmulator:
    def __init__(
        self, sc: Scenario, session: Any, channel: AcousticChannel, wait_s: float = 1.0
    ) -> None:
        self.sc, self.channel, self.wait_s = sc, channel, wait_s
        self.ids = [r.id for r in sc.robots]
        self._tx: deque[m.AcousticTx] = deque()
        self._ticks: queue.SimpleQueue[m.Clock] = queue.SimpleQueue()
        self._faults: deque[m.FaultCommand] = deque()
        self.positions: dict[int, tuple[float, float, float]] = {
            r.id: r.position_m for r in sc.robots
        }
        self.tx_seen = dict.fromkeys(self.ids, 0)
        # what each agent says it has sent to its modem, judged before it is waited for
        self.acks = AckCheck(MAX_MODEM_FRAMES_PER_TICK, lead=ACK_LEAD_TICKS)
        self.acked_tick = dict.fromkeys(self.ids, -2)  # the last tick each agent finished
        self.read_tick = dict.fromkeys(self.ids, 0)  # each agent's next modem read
        # an agent waits at its reads only once it has had a mark: each gets one at once
        self._unmarked = set(self.ids)
        self.counters: Counter[str] = Counter()
        self._last_t = 0.0
        self.clock = TickClock()
        self.t = 0.0
        self.lateness: deque[float] = deque(maxlen=100_000)  # sim seconds, per delivery
        self.rejected: Counter[str] = Counter()  # by topic: mesh input refused
        subs: list[tuple[T.Topic, Callable[[Any], object]]] = [
            (T.ACOUSTIC_TX, self._on_tx),
            (T.TRUTH, self._on_truth),
            (T.CLOCK, self._ticks.put),
            (T.CLOCK_ACK, self._on_ack),
        ]
        self._subs = [t.subscribe(session, sink, rejected=self.rejected) for t, sink in subs]
        self._subs.append(
            T.FAULTS.subscribe(
                session,
                self._faults.append,
                rejected=self.rejected,
                check=lambda c: check_fault(c.fault, self.ids),  # as a scenario's faults
            )
        )
        self._rx = {i: session.declare_publisher(T.ACOUSTIC_RX.key(i)) for i in self.ids}
        self._stats = session.declare_publisher(T.ACOUSTIC_STATS.key())

    # ---------------------------------------------------------------- mesh input
    def _on_tx(self, msg: m.AcousticTx) -> None:
        if msg.src not in self.tx_seen:
            self.counters["tx_unknown_robot"] += 1
            return
        self._tx.append(msg)
        self.tx_seen[msg.src] += 1

    def _on_truth(self, msg: m.Truth) -> None:
        if msg.id in self.positions:
            self.positions[msg.id] = msg.position_m

    def _on_ack(self, msg: m.ClockAck) -> None:
        if msg.id not in self.tx_seen or not self.acks.take(
            msg.id, msg.tick, msg.modem_frames, self.clock.tick
        ):
            raise T.MessageError(T.CLOCK_ACK.name, "refused")  # counted by subscribe
        self.acked_tick[msg.id] = max(self.acked_tick[msg.id], msg.tick)
        if msg.modem_read_tick > msg.tick + MODEM_READ_LEAD_TICKS:
            # believed, it would silence this robot's marks: it would wait at every read
            self.counters["modem_read_tick_refused"] += 1
            self.read_tick[msg.id] = 0
        else:
            self.read_tick[msg.id] = msg.modem_read_tick

    # ---------------------------------------------------------------- one step
    def advance(self, t: float, lockstep: bool, tick: int = 0) -> None:
        """Bring the channel to time t and hand out what has arrived by then; in lockstep,
        ``tick`` is the tick at time t."""
        t = max(t, self._last_t)  # extrapolated time may run past the next tick's stamp
        self.t = t
        if lockstep:
            self._wait_for_tx(tick)
        while self._faults:
            fault = self._faults.popleft().fault
            try:
                self.channel.inject(from_fault(fault))
                log.warning("fault injected: %s", fault)
            except ValueError:
                self.counters["fault_not_acoustic"] += 1  # the sim's to apply, not ours
        # in real time, a frame handed over for later (a clock a little ahead) waits till
        # then; in lockstep, one of this tick waits for the next (see the module's text)
        due = (lambda x: x.t < t - 1e-9) if lockstep else (lambda x: x.t <= t)
        pending = sorted(self._tx, key=lambda x: (x.t, x.src))
        self._tx.clear()
        self._tx.extend(x for x in pending if not due(x))
        # the channel only moves forward, from where it was last brought: a frame handed
        # over ahead of its time starts at that time, however late this call wakes for it
        earliest = self._last_t
        for tx in filter(due, pending):
            if lockstep and tx.t < earliest:
                self.counters["tx_late"] += 1  # in real time a late frame simply goes now
            self.channel.set_positions(max(tx.t, earliest), self.positions)
            self.channel.send(max(tx.t, earliest), tx.src, tx.frame)
        self.channel.set_positions(self.t, self.positions)
        self._last_t = self.t
        for d in self.channel.deliveries(self.t):
            self.lateness.append(self.t - d.t)
            self._deliver(d)
        if lockstep:
            for i in self.ids:
                if tick >= self.read_tick[i] or i in self._unmarked:
                    self._rx[i].put(T.ACOUSTIC_RX.encode(m.AcousticRx(self.t, i, b"")))
                    self._unmarked.discard(i)

    def _deliver(self, d: Delivery) -> None:
        self._rx[d.dst].put(T.ACOUSTIC_RX.encode(m.AcousticRx(d.t, d.dst, d.frame, d.snr_db)))

    def _wait_for_tx(self, tick: int) -> None:
        """Until every agent in step has finished tick-1 and its frames have come. In step:
        it finished tick-2 (or this waits for an agent that left once, not every tick)."""
        deadline = time.monotonic() + self.wait_s
        in_step = [i for i in self.ids if self.acked_tick[i] >= tick - 2]
        while any(
            self.acked_tick[i] < tick - 1 or self.tx_seen[i] < self.acks.frames(i) for i in in_step
        ):
            if time.monotonic() >= deadline:
                # Frames that never came (sent before we subscribed, or by an agent since
                # restarted with its count at zero) are written off, or every later tick
                # would wait for them too.
                self.counters["lockstep_tx_timeouts"] += 1
                for i in self.ids:
                    if self.tx_seen[i] < (acked := self.acks.frames(i)):
                        self.counters["lockstep_tx_written_off"] += acked - self.tx_seen[i]
                        self.tx_seen[i] = acked
                return
            time.sleep(0.0002)

    def publish_stats(self) -> None:
        self._stats.put(T.ACOUSTIC_STATS.encode(self.channel.acoustic_stats(self.t)))

    # ---------------------------------------------------------------- the loop
    def run(self, stop: threading.Event, duration_s: float) -> None:
        next_stats = 0.0  # the first, on the first tick heard, says the emulator is up
        wait = 0.1
        clock = self.clock
        while not stop.is_set() and self.t < duration_s - 1e-9:
            try:
                tick = self._ticks.get(timeout=wait)
                # a repeat comes while the sim waits for the agents: nothing new to do
                fresh = clock.on_tick(tick, time.monotonic())
            except queue.Empty:
                tick, fresh = None, False
            except ClockError:
                self.rejected[T.CLOCK.name] += 1
                tick, fresh = None, False
            if not clock.started:
                continue
            if clock.lockstep:
                if fresh and tick is not None:
                    self.advance(tick.t, lockstep=True, tick=tick.tick)
                wait = 0.1
            else:
                now = clock.now(time.monotonic())
                self.advance(now, lockstep=False)
                # sleep until the next thing due in the water, on the wall
                due = (self.channel.next_time() - now) / clock.speedup
                wait = min(max(due, 0.0002), 0.02)
            if self.t + 1e-9 >= next_stats:
                next_stats += 1.0
                self.publish_stats()

    def lateness_ms(self) -> dict[str, float]:
        late = np.asarray(self.lateness) * 1e3 if self.lateness else np.zeros(1)
        return {
            "median": float(np.median(late)),
            "p99": float(np.percentile(late, 99)),
            "max": float(late.max()),
        }

    def summary(self) -> str:
        totals = self.channel.totals()
        late = self.lateness_ms()
        lines = [
            f"acoustic: {self.channel.sent} frames sent by t={self.t:.1f} s; delivery lateness "
            f"median {late['median']:.2f} ms, p99 {late['p99']:.2f} ms, max {late['max']:.2f} ms"
        ]
        lines += [f"  {k:<15} {v}" for k, v in sorted(totals.items())]
        counters = {**self.counters, **{f"rejected_{k}": n for k, n in self.rejected.items()}}
        lines += [f"  {k:<15} {v}" for k, v in sorted(counters.items())]
        return "\n".join(lines)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in [*self._rx.values(), self._stats]:
            p.undeclare()
