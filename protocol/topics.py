"""The Zenoh key space: every key expression, its message type and its meaning.

In the manner of PX4's uORB topics, each topic is a named, documented contract. Keys
live under one prefix; per-robot keys carry the robot id. ``Topic.encode`` and
``Topic.decode`` are the only way messages go on and off the mesh, and ``decode``
raises MessageError (never anything else) for bytes that are not a valid message.
``Topic.subscribe`` is the one way to read a topic: it counts what does not decode, or
what the reader refuses.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Generic, TypeVar

import msgspec

from protocol import messages as m
from protocol.errors import InputError

if TYPE_CHECKING:  # only the caller's session is used here: the wire format needs no Zenoh
    import zenoh

PREFIX = "asr"
log = logging.getLogger("asr.mesh")

M = TypeVar("M", bound=msgspec.Struct)


class MessageError(ValueError):
    """Bytes off the mesh that do not decode as the topic's message type."""

    def __init__(self, topic: str, problem: str) -> None:
        self.topic = topic
        self.problem = problem
        super().__init__(f"{topic}: {problem}")


@dataclass(frozen=True)
class Topic(Generic[M]):
    name: str
    template: str  # key expression below PREFIX; ``{id}`` is a robot id
    type: type[M]
    publisher: str
    subscribers: str
    doc: str
    _decoder: msgspec.msgpack.Decoder = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_decoder", msgspec.msgpack.Decoder(self.type))

    @property
    def per_robot(self) -> bool:
        return "{id}" in self.template

    def key(self, robot_id: int | None = None) -> str:
        """The concrete key expression (for a robot, on per-robot topics)."""
        if self.per_robot:
            if robot_id is None:
                raise ValueError(f"topic {self.name} needs a robot id")
            return f"{PREFIX}/{self.template.format(id=int(robot_id))}"
        return f"{PREFIX}/{self.template}"

    def wildcard(self) -> str:
        """The key expression matching this topic for every robot."""
        return f"{PREFIX}/{self.template.replace('{id}', '*')}"

    def encode(self, msg: M) -> bytes:
        if not isinstance(msg, self.type):
            raise TypeError(f"topic {self.name} carries {self.type.__name__}, not {type(msg)}")
        return _ENCODER.encode(msg)

    def decode(self, data: bytes | bytearray | memoryview) -> M:
        try:
            return self._decoder.decode(data)
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            raise MessageError(self.name, str(exc)) from None

    def subscribe(
        self,
        session: zenoh.Session,
        sink: Callable[[M], object],
        *,
        robot_id: int | None = None,
        rejected: Counter[str] | None = None,
        check: Callable[[M], object] | None = None,
    ) -> zenoh.Subscriber:
        """Hand every message on this topic to ``sink``, on Zenoh's network thread: a sink
        must be quick and never wait on the mesh.

        ``robot_id`` picks one robot's key; without it, every robot's (``wildcard()``).
        Bytes that do not decode, messages ``check`` raises InputError on, and messages the
        sink refuses by raising MessageError, are dropped and counted in
        ``rejected[self.name]`` (if given), the first with a warning: raised on Zenoh's
        thread they would only be logged there. Returns the subscriber, to undeclare.
        """
        key = self.wildcard() if robot_id is None else self.key(robot_id)

        def take(sample: zenoh.Sample) -> None:
            try:
                msg = self.decode(sample.payload.to_bytes())
                if check is not None:
                    check(msg)
                sink(msg)
            except (MessageError, InputError) as exc:
                if rejected is not None:
                    rejected[self.name] += 1
                    if rejected[self.name] == 1:
                        log.warning("refused on %s: %s (the rest are counted)", key, exc)

        # On the thread that reads the link, not Zenoh's default of a Python thread per
        # subscriber: so messages reach the sinks in the order they were sent, across
        # topics (a tick's sensor readings before the tick), without a thread hop each.
        from zenoh.handlers import Callback  # here: decoding alone needs no Zenoh

        return session.declare_subscriber(key, Callback(take, indirect=False))


_ENCODER = msgspec.msgpack.Encoder()


def robot_id_from_key(key: str) -> int:
    """The robot id in a concrete per-robot key such as ``asr/sim/3/truth``."""
    for part in key.split("/"):
        if part.isdigit():
            return int(part)
    raise ValueError(f"no robot id in key {key!r}")


SENSORS = Topic(
    "sensors",
    "sim/{id}/sensors",
    m.Readings,
    "sim",
    "agent",
    "the tick and the robot's readings due at it, one message a tick",
)
TRUTH = Topic(
    "truth",
    "sim/{id}/truth",
    m.Truth,
    "sim",
    "acoustic, recorder, evaluation (never an agent)",
    "the robot's true state",
)
CLOCK = Topic(
    "clock",
    "clock",
    m.Clock,
    "sim",
    "acoustic, launcher, tools (an agent takes it in its sensors)",
    "sim time, one per tick",
)
CLOCK_ACK = Topic(
    "clock_ack", "clock/ack/{id}", m.ClockAck, "agent", "sim", "lockstep: tick finished"
)
ACOUSTIC_TX = Topic(
    "acoustic_tx", "acoustic/tx/{id}", m.AcousticTx, "agent", "acoustic", "frame to send"
)
ACOUSTIC_RX = Topic(
    "acoustic_rx", "acoustic/rx/{id}", m.AcousticRx, "acoustic", "agent", "frame received"
)
ACOUSTIC_STATS = Topic(
    "acoustic_stats",
    "acoustic/stats",
    m.AcousticStats,
    "acoustic",
    "launcher, gcs, report",
    "outcome counts per link",
)
# A robot's CAN bus, one key per direction, so that the mesh's access control can let the
# flight controller (the agent) say only its side and the ESCs (the sim) only theirs.
CAN_FC = Topic(
    "can_fc", "can/{id}/fc", m.CanFrames, "agent (flight controller side)",
    "the ESCs (sim), bus tools", "CAN frames the flight controller sends: set-points, heartbeat",
)  # fmt: skip
CAN_ESC = Topic(
    "can_esc", "can/{id}/esc", m.CanFrames, "sim (ESC side)", "the agent, bus tools",
    "CAN frames the ESCs send: status, heartbeat",
)  # fmt: skip
AGENT_STATUS = Topic(
    "agent_status",
    "agent/{id}/status",
    m.AgentStatus,
    "agent",
    "launcher, report",
    "loop figures and counters, 1 Hz",
)
SIM_STATS = Topic(
    "sim_stats",
    "sim/stats",
    m.SimStats,
    "sim",
    "launcher, report",
    "CAN, ESC and lockstep counters, 1 Hz",
)
FAULTS = Topic(
    "faults", "faults", m.FaultCommand, "launcher, user", "sim, acoustic", "inject a fault now"
)

TOPICS: tuple[Topic, ...] = (
    SENSORS,
    TRUTH,
    CLOCK,
    CLOCK_ACK,
    ACOUSTIC_TX,
    ACOUSTIC_RX,
    ACOUSTIC_STATS,
    CAN_FC,
    CAN_ESC,
    AGENT_STATUS,
    SIM_STATS,
    FAULTS,
)
# What an agent may subscribe to: its sensors (which carry the clock), its modem, its
# thruster bus. Never truth.
AGENT_READABLE = frozenset({SENSORS, ACOUSTIC_RX, CAN_ESC})
