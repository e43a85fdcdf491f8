"""The robot's parameters: the scenario's ``[search]``, ``[control]`` and ``[failsafe]``
settings as MAVLink parameters (the PARAM protocol, as ArduSub serves its own).

Names are at most 16 characters (PARAM_VALUE's ``param_id`` is char[16]) and start with
the table's prefix: ``SRCH_``, ``CTL_``, ``FS_``. A setting that is a float is a REAL32
parameter; a count is INT32, sent C-cast (the number itself in the float field, as
ArduPilot does; AUTOPILOT_VERSION says PARAM_ENCODE_C_CAST). A setting the scenario may
leave unset (the method's own choice) is 0 when unset; ``SRCH_PRESCREEN`` is -1 unset,
0 off, 1 on.

A value is checked as the scenario loader checks the file (``check_settings``: the same
code), plus the type: a count must be whole, every value finite. Pure logic: the agent
applies and persists what this module accepts; the file format is MAVProxy's ``param
save`` (``NAME VALUE`` per line, ``#`` comments), so ``param load`` reads it back.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal, NamedTuple, get_type_hints

import msgspec
from pymavlink.dialects.v20 import common as mav

from protocol.errors import InputError
from protocol.scenario import (
    ControlGains,
    FailsafeTimeouts,
    ScenarioError,
    SearchParams,
    check_settings,
)

Table = Literal["search", "control", "failsafe"]
NAME_LEN = 16

# Per table: setting -> parameter name. Every setting of the three tables has one.
_NAMES: dict[Table, dict[str, str]] = {
    "search": {
        "alliance_size": "SRCH_ALLY_SIZE",
        "step_min_m": "SRCH_STEP_MIN",
        "step_max_m": "SRCH_STEP_MAX",
        "memory_cell_m": "SRCH_CELL",
        "sensed_fraction": "SRCH_SENSED_FRAC",
        "proposals": "SRCH_PROPOSALS",
        "t0": "SRCH_T0",
        "t_decay": "SRCH_T_DECAY",
        "t_min": "SRCH_T_MIN",
        "safety_margin_m": "SRCH_SAFE_MARGIN",
        "peer_memory_s": "SRCH_PEER_MEM",
        "peer_goal_fraction": "SRCH_PEER_GOAL",
        "bid_window_s": "SRCH_BID_WIN",
        "award_wait_s": "SRCH_AWARD_WAIT",
        "award_repeats": "SRCH_AWARD_RPT",
        "bid_reach_m": "SRCH_BID_REACH",
        "abc_step_m": "SRCH_ABC_STEP",
        "abc_step_min_m": "SRCH_ABC_STEPMIN",
        "abc_step_fraction": "SRCH_ABC_FRAC",
        "abc_candidates": "SRCH_ABC_CANDS",
        "prescreen": "SRCH_PRESCREEN",
        "limit": "SRCH_LIMIT",
        "pso_inertia": "SRCH_PSO_W",
        "pso_acceleration": "SRCH_PSO_C",
        "share_max_age_s": "SRCH_SHARE_AGE",
        "max_iterations": "SRCH_MAX_ITER",
        "lock_confirm": "SRCH_LOCK_CONF",
        "arrive_m": "SRCH_ARRIVE",
        "status_period_s": "SRCH_STATUS_S",
    },
    "control": {
        "position_bandwidth_rad_s": "CTL_POS_BW",
        "braking_accel_m_s2": "CTL_BRAKE_ACC",
        "velocity_bandwidth_rad_s": "CTL_VEL_BW",
        "velocity_integral_rad_s": "CTL_VEL_I",
        "integral_limit_n": "CTL_I_LIMIT",
        "integral_band_m_s": "CTL_I_BAND",
        "force_fraction": "CTL_FORCE_FRAC",
        "force_filter_s": "CTL_FORCE_FILT",
        "yaw_bandwidth_rad_s": "CTL_YAW_BW",
        "yaw_damping_ratio": "CTL_YAW_DAMP",
        "yaw_torque_fraction": "CTL_YAW_TRQ_FRAC",
        "heading_hold_radius_m": "CTL_HDG_HOLD_R",
        "turn_hysteresis_rad": "CTL_TURN_HYST",
        "rise_speed_m_s": "CTL_RISE_SPD",
    },
    "failsafe": {
        "gcs_lost_timeout_s": "FS_GCS_TIMEOUT",
        "ekf_timeout_s": "FS_EKF_TIMEOUT",
        "esc_timeout_s": "FS_ESC_TIMEOUT",
        "esc_heartbeat_timeout_s": "FS_ESCHB_TIMEOUT",
        "sensor_timeout_s": "FS_SNS_TIMEOUT",
        "stall_timeout_s": "FS_STALL_TIMEOUT",
        "sim_lost_timeout_s": "FS_SIM_TIMEOUT",
    },
}
# Applied when the agent next starts, not live: the visited-cell grid is built for its cell.
AT_START = frozenset({"SRCH_CELL"})


class Settings(NamedTuple):
    """The three tables the parameters are made of."""

    search: SearchParams = SearchParams()
    control: ControlGains = ControlGains()
    failsafe: FailsafeTimeouts = FailsafeTimeouts()


class Param(NamedTuple):
    name: str
    table: Table
    field: str
    type: int  # MAV_PARAM_TYPE_REAL32 or _INT32
    unset: float | None  # the value that stands for "unset", if the setting may be

    @property
    def live(self) -> bool:
        """Whether a set takes effect at once (else at the agent's next start)."""
        return self.name not in AT_START


class ParamError(InputError):
    """A parameter that does not exist, or a value it may not take. ``reason`` is short
    enough for the refusal's STATUSTEXT; the message says it in full."""

    def __init__(self, name: str, reason: str, detail: str = "") -> None:
        self.name, self.reason = name, reason
        super().__init__(f"{name}: {detail or reason}")


def _table_types() -> dict[Table, dict[str, Any]]:
    return {
        "search": get_type_hints(SearchParams),
        "control": get_type_hints(ControlGains),
        "failsafe": get_type_hints(FailsafeTimeouts),
    }


def _param(table: Table, field: str, name: str, hint: Any) -> Param:
    optional = type(None) in getattr(hint, "__args__", ())
    base = next(a for a in getattr(hint, "__args__", (hint,)) if a is not type(None))
    whole = base in (int, bool)
    kind = mav.MAV_PARAM_TYPE_INT32 if whole else mav.MAV_PARAM_TYPE_REAL32
    unset = (-1.0 if base is bool else 0.0) if optional else None
    return Param(name, table, field, kind, unset)


def _all_params() -> tuple[Param, ...]:
    types = _table_types()
    return tuple(
        _param(table, field, name, types[table][field])
        for table, names in _NAMES.items()
        for field, name in names.items()
    )


PARAMS: tuple[Param, ...] = _all_params()  # in PARAM_VALUE index order
BY_NAME: dict[str, Param] = {p.name: p for p in PARAMS}
INDEX: dict[str, int] = {p.name: i for i, p in enumerate(PARAMS)}
_BY_KEY: dict[str, str] = {f"{p.table}.{p.field}": p.name for p in PARAMS}


def param(name: str) -> Param:
    """The parameter called ``name`` (ParamError if there is none)."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise ParamError(name, "unknown", "no such parameter") from None


def value_of(settings: Settings, p: Param) -> float:
    """``p``'s value as PARAM_VALUE carries it."""
    v = getattr(getattr(settings, p.table), p.field)
    if v is None:
        assert p.unset is not None
        return p.unset
    return float(v)


def values(settings: Settings) -> dict[str, float]:
    """Every parameter's value, in index order."""
    return {p.name: value_of(settings, p) for p in PARAMS}


def _setting(p: Param, v: float) -> float | int | bool | None:
    if not math.isfinite(v):
        raise ParamError(p.name, "must be finite", f"must be finite, got {v}")
    if p.unset is not None and v == p.unset:
        return None
    if p.type == mav.MAV_PARAM_TYPE_REAL32:
        return float(v)
    if v != int(v):
        raise ParamError(p.name, "must be whole", f"must be a whole number, got {v}")
    if p.unset == -1.0:  # the only bool: -1 unset, 0 off, 1 on
        if v not in (0.0, 1.0):
            raise ParamError(p.name, "must be -1, 0 or 1", f"must be -1, 0 or 1, got {v:g}")
        return bool(v)
    return int(v)


def with_values(settings: Settings, new: Mapping[str, float]) -> Settings:
    """``settings`` with the parameters in ``new`` set, checked together as the scenario
    loader checks its tables; ParamError names the first one that is wrong."""
    changes: dict[Table, dict[str, Any]] = {"search": {}, "control": {}, "failsafe": {}}
    for name, v in new.items():
        p = param(name)
        changes[p.table][p.field] = _setting(p, float(v))
    out = Settings(
        *(msgspec.structs.replace(getattr(settings, t), **changes[t]) for t in Settings._fields)
    )
    try:
        check_settings(*out)
    except ScenarioError as exc:
        name = _BY_KEY.get(exc.key, exc.key)
        reason = f"must be {exc.limit}" if exc.limit else "invalid"
        raise ParamError(name, reason, exc.problem) from None
    return out


def with_value(settings: Settings, name: str, v: float) -> Settings:
    """``settings`` with parameter ``name`` set to ``v`` (ParamError if it may not be)."""
    return with_values(settings, {name: v})


# --- The parameter file ------------------------------------------------------------------


def format_file(vals: Mapping[str, float]) -> str:
    """A parameter file: ``NAME VALUE`` lines, sorted, as MAVProxy's ``param save`` writes."""
    return "".join(f"{n:<16} {v:.9g}\n" for n, v in sorted(vals.items()))


def parse_file(text: str, source: str = "parameter file") -> dict[str, float]:
    """The values in a parameter file (names checked, not values: ``with_values`` does)."""
    out: dict[str, float] = {}
    for n, line in enumerate(text.splitlines(), 1):
        words = line.split("#", 1)[0].replace(",", " ").split()
        if not words:
            continue
        try:
            name, value = words
            param(name)
            out[name] = float(value)
        except ParamError as exc:
            raise InputError(f"{source}:{n}: {exc}") from None
        except ValueError:
            raise InputError(f"{source}:{n}: expected NAME VALUE, got {line.strip()!r}") from None
    return out
