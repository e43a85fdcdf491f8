"""The acoustic message types and the field table each is sent as.

Every message starts with ``src`` (the sender's robot id) and ``seq`` (its 8-bit frame
counter, which wraps: the sender sends ``(seq + 1) & 0xFF`` next). Positions are
``(x, y, z)`` in metres, z being depth, positive down.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import msgspec

from protocol.acoustic.fields import Enumerated, Field, Flags, Group, Repeated, Scaled, UInt


class Stage(enum.IntEnum):
    """Where a robot is in its mission."""

    IDLE = 0
    CRUISE = 1
    ALLIANCE = 2
    CAPTURE = 3
    RETURN = 4
    FAILSAFE = 5


class StatusFlag(enum.IntFlag):
    """Health bits carried by STATUS."""

    ARMED = 1
    EKF_OK = 2
    FAILSAFE = 4
    LOW_LINK = 8
    SPARE = 16  # reserved so the bit has a name; senders leave it clear


class TargetRef(msgspec.Struct, frozen=True):
    """A target, named by the robot that first noticed it and that robot's own counter."""

    owner: int
    number: int


class Status(msgspec.Struct, frozen=True):
    """A robot's periodic heartbeat: where it is, its mission stage and health flags.

    ``locks`` is how many targets the sender knows to be locked (0..15): a robot that
    locked one announces it until every peer's STATUS shows it knows. ``goal`` is where
    the sender is heading: while it cruises, peers leave the ground around it to the
    sender. Left out, it is ``position``: a robot going nowhere is where it heads."""

    src: int
    seq: int
    position: tuple[float, float, float]
    stage: Stage
    flags: StatusFlag
    locks: int = 0
    goal: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.goal is None:
            msgspec.structs.force_setattr(self, "goal", self.position)


class Notice(msgspec.Struct, frozen=True):
    """``position`` is the noticer's own estimated position when it perceived the target."""

    src: int
    seq: int
    target: TargetRef
    position: tuple[float, float, float]
    intensity: float


class Bid(msgspec.Struct, frozen=True):
    """``cost`` is the bidder's estimated distance to the target, in metres."""

    src: int
    seq: int
    target: TargetRef
    cost: float


class Award(msgspec.Struct, frozen=True):
    """``position`` is the target estimate; ``members`` the 0..8 robot ids awarded it."""

    src: int
    seq: int
    target: TargetRef
    position: tuple[float, float, float]
    members: tuple[int, ...]


class Share(msgspec.Struct, frozen=True):
    """One ABC bee's food source: its position, fitness and Limit counter ``trials``.

    ``source`` names the robot whose food source this is when the sender improved or tried
    another's (a textbook ABC onlooker); 0: the sender's own."""

    src: int
    seq: int
    target: TargetRef
    iteration: int
    position: tuple[float, float, float]
    fitness: float
    trials: int
    source: int = 0


class Locked(msgspec.Struct, frozen=True):
    """``position`` is the locked target's position."""

    src: int
    seq: int
    target: TargetRef
    position: tuple[float, float, float]
    intensity: float


class StatusShare(msgspec.Struct, frozen=True):
    """A STATUS and a SHARE of the same sender in one frame: on a slow modem one frame a
    slot goes, and the two facts a capturing robot sends most often then share one turn,
    one preamble and one header. ``share_position`` is the SHARE's ``position``;
    ``status()`` and ``share()`` give the two messages it carries, with its ``seq``. It
    carries no ``goal``: the SHARE's position says where the sender's search is."""

    src: int
    seq: int
    position: tuple[float, float, float]
    stage: Stage
    flags: StatusFlag
    locks: int
    target: TargetRef
    iteration: int
    share_position: tuple[float, float, float]
    fitness: float
    trials: int
    source: int = 0

    def status(self) -> Status:
        """The STATUS it carries; its goal is its position (a capturing robot's next
        points lie within the target's sphere, which its alliance claims anyway)."""
        return Status(self.src, self.seq, self.position, self.stage, self.flags, self.locks)

    def share(self) -> Share:
        return Share(
            self.src, self.seq, self.target, self.iteration, self.share_position,
            self.fitness, self.trials, self.source,
        )  # fmt: skip


Message = Status | Notice | Bid | Award | Share | Locked | StatusShare


# The field specs, declared once; senders clamp (or wrap) values with them.
def robot_id(name: str) -> UInt:
    """A robot id: 8 bits, 1..254 (0 is reserved, 255 unused)."""
    return UInt(name, 8, 1, 254)


def _position(name: str) -> Group:
    return Group(
        name,
        (
            Scaled("x", -50.0, 1000.0, 0.1),
            Scaled("y", -50.0, 1000.0, 0.1),
            Scaled("z", -10.0, 500.0, 0.1),
        ),
    )


POSITION = _position("position")
TARGET_NUMBER = UInt("number", 4)  # the owner's own counter of the targets it noticed
TARGET = Group("target", (robot_id("owner"), TARGET_NUMBER), make=TargetRef)
INTENSITY = Scaled("intensity", 0.0, 655.35, 0.01)
COST = Scaled("cost", 0.0, 3276.7, 0.1)
FITNESS = Scaled("fitness", -10.0, 645.35, 0.01)
ITERATION = UInt("iteration", 8)
TRIALS = UInt("trials", 4)
SOURCE = UInt("source", 8, 0, 254)  # a robot id, or 0
SEQ = UInt("seq", 8)
LOCKS = UInt("locks", 4)

HEADER_FIELDS: tuple[Field, ...] = (robot_id("src"), SEQ)


@dataclass(frozen=True)
class Schema:
    """A message type: its 4-bit type number, its class and its payload field table."""

    type_id: int
    cls: type[Message]
    fields: tuple[Field, ...]


_STATUS = (POSITION, Enumerated("stage", Stage, 3), Flags("flags", StatusFlag, 5), LOCKS)
_SHARE = (TARGET, ITERATION, POSITION, FITNESS, TRIALS, SOURCE)

SCHEMAS: tuple[Schema, ...] = (
    Schema(1, Status, (*_STATUS, _position("goal"))),
    Schema(2, Notice, (TARGET, POSITION, INTENSITY)),
    Schema(3, Bid, (TARGET, COST)),
    Schema(4, Award, (TARGET, POSITION, Repeated("members", robot_id("id"), 8))),
    Schema(5, Share, _SHARE),
    Schema(6, Locked, (TARGET, POSITION, INTENSITY)),
    Schema(7, StatusShare, (*_STATUS, *_SHARE[:2], _position("share_position"), *_SHARE[3:])),
)
