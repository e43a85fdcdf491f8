"""MAVLink 2 connections with signing, for the agents and the ground station.

pymavlink 2.4.50, with a key set up, raises ``MAVError("Invalid signature")`` inside
``MAVLink.decode`` for an unsigned or badly signed frame unless ``allow_unsigned_callback``
returns True; mavutil's robust parser turns the error into a BAD_DATA message that carries
only the raw bytes, and the callback itself sees only the message id. So every link here
installs a callback that accepts everything, and ``Link.recv`` classifies each decoded frame
from its header (the MAVLINK_IFLAG_SIGNED bit says a signature is present) and
``msg.get_signed()`` (True only when the signature checked out), then applies the policy:
frames without a good signature are dropped unless ``accept_unsigned`` admits their type,
and commands always come through, marked, so a robot can refuse them with COMMAND_ACK.

UDP links parse each datagram on its own: pymavlink parses a byte stream, so a datagram
that ends inside a frame used to swallow the ones after it, and thirty 23-byte partial
headers a second starved a robot's MAVLink input. A new signed stream must be stamped
after the link was opened (a captured command replayed to a freshly started agent was
accepted up to 59 s later). A ``udpin`` link refuses a port another process has bound
(a second ground station used to take every datagram), and stops sending to a client
silent for ``CLIENT_TIMEOUT_S`` (one datagram used to make it a recipient for ever).
"""

from __future__ import annotations

import os
import socket
import time
from collections import Counter, defaultdict, deque
from collections.abc import Collection
from enum import StrEnum
from typing import NamedTuple

# mavutil picks the dialect module (and MAVLink 1 or 2) from these when it is imported.
os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "common"

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavcommon

from protocol.errors import InputError
from protocol.mavlink import (
    COMMAND_MESSAGES,
    COMMANDS,
    GCS_SYSID,
    ROBOT_COMPID,
    Refusal,
)
from protocol.mission_key import parse_key

SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC, where MAVLink signing time starts
CLIENT_TIMEOUT_S = 5.0  # a udpin peer silent this long is sent nothing more (robots: 5 Hz)


def signing_timestamp(unix_time: float | None = None) -> int:
    """MAVLink signing time for ``unix_time`` (default now): 10 µs units since 2015-01-01."""
    t = time.time() if unix_time is None else unix_time
    return max(0, int((t - SIGNING_EPOCH) * 100_000))


class _SigningMAVLink(mavcommon.MAVLink):
    """The common-dialect MAVLink 2 codec with two fixes to pymavlink's signing."""

    def send(self, mavmsg: mavcommon.MAVLink_message, force_mavlink1: bool = False) -> None:
        # pymavlink only adds 1 per frame sent, so a quiet link's time falls behind the
        # clock, and a peer that starts later rejects it as a stale stream (> 1 min old).
        # Following the clock, never going back, keeps the timestamp monotonic and current.
        self.signing.timestamp = max(self.signing.timestamp, signing_timestamp())
        super().send(mavmsg, force_mavlink1)

    not_before = 0  # signing time: a new stream stamped earlier is refused

    def check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        # pymavlink stores a frame's timestamp before it checks the signature, so one forged
        # frame with a far-future timestamp would make every genuine frame of that stream
        # "old". Keep the stored timestamp unless the signature is good.
        stream = (msgbuf[-13], src_system, src_component)
        stamps = self.signing.stream_timestamps
        before = stamps.get(stream)
        if before is None and int.from_bytes(msgbuf[-12:-6], "little") < self.not_before:
            return False  # pymavlink would take a new stream up to a minute old
        ok = super().check_signature(msgbuf, src_system, src_component)
        if not ok:
            if before is None:
                stamps.pop(stream, None)
            else:
                stamps[stream] = before
        return ok


class Signature(StrEnum):
    """What a received frame's signature says."""

    SIGNED = "signed"  # signed with our key, timestamp fresh
    UNSIGNED = "unsigned"  # no signature (or a MAVLink 1 frame)
    BAD = "bad"  # signed, but with another key, tampered with, replayed or stale
    UNCHECKED = "unchecked"  # signed, but this link has no key to check it


def signature_of(msg: mavcommon.MAVLink_message, keyed: bool = True) -> Signature:
    """Classify a frame decoded by a link that has (``keyed``) or has not a signing key."""
    if not msg.get_header().incompat_flags & mavcommon.MAVLINK_IFLAG_SIGNED:
        return Signature.UNSIGNED
    if msg.get_signed():
        return Signature.SIGNED
    return Signature.BAD if keyed else Signature.UNCHECKED


class Frame(NamedTuple):
    """A received message and what its signature says."""

    msg: mavcommon.MAVLink_message
    signature: Signature

    @property
    def trusted(self) -> bool:
        return self.signature is Signature.SIGNED


class Link:
    """A mavutil connection plus the signature policy; open one with ``open_link``.

    Send with ``link.mav.<message>_send(...)``: every frame goes out as MAVLink 2, signed
    when the link signs. Receive with ``recv``. ``signature_counts[sysid]`` counts every
    frame decoded from that system by signature, including the ones the policy dropped.
    """

    def __init__(
        self,
        conn: mavutil.mavfile,
        keyed: bool,
        accept_unsigned: bool | Collection[str],
        router: bool = False,
    ) -> None:
        self.conn = conn
        self.keyed = keyed
        self._accept_unsigned = accept_unsigned
        self.router = router  # returns frames for any target: it passes them on
        self.signature_counts: defaultdict[int, Counter[Signature]] = defaultdict(Counter)
        self._per_datagram = isinstance(conn, mavutil.mavudp)
        self._decoded: deque[mavcommon.MAVLink_message] = deque()  # from the last datagram
        self.datagrams: Counter[str] = Counter()  # UDP: "read", and "no frame" in one

    @property
    def mav(self) -> mavcommon.MAVLink:
        return self.conn.mav

    @property
    def sysid(self) -> int:
        return self.conn.mav.srcSystem

    @property
    def compid(self) -> int:
        return self.conn.mav.srcComponent

    def recv(self, timeout: float = 0.0) -> Frame | None:
        """The next frame the policy admits, waiting up to ``timeout`` s; None if none came.

        Dropped silently: BAD_DATA and messages outside the common dialect, frames addressed
        to another system or component, and frames without a good signature whose type
        ``accept_unsigned`` does not admit, except COMMAND_LONG/COMMAND_INT.
        """
        deadline = time.monotonic() + timeout
        while True:
            msg = self._next_message()
            if msg is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self.conn.select(remaining)
                continue
            if msg.get_msgId() < 0:  # BAD_DATA, or unknown ids (pymavlink skips their checks)
                continue
            signature = signature_of(msg, self.keyed)
            self.signature_counts[msg.get_srcSystem()][signature] += 1
            if self._admits(msg, signature):
                return Frame(msg, signature)

    def _next_message(self) -> mavcommon.MAVLink_message | None:
        if not self._per_datagram:
            return self.conn.recv_msg()  # a stream: pymavlink's own parser
        while not self._decoded:
            data = self.conn.recv()  # one datagram; mavudp notes its sender as a client
            if not data:
                return None
            self.datagrams["read"] += 1
            msgs = _parse_datagram(self.conn.mav, data)
            if not any(msg.get_msgId() >= 0 for msg in msgs):
                self.datagrams["no frame"] += 1
            for msg in msgs:
                self.conn.post_message(msg)
            self._decoded.extend(msgs)
        return self._decoded.popleft()

    def _admits(self, msg: mavcommon.MAVLink_message, signature: Signature) -> bool:
        # Robots share the ground station's UDP port, so each hears the commands for all.
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        mine = target in (0, self.sysid) and component in (0, self.compid)
        if not (mine or self.router):
            return False
        kind = msg.get_type()
        if signature is Signature.SIGNED or kind in COMMAND_MESSAGES:
            return True
        if isinstance(self._accept_unsigned, bool):
            return self._accept_unsigned
        return kind in self._accept_unsigned

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _use_common_v2() -> None:
    # Someone may have imported mavutil before us, or switched its dialect since.
    if mavutil.current_dialect != "common" or mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect("common")


def _parse_datagram(mav: mavcommon.MAVLink, data: bytes) -> list[mavcommon.MAVLink_message]:
    """Every frame in one datagram, and nothing carried over to the next: the parser's
    buffer (public attributes of pymavlink's generated codec) starts empty each time."""
    mav.buf, mav.buf_index, mav.have_prefix_error = bytearray(), 0, False
    mav.expected_length = mavcommon.HEADER_LEN_V1 + 2
    return mav.parse_buffer(data) or []


def _refuse_bound_port(url: str) -> None:
    # mavutil binds a udpin port with SO_REUSEADDR, which lets a second process bind it
    # too and take the datagrams; a bind without it fails where another socket holds it.
    kind, _, addr = url.partition(":")
    if kind not in ("udpin", "udp"):
        return
    host, _, port = addr.rpartition(":")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((host, int(port)))
        except OSError as exc:
            raise MavlinkPortError(f"{url}: UDP port {port} is taken ({exc.strerror})") from None


class MavlinkPortError(InputError):
    """A MAVLink listening port that another process has bound."""


def _decode_all(_mav: mavcommon.MAVLink, _msg_id: int) -> bool:
    # Let pymavlink decode every frame; Link.recv decides what to do with it.
    return True


def open_link(
    url: str,
    sysid: int,
    compid: int,
    key: bytes | None,
    *,
    sign_outgoing: bool = True,
    accept_unsigned: bool | Collection[str] = False,
    link_id: int = 0,
    router: bool = False,
) -> Link:
    """Open a MAVLink 2 common-dialect connection (any mavutil URL) as ``sysid``/``compid``.

    ``key``: the 32-byte mission key (raw, or 64 hex digits) that signs outgoing frames when
    ``sign_outgoing`` and checks incoming ones; None opens a link that neither signs nor
    checks. ``accept_unsigned``: which frames without a good signature ``recv`` returns
    (marked): True for all, False for none, or a collection of message type names;
    commands always come through. ``link_id`` names this sender's signing stream: two
    processes sending as the same sysid and compid need different ids. ``router``: return
    frames addressed to anyone (the ground station passes them on), not only to us.
    """
    if not (1 <= sysid <= 255 and 0 <= compid <= 255 and 0 <= link_id <= 255):
        raise ValueError(f"bad sysid {sysid}, compid {compid} or link_id {link_id}")
    if key is None and sign_outgoing:
        raise ValueError("sign_outgoing needs a key")
    if key is not None:
        key = parse_key(key, "signing key")
    _use_common_v2()
    _refuse_bound_port(url)
    conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                      udp_timeout=CLIENT_TIMEOUT_S)  # fmt: skip
    conn.mav = _SigningMAVLink(conn, srcSystem=sysid, srcComponent=compid)
    conn.mav.robust_parsing = True
    conn.mav.not_before = signing_timestamp()
    if key is not None:
        conn.setup_signing(
            key,
            sign_outgoing=sign_outgoing,
            allow_unsigned_callback=_decode_all,
            initial_timestamp=signing_timestamp(),
            link_id=link_id,
        )
    return Link(conn, key is not None, accept_unsigned, router)


def send_command(
    link: Link,
    target_sysid: int,
    command: int,
    *params: float,
    target_compid: int = ROBOT_COMPID,
    confirmation: int = 0,
) -> None:
    """Send COMMAND_LONG ``command`` with up to 7 params (the rest 0); target 0 = every robot."""
    if len(params) > 7:
        raise ValueError(f"COMMAND_LONG has 7 params, got {len(params)}")
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    link.mav.command_long_send(target_sysid, target_compid, command, confirmation, *p)


def send_ack(
    link: Link, command: mavcommon.MAVLink_message, result: int, command_id: int | None = None
) -> None:
    """Answer a received COMMAND_LONG/COMMAND_INT with COMMAND_ACK ``result`` to its sender
    (``command_id``: for another message, the id to acknowledge, as SET_MODE's 11)."""
    link.mav.command_ack_send(
        command.command if command_id is None else command_id,
        result,
        target_system=command.get_srcSystem(),
        target_component=command.get_srcComponent(),
    )


def check_sender(frame: Frame) -> Refusal | None:
    """Why a robot must not let this frame change anything, or None if the ground station
    signed it: good signature, and the ground station's system id. Any component of it:
    the station's own, or a GCS forwarded through it (MAVProxy is 255/230, QGC 255/190)."""
    if frame.signature is Signature.UNSIGNED:
        return Refusal.UNSIGNED
    if frame.signature is not Signature.SIGNED:
        return Refusal.BAD_SIGNATURE  # includes UNCHECKED: a keyless link trusts no command
    if frame.msg.get_srcSystem() != GCS_SYSID:
        return Refusal.NOT_GCS  # every robot holds the key: a robot must not command another
    return None


def check_command(frame: Frame) -> Refusal | None:
    """Why a robot must refuse this command frame, or None if it may act on it.

    Checks the sender (``check_sender``) and the command set only; the parameters and
    whether the command makes sense in the current stage are the agent's to check.
    """
    refusal = check_sender(frame)
    if refusal is not None:
        return refusal
    if frame.msg.get_type() != "COMMAND_LONG" or frame.msg.command not in COMMANDS:
        return Refusal.UNSUPPORTED
    return None
