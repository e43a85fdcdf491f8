"""The water between the modems: queues, airtime, delay, range tiers, collisions, loss.

A discrete-event model, advanced by the host's calls (time never goes back). Every frame
handed to ``send`` gets exactly one outcome per other robot (``OUTCOMES``):

- at the queue: ``too_long`` (longer than the profile's frame_bytes), ``queue_overflow``,
  ``expired`` (queues.py);
- when it goes into the water, at time t0 with airtime = preamble + 8 bytes / bitrate:
  ``partition`` (a fault separates the two: the frame is not heard there at all), or
  ``out_of_range`` beyond the communication range. Frames out to the detection range are
  heard (carrier sense sees them) and, out to the interference range, they still collide
  with others; beyond it a frame does not exist for that receiver;
- when its reception ends, at t0 + d/c + airtime (the receiver's clock, d the range at t0,
  c the sound speed): ``half_duplex`` (the receiver transmitted during the reception),
  ``collision`` (another robot's signal overlapped it at the receiver: both are lost, no
  capture by SIR), ``per_loss`` (the link budget's frame error rate at d), ``injected_loss``
  (the profile's uniform loss and the loss faults), else ``delivered``.

Delivered frames are handed out by ``receive`` once their reception has ended (plus any
extra delay a fault adds). Duplicates and corrupted copies are counted per link in
``events`` ("duplicated", "corrupted"); they do not change the outcome, which stays
``delivered``.

MAC (the profile's ``mac``): ``aloha`` transmits as soon as the modem is idle; ``csma``
also waits while it hears a signal (within detection range), then backs off uniform(0,
airtime); ``tdma`` gives robot i (in ``ids`` order) slot i of n, as the robots' own plan
has it (``protocol.modems.ModemPlan``: slot = airtime(frame_bytes) + the longest
propagation across the world + a guard), and starts a frame only if it will have arrived
everywhere before the slot ends. A modem sends one frame at a time;
while it transmits, it hears nothing (half duplex).
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from protocol.messages import AcousticStats, LinkCounts
from protocol.modems import ModemPlan
from protocol.scenario.schema import Scenario, World
from sim_bridge.acoustic.faults import Faults, Impairment, impairments_from
from sim_bridge.acoustic.link_budget import Environment
from sim_bridge.acoustic.profiles import ModemProfile, profile_for
from sim_bridge.acoustic.queues import DEFAULT_RULES, QueueRule, TxQueue
from sim_bridge.world.water import sound_speed_mackenzie

Vec3 = tuple[float, float, float]
Link = tuple[int, int]
OUTCOMES: tuple[str, ...] = (
    "delivered",
    "out_of_range",
    "collision",
    "per_loss",
    "injected_loss",
    "queue_overflow",
    "expired",
    "half_duplex",
    "partition",
    "too_long",
)
_PRUNE_AT = 16  # signals kept per receiver before ended ones are dropped


@dataclass(frozen=True, slots=True)
class Delivery:
    t: float  # when the receiver has the frame
    src: int
    dst: int
    frame: bytes
    snr_db: float
    t_sent: float  # when the transmission started


class _Arrival:
    """One transmission as one receiver hears it."""

    __slots__ = (
        "collided",
        "decodable",
        "detected",
        "dist",
        "dst",
        "end",
        "frame",
        "half_duplex",
        "src",
        "start",
        "t0",
    )

    def __init__(
        self, src: int, dst: int, frame: bytes, t0: float, start: float, end: float, dist: float
    ) -> None:
        self.src, self.dst, self.frame, self.t0 = src, dst, frame, t0
        self.start, self.end, self.dist = start, end, dist
        self.decodable = self.detected = self.collided = self.half_duplex = False


class _Modem:
    __slots__ = ("busy_until", "queue", "try_at", "tx_start")

    def __init__(self, queue: TxQueue) -> None:
        self.queue = queue
        self.tx_start = -math.inf
        self.busy_until = -math.inf
        self.try_at: float | None = None  # the pending queue look, if any


class AcousticChannel:
    """The broadcast channel among ``ids``: ``send`` and ``receive`` like SimpleChannel.

    The host tells it where the robots are (``set_positions``, from truth) and calls it
    with non-decreasing sim times. ``seed`` seeds the one numpy Generator behind every
    random draw, so the same calls give the same outcomes. ``sound_speed_m_s`` (else the
    profile's, else Mackenzie at half the world's depth) sets the delay; ``env`` the link
    budget's water and noise (else the world's temperature and salinity, Thorp absorption).
    """

    def __init__(
        self,
        ids: Sequence[int],
        profile: ModemProfile,
        world: World,
        seed: int = 0,
        sound_speed_m_s: float | None = None,
        *,
        faults: Iterable[Impairment] = (),
        rules: Mapping[int, QueueRule] = DEFAULT_RULES,
        env: Environment | None = None,
        positions: Mapping[int, Vec3] | None = None,
    ) -> None:
        self.ids = list(ids)
        if len(set(self.ids)) != len(self.ids):
            raise ValueError("robot ids must be unique")
        self.profile = p = profile
        depth = world.size_m[2] / 2.0
        self.env = env or Environment(world.temperature_c, world.salinity_ppt, depth)
        self.budget = p.budget(self.env)
        self.sound_speed_m_s = float(
            sound_speed_m_s
            or p.sound_speed_m_s
            or sound_speed_mackenzie(world.temperature_c, world.salinity_ppt, depth)
        )
        self.rng = np.random.default_rng(seed)
        self.faults = Faults(faults)
        self._others = {i: [j for j in self.ids if j != i] for i in self.ids}
        self._modems = {i: _Modem(TxQueue(rules)) for i in self.ids}
        self._signals: dict[int, list[_Arrival]] = {i: [] for i in self.ids}
        self._positions: dict[int, Vec3] = dict(positions or {})
        self._events: list[tuple[float, int, int | _Arrival]] = []
        self._rx: list[tuple[float, int, Delivery]] = []
        self._seq = 0
        self._now = -math.inf
        reach = min(math.hypot(*world.size_m), p.interference_range_m)
        self.max_propagation_s = reach / self.sound_speed_m_s
        self.plan = ModemPlan.of(p, len(self.ids), world.size_m)
        self.slot_s = self.plan.slot_s
        if p.mac == "tdma" and self.slot_s < p.airtime_s(p.frame_bytes) + self.max_propagation_s:
            raise ValueError(f"TDMA slot {self.slot_s} s is too short for a full frame")
        self._slot_of = {i: k for k, i in enumerate(self.ids)}
        # counters
        self.sent = 0  # frames handed to send()
        self.delivered = 0  # frame copies handed out by receive() / deliveries()
        self.lost = 0  # (frame, receiver) pairs with an outcome other than delivered
        self.bytes_sent: dict[int, int] = dict.fromkeys(self.ids, 0)
        self.transmitted: dict[int, int] = dict.fromkeys(self.ids, 0)  # frames on the water
        self.outcomes: dict[Link, Counter[str]] = {
            (s, d): Counter() for s in self.ids for d in self._others[s]
        }
        self.events: dict[Link, Counter[str]] = {link: Counter() for link in self.outcomes}

    @classmethod
    def from_scenario(cls, sc: Scenario, seed: int) -> AcousticChannel:
        """The scenario's modem, water and acoustic faults, robots at their start positions."""
        return cls(
            [r.id for r in sc.robots],
            profile_for(sc.acoustic),
            sc.world,
            seed,
            faults=impairments_from(sc.faults),
            positions={r.id: r.position_m for r in sc.robots},
        )

    # -- the host's calls ---------------------------------------------------------------

    def set_positions(self, t: float, positions: Mapping[int, Vec3]) -> None:
        """Robots' true positions from time t on (events before t used the old ones)."""
        self._advance(t)
        self._positions.update(positions)

    def send(
        self,
        t: float,
        src: int,
        frame: bytes,
        priority: int | None = None,
        ttl_s: float | None = None,
    ) -> None:
        """Hand a frame to src's modem at time t (broadcast to every other robot).

        ``priority`` and ``ttl_s`` override the frame type's queue rule.
        """
        if src not in self._modems:
            raise ValueError(f"robot {src} is not on this channel")
        self._advance(t)
        self.sent += 1
        self.bytes_sent[src] += len(frame)
        if len(frame) > self.profile.frame_bytes:
            self._refuse(src, "too_long")
            return
        m = self._modems[src]
        if m.queue.push(t, frame, priority, ttl_s) is not None:
            self._refuse(src, "queue_overflow")
        if m.try_at is None:
            self._service(src)

    def inject(self, imp: Impairment) -> None:
        """Add an impairment at run time (it acts from its at_s on)."""
        self.faults.add(imp)

    def deliveries(self, t: float) -> list[Delivery]:
        """Frames whose reception ended by t, in arrival order."""
        self._advance(t)
        out: list[Delivery] = []
        rx = self._rx
        while rx and rx[0][0] <= t:
            out.append(heapq.heappop(rx)[2])
        self.delivered += len(out)
        return out

    def receive(self, t: float) -> dict[int, list[bytes]]:
        """Frames whose reception ended by t, per receiver, in arrival order."""
        out: dict[int, list[bytes]] = {}
        for d in self.deliveries(t):
            out.setdefault(d.dst, []).append(d.frame)
        return out

    def next_time(self) -> float:
        """When something may next happen inside the channel (inf: nothing pending)."""
        return min(
            self._events[0][0] if self._events else math.inf,
            self._rx[0][0] if self._rx else math.inf,
        )

    # -- counters -----------------------------------------------------------------------

    def totals(self) -> Counter[str]:
        out: Counter[str] = Counter()
        for c in self.outcomes.values():
            out.update(c)
        return out

    def stats(self) -> dict[Link, dict[str, int]]:
        """Per (src, dst) link: outcome -> frames (outcomes that happened)."""
        return {link: {k: n for k, n in c.items() if n} for link, c in self.outcomes.items()}

    def acoustic_stats(self, t: float) -> AcousticStats:
        """The per-link outcomes as the emulator publishes them."""
        return AcousticStats(
            t, [LinkCounts(s, d, outcomes) for (s, d), outcomes in self.stats().items()]
        )

    # -- the model ----------------------------------------------------------------------

    def _advance(self, t: float) -> None:
        if t < self._now:
            raise ValueError(f"time went back: {t} < {self._now}")
        ev = self._events
        while ev and ev[0][0] <= t:
            when, _, obj = heapq.heappop(ev)
            self._now = when
            if isinstance(obj, _Arrival):
                self._finish(obj)
            elif self._modems[obj].try_at == when:  # else superseded by an earlier look
                self._modems[obj].try_at = None
                self._service(obj)
        self._now = t

    def _push(self, when: float, obj: int | _Arrival) -> None:
        """Schedule a reception's end (an _Arrival) or a modem's queue look (its id)."""
        self._seq += 1
        heapq.heappush(self._events, (when, self._seq, obj))

    def _try_at(self, src: int, when: float) -> None:
        m = self._modems[src]
        if m.try_at is None or when < m.try_at:
            m.try_at = when
            self._push(when, src)

    def _record(self, src: int, dst: int, outcome: str) -> None:
        self.outcomes[(src, dst)][outcome] += 1
        if outcome != "delivered":
            self.lost += 1

    def _refuse(self, src: int, outcome: str) -> None:
        for dst in self._others[src]:
            self._record(src, dst, outcome)

    def _service(self, src: int) -> None:
        """The modem may be idle: send queued frames while the MAC allows it now."""
        now, m = self._now, self._modems[src]
        while m.busy_until <= now:
            for _ in m.queue.expire(now):
                self._refuse(src, "expired")
            q = m.queue.peek()
            if q is None:
                return
            airtime = self.profile.airtime_s(len(q.frame))
            start = self._mac_start(src, now, airtime)
            if start > now:
                self._try_at(src, start)
                return
            m.queue.pop()
            self._transmit(src, q.frame, now, airtime)
        self._try_at(src, m.busy_until)

    def _mac_start(self, src: int, now: float, airtime: float) -> float:
        mac = self.profile.mac
        if mac == "csma":
            busy = max(
                (s.end for s in self._signals[src] if s.detected and s.start <= now < s.end),
                default=now,
            )
            return busy + airtime * float(self.rng.random()) if busy > now else now
        if mac == "tdma":
            return self.plan.tdma_start(self._slot_of[src], now, airtime, self.max_propagation_s)
        return now

    def _transmit(self, src: int, frame: bytes, t0: float, airtime: float) -> None:
        p, m = self.profile, self._modems[src]
        t1 = t0 + airtime
        m.tx_start, m.busy_until = t0, t1
        self.transmitted[src] += 1
        if p.half_duplex:  # what src was receiving is lost
            for s in self._signals[src]:
                if s.decodable and s.start < t1 and t0 < s.end:
                    s.half_duplex = True
        try:
            here = self._positions[src]
        except KeyError:
            raise ValueError(f"no position for robot {src}; call set_positions") from None
        c, faults = self.sound_speed_m_s, self.faults
        comm, detect, reach = p.comm_range_m, p.detection_range_m, p.interference_range_m
        for dst in self._others[src]:
            if faults and faults.partitioned(t0, src, dst):
                self._record(src, dst, "partition")
                continue
            d = math.dist(here, self._positions[dst])
            if d > reach:
                self._record(src, dst, "out_of_range")
                continue
            start = t0 + d / c
            a = _Arrival(src, dst, frame, t0, start, start + airtime, d)
            a.detected = d <= detect
            a.decodable = d <= comm
            signals = self._signals[dst]
            if len(signals) > _PRUNE_AT:  # ended signals cannot overlap new ones
                signals[:] = [s for s in signals if s.end > t0]
            for s in signals:
                if s.src != src and s.start < a.end and start < s.end:
                    s.collided = a.collided = True
            signals.append(a)
            if not a.decodable:
                self._record(src, dst, "out_of_range")
                continue
            other = self._modems[dst]
            if p.half_duplex and other.tx_start < a.end and start < other.busy_until:
                a.half_duplex = True
            self._push(a.end, a)

    def _finish(self, a: _Arrival) -> None:
        src, dst = a.src, a.dst
        if a.half_duplex:
            self._record(src, dst, "half_duplex")
            return
        if a.collided:
            self._record(src, dst, "collision")
            return
        rng, budget = self.rng, self.budget
        if budget.modulation != "none" and rng.random() < budget.per(a.dist, 8 * len(a.frame)):
            self._record(src, dst, "per_loss")
            return
        faults = self.faults
        injected = bool(faults) and faults.lost(a.t0, src, dst, rng)
        if self.profile.loss and rng.random() < self.profile.loss:
            injected = True
        if injected:
            self._record(src, dst, "injected_loss")
            return
        self._record(src, dst, "delivered")
        snr = budget.snr_db(a.dist)
        copies = faults.shape(a.t0, src, dst, a.frame, rng) if faults else [(0.0, a.frame)]
        if len(copies) > 1:
            self.events[(src, dst)]["duplicated"] += len(copies) - 1
        if copies[0][1] != a.frame:
            self.events[(src, dst)]["corrupted"] += 1
        for extra, frame in copies:
            self._seq += 1
            delivery = Delivery(a.end + extra, src, dst, frame, snr, a.t0)
            heapq.heappush(self._rx, (delivery.t, self._seq, delivery))
