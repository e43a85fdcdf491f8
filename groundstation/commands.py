"""The operator's command lines: ``VERB TARGET [VALUE]``, e.g. ``arm all``, ``start 2``.

Verbs: arm, disarm, start, abort and return (both RTL: stop searching, go to the surface),
speed (``speed all 0.3``, m/s). TARGET is a robot id or ``all`` (sysid 0, every robot).
"""

from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import common as mav

from protocol import mavlink as mp

VERBS: dict[str, tuple[int, tuple[float, ...]]] = {
    "arm": (mav.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)),
    "disarm": (mav.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,)),
    "start": (mav.MAV_CMD_MISSION_START, ()),
    "abort": (mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()),
    "return": (mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()),
    "speed": (mav.MAV_CMD_DO_CHANGE_SPEED, ()),
}
HELP = "commands: arm|disarm|start|abort|return ID|all; speed ID|all M/S; quit"


class Command(NamedTuple):
    verb: str
    target: int  # 0: every robot
    command: int  # MAV_CMD id
    params: tuple[float, ...]


def parse_command(line: str) -> Command:
    """Parse one command line, or raise ValueError with a message for the operator."""
    words = line.split()
    if not words or words[0].lower() not in VERBS:
        raise ValueError(f"unknown command {line.strip()!r}; {HELP}")
    verb = words[0].lower()
    want = 3 if verb == "speed" else 2
    if len(words) != want:
        raise ValueError(f"{verb}: expected {want - 1} argument(s); {HELP}")
    if words[1].lower() == "all":
        target = 0
    elif words[1].isdigit() and int(words[1]) in mp.ROBOT_SYSIDS:
        target = int(words[1])
    else:
        raise ValueError(f"{verb}: target must be a robot id 1..254 or 'all', got {words[1]!r}")
    command, params = VERBS[verb]
    if verb == "speed":
        try:
            speed = float(words[2])
        except ValueError:
            raise ValueError(f"speed: not a number: {words[2]!r}") from None
        if not speed > 0:
            raise ValueError("speed: must be > 0 m/s")
        params = (0.0, speed)
    return Command(verb, target, command, params)
