"""The faults the mission launcher carries out itself (``LAUNCHER_FAULTS``), on sim time.

``kill_agent`` and ``restart_agent`` act on an agent's process; ``gcs_loss`` stops the
ground station's process (SIGSTOP) and lets it go on after ``duration_s``; ``mesh_corrupt``
and ``mesh_forge`` make the launcher a stranger on the mesh that hands one robot messages
it must reject and count. Pure: the schedule says what is due and the injector what to
publish; the launcher does the I/O.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from protocol import messages as m
from protocol import topics as T
from protocol.acoustic import Stage, Status, StatusFlag, encode
from protocol.scenario import (
    Fault,
    GcsLoss,
    KillAgent,
    MeshCorrupt,
    MeshForge,
    RestartAgent,
)

Kind = Literal["kill", "restart", "gcs_stop", "gcs_resume", "inject"]

# What a robot takes off the mesh, and well-formed messages of each for garbling: its
# readings (every sensor in turn) and its modem's frames.
_CLOCK = m.Clock(0, 0.0, 0.02, "realtime", 1.0)
_SAMPLES: tuple[tuple[T.Topic, m.Readings | m.AcousticRx], ...] = (
    (
        T.SENSORS,
        m.Readings(
            _CLOCK,
            imu=m.Imu(0.0, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
            depth=m.Depth(0.0, 10.0),
        ),
    ),
    (
        T.SENSORS,
        m.Readings(
            _CLOCK,
            sonar=m.Sonar(0.0, (10.0,) * 6, 10.0),
            fixes=(m.Fix(0.0, 0.0, (50.0, 50.0, 10.0), 1.0),),
        ),
    ),
    (T.ACOUSTIC_RX, m.AcousticRx(0.0, 1, bytes(15), 10.0)),
)


@dataclass(frozen=True)
class Action:
    at_s: float
    kind: Kind
    fault: Fault


def schedule(faults: list[Fault]) -> list[Action]:
    """Every launcher action the scenario's faults ask for, in sim-time order."""
    out: list[Action] = []
    for f in faults:
        if isinstance(f, KillAgent):
            out.append(Action(f.at_s, "kill", f))
        elif isinstance(f, RestartAgent):
            out.append(Action(f.at_s, "restart", f))
        elif isinstance(f, GcsLoss):
            out.append(Action(f.at_s, "gcs_stop", f))
            out.append(Action(f.at_s + f.duration_s, "gcs_resume", f))
        elif isinstance(f, MeshCorrupt | MeshForge):
            out.append(Action(f.at_s, "inject", f))
    return sorted(out, key=lambda a: a.at_s)


@dataclass
class Injector:
    """Messages due by sim time t for one mesh_corrupt or mesh_forge window.

    Corrupt messages are well-formed ones cut short: MessagePack arrays declare their
    length, so every one of them fails to decode. Forged ones are valid mesh messages that
    carry a STATUS frame authenticated with a key that is not the mission's.
    """

    fault: MeshCorrupt | MeshForge
    seed: int
    sent: int = 0
    _rng: np.random.Generator = field(init=False)
    _key: bytes = field(init=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng([self.seed, 7331, self.fault.robot])
        self._key = os.urandom(32)

    @property
    def until_s(self) -> float:
        return self.fault.at_s + self.fault.duration_s

    def _total_by(self, t: float) -> int:
        """How many messages the window holds up to ``t`` (one at its start)."""
        f = self.fault
        return 0 if t < f.at_s else math.floor((min(t, self.until_s) - f.at_s) * f.rate_hz) + 1

    def due(self, t: float) -> list[tuple[str, bytes]]:
        """(key expression, payload) of every message due by ``t``, in order."""
        out = []
        while self.sent < self._total_by(t):
            out.append(self._one(self.fault.at_s + self.sent / self.fault.rate_hz))
            self.sent += 1
        return out

    @property
    def done(self) -> bool:
        return self.sent >= self._total_by(self.until_s)

    def _one(self, t: float) -> tuple[str, bytes]:
        robot = self.fault.robot
        if isinstance(self.fault, MeshForge):
            src = int(self._rng.integers(1, 255))
            frame = Status(src, self.sent % 256, (50.0, 50.0, 10.0), Stage.CRUISE, StatusFlag.ARMED)
            # sent as old news, so it never moves the robot's view of what has been delivered
            rx = m.AcousticRx(max(0.0, t - 1.0), src, encode(frame, self._key), 20.0)
            return T.ACOUSTIC_RX.key(robot), T.ACOUSTIC_RX.encode(rx)
        topic, sample = _SAMPLES[self.sent % len(_SAMPLES)]
        whole = topic.encode(sample)
        cut = int(self._rng.integers(1, len(whole)))
        return topic.key(robot), whole[:cut]
