"""A python-can interface that carries a CAN bus on this host's Zenoh mesh (DESIGN.md §5).

The fallback transport where the kernel has no vcan. Registered as the ``asr_zenoh``
interface through python-can's ``can.interface`` entry point, so any python-can tool
works on it::

    bus = can.Bus(interface="asr_zenoh", channel=3, side="fc")  # robot 3's, as its agent
    python -m can.logger -i asr_zenoh -c 3 --bus-kwargs key=out/mission/mission.key

The channel is the robot id. A bus has two sides, each its own key (message ``CanFrames``),
so that the mesh's access control can let each say only its own: ``fc``, the flight
controller (the agent: ``asr/can/<id>/fc``), hears the ESCs; ``esc`` (the sim:
``asr/can/<id>/esc``) hears the flight controller; ``monitor`` (a bus tool, the default)
hears both and sends nothing. A Bus never hears its own frames unless
``receive_own_messages=True``. Its own session joins the mesh as the side's role (``fc``
as the robot's agent, ``esc`` as the sim, ``monitor`` as an observer) with the mission
key ``key`` (a key file; the public development key if none). Frames keep their order
per sender (Zenoh keeps order per publisher; the publisher is reliable and blocks rather
than drops when its queue is full). ``send_all`` puts several frames in one sample
(``can_bus.send_frames`` does it for any Bus): a Zenoh put from Python costs more than
encoding a frame, and a robot sends its four set-points at once. Counters: ``rejected``
(payloads that are not a valid frame, dropped), ``lost`` (gaps in a sender's ``seq``),
``reordered`` (a ``seq`` at or below the last one seen), ``overflow`` (frames dropped,
oldest first, because nobody read them).

A bus that joins while frames flow hears them from when its subscription reaches the
sender (``has_listeners`` turns true there). Before that, Zenoh may deliver a frame or
two anyway (sent while the link's initial declarations were still open) and then none
until the subscription arrives, a few milliseconds later: the joining bus counts that
gap in ``lost``. Every frame sent after ``has_listeners`` is heard.
"""

from __future__ import annotations

import itertools
import logging
import os
import random
import threading
import time
from collections import Counter, deque
from collections.abc import Sequence
from typing import Any

import can
import zenoh

from protocol.messages import CanFrame, CanFrames
from protocol.mission_key import default_key, load_key
from protocol.topics import CAN_ESC, CAN_FC
from protocol.transport.mesh_auth import MeshAuth, agent_role
from protocol.transport.zenoh_config import ZenohConfigError, make_config, open_session

SIDES = ("fc", "esc", "monitor")
log = logging.getLogger("asr.can")

Endpoints = Sequence[str] | str | None


def _endpoints(value: Endpoints) -> list[str] | None:
    """An endpoint list from a list or a comma-separated string ("" is an empty list)."""
    if value is None:
        return None
    if isinstance(value, str):
        return [ep.strip() for ep in value.split(",") if ep.strip()]
    return list(value)


def _robot_id(channel: can.typechecking.Channel) -> int:
    try:
        robot_id = int(channel)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"asr_zenoh channel must be a robot id, got {channel!r}") from None
    if robot_id < 0:
        raise ValueError(f"asr_zenoh channel must be a robot id >= 0, got {robot_id}")
    return robot_id


class ZenohBus(can.BusABC):
    """One robot's CAN bus on the Zenoh mesh.

    :param channel: the robot id (int, or a str of digits as the python-can tools give it).
    :param side: ``fc`` (the agent's), ``esc`` (the sim's) or ``monitor`` (hears both,
        sends nothing).
    :param key: the mission key file its own session authenticates with (default: the
        public development key).
    :param receive_own_messages: hear the frames this Bus sends, as socketcan can.
    :param zenoh_config: a json5 Zenoh config file (multicast scouting is forced off).
    :param connect: endpoints to connect to, a list or a comma-separated string; overrides
        the file's. Without file and endpoints: ``protocol.zenoh_config.DEFAULT_ENDPOINT``.
    :param listen: endpoints to listen on, likewise.
    :param session: an open ``zenoh.Session`` to use instead of opening one; it is left
        open by ``shutdown()`` (its owner closes it).
    :param rx_queue_size: frames held for ``recv``; when full the oldest is dropped.
    """

    def __init__(
        self,
        channel: can.typechecking.Channel,
        can_filters: can.typechecking.CanFilters | None = None,
        receive_own_messages: bool = False,
        side: str = "monitor",
        key: str | os.PathLike[str] | None = None,
        zenoh_config: str | os.PathLike[str] | None = None,
        connect: Endpoints = None,
        listen: Endpoints = None,
        session: zenoh.Session | None = None,
        rx_queue_size: int = 65536,
        **kwargs: Any,  # python-can passes generic options (bitrate, single_handle, ...)
    ) -> None:
        self.channel = _robot_id(channel)
        if side not in SIDES:
            raise ValueError(f"asr_zenoh side must be one of {', '.join(SIDES)}, got {side!r}")
        self.side = side
        self.receive_own_messages = receive_own_messages
        self._rejected: Counter[str] = Counter()
        self.lost = 0
        self.reordered = 0
        self.overflow = 0
        self._sender = random.getrandbits(63)
        self._seq = itertools.count()
        self._last_seq: dict[int, int] = {}
        self._rx: deque[can.Message] = deque(maxlen=rx_queue_size)
        self._cond = threading.Condition()
        self._tx_lock = threading.Lock()
        self._closed = False
        mine, theirs = {"fc": ([CAN_FC], [CAN_ESC]), "esc": ([CAN_ESC], [CAN_FC]),
                        "monitor": ([], [CAN_FC, CAN_ESC])}[side]  # fmt: skip
        self._owns_session = session is None
        if session is None:
            role = {"fc": agent_role(self.channel), "esc": "sim", "monitor": "observer"}[side]
            auth = MeshAuth(load_key(key) if key else default_key(), role, (self.channel,))
            cfg = make_config(zenoh_config, connect=_endpoints(connect),
                              listen=_endpoints(listen), auth=auth)  # fmt: skip
            try:  # open_session: Zenoh's log at errors only, RUST_LOG as in every process
                session = open_session(cfg)
            except ZenohConfigError as exc:  # e.g. the endpoint is taken
                raise can.CanInitializationError(f"asr_zenoh: {exc}") from exc
            where = ", ".join(
                f"{k} {cfg.get_json(f'{k}/endpoints')}" for k in ("connect", "listen")
            )
        else:
            where = "shared session"
        self.session: zenoh.Session = session
        keys = ", ".join(t.key(self.channel) for t in mine) or "sends nothing"
        self.channel_info = f"asr_zenoh channel {self.channel}, {side} side: {keys} ({where})"
        self._pub = None
        self._subs: list[Any] = []
        try:
            for topic in mine:
                self._pub = session.declare_publisher(
                    topic.key(self.channel),
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                    # the mesh's one priority: Zenoh keeps order only within a priority,
                    # and a tick's ESC frames must reach the agent before the tick does
                )
            for topic in theirs:
                self._subs.append(topic.subscribe(session, self._on_batch, robot_id=self.channel,
                                                  rejected=self._rejected))  # fmt: skip
        except Exception:
            if self._owns_session:
                session.close()
            raise
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Publish one frame; blocks while Zenoh's queue is full (``timeout`` is not used)."""
        self.send_all((msg,))

    def send_all(self, msgs: Sequence[can.Message]) -> None:
        """Publish frames in one sample, in order, as ``send`` would one by one."""
        if self._closed:
            raise can.CanOperationError("asr_zenoh: bus is shut down")
        if self._pub is None:
            raise can.CanOperationError(
                "asr_zenoh: a monitor bus sends nothing; side=fc sends as the robot's "
                "flight controller, side=esc as its ESCs"
            )
        with self._tx_lock:  # seq order is publish order
            now = time.time()
            batch = CanFrames(tuple(
                CanFrame(
                    sender=self._sender,
                    seq=next(self._seq),
                    timestamp=now,
                    arbitration_id=msg.arbitration_id,
                    is_extended_id=msg.is_extended_id,
                    is_remote_frame=msg.is_remote_frame,
                    is_error_frame=msg.is_error_frame,
                    is_fd=msg.is_fd,
                    dlc=msg.dlc,
                    data=bytes(msg.data),
                )
                for msg in msgs
            ))  # fmt: skip
            self._pub.put(CAN_FC.encode(batch))  # either side's: one message type
            if self.receive_own_messages:  # the other side's key: heard here, not off the mesh
                self._on_batch(batch)

    @property
    def has_listeners(self) -> bool:
        """True while a bus that hears this side (the other side or a monitor) has its
        subscription known here, so every frame sent now reaches it; False on a monitor,
        which sends nothing."""
        return self._pub is not None and self._pub.matching_status.matching

    @property
    def rejected(self) -> int:
        """Payloads that are not a valid frame: not a CanFrame, or refused by can.Message."""
        return sum(self._rejected.values())

    def _on_batch(self, batch: CanFrames) -> None:
        # Runs on a Zenoh thread. A frame can.Message refuses is counted, and the rest of
        # its batch still taken.
        for f in batch.frames:
            try:
                self._on_frame(f)
            except ValueError as exc:  # can.Message's own checks: well-formed but invalid
                self._rejected[CAN_FC.name] += 1
                if self._rejected[CAN_FC.name] == 1:
                    log.warning("refused on channel %s: %s (the rest are counted)",
                                self.channel, exc)  # fmt: skip

    def _on_frame(self, f: CanFrame) -> None:
        own = f.sender == self._sender
        msg = can.Message(
            timestamp=f.timestamp,
            arbitration_id=f.arbitration_id,
            is_extended_id=f.is_extended_id,
            is_remote_frame=f.is_remote_frame,
            is_error_frame=f.is_error_frame,
            is_fd=f.is_fd,
            dlc=f.dlc,
            data=f.data,
            channel=self.channel,
            is_rx=not own,
            check=True,
        )
        with self._cond:
            last = self._last_seq.get(f.sender)
            if last is None or f.seq > last:
                if last is not None:
                    self.lost += f.seq - last - 1
                self._last_seq[f.sender] = f.seq
            else:
                self.reordered += 1
            if len(self._rx) == self._rx.maxlen:
                self.overflow += 1
            self._rx.append(msg)
            self._cond.notify()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        with self._cond:
            # a poll (timeout 0, the sim's every tick) skips the wait and its predicate
            if not (self._rx or self._closed) and timeout != 0.0:
                self._cond.wait_for(lambda: self._rx or self._closed, timeout)
            if self._closed:
                raise can.CanOperationError("asr_zenoh: bus is shut down")
            return (self._rx.popleft() if self._rx else None), False

    def shutdown(self) -> None:
        """Undeclare this Bus's publisher and subscriber; close the session if it opened it."""
        if self._is_shutdown:
            return
        super().shutdown()
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        for sub in self._subs:
            sub.undeclare()
        if self._pub is not None:
            self._pub.undeclare()
        if self._owns_session:
            self.session.close()
