"""The search brain of the paper (cruise, auction, I-ABC) and its baselines.

``make_brain(method, config)`` builds one robot's brain; every method shares the stage
machine, the auction and the frames, and differs only in its cruise or its capture.
"""

from __future__ import annotations

from collections.abc import Callable

from firmware_py.search.brain import Brain
from firmware_py.search.capture import Capture, ImprovedABC, ParticleSwarm, StandardABC
from firmware_py.search.cruise import ImprovedRandomWalk, Lawnmower, LevyWalk
from firmware_py.search.types import (
    BrainConfig,
    BrainInput,
    BrainOutput,
    Event,
    EventKind,
    RobotFlag,
    SearchParams,
    SignalModel,
    TargetFlag,
    Vec,
)


def _walk(b: Brain) -> ImprovedRandomWalk:
    return ImprovedRandomWalk(b.knowledge, b.memory, b.prm, b.rng)


def _levy(b: Brain) -> LevyWalk:
    return LevyWalk(b.knowledge, b.memory, b.prm, b.rng)


def _lawnmower(b: Brain) -> Lawnmower:
    return Lawnmower(
        b.knowledge, b.memory, b.prm, b.rng,
        robot_id=b.id, roster=b.cfg.roster, notice_radius_m=b.notice_radius,
    )  # fmt: skip


def _capture(cls: type[Capture]) -> Callable[[Brain, Vec], Capture]:
    return lambda b, centre: cls(b.id, b.knowledge, b.prm, b.rng, b.signal, centre, b.notice_radius)


METHODS: dict[str, tuple[Callable, Callable]] = {
    "iabc": (_walk, _capture(ImprovedABC)),
    "abc": (_walk, _capture(StandardABC)),
    "pso": (_walk, _capture(ParticleSwarm)),
    "lawnmower": (_lawnmower, _capture(ImprovedABC)),
    "levy": (_levy, _capture(ImprovedABC)),
}


def make_brain(method: str, config: BrainConfig) -> Brain:
    """One robot's brain for a method of METHODS."""
    try:
        cruise, capture = METHODS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}; one of {', '.join(METHODS)}") from None
    return Brain(config, cruise, capture)


__all__ = [
    "METHODS",
    "Brain",
    "BrainConfig",
    "BrainInput",
    "BrainOutput",
    "Event",
    "EventKind",
    "RobotFlag",
    "SearchParams",
    "SignalModel",
    "TargetFlag",
    "make_brain",
]
