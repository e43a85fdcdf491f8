"""What an agent knows before it starts: the parts of the mission a real robot is given.

The scenario file also holds the targets and obstacles; ``from_scenario`` copies only
what a robot may know (its id, the roster and launch positions, the search box, its own
model and sensors and modem, the signal thresholds, the search, control and failsafe
settings), so
nothing downstream can reach the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.failsafe import Action
from firmware_py.search import SearchParams, SignalModel
from protocol.modems import ModemPlan, modem_for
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
    origin_deg: tuple[float, float]  # the world's corner on the Earth (protocol/geodesy.py)
    key: bytes
    seed: int
    method: str = "iabc"
    params: SearchParams = field(default_factory=SearchParams)
    control: ControlGains = field(default_factory=ControlGains)
    failsafe: FailsafeTimeouts = field(default_factory=FailsafeTimeouts)
    gcs_loss_action: Action = Action.HOLD
    # the sim gone: SURFACE ends the agent (its world is gone), HOLD waits for the ticks
    sim_loss_action: Action = Action.SURFACE
    launch_positions_m: tuple[tuple[float, float, float], ...] = ()  # in roster order
    modem: ModemPlan | None = None  # None: the ideal modem


def from_scenario(sc: Scenario, robot_id: int, key: bytes, **extra: object) -> AgentConfig:
    """The agent's configuration for robot ``robot_id`` (KeyError if it is not in ``sc``)."""
    me = sc.robot(robot_id)
    return AgentConfig(
        robot_id=robot_id,
        roster=tuple(r.id for r in sc.robots),
        launch_positions_m=tuple(r.position_m for r in sc.robots),
        start_position=me.position_m,
        start_yaw_rad=math.radians(me.yaw_deg),
        world_size_m=sc.world.size_m,
        signal=robot_signal(sc),
        model=sc.robot_model,
        sensors=sc.sensors,
        water_density_kg_m3=sc.world.water_density_kg_m3,
        origin_deg=sc.world.origin_deg,
        key=key,
        seed=sc.seed,
        params=sc.search,
        control=sc.control,
        failsafe=sc.failsafe,
        modem=modem_plan(sc),
        **extra,  # type: ignore[arg-type]
    )


def modem_plan(sc: Scenario) -> ModemPlan:
    """The robot's own modem (the scenario's profile and datasheet overrides) as the whole
    roster shares it in this world: what the brain paces its traffic by."""
    return ModemPlan.of(modem_for(sc.acoustic), len(sc.robots), sc.world.size_m)


def robot_signal(sc: Scenario) -> SignalModel:
    """What the robots know of their sensor: Eq. 1 as they believe it (the scenario's model
    mismatch, if any), the thresholds, and the noise on the datasheet."""
    s, i = sc.signal, sc.sensors.intensity
    return SignalModel(
        i_max=s.i_max if i.model_i_max is None else i.model_i_max,
        i_min=s.i_min,
        dis_min_m=s.dis_min_m,
        dis_max_m=s.dis_max_m if i.model_dis_max_m is None else i.model_dis_max_m,
        notice=s.notice,
        lock=s.lock,
        noise=i.noise,
        fading_db=i.fading_db,
    )
