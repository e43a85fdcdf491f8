"""What an agent knows before it starts: the parts of the mission a real robot is given.

The scenario file also holds the targets and obstacles; ``from_scenario`` copies only
what a robot may know (its id, the roster and launch positions, the search box, its own
model and sensors, the signal thresholds, the search, control and failsafe settings), so
nothing downstream can reach the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.failsafe import Action
from firmware_py.search import SearchParams, SignalModel
from protocol.scenario import ControlGains, FailsafeTimeouts, RobotModel, Scenario, Sensors


@dataclass(frozen=True)
class AgentConfig:
    robot_id: int
    roster: tuple[int, ...]
    start_position: tuple[float, float, float]
    start_yaw_rad: float
    world_size_m: tuple[float, float, float]
    signal: SignalModel
    model: RobotModel
    sensors: Sensors
    water_density_kg_m3: float
    key: bytes
    seed: int
    method: str = "iabc"
    params: SearchParams = field(default_factory=SearchParams)
    control: ControlGains = field(default_factory=ControlGains)
    failsafe: FailsafeTimeouts = field(default_factory=FailsafeTimeouts)
    gcs_loss_action: Action = Action.HOLD


def from_scenario(sc: Scenario, robot_id: int, key: bytes, **extra: object) -> AgentConfig:
    """The agent's configuration for robot ``robot_id`` (KeyError if it is not in ``sc``)."""
    me = sc.robot(robot_id)
    s = sc.signal
    return AgentConfig(
        robot_id=robot_id,
        roster=tuple(r.id for r in sc.robots),
        start_position=me.position_m,
        start_yaw_rad=math.radians(me.yaw_deg),
        world_size_m=sc.world.size_m,
        signal=SignalModel(s.i_max, s.i_min, s.dis_min_m, s.dis_max_m, s.notice, s.lock),
        model=sc.robot_model,
        sensors=sc.sensors,
        water_density_kg_m3=sc.world.water_density_kg_m3,
        key=key,
        seed=sc.seed,
        params=sc.search,
        control=sc.control,
        failsafe=sc.failsafe,
        **extra,  # type: ignore[arg-type]
    )
