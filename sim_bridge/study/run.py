"""One fast-time run: N brains over kinematic robots and an in-process channel.

The brains are the agents' own (firmware_py.search), fed only what a robot would have:
its position (here the truth, as a perfect navigation solution), the intensity measured
where it is (with the scenario's sensor noise), its sonar ranges and received frames.
Success is judged from truth: a target counts as locked when a robot claims a lock
within the lock radius of it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from firmware_py.config import modem_plan, robot_signal
from firmware_py.search import (
    BrainConfig,
    BrainInput,
    EventKind,
    SearchParams,
    make_brain,
)
from firmware_py.search.types import Vec
from protocol.mission_key import default_key
from protocol.scenario import Scenario, radius_for
from sim_bridge.acoustic.channel import AcousticChannel
from sim_bridge.study.channel import Channel, SimpleChannel
from sim_bridge.study.kinematics import KinematicSwarm
from sim_bridge.world.sensors import intensity_reading


@dataclass(frozen=True)
class RunOptions:
    dt_s: float = 0.5
    delay_s: float = 0.0
    loss: float = 0.0
    trace_every_s: float = 0.0  # 0: no position trace
    params: SearchParams | None = None  # None: the scenario's [search]


@dataclass
class RunResult:
    method: str
    seed: int
    success: bool
    time_to_all_locked_s: float
    locked_at_s: list[float | None]
    # when each target first came within the notice radius of a robot (truth): what the
    # search took, before the noticing, the auction and the capture
    in_range_at_s: list[float | None]
    capture_iterations: int
    evaluations: int
    path_length_m: float
    bytes_sent_per_robot: float
    collisions: int
    compute_s: float
    frames_sent: int
    frames_lost: int
    frames_offered: int = 0  # (frame, intended receiver) pairs the brains handed the modem
    frames_delivered: int = 0  # of those, the pairs that arrived
    alliances: int = 0  # alliances formed, locked or not
    give_ups: int = 0  # alliances that reached max_iterations without a lock
    false_locks: int = 0  # locks claimed with no target within the lock radius (truth)
    capture_efficiency: float | None = None  # median over locked targets; None: none locked
    trace: list[list[list[float]]] = field(default_factory=list)  # [time][robot][xyz]
    # 'robot r, target o.n' -> [(iteration, best fitness)]
    fitness_curves: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    lock_positions: list[list[float]] = field(default_factory=list)


def make_channel(sc: Scenario, ids: list[int], opts: RunOptions, seed: int) -> Channel:
    """The scenario's modem when it names one (every frame through the acoustic channel
    model, with its faults), else the simple channel with the run's delay and loss."""
    if sc.acoustic is None:
        return SimpleChannel(ids, opts.delay_s, opts.loss, seed=seed)
    return AcousticChannel.from_scenario(sc, seed)


def run_one(sc: Scenario, method: str, seed: int, opts: RunOptions | None = None) -> RunResult:
    opts = opts or RunOptions()
    cpu0 = time.process_time()
    ids = [r.id for r in sc.robots]
    key = default_key()
    brains = [
        make_brain(
            method,
            BrainConfig(
                robot_id=r.id,
                roster=tuple(ids),
                world_size_m=sc.world.size_m,
                signal=robot_signal(sc),
                key=key,
                speed_m_s=sc.robot_model.max_speed_m_s,
                robot_radius_m=sc.robot_model.radius_m,
                params=opts.params or sc.search,
                seed=seed,
                launch_positions_m=tuple(r.position_m for r in sc.robots),
                modem=modem_plan(sc),
            ),
        )
        for r in sc.robots
    ]
    swarm = KinematicSwarm(sc, np.array([r.position_m for r in sc.robots]))
    channel = make_channel(sc, ids, opts, seed)
    rng = np.random.default_rng([seed, 7])  # the same noise stream for every method
    sensor = sc.sensors.intensity
    sonar_max = sc.sensors.sonar.max_range_m
    lock_r = radius_for(sc.signal.lock, sc.signal) + 0.5
    locked_at: list[float | None] = [None] * len(sc.targets)
    in_range_at: list[float | None] = [None] * len(sc.targets)
    notice_r = radius_for(sc.signal.notice, sc.signal)
    efficiency: list[float] = []
    false_locks = 0
    began: dict[int, tuple[float, Vec]] = {}  # robot -> (path so far, position) at alliance start
    trace: list[list[list[float]]] = []
    next_trace = 0.0
    goals = swarm.p.copy()
    speeds = np.full(len(ids), sc.robot_model.max_speed_m_s)
    t = 0.0
    steps = int(np.ceil(sc.limits.max_time_s / opts.dt_s))
    for _ in range(steps + 1):
        channel.set_positions(t, dict(zip(ids, map(tuple, swarm.p.tolist()), strict=True)))
        inbox = channel.receive(t)
        s = intensity_reading(swarm.intensity(), sensor, rng)
        sonar = swarm.sonar(sonar_max)
        for i, brain in enumerate(brains):
            n_events = len(brain.events)
            out = brain.step(
                BrainInput(
                    t=t,
                    position=swarm.p[i].copy(),
                    yaw_rad=0.0,
                    intensity=float(s[i]),
                    sonar=tuple(sonar[i]),
                    sonar_max_m=sonar_max,
                    frames=tuple(inbox.get(ids[i], ())),
                )
            )
            goals[i] = out.goal
            speeds[i] = out.speed_m_s
            for frame in out.frames:
                channel.send(t, ids[i], frame)
            for ev in brain.events[n_events:]:
                if ev.kind in (EventKind.NOTICE, EventKind.JOIN):
                    began[i] = (float(swarm.path_m[i]), swarm.p[i].copy())
                elif ev.kind is EventKind.LOCK:
                    k = _target_at(swarm, i, lock_r)
                    false_locks += k is None
                    if k is not None and locked_at[k] is None:
                        locked_at[k] = t
                        if i in began:
                            efficiency.append(_efficiency(swarm, i, k, *began[i]))
        if None in in_range_at:
            near = np.linalg.norm(swarm.p[:, None] - swarm.targets[None], axis=2).min(axis=0)
            for k in np.flatnonzero(near <= notice_r):
                in_range_at[k] = t if in_range_at[k] is None else in_range_at[k]
        if opts.trace_every_s and t >= next_trace:
            trace.append(swarm.p.tolist())
            next_trace = t + opts.trace_every_s
        if all(x is not None for x in locked_at):
            break
        swarm.step(goals, speeds, opts.dt_s)
        t += opts.dt_s
    success = all(x is not None for x in locked_at)
    rounds = _alliance_rounds(brains)
    others = len(ids) - 1
    return RunResult(
        method=method,
        seed=seed,
        success=success,
        time_to_all_locked_s=max(t for t in locked_at if t is not None)
        if success
        else sc.limits.max_time_s,
        locked_at_s=locked_at,
        in_range_at_s=in_range_at,
        capture_iterations=sum(rounds.values()),
        evaluations=len(_events(brains, EventKind.SEARCH, EventKind.ITERATION)),
        path_length_m=float(swarm.path_m.sum()),
        bytes_sent_per_robot=sum(channel.bytes_sent.values()) / len(ids),
        collisions=swarm.collisions,
        compute_s=time.process_time() - cpu0,
        frames_sent=channel.sent,
        frames_lost=channel.lost,
        frames_offered=channel.sent * others,
        frames_delivered=channel.delivered,
        alliances=len(rounds),
        give_ups=len(
            {e.data["ref"] for b in brains for e in b.events if e.kind is EventKind.GIVE_UP}
        ),
        false_locks=false_locks,
        capture_efficiency=float(np.median(efficiency)) if efficiency else None,
        trace=trace,
        fitness_curves=_fitness_curves(brains),
        lock_positions=[
            e.data["position"] for b in brains for e in b.events if e.kind is EventKind.LOCK
        ],
    )


def _target_at(swarm: KinematicSwarm, i: int, radius: float) -> int | None:
    d = np.linalg.norm(swarm.targets - swarm.p[i], axis=1)
    k = int(np.argmin(d))
    return k if d[k] <= radius else None


def _efficiency(swarm: KinematicSwarm, i: int, k: int, path0: float, p0: Vec) -> float:
    """Robot i's path from its alliance's start to its lock of target k, over the straight
    distance from where it was then to the target (1: straight there)."""
    straight = float(np.linalg.norm(swarm.targets[k] - p0))
    return (float(swarm.path_m[i]) - path0) / max(straight, 1e-9)


def _alliance_rounds(brains: list) -> dict[tuple[int, int], int]:
    """Per alliance (target ref), its alliance-wide rounds of fitness measurements: the
    most iterations any member measured in it, locked, given up or dissolved alike."""
    rounds: dict[tuple[int, int], int] = {}
    for e in _events(brains, EventKind.SEARCH, EventKind.ITERATION):
        ref = tuple(e.data["ref"])
        rounds[ref] = max(rounds.get(ref, 0), int(e.data.get("iteration", 0)))
    return rounds


def _events(brains: list, *kinds: EventKind) -> list:
    """Every brain's events of these kinds, brain by brain."""
    return [e for b in brains for e in b.events if e.kind in kinds]


def _fitness_curves(brains: list) -> dict[str, list[tuple[int, float]]]:
    """Best alliance fitness against iteration, one curve per robot and alliance."""
    curves: dict[str, list[tuple[int, float]]] = {}
    for b in brains:
        for e in b.events:
            if e.kind is EventKind.ITERATION:
                owner, number = e.data["ref"]
                key = f"robot {e.data['robot']}, target {owner}.{number}"
                curves.setdefault(key, []).append((e.data["iteration"], e.data["best"]))
    return curves
