"""The sim bridge process: the robots and the water on the mesh.

Each clock tick (50 Hz by default) it takes the CAN frames the agents sent, runs every
robot's ESC emulator, steps the physics at its own rate, publishes the truth, puts the
ESCs' frames on the buses, and announces the tick: to each robot in one message with the
readings due for it (``asr/sim/<id>/sensors``), and to every other process on ``asr/clock``.
In lockstep it waits, on the barrier of ``clock.py``, for every agent to finish the tick
it announced, and steps the world to the next one meanwhile: the agents' set-points of
tick k drive the ESCs from tick k+1, one tick late, as in real time (where frames sent
after a tick are taken at the next one), and the sim's step no longer leaves a core idle
while the agents wait for it. What the step made (readings, truth, ESC frames) goes out
only once the barrier is passed, so no agent sees tick k+1 while it works on tick k. The
pure parts (physics, sensors, ESC, clock) live in their own modules; this is the shell
that wires them to Zenoh and CAN.
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from protocol import messages as m
from protocol import topics as T
from protocol.scenario import CanLoss, Scenario, SensorDropout, check_fault
from protocol.transport.can_bus import send_frames
from sim_bridge.world.clock import Barrier, Pacer
from sim_bridge.world.esc import EscEmulator
from sim_bridge.world.physics import Physics
from sim_bridge.world.sensors import SensorSuite, per_robot

log = logging.getLogger("asr.sim")

REANNOUNCE_S = 0.2  # lockstep: repeat a tick's announcement this often while waiting
# lockstep: an ack wakes the barrier; this is how often it looks at the buses besides
# (frames on vcan travel apart from the acks; on asr_zenoh they come before them)
BARRIER_LOOK_S = 0.002


@dataclass(frozen=True)
class BridgeOptions:
    speedup: float = 1.0  # math.inf: as fast as the work (and, in lockstep, the agents) allow
    lockstep: bool = False
    tick_hz: float = 50.0
    physics_hz: float = 400.0
    truth_hz: float = 10.0
    ack_timeout_s: float = 5.0  # wall seconds an agent may hold up one tick
    expect_agents: bool = True  # lockstep: wait at the start for every scenario robot


class SimBridge:
    def __init__(
        self, sc: Scenario, session: Any, buses: dict[int, can.BusABC], opts: BridgeOptions
    ) -> None:
        self.sc, self.session, self.buses, self.opts = sc, session, buses, opts
        self.physics = Physics(sc, opts.physics_hz)
        self.sensors = SensorSuite(sc, seed=sc.seed)
        self.escs = {r.id: EscEmulator(sc.robot_model, now=0.0) for r in sc.robots}
        self.ids = [r.id for r in sc.robots]
        self.dt = 1.0 / opts.tick_hz
        self.tick = 0
        self.t = 0.0
        self.announced = 0  # the last tick announced: in lockstep, the one the agents are on
        self._announcement: list[tuple[Any, bytes]] = []  # (publisher, payload): to repeat
        self._readings: list[tuple[int, Any]] = []  # the last step's, until it is published
        self._esc_out: list[tuple[int, list[can.Message]]] = []
        # this mission's, on every tick: the agents bind their acoustic frames to it, so a
        # frame from another run (with the same key) is refused (protocol/acoustic/keys.py)
        self.epoch = secrets.randbits(63)
        self.start_unix = time.time()  # when tick 0 is first announced: fixed for the mission
        self.rng = np.random.default_rng([sc.seed, 4242])
        self.pacer = Pacer(opts.speedup)
        expected = set(self.ids) if opts.lockstep and opts.expect_agents else set()
        self.barrier = Barrier(opts.ack_timeout_s, expected=expected)
        self.can_received = dict.fromkeys(self.ids, 0)
        self._can_heard_t = dict.fromkeys(self.ids, -math.inf)  # sim time of each bus's last frame
        self.can_dropped = dict.fromkeys(self.ids, 0)
        self.rejected: Counter[str] = Counter()  # by topic; reported as one mesh_rejected
        self._acks: deque[m.ClockAck] = deque()
        self._acked = threading.Event()  # set by each ack, so the barrier sleeps till one
        self._faults: deque[m.FaultCommand] = deque()
        self._can_loss: dict[int, tuple[float, float]] = {}  # robot -> (rate, until)
        self._timed = sorted(
            (f for f in sc.faults if isinstance(f, SensorDropout | CanLoss)), key=lambda f: f.at_s
        )
        self._next_truth = 0.0
        pub = session.declare_publisher
        self._pubs = {(t.name, i): pub(t.key(i)) for t in (T.SENSORS, T.TRUTH) for i in self.ids}
        self._clock_pub = pub(T.CLOCK.key())
        self._stats_pub = pub(T.SIM_STATS.key())
        self._subs = [
            T.CLOCK_ACK.subscribe(session, self._on_ack, rejected=self.rejected),
            T.FAULTS.subscribe(
                session,
                self._faults.append,
                rejected=self.rejected,
                check=lambda c: check_fault(c.fault, self.ids),  # as a scenario's faults
            ),
        ]

    # ----------------------------------------------------------------- mesh input
    def _on_ack(self, ack: m.ClockAck) -> None:
        self._acks.append(ack)
        self._acked.set()

    def _drain_acks(self) -> None:
        while self._acks:
            a = self._acks.popleft()
            if a.id not in self.escs or not self.barrier.ack(
                a.id, a.tick, a.can_frames, self.announced
            ):
                self.rejected[T.CLOCK_ACK.name] += 1

    # ----------------------------------------------------------------- faults
    def _apply_fault(self, f: object) -> None:
        if isinstance(f, SensorDropout) and f.robot in self.escs:
            self.sensors.dropout(self.ids.index(f.robot), f.sensor, self.t + f.duration_s)
            log.warning("fault: %s dropout on robot %d for %g s", f.sensor, f.robot, f.duration_s)
        elif isinstance(f, CanLoss) and f.robot in self.escs:
            self._can_loss[f.robot] = (f.rate, self.t + f.duration_s)
            log.warning(
                "fault: CAN loss %.0f%% on robot %d for %g s", 100 * f.rate, f.robot, f.duration_s
            )

    def _faults_due(self) -> None:
        while self._timed and self._timed[0].at_s <= self.t:
            self._apply_fault(self._timed.pop(0))
        while self._faults:
            self._apply_fault(self._faults.popleft().fault)

    # ----------------------------------------------------------------- one tick
    def _can_in(self, rid: int, bus: can.BusABC) -> None:
        esc = self.escs[rid]
        rate, until = self._can_loss.get(rid, (0.0, -1.0))
        while (msg := bus.recv(timeout=0.0)) is not None:
            self.can_received[rid] += 1
            self._can_heard_t[rid] = self.t
            if self.t < until and self.rng.random() < rate:
                self.can_dropped[rid] += 1
                continue
            esc.receive(self.t, msg)

    def step(self) -> None:
        """Take the CAN frames sent so far, advance the world by one tick and publish what
        is due at its end."""
        for rid, bus in self.buses.items():
            self._can_in(rid, bus)
        self._advance()
        self._publish()

    def _advance(self) -> None:
        """Advance the world by one tick on the frames the ESCs have taken; what is due at
        its end waits for ``_publish``. In lockstep only the barrier takes frames: by the
        time it is passed every frame of the tick announced is in, and none of the next."""
        self._faults_due()
        for i, rid in enumerate(self.ids):
            esc = self.escs[rid]
            esc.step(self.t, self.dt)
            self.physics.command(i, esc.thrust_n, esc.yaw_rad, esc.pitch_rad)
        self.physics.advance(self.dt)
        self.tick += 1
        self.t = self.tick * self.dt
        ph = self.physics
        self._readings = self.sensors.due(
            self.t, ph.position, ph.velocity, ph.attitude, ph.rates, ph.accel
        )
        self._esc_out = [(rid, f) for rid in self.ids if (f := self.escs[rid].due(self.t))]

    def _publish(self) -> None:
        """The truth and ESC frames of the last step, then its tick with its readings."""
        if self.t + 1e-9 >= self._next_truth:
            self._next_truth += 1.0 / self.opts.truth_hz
            self.publish_truth()
        for rid, frames in self._esc_out:
            send_frames(self.buses[rid], frames)
        self.announce()

    def publish_truth(self) -> None:
        ph = self.physics
        for i, rid in enumerate(self.ids):
            msg = m.Truth(
                self.t,
                rid,
                tuple(ph.position[i].tolist()),
                tuple(ph.velocity[i].tolist()),
                tuple(ph.attitude[i].tolist()),
                int(ph.collision_count[i]),
            )
            self._pubs[T.TRUTH.name, rid].put(T.TRUTH.encode(msg))

    def announce(self) -> None:
        """The tick: to each robot with the readings the last step made for it (one message,
        so an agent never has a tick without its readings), then to every process."""
        mode = (
            "lockstep"
            if self.opts.lockstep
            else "realtime"
            if self.opts.speedup == 1
            else "speedup"
        )
        clock = m.Clock(self.tick, self.t, self.dt, mode, self.opts.speedup, self.epoch,
                        self.start_unix)  # fmt: skip
        readings = per_robot(clock, self._readings, len(self.ids))
        self._readings = []  # sent: a repeat of the tick carries the same bytes
        self.announced = self.tick
        self._announcement = [
            (self._pubs[T.SENSORS.name, rid], T.SENSORS.encode(r))
            for rid, r in zip(self.ids, readings, strict=True)
        ]
        self._announcement.append((self._clock_pub, T.CLOCK.encode(clock)))
        self._repeat_announcement()

    def _repeat_announcement(self) -> None:
        for pub, payload in self._announcement:
            pub.put(payload)

    # ----------------------------------------------------------------- the loop
    def run(self, duration_s: float, stop: threading.Event) -> None:
        """Run until ``duration_s`` of sim time has passed or ``stop`` is set."""
        self.publish_truth()
        self.announce()
        if self.opts.lockstep and not self._wait_barrier(stop):
            return  # stopped while waiting for the agents to join
        self.pacer.start(time.monotonic(), self.t)
        next_status = 1.0
        while self.t < duration_s - 1e-9 and not stop.is_set():
            if self.opts.lockstep:
                self._advance()  # while the agents work on the tick announced
                if not self._wait_barrier(stop):
                    break
                self._publish()
            else:
                self.step()
            if self.t + 1e-9 >= next_status:
                next_status += 1.0
                self._status()
            delay = self.pacer.wall_deadline(self.t) - time.monotonic()
            if delay > 0:
                stop.wait(delay)
        for rid, bus in self.buses.items():  # the frames sent as the agents stopped
            self._can_in(rid, bus)
        self._publish_stats()  # the final counters, for the report (the log has its line)

    def _wait_barrier(self, stop: threading.Event) -> bool:
        n_dropped = len(self.barrier.dropped)
        repeat_at = time.monotonic() + REANNOUNCE_S
        while not stop.is_set():
            self._acked.clear()  # before draining: an ack after this wakes the wait below
            self._drain_acks()
            now = time.monotonic()
            if self.barrier.ready(self.announced, now, self.can_received):
                for rid, tick in self.barrier.dropped[n_dropped:]:
                    log.warning("agent %d silent at tick %d: dropped from the lockstep", rid, tick)
                return True
            if now >= repeat_at:  # an agent that joined late missed the announcement
                repeat_at = now + REANNOUNCE_S
                self._repeat_announcement()
            self._acked.wait(BARRIER_LOOK_S)  # not a busy poll: the agents need the cores
            for rid, bus in self.buses.items():  # frames may be what we wait for
                self._can_in(rid, bus)
        return False

    def _agents_live(self) -> int:
        """In lockstep the agents in the barrier; paced, where agents do not acknowledge,
        those heard on their CAN bus in the last sim second (the status line said 0)."""
        if self.opts.lockstep:
            return len(self.barrier.members)
        return sum(1 for t in self._can_heard_t.values() if self.t - t <= 1.0)

    def _status(self) -> None:
        wall_rtf = self.pacer.real_time_factor(time.monotonic(), self.t)
        ph = self.physics
        log.info(
            "t=%.1f s tick=%d rtf=%.2f agents=%d collisions=%d can_rx=%d can_bad=%d "
            "mesh_rejects=%d",
            self.t,
            self.tick,
            wall_rtf,
            self._agents_live(),
            int(ph.collision_count.sum()),
            sum(self.can_received.values()),
            sum(sum(e.bad.values()) for e in self.escs.values()),
            self.rejected.total(),
        )
        self._publish_stats()

    def _publish_stats(self) -> None:
        rtf = self.pacer.real_time_factor(time.monotonic(), self.t)
        self._stats_pub.put(T.SIM_STATS.encode(self.stats(rtf)))

    def stats(self, real_time_factor: float) -> m.SimStats:
        """Counters per robot: CAN frames taken and dropped by a fault, the ESC's own."""
        robots = {}
        for i, rid in enumerate(self.ids):
            counters = {f"esc_{k}": n for k, n in self.escs[rid].counters().items()}
            counters["can_received"] = self.can_received[rid]
            counters["can_dropped_fault"] = self.can_dropped[rid]
            counters["collisions"] = int(self.physics.collision_count[i])
            robots[str(rid)] = counters
        dropped = [rid for rid, _ in self.barrier.dropped]
        return m.SimStats(
            self.t, self.tick, real_time_factor, robots, self.rejected.total(), dropped
        )

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in [*self._pubs.values(), self._clock_pub, self._stats_pub]:
            p.undeclare()
