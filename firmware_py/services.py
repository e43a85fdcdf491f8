"""The MAVLink services a ground station asks a robot for, as ArduSub answers them: the
parameters (PARAM_*), the mission (MISSION_*, read only), time (TIMESYNC) and MAVLink FTP
(no files: every request is refused, so that MAVProxy's ``param fetch``, which asks for
``@PARAM/param.pck`` first, falls back to PARAM_REQUEST_LIST at once, not after a timeout).

Reading needs a frame signed with the mission key (the link drops the rest); changing
anything (PARAM_SET, a mission upload) needs the ground station's system id as commands
do (``check_sender``). A refused PARAM_SET is answered, as the protocol has it, with
PARAM_VALUE carrying the value kept, and a STATUSTEXT saying why (rate-limited).

Parameters (``protocol.params``) apply live through ``apply`` (the agent retunes its
brain, controller and failsafes) and are persisted per run: every accepted set rewrites
``path``, a parameter file holding what was set over MAVLink, which the agent reads back
when it (re)starts (``--params``).

The mission: the robot plans its own search, so it holds no mission items but the goal of
``--goto`` mode (one NAV_WAYPOINT, global frame, altitude minus the depth); uploads are
answered MAV_MISSION_UNSUPPORTED, fence and rally lists are empty.
"""

from __future__ import annotations

import logging
import os
import struct
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mav

from firmware_py.drivers.mavlink_io import MavlinkIO, Service
from protocol import mavlink as mp
from protocol import params as P
from protocol.geodesy import e7, to_geodetic
from protocol.transport.mavlink_link import Frame, check_sender

log = logging.getLogger("asr.agent")


class ParamService:
    """PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET over ``settings``."""

    def __init__(
        self,
        io: MavlinkIO,
        settings: P.Settings,
        apply: Callable[[P.Settings], None],
        path: Path | None = None,
        overrides: dict[str, float] | None = None,
    ) -> None:
        self.io, self.settings, self.apply, self.path = io, settings, apply, path
        self.overrides = dict(overrides or {})  # what the file holds: set over MAVLink

    @property
    def handlers(self) -> dict[str, Service]:
        return {
            "PARAM_REQUEST_LIST": self._list,
            "PARAM_REQUEST_READ": self._read,
            "PARAM_SET": self._set,
        }

    def _value(self, p: P.Param) -> None:
        self.io.send("PARAM_VALUE", p.name.encode(), P.value_of(self.settings, p), p.type,
                     len(P.PARAMS), P.INDEX[p.name])  # fmt: skip

    def _list(self, frame: Frame) -> None:
        for p in P.PARAMS:
            self._value(p)

    def _read(self, frame: Frame) -> None:
        msg = frame.msg
        if 0 <= msg.param_index < len(P.PARAMS):
            self._value(P.PARAMS[msg.param_index])
        elif msg.param_index < 0 and msg.param_id in P.BY_NAME:
            self._value(P.BY_NAME[msg.param_id])
        # else: no such parameter, and the protocol has no answer for it

    def _set(self, frame: Frame) -> None:
        msg, name = frame.msg, frame.msg.param_id
        p = P.BY_NAME.get(name)
        refusal = check_sender(frame)
        try:
            if refusal is not None:
                raise P.ParamError(name, refusal.value)
            self.settings = P.with_value(self.settings, name, msg.param_value)
        except P.ParamError as exc:
            log.warning("robot %d: PARAM_SET %s = %g refused: %s", self.io.link.sysid, name,
                        msg.param_value, exc)  # fmt: skip
            self.io.refusal_text(name, exc.reason, mp.param_refused_text(name, exc.reason))
            if p is not None:
                self._value(p)  # the value kept: the refusal's answer
            return
        assert p is not None
        value = P.value_of(self.settings, p)
        self.overrides[name] = value
        if p.live:
            self.apply(self.settings)
        self._persist()
        log.info("robot %d: %s set to %g%s", self.io.link.sysid, name, value,
                 "" if p.live else " (at the next start)")  # fmt: skip
        self._value(p)
        self.io.text(mp.param_set_text(name, value, p.live))

    def _persist(self) -> None:
        if self.path is None:
            return
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(P.format_file(self.overrides))
        os.replace(tmp, self.path)  # never half a file, whatever stops the agent


class MissionService:
    """The read side of the MISSION protocol: ``items`` (x, y, z in the scenario frame)."""

    def __init__(
        self,
        io: MavlinkIO,
        items: Sequence[tuple[float, float, float]],
        origin_deg: tuple[float, float],
    ) -> None:
        self.io, self.items, self.origin_deg = io, list(items), origin_deg

    @property
    def handlers(self) -> dict[str, Service]:
        return {
            "MISSION_REQUEST_LIST": self._count,
            "MISSION_REQUEST_INT": self._item,
            "MISSION_REQUEST": self._item,  # deprecated, still sent by older GCSs
            "MISSION_COUNT": self._upload,
            "MISSION_CLEAR_ALL": self._upload,
            "MISSION_ITEM_INT": self._upload,
        }

    def _mine(self, msg: Any) -> list[tuple[float, float, float]]:
        kind = getattr(msg, "mission_type", mav.MAV_MISSION_TYPE_MISSION)
        return self.items if kind == mav.MAV_MISSION_TYPE_MISSION else []

    def _count(self, frame: Frame) -> None:
        msg = frame.msg
        self.io.send("MISSION_COUNT", msg.get_srcSystem(), msg.get_srcComponent(),
                     len(self._mine(msg)), msg.mission_type)  # fmt: skip

    def _item(self, frame: Frame) -> None:
        msg = frame.msg
        items = self._mine(msg)
        if not 0 <= msg.seq < len(items):
            self._ack(msg, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        lat, lon, alt = to_geodetic(self.origin_deg, items[msg.seq])
        self.io.send("MISSION_ITEM_INT", msg.get_srcSystem(), msg.get_srcComponent(), msg.seq,
                     mav.MAV_FRAME_GLOBAL_INT, mav.MAV_CMD_NAV_WAYPOINT, int(msg.seq == 0), 0,
                     0.0, 0.0, 0.0, float("nan"), e7(lat), e7(lon), float(alt),
                     msg.mission_type)  # fmt: skip

    def _upload(self, frame: Frame) -> None:
        self._ack(frame.msg, mav.MAV_MISSION_UNSUPPORTED)

    def _ack(self, msg: Any, result: int) -> None:
        kind = getattr(msg, "mission_type", mav.MAV_MISSION_TYPE_MISSION)
        self.io.send("MISSION_ACK", msg.get_srcSystem(), msg.get_srcComponent(), result, kind)


def timesync_handler(io: MavlinkIO, now_s: Callable[[], float]) -> Service:
    """TIMESYNC: a request (tc1 = 0) is answered with our time in ns and its own stamp."""

    def handle(frame: Frame) -> None:
        if frame.msg.tc1 == 0:
            io.send("TIMESYNC", int(now_s() * 1e9), frame.msg.ts1)

    return handle


# MAVLink FTP (FILE_TRANSFER_PROTOCOL): the payload's header, and the codes used here
# seq, session, opcode, size, req_opcode, burst_complete, padding, offset
FTP_HEADER = struct.Struct("<HBBBBBBI")
FTP_PAYLOAD = 251
FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS = 1, 2
FTP_ACK, FTP_NAK = 128, 129
FTP_ERR_FILE_NOT_FOUND = 10


def ftp_handler(io: MavlinkIO) -> Service:
    """MAVLink FTP with no files: ending sessions is acknowledged, all else refused with
    FileNotFound (a GCS asking for the parameter file then uses the PARAM protocol)."""

    def handle(frame: Frame) -> None:
        msg = frame.msg
        payload = bytes(msg.payload)
        if len(payload) < FTP_HEADER.size:
            return
        seq, session, opcode, *_ = FTP_HEADER.unpack_from(payload)
        if opcode >= FTP_ACK:
            return  # a reply: not for us
        done = opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS)
        reply = FTP_HEADER.pack((seq + 1) % 65536, session, FTP_ACK if done else FTP_NAK,
                                0 if done else 1, opcode, 0, 0, 0)  # fmt: skip
        reply += b"" if done else bytes([FTP_ERR_FILE_NOT_FOUND])
        io.send("FILE_TRANSFER_PROTOCOL", 0, msg.get_srcSystem(), msg.get_srcComponent(),
                list(reply.ljust(FTP_PAYLOAD, b"\0")))  # fmt: skip

    return handle
