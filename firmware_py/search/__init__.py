"""The search brain of the paper (cruise, auction, I-ABC) and its baselines.

``make_brain(method, config)`` builds one robot's brain; every method shares the stage
machine, the auction and the frames, and differs only in its cruise or its capture.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import msgspec

from firmware_py.search.bayes import BayesCapture
from firmware_py.search.brain import Brain
from firmware_py.search.capture import (
    Capture,
    Homing,
    ImprovedABC,
    PaperABC,
    ParticleSwarm,
    StandardABC,
)
from firmware_py.search.cruise import ImprovedRandomWalk, Lawnmower, LevyWalk, PaperRandomWalk
from firmware_py.search.memory import VisitedCells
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
    return ImprovedRandomWalk(b.knowledge, b.memory, b.prm, b.rng, notice_radius_m=b.notice_radius)


def _levy(b: Brain) -> LevyWalk:
    return LevyWalk(b.knowledge, b.memory, b.prm, b.rng, notice_radius_m=b.notice_radius)


def _paper_walk(b: Brain) -> PaperRandomWalk:
    # its own memory list L (the positions it has been at), not the brain's sensed spheres
    return PaperRandomWalk(
        b.knowledge, VisitedCells(b.cfg.world_size_m, b.prm.memory_cell_m), b.prm, b.rng,
        notice_radius_m=b.notice_radius,
    )  # fmt: skip


def _lawnmower(b: Brain) -> Lawnmower:
    return Lawnmower(
        b.knowledge, b.memory, b.prm, b.rng,
        robot_id=b.id, roster=b.cfg.roster, notice_radius_m=b.notice_radius,
        launch_positions_m=b.cfg.launch_positions_m,
    )  # fmt: skip


def _capture(cls: type[Capture]) -> Callable[[Brain, Vec], Capture]:
    return lambda b, centre: cls(b.id, b.knowledge, b.prm, b.rng, b.signal, centre, b.notice_radius)


@dataclass(frozen=True)
class Method:
    """A search method: how its robots cruise, how an alliance captures, and whether the
    modem is on (``solo``: the same brain, nothing sent and nothing heard)."""

    cruise: Callable[[Brain], Any]
    capture: Callable[[Brain, Vec], Capture]
    modem: bool = True


METHODS: dict[str, Method] = {
    "iabc-paper": Method(_paper_walk, _capture(PaperABC)),
    "iabc": Method(_walk, _capture(ImprovedABC)),
    "abc": Method(_walk, _capture(StandardABC)),
    "pso": Method(_walk, _capture(ParticleSwarm)),
    "homing": Method(_walk, _capture(Homing)),
    "bayes": Method(_walk, _capture(BayesCapture)),
    "lawnmower": Method(_lawnmower, _capture(ImprovedABC)),
    "levy": Method(_levy, _capture(ImprovedABC)),
    "solo": Method(_walk, _capture(ImprovedABC), modem=False),
}
# A method name may end in one of these: the pre-screen switched on or off for it.
VARIANTS = {"+prescreen": True, "+noprescreen": False}
# ... and then in this: the same method with its modem off, nothing sent and nothing heard
# (what its own frames buy it; ``solo`` is ``iabc+solo``).
MODEM_OFF = "+solo"


def split_name(name: str) -> tuple[str, bool | None, bool]:
    """(base, pre-screen switch or None, modem off) of a name of the form
    ``base[+prescreen|+noprescreen][+solo]``, whether or not the base is a known method."""
    bare = name.removesuffix(MODEM_OFF)
    for suffix, switch in VARIANTS.items():
        if bare.endswith(suffix):
            return bare.removesuffix(suffix), switch, bare != name
    return bare, None, bare != name


def parse_method(name: str) -> tuple[str, bool | None]:
    """(method, pre-screen switch or None) of a name such as ``abc+prescreen`` or
    ``lawnmower+solo``; ValueError naming the known methods when it is none of them."""
    base, on, off = split_name(name)
    # a method whose modem is already off takes no MODEM_OFF: "solo+solo" is a typo
    if base in METHODS and (not off or METHODS[base].modem):
        return base, on
    known = ", ".join(METHODS)
    raise ValueError(
        f"unknown method {name!r}; one of {known}, each optionally +prescreen or "
        f"+noprescreen, then {MODEM_OFF}"
    )


def modem_on(name: str) -> bool:
    """Does a method of this name (``parse_method``'s) send and hear frames?"""
    return METHODS[parse_method(name)[0]].modem and not name.endswith(MODEM_OFF)


def make_brain(method: str, config: BrainConfig) -> Brain:
    """One robot's brain for a method of METHODS (optionally with a VARIANTS suffix, then
    MODEM_OFF)."""
    base, prescreen = parse_method(method)
    m = METHODS[base]
    if prescreen is not None:
        config = replace(config, params=msgspec.structs.replace(config.params, prescreen=prescreen))
    return Brain(config, m.cruise, m.capture, modem=modem_on(method))


__all__ = [
    "METHODS",
    "MODEM_OFF",
    "VARIANTS",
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
    "modem_on",
    "parse_method",
    "split_name",
]
