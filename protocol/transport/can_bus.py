"""Open a robot's thruster CAN bus (DESIGN.md §5).

Selection, in order:

1. whatever the user configured for python-can (``can.rc``, env ``CAN_INTERFACE`` /
   ``CAN_CHANNEL`` / ``CAN_CONFIG``, or a ``can.conf`` file; see ``can.util.load_config``).
   A configured channel may hold ``{id}``, replaced by the robot id (``vcan{id}``), so
   one setting serves every robot of a sim; without a channel: ``vcan<id>`` for
   socketcan, the robot id for any other interface;
2. ``socketcan`` on ``vcan<id>`` when that interface exists;
3. ``asr_zenoh`` on channel ``<id>`` (``protocol.transport.can_zenoh``).

Zenoh keyword arguments (``session``, ``connect``, ``listen``, ``zenoh_config``) apply
only when the bus is ``asr_zenoh``; they override configured values.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can
import can.util

from protocol.errors import InputError


def _configured() -> bool:
    sources = (can.rc, can.util.load_environment_config(), can.util.load_file_config())
    return any(s.get("interface") or s.get("bustype") for s in sources)


class CanBusError(InputError):
    """The configured (or found) CAN bus cannot be opened; the message says which."""


def open_bus(robot_id: int, side: str, **zenoh_kwargs: Any) -> can.BusABC:
    """The CAN bus of robot ``robot_id``, chosen as the module docstring says, as its
    ``side`` sees it (``fc``: the agent, ``esc``: the sim; ``asr_zenoh`` keeps them apart)."""
    if _configured():
        try:
            cfg = dict(can.util.load_config())
        except (can.CanError, ValueError) as exc:  # an unknown interface, a bad bitrate
            raise CanBusError(f"CAN configuration: {exc}") from None
        channel = cfg.get("channel")
        if channel is None:
            channel = f"vcan{robot_id}" if cfg["interface"] == "socketcan" else robot_id
        elif isinstance(channel, str):
            channel = channel.format(id=robot_id)
        cfg["channel"] = channel
        if cfg["interface"] == "asr_zenoh":
            cfg.update(zenoh_kwargs, side=side)
        return _bus(robot_id, **cfg)
    if Path(f"/sys/class/net/vcan{robot_id}").exists():
        return _bus(robot_id, interface="socketcan", channel=f"vcan{robot_id}")
    from protocol.transport.can_zenoh import ZenohBus

    return ZenohBus(robot_id, side=side, **zenoh_kwargs)


def _bus(robot_id: int, **cfg: Any) -> can.BusABC:
    try:
        return can.Bus(ignore_config=True, **cfg)
    except (can.CanError, OSError, ValueError) as exc:
        where = f"interface {cfg.get('interface')}, channel {cfg.get('channel')}"
        raise CanBusError(f"CAN bus of robot {robot_id} ({where}): {exc}") from None


def send_frames(bus: can.BusABC, msgs: Sequence[can.Message]) -> None:
    """Send frames in order: at once where the bus can (``asr_zenoh``'s ``send_all``, one
    Zenoh sample), else one by one (SocketCAN sends a frame a syscall anyway)."""
    send_all = getattr(bus, "send_all", None)
    if send_all is not None:
        send_all(msgs)
    else:
        for msg in msgs:
            bus.send(msg)


def log_channel(bus: can.BusABC, robot_id: int) -> str:
    """The channel a robot's CAN log names for both directions of its one bus: the
    SocketCAN interface it is on, else ``vcan<id>``, the interface it would be on, so
    that ``canplayer`` replays a log onto the robot's vcan as it stands."""
    ch = getattr(bus, "channel", None)
    return ch if isinstance(ch, str) and ch and not ch.isdigit() else f"vcan{robot_id}"


def describe(bus: can.BusABC) -> str:
    """One line for logs: the bus class and its channel."""
    return f"{type(bus).__name__}: {bus.channel_info}"
