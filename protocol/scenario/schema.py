"""The scenario file's schema (DESIGN.md §6): typed, strict, with stated defaults.

Every table is a frozen msgspec Struct that forbids unknown keys, so a typo is an
error rather than a silently ignored setting. Types and required keys are checked by
msgspec while converting the parsed TOML; the value checks that need more than one
key live in ``checks.py``.

Frame: x and y horizontal, z is depth (positive down, 0 at the surface), origin at a
surface corner of the world box; distances in metres, times in seconds.
"""

from __future__ import annotations

import math
from typing import Literal, get_args

import msgspec

Vec3 = tuple[float, float, float]

MODEM_PROFILES = ("ideal", "micron", "micromodem-rate0", "micromodem-psk6", "nanomodem", "s2c")
Mac = Literal["aloha", "csma", "tdma"]  # how a modem takes the water (see the channel model)
MACS: tuple[str, ...] = get_args(Mac)
SENSOR_NAMES = ("imu", "depth", "intensity", "sonar", "fix")


class _Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    pass


class World(_Table):
    size_m: Vec3
    current_m_s: Vec3 = (0.0, 0.0, 0.0)  # uniform water current
    water_density_kg_m3: float = 1025.0
    temperature_c: float = 15.0  # for the sound speed (Mackenzie 1981)
    salinity_ppt: float = 35.0
    # where the world's corner is (latitude, longitude), for the robots' global position
    # on a map (protocol/geodesy.py); by default Kunming Lake in Beijing: water, not 0, 0
    origin_deg: tuple[float, float] = (39.9990, 116.2640)


class Signal(_Table):
    """Eq. 1 of the paper: S = I_max inside DIS_min, I_max / d up to DIS_max, I_min beyond."""

    i_max: float
    i_min: float
    dis_min_m: float
    dis_max_m: float
    notice: float  # I1: above this a robot perceives a target
    lock: float  # I2: at or above this a robot locks it


class Limits(_Table):
    max_time_s: float


class Robot(_Table):
    id: int
    position_m: Vec3
    yaw_deg: float = 0.0


class Target(_Table):
    position_m: Vec3


class Obstacle(_Table):
    center_m: Vec3
    radius_m: float


class RobotModel(_Table):
    """The ASR: a 250 mm sphere with four vectored water-jets. Defaults are the lab robot's."""

    radius_m: float = 0.125
    mass_kg: float = 8.0
    net_buoyancy_n: float = 0.0  # buoyancy minus weight; positive floats up
    inertia_kg_m2: float = 0.05  # about each axis (near 2/5 m r^2)
    drag_coefficient: float = 0.47  # sphere, subcritical Reynolds number
    added_mass_coefficient: float = 0.5  # potential flow around a sphere
    thrust_max_n: float = 1.0  # per water-jet
    motor_time_constant_s: float = 0.1
    nozzle_yaw_limit_deg: float = 180.0
    nozzle_pitch_limit_deg: float = 90.0
    nozzle_rate_deg_s: float = 180.0
    max_speed_m_s: float = 0.5  # the speed the controller and the study never exceed


class Imu(_Table):
    rate_hz: float = 100.0
    accel_noise_m_s2: float = 0.02
    accel_bias_m_s2: float = 0.0
    gyro_noise_rad_s: float = 0.002
    gyro_bias_rad_s: float = 0.0
    attitude_noise_deg: float = 0.5


class Depth(_Table):
    rate_hz: float = 10.0
    noise_m: float = 0.02
    bias_m: float = 0.0


class Intensity(_Table):
    """The target-signal sensor: a reading is max(0, S * 10^(F/10) + bias + N), F ~ N(0,
    fading_db) (log-normal fading) and N ~ N(0, noise) (additive), S from Eq. 1.

    ``model_i_max`` and ``model_dis_max_m`` are what the robots believe of Eq. 1 (a model
    mismatch); unset, they believe the truth ([signal])."""

    rate_hz: float = 5.0
    noise: float = 0.05  # standard deviation, in signal units
    bias: float = 0.0
    fading_db: float = 0.0  # standard deviation of the reading's level, in dB
    model_i_max: float | None = None
    model_dis_max_m: float | None = None


class Sonar(_Table):
    rate_hz: float = 5.0
    noise_m: float = 0.05
    bias_m: float = 0.0
    max_range_m: float = 10.0


class Fix(_Table):
    """USBL-like acoustic position fix: noisy, slow, and late by the acoustic travel time."""

    rate_hz: float = 0.2
    noise_m: float = 0.5
    bias_m: float = 0.0


class Sensors(_Table):
    imu: Imu = Imu()
    depth: Depth = Depth()
    intensity: Intensity = Intensity()
    sonar: Sonar = Sonar()
    fix: Fix = Fix()


class Acoustic(_Table):
    """A named modem profile; any key set here overrides the profile's figure."""

    profile: str
    loss: float | None = None  # extra uniform frame loss, 0..1
    bitrate_bps: float | None = None
    frame_bytes: int | None = None
    range_m: float | None = None
    preamble_s: float | None = None
    sound_speed_m_s: float | None = None  # else computed from the water (Mackenzie 1981)
    mac: str | None = None  # one of MACS; else the profile's


class SearchParams(_Table):
    """``[search]``: tuning of the strategy (firmware_py.search); defaults are those the
    README's figures were made with."""

    alliance_size: int = 3  # the paper's alliances have three robots
    # cruise: improved random walk (III-A)
    step_min_m: float = 6.0
    step_max_m: float = 14.0
    memory_cell_m: float = 10.0
    # a cell counts as visited once a robot passed within this fraction of the notice
    # radius of its centre: it would have noticed a target there
    sensed_fraction: float = 0.6
    proposals: int = 24  # fresh candidates drawn before falling back to the nearest unvisited cell
    t0: float = 1.0  # temperature schedule T_k = max(t_min, t0 * decay^k), k = accepted steps
    t_decay: float = 0.97
    t_min: float = 0.05
    safety_margin_m: float = 3.0  # CrashCheck counts a hazard this close
    peer_memory_s: float = 60.0  # how long a peer's reported position counts as a hazard
    # A cruising robot leaves the ground within this fraction of the notice radius of a
    # peer's announced goal (STATUS ``goal``) to that peer, which will sense it; 0: off.
    peer_goal_fraction: float = 1.2
    # alliance (III-B)
    bid_window_s: float = 3.0
    award_wait_s: float = 12.0  # a bidder that hears no award by then forgets the auction
    award_repeats: int = 2  # the leader sends AWARD this many extra times, against loss
    # V of the auction: a robot farther than this from a NOTICE would lose by joining
    # (profit V - C < 0) and does not bid. Unset: the world's diagonal, everyone bids.
    bid_reach_m: float | None = None
    # capture (III-C)
    # Eq. 10: the box one step reaches. Its half-width adapts to the reading: a fraction
    # of the distance that S implies (Eq. 1 inverted), within these bounds.
    abc_step_m: float = 6.0
    abc_step_min_m: float = 1.0
    abc_step_fraction: float = 0.5
    abc_candidates: int = 8  # draws the signal-model pre-screen ranks (see ``prescreen``)
    # The pre-screen: a bee draws abc_candidates positions by its method's own rule and goes
    # to the one nearest where Eq. 1, inverted over the alliance's readings, puts the target.
    # Unset: each method's own choice (only iabc and homing use it).
    prescreen: bool | None = None
    # The Limit rule: abandon a source unimproved this many iterations. Unset: the method's
    # own (iabc and iabc-paper 4; abc SN * D, Karaboga's, for SN sources in D = 3 dimensions).
    limit: int | None = None
    pso_inertia: float = 0.7298  # constriction PSO (Clerc and Kennedy): chi
    pso_acceleration: float = 1.4962  # chi * 2.05, for both the personal and the swarm term
    share_max_age_s: float = 90.0
    max_iterations: int = 80  # give the target up (and cruise again) after this many cycles
    # A lock's first look needs this many recent readings taken within 2 * arrive_m of the
    # robot whose geometric mean, less z times its spread (fading_db / sqrt(n)), reaches the
    # lock level: one faded reading must not lock a target metres away. z is spent over the
    # looks (firmware_py/search/lock_test.py). Unset: ceil(fading_db^2), at least 1. Without
    # fading a reading reaching the level locks, as the paper has it; with any fading even a
    # single reading is judged on its bound.
    lock_confirm: int | None = None
    # motion
    arrive_m: float = 0.5
    status_period_s: float = 10.0


class ControlGains(_Table):
    """``[control]``: the controller's loop shapes in physical terms
    (firmware_py.control.controller); it scales them by the robot model."""

    position_bandwidth_rad_s: float = 0.4  # P of the square-root controller
    braking_accel_m_s2: float = 0.1  # its deceleration limit
    velocity_bandwidth_rad_s: float = 1.0  # P of the velocity loop, times the mass
    velocity_integral_rad_s: float = 0.1  # corner of the PI
    integral_limit_n: float = 1.0  # the most the integral may add
    integral_band_m_s: float = 0.05  # integrate only within this velocity error
    force_fraction: float = 0.75  # force cap, of N_JETS * thrust_max
    force_filter_s: float = 0.2  # low-pass on the force: estimate noise, not nozzle slewing
    yaw_bandwidth_rad_s: float = 1.5
    yaw_damping_ratio: float = 1.0
    yaw_torque_fraction: float = 0.3  # torque cap, of N_JETS * thrust_max * jet radius
    heading_hold_radius_m: float = 1.0
    turn_hysteresis_rad: float = math.radians(30.0)  # keep turning one way near 180 off
    rise_speed_m_s: float = 0.25  # return_to_surface


class FailsafeTimeouts(_Table):
    """``[failsafe]``: how long each failsafe rule's cause must last before it trips
    (firmware_py.failsafe), in sim seconds; the stall watchdog's in wall seconds, since
    agent time stops with the loop it watches."""

    gcs_lost_timeout_s: float = 5.0  # the ground station's heartbeat, once it was heard
    ekf_timeout_s: float = 2.0  # the EKF unhealthy
    esc_timeout_s: float = 0.5  # an ESC fault bit, or the ESC heartbeat gone
    esc_heartbeat_timeout_s: float = 3.0  # the ESC heartbeat counts as gone after this
    sensor_timeout_s: float = 1.0  # the IMU silent
    stall_timeout_s: float = 2.0  # the loop took no tick (wall seconds)
    # no tick at all (wall seconds): the sim repeats one every 0.2 s while it waits, so
    # only a sim that is gone (or starved that long) is silent
    sim_lost_timeout_s: float = 10.0


class _Fault(_Table, tag_field="kind"):
    at_s: float


class KillAgent(_Fault, tag="kill_agent"):
    robot: int


class RestartAgent(_Fault, tag="restart_agent"):
    robot: int


class AcousticLoss(_Fault, tag="acoustic_loss"):
    duration_s: float
    rate: float
    robot: int | None = None  # None: every link


class AcousticPartition(_Fault, tag="acoustic_partition"):
    duration_s: float
    groups: list[list[int]]


class AcousticBurst(_Fault, tag="acoustic_burst"):
    """Gilbert-Elliott burst loss: per link, good -> bad with p_gb, bad -> good with p_bg."""

    duration_s: float
    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0
    robot: int | None = None


class AcousticDelay(_Fault, tag="acoustic_delay"):
    duration_s: float
    delay_s: float
    jitter_s: float = 0.0
    robot: int | None = None


class AcousticReorder(_Fault, tag="acoustic_reorder"):
    """With probability ``rate`` a frame is held back up to ``delay_s``: later ones overtake."""

    duration_s: float
    rate: float
    delay_s: float
    robot: int | None = None


class AcousticDuplicate(_Fault, tag="acoustic_duplicate"):
    duration_s: float
    rate: float
    robot: int | None = None


class AcousticCorrupt(_Fault, tag="acoustic_corrupt"):
    """With probability ``rate``, ``bits`` random bits of a frame are flipped."""

    duration_s: float
    rate: float
    bits: int = 1
    robot: int | None = None


class CanLoss(_Fault, tag="can_loss"):
    duration_s: float
    rate: float
    robot: int


class SensorDropout(_Fault, tag="sensor_dropout"):
    duration_s: float
    robot: int
    sensor: str


class GcsLoss(_Fault, tag="gcs_loss"):
    """The ground station falls silent (its process is stopped) for ``duration_s``."""

    duration_s: float


class MeshCorrupt(_Fault, tag="mesh_corrupt"):
    """Garbled messages on the robot's mesh topics (sensors, modem), ``rate_hz`` of them."""

    duration_s: float
    robot: int
    rate_hz: float = 20.0


class MeshForge(_Fault, tag="mesh_forge"):
    """Well-formed modem frames not signed with the mission key, handed to the robot."""

    duration_s: float
    robot: int
    rate_hz: float = 5.0


Fault = (
    KillAgent
    | RestartAgent
    | AcousticLoss
    | AcousticPartition
    | AcousticBurst
    | AcousticDelay
    | AcousticReorder
    | AcousticDuplicate
    | AcousticCorrupt
    | CanLoss
    | SensorDropout
    | GcsLoss
    | MeshCorrupt
    | MeshForge
)
ACOUSTIC_FAULTS = (
    AcousticLoss,
    AcousticPartition,
    AcousticBurst,
    AcousticDelay,
    AcousticReorder,
    AcousticDuplicate,
    AcousticCorrupt,
)
# Faults the launcher carries out itself: on processes, or as a stranger on the mesh.
LAUNCHER_FAULTS = (KillAgent, RestartAgent, GcsLoss, MeshCorrupt, MeshForge)
FAULT_KINDS = tuple(t.__struct_config__.tag for t in Fault.__args__)


class Scenario(_Table):
    name: str
    seed: int
    world: World
    signal: Signal
    limits: Limits
    robots: list[Robot]
    targets: list[Target]
    obstacles: list[Obstacle] = []
    robot_model: RobotModel = RobotModel()
    sensors: Sensors = Sensors()
    acoustic: Acoustic | None = None
    faults: list[Fault] = []
    search: SearchParams = SearchParams()
    control: ControlGains = ControlGains()
    failsafe: FailsafeTimeouts = FailsafeTimeouts()

    def robot(self, robot_id: int) -> Robot:
        """The robot with this id (KeyError if none)."""
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise KeyError(robot_id)
