"""Value checks that types alone cannot express: ranges, geometry, cross references.

Each check raises ScenarioError naming the key (a path such as ``robots[2].position_m``,
0-based like msgspec's) and the problem. The first problem found is reported.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable

from protocol.acoustic import SIZES
from protocol.scenario.errors import ScenarioError
from protocol.scenario.schema import (
    MACS,
    MODEM_PROFILES,
    SENSOR_NAMES,
    AcousticPartition,
    ControlGains,
    FailsafeTimeouts,
    Fault,
    Scenario,
    SearchParams,
    SensorDropout,
    Vec3,
)

ROBOT_ID_RANGE = (1, 254)  # MAVLink sysid 255 is the ground station; 0 is broadcast
# Acoustic frames carry positions up to these (protocol/README.md, "Acoustic frames").
MAX_WORLD_M = (1000.0, 1000.0, 500.0)
LARGEST_FRAME = max(SIZES.values())


def _positive(key: str, value: float) -> None:
    if not value > 0 or math.isinf(value):
        raise ScenarioError(key, f"must be a positive finite number, got {value}", limit="> 0")


def _non_negative(key: str, value: float) -> None:
    if not value >= 0 or math.isinf(value):
        raise ScenarioError(key, f"must be zero or more and finite, got {value}", limit=">= 0")


def _fraction(key: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ScenarioError(key, f"must be between 0 and 1, got {value}", limit="0..1")


def _finite(key: str, values: Iterable[float]) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ScenarioError(key, f"must be finite, got {v}")


def _inside(key: str, p: Vec3, size: Vec3) -> None:
    _finite(key, p)
    for axis, v, s in zip("xyz", p, size, strict=True):
        if not 0.0 <= v <= s:
            raise ScenarioError(key, f"{axis} = {v} is outside the world (0 to {s})")


def check(sc: Scenario) -> None:
    """Raise ScenarioError for the first impossible value in ``sc``."""
    _check_world(sc)
    _check_signal(sc)
    _positive("limits.max_time_s", sc.limits.max_time_s)
    _check_models(sc)
    _check_placements(sc)
    _check_faults(sc)
    check_settings(sc.search, sc.control, sc.failsafe)


def _check_world(sc: Scenario) -> None:
    lat, lon = sc.world.origin_deg
    _finite("world.origin_deg", (lat, lon))
    if not (-85.0 <= lat <= 85.0 and -180.0 <= lon <= 180.0):
        raise ScenarioError(
            "world.origin_deg", f"({lat}, {lon}) is not a latitude within 85 deg and a longitude"
        )
    for i, (s, most) in enumerate(zip(sc.world.size_m, MAX_WORLD_M, strict=True)):
        _positive(f"world.size_m[{i}]", s)
        if s > most:
            raise ScenarioError(
                f"world.size_m[{i}]", f"{s} m is more than acoustic frames can carry ({most} m)"
            )
    _finite("world.current_m_s", sc.world.current_m_s)
    _positive("world.water_density_kg_m3", sc.world.water_density_kg_m3)
    if not -2.0 <= sc.world.temperature_c <= 40.0:
        raise ScenarioError("world.temperature_c", "must be between -2 and 40 degC")
    if not 0.0 <= sc.world.salinity_ppt <= 45.0:
        raise ScenarioError("world.salinity_ppt", "must be between 0 and 45 ppt")


def _check_signal(sc: Scenario) -> None:
    s = sc.signal
    _non_negative("signal.i_min", s.i_min)
    _positive("signal.i_max", s.i_max)
    if s.i_max <= s.i_min:
        raise ScenarioError("signal.i_max", f"must be greater than signal.i_min ({s.i_min})")
    _positive("signal.dis_min_m", s.dis_min_m)
    if s.dis_max_m <= s.dis_min_m:
        raise ScenarioError(
            "signal.dis_max_m", f"must be greater than signal.dis_min_m ({s.dis_min_m})"
        )
    if math.isinf(s.dis_max_m):
        raise ScenarioError("signal.dis_max_m", "must be finite")
    if not s.i_min < s.notice < s.i_max:
        raise ScenarioError(
            "signal.notice",
            f"must lie between signal.i_min ({s.i_min}) and signal.i_max ({s.i_max}), "
            f"got {s.notice}",
        )
    if s.lock <= s.notice:
        raise ScenarioError("signal.lock", f"must be greater than signal.notice ({s.notice})")
    if s.lock > s.i_max:
        raise ScenarioError("signal.lock", f"can never be reached: above signal.i_max ({s.i_max})")


def _check_models(sc: Scenario) -> None:
    m = sc.robot_model
    for name in (
        "radius_m",
        "mass_kg",
        "inertia_kg_m2",
        "drag_coefficient",
        "thrust_max_n",
        "motor_time_constant_s",
        "nozzle_rate_deg_s",
        "max_speed_m_s",
    ):
        _positive(f"robot_model.{name}", getattr(m, name))
    _non_negative("robot_model.added_mass_coefficient", m.added_mass_coefficient)
    _finite("robot_model.net_buoyancy_n", (m.net_buoyancy_n,))
    if not 0 <= m.nozzle_yaw_limit_deg <= 180:
        raise ScenarioError("robot_model.nozzle_yaw_limit_deg", "must be between 0 and 180")
    if not 0 <= m.nozzle_pitch_limit_deg <= 90:
        raise ScenarioError("robot_model.nozzle_pitch_limit_deg", "must be between 0 and 90")
    for sensor in SENSOR_NAMES:
        table = getattr(sc.sensors, sensor)
        for field in table.__struct_fields__:
            key = f"sensors.{sensor}.{field}"
            value = getattr(table, field)
            if field.startswith("model_"):
                if value is not None:
                    _positive(key, value)
            elif field == "rate_hz" or field == "max_range_m":
                _positive(key, value)
            elif "bias" in field:
                _finite(key, (value,))
            else:
                _non_negative(key, value)
    i, dis_min = sc.sensors.intensity, sc.signal.dis_min_m
    if i.model_dis_max_m is not None and i.model_dis_max_m <= dis_min:
        key = "sensors.intensity.model_dis_max_m"
        raise ScenarioError(key, f"must be greater than signal.dis_min_m ({dis_min})")
    if sc.acoustic is not None:
        a = sc.acoustic
        if a.profile not in MODEM_PROFILES:
            raise ScenarioError(
                "acoustic.profile",
                f"unknown modem profile '{a.profile}'; one of {', '.join(MODEM_PROFILES)}",
            )
        if a.mac is not None and a.mac not in MACS:
            raise ScenarioError("acoustic.mac", f"unknown MAC '{a.mac}'; one of {', '.join(MACS)}")
        if a.loss is not None:
            _fraction("acoustic.loss", a.loss)
        for name in ("bitrate_bps", "range_m", "sound_speed_m_s"):
            if getattr(a, name) is not None:
                _positive(f"acoustic.{name}", getattr(a, name))
        if a.preamble_s is not None:
            _non_negative("acoustic.preamble_s", a.preamble_s)
        if a.frame_bytes is not None and not LARGEST_FRAME <= a.frame_bytes <= 4096:
            raise ScenarioError(
                "acoustic.frame_bytes",
                f"must be {LARGEST_FRAME} (the largest frame) to 4096, got {a.frame_bytes}",
            )


def _check_placements(sc: Scenario) -> None:
    size = sc.world.size_m
    r = sc.robot_model.radius_m
    if not sc.robots:
        raise ScenarioError("robots", "at least one robot is required")
    if not sc.targets:
        raise ScenarioError("targets", "at least one target is required")
    seen: dict[int, int] = {}
    for i, rb in enumerate(sc.robots):
        lo, hi = ROBOT_ID_RANGE
        if not lo <= rb.id <= hi:
            raise ScenarioError(f"robots[{i}].id", f"must be between {lo} and {hi}, got {rb.id}")
        if rb.id in seen:
            raise ScenarioError(
                f"robots[{i}].id", f"duplicate robot id {rb.id} (also robots[{seen[rb.id]}])"
            )
        seen[rb.id] = i
        _inside(f"robots[{i}].position_m", rb.position_m, size)
        _finite(f"robots[{i}].yaw_deg", (rb.yaw_deg,))
        for j in range(i):
            d = math.dist(rb.position_m, sc.robots[j].position_m)
            if d < 2 * r:
                raise ScenarioError(
                    f"robots[{i}].position_m",
                    f"overlaps robots[{j}] ({d:.3f} m apart, robots are {2 * r} m across)",
                )
    for i, t in enumerate(sc.targets):
        _inside(f"targets[{i}].position_m", t.position_m, size)
    for i, ob in enumerate(sc.obstacles):
        _positive(f"obstacles[{i}].radius_m", ob.radius_m)
        _inside(f"obstacles[{i}].center_m", ob.center_m, size)
        for j, rb in enumerate(sc.robots):
            if math.dist(ob.center_m, rb.position_m) < ob.radius_m + r:
                raise ScenarioError(
                    f"obstacles[{i}]", f"contains robots[{j}] (id {rb.id}) at {rb.position_m}"
                )
        for j, t in enumerate(sc.targets):
            if math.dist(ob.center_m, t.position_m) < ob.radius_m:
                raise ScenarioError(f"obstacles[{i}]", f"contains targets[{j}] at {t.position_m}")


def _check_faults(sc: Scenario) -> None:
    ids = {rb.id for rb in sc.robots}
    for i, f in enumerate(sc.faults):
        key = f"faults[{i}]"
        check_fault(f, ids, key)
        if f.at_s >= sc.limits.max_time_s:
            raise ScenarioError(
                f"{key}.at_s",
                f"{f.at_s} s is not before limits.max_time_s ({sc.limits.max_time_s})",
            )


def check_fault(f: Fault, robot_ids: Collection[int], key: str = "fault") -> None:
    """Raise ScenarioError for the first impossible value of one fault. The same rules for
    a scenario's ``[[faults]]`` and for a fault sent at run time on ``asr/faults``, where
    one unchecked (a NaN delay, an unknown sensor) crashed the sim or silenced the modems."""
    _non_negative(f"{key}.at_s", f.at_s)
    if hasattr(f, "duration_s"):
        _positive(f"{key}.duration_s", f.duration_s)
    for name in ("rate", "p_gb", "p_bg", "loss_good", "loss_bad"):
        if hasattr(f, name):
            _fraction(f"{key}.{name}", getattr(f, name))
    if hasattr(f, "rate_hz"):
        _positive(f"{key}.rate_hz", f.rate_hz)
    for name in ("delay_s", "jitter_s"):
        if hasattr(f, name):
            _non_negative(f"{key}.{name}", getattr(f, name))
    if getattr(f, "bits", 1) < 1:
        raise ScenarioError(f"{key}.bits", "must be at least 1")
    robot = getattr(f, "robot", None)
    if robot is not None and robot not in robot_ids:
        raise ScenarioError(f"{key}.robot", f"no robot has id {robot}")
    if isinstance(f, SensorDropout) and f.sensor not in SENSOR_NAMES:
        raise ScenarioError(
            f"{key}.sensor", f"unknown sensor '{f.sensor}'; one of {', '.join(SENSOR_NAMES)}"
        )
    if isinstance(f, AcousticPartition):
        _check_groups(f"{key}.groups", f.groups, set(robot_ids))


def _check_groups(key: str, groups: list[list[int]], ids: set[int]) -> None:
    if len(groups) < 2:
        raise ScenarioError(key, "a partition needs at least two groups")
    placed: set[int] = set()
    for g, members in enumerate(groups):
        if not members:
            raise ScenarioError(f"{key}[{g}]", "a group needs at least one robot")
        for rid in members:
            if rid not in ids:
                raise ScenarioError(f"{key}[{g}]", f"no robot has id {rid}")
            if rid in placed:
                raise ScenarioError(f"{key}[{g}]", f"robot {rid} is in more than one group")
            placed.add(rid)


# [search] keys that count something: at least this many
_SEARCH_COUNTS = {
    "alliance_size": 1,
    "proposals": 1,
    "award_repeats": 0,
    "abc_candidates": 1,
    "limit": 1,
    "max_iterations": 1,
    "lock_confirm": 1,
}
_SEARCH_FRACTIONS = ("sensed_fraction", "abc_step_fraction", "t_decay")
_SEARCH_NON_NEGATIVE = ("peer_goal_fraction",)  # 0 switches it off
_CONTROL_FRACTIONS = ("force_fraction", "yaw_torque_fraction")
_CONTROL_NON_NEGATIVE = ("integral_limit_n", "force_filter_s", "heading_hold_radius_m")


def check_settings(s: SearchParams, c: ControlGains, fs: FailsafeTimeouts) -> None:
    """[search], [control] and [failsafe]: counts whole and large enough, the rest positive
    (or a fraction, where the key is one), and the pairs in order. Also the check of every
    parameter a ground station sets (protocol/params.py)."""
    for name in s.__struct_fields__:
        key, value = f"search.{name}", getattr(s, name)
        if value is None or isinstance(value, bool):
            continue  # unset (the method's own) or a switch
        if name in _SEARCH_COUNTS:
            if value < _SEARCH_COUNTS[name]:
                least = _SEARCH_COUNTS[name]
                raise ScenarioError(key, f"must be at least {least}, got {value}",
                                    limit=f">= {least}")  # fmt: skip
        elif name in _SEARCH_FRACTIONS:
            _positive(key, value)
            _fraction(key, value)
        elif name in _SEARCH_NON_NEGATIVE:
            _non_negative(key, value)
        else:
            _positive(key, value)
    if s.step_max_m < s.step_min_m:
        raise ScenarioError("search.step_max_m",
                            f"must be at least search.step_min_m ({s.step_min_m})",
                            limit=f">= {s.step_min_m:g}")  # fmt: skip
    if s.abc_step_m < s.abc_step_min_m:
        raise ScenarioError("search.abc_step_m",
                            f"must be at least search.abc_step_min_m ({s.abc_step_min_m})",
                            limit=f">= {s.abc_step_min_m:g}")  # fmt: skip
    if s.t0 < s.t_min:
        raise ScenarioError("search.t0", f"must be at least search.t_min ({s.t_min})",
                            limit=f">= {s.t_min:g}")  # fmt: skip
    for name in c.__struct_fields__:
        key, value = f"control.{name}", getattr(c, name)
        if name in _CONTROL_NON_NEGATIVE:
            _non_negative(key, value)
        else:
            _positive(key, value)
            if name in _CONTROL_FRACTIONS:
                _fraction(key, value)
    if c.turn_hysteresis_rad >= math.pi:
        raise ScenarioError("control.turn_hysteresis_rad", "must be less than pi",
                            limit="< 3.14159")  # fmt: skip
    for name in fs.__struct_fields__:
        _positive(f"failsafe.{name}", getattr(fs, name))
