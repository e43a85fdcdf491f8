"""Which commands reach a robot and which it may act on (protocol/README.md, "MAVLink
mapping": COMMAND_LONG only; frames for another system or component are dropped), over
real pymavlink UDP links on loopback: the ground station sends straight to the robot."""

from __future__ import annotations

import socket
import time
from typing import NamedTuple

import pytest
from helpers import free_port
from pymavlink.dialects.v20 import common as mav

from protocol.mavlink import COMMANDS, GCS_COMPID, GCS_SYSID, ROBOT_COMPID, Refusal
from protocol.mission_key import default_key
from protocol.transport.mavlink_link import (
    Frame,
    Link,
    Signature,
    check_command,
    open_link,
    send_command,
)

KEY = default_key()
ROBOT = 1
OTHER_COMPID = mav.MAV_COMP_ID_CAMERA


class Links(NamedTuple):
    gcs: Link  # signs its commands
    intruder: Link  # has no key
    robot: Link  # robot 1, which both send to


@pytest.fixture
def links():
    url = f"127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
    robot = open_link(f"udpin:{url}", ROBOT, ROBOT_COMPID, KEY)
    gcs = open_link(f"udpout:{url}", GCS_SYSID, GCS_COMPID, KEY)
    intruder = open_link(f"udpout:{url}", GCS_SYSID, GCS_COMPID, None, sign_outgoing=False)
    try:
        yield Links(gcs, intruder, robot)
    finally:
        for link in (gcs, intruder, robot):
            link.close()


def received(robot: Link, last_label: float) -> list[Frame]:
    """Every command frame the robot's policy lets through, up to the one labelled last."""
    frames: list[Frame] = []
    deadline = time.monotonic() + 5.0
    while not frames or frames[-1].msg.param1 != last_label:
        assert time.monotonic() < deadline, f"got {[f.msg.param1 for f in frames]}"
        frame = robot.recv(0.1)
        if frame is not None and frame.msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            frames.append(frame)
    return frames


def command_int(link: Link, command: int, label: float) -> None:
    link.mav.command_int_send(
        ROBOT, ROBOT_COMPID, mav.MAV_FRAME_LOCAL_NED, command, 0, 0, label, 0, 0, 0, 0, 0, 0.0
    )


def command_long(link: Link, target: tuple[int, int], label: float) -> None:
    link.mav.command_long_send(*target, mav.MAV_CMD_MISSION_START, 0, label, 0, 0, 0, 0, 0, 0)


def test_a_command_sent_as_command_int_is_refused_as_unsupported(links):
    for label, command in enumerate(COMMANDS, start=1):
        command_int(links.gcs, command, label)
    command_long(links.gcs, (ROBOT, ROBOT_COMPID), 99)
    *ints, long = received(links.robot, 99)
    assert [(f.msg.get_type(), f.msg.command) for f in ints] == [
        ("COMMAND_INT", c) for c in COMMANDS
    ]
    assert all(f.signature is Signature.SIGNED for f in ints)
    assert [check_command(f) for f in ints] == [Refusal.UNSUPPORTED] * len(COMMANDS)
    assert check_command(long) is None  # the same command as COMMAND_LONG is taken


def test_an_unsigned_command_int_still_reaches_the_robot_to_be_refused(links):
    command_int(links.intruder, mav.MAV_CMD_MISSION_START, 1)
    (frame,) = received(links.robot, 1)
    assert frame.signature is Signature.UNSIGNED and check_command(frame) is Refusal.UNSIGNED


def test_commands_for_another_system_or_component_are_dropped(links):
    sent = {
        1: (7, ROBOT_COMPID),  # another robot
        2: (ROBOT, OTHER_COMPID),  # this robot, another component
        3: (7, 0),
        4: (ROBOT, 0),  # every component of this robot
        5: (0, 0),  # every robot
        6: (0, ROBOT_COMPID),
        7: (0, OTHER_COMPID),
        8: (ROBOT, ROBOT_COMPID),
    }
    for label, target in sent.items():
        command_long(links.gcs, target, label)
    assert [f.msg.param1 for f in received(links.robot, 8)] == [4, 5, 6, 8]


def test_send_command_sends_the_params_not_given_as_zero(links):
    send_command(links.gcs, ROBOT, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 2.5)
    (frame,) = received(links.robot, 1)
    msg = frame.msg
    assert (msg.target_system, msg.target_component, msg.confirmation) == (ROBOT, ROBOT_COMPID, 0)
    params = [getattr(msg, f"param{i}") for i in range(1, 8)]
    assert params == [1.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    send_command(links.gcs, ROBOT, mav.MAV_CMD_MISSION_START, *range(2, 9))  # all 7: param1 2
    assert [f.msg.param7 for f in received(links.robot, 2)] == [8.0]
    with pytest.raises(ValueError, match="7 params"):
        send_command(links.gcs, ROBOT, mav.MAV_CMD_MISSION_START, *range(8))


def test_a_badly_signed_frame_does_not_reopen_the_replay_window(links):
    command_long(links.gcs, (ROBOT, ROBOT_COMPID), 1)
    (genuine,) = received(links.robot, 1)
    raw = bytes(genuine.msg.get_msgbuf())
    # the same stream 100 s ahead, which the old signature does not cover: a forgery that
    # pymavlink would record as the stream's time, locking the ground station out
    later = int.from_bytes(raw[-12:-6], "little") + 100 * 100_000
    forged = raw[:-12] + later.to_bytes(6, "little") + raw[-6:]
    links.intruder.conn.write(forged)
    links.intruder.conn.write(raw)  # the genuine frame replayed after the forgery
    command_long(links.gcs, (ROBOT, ROBOT_COMPID), 2)
    assert [(f.msg.param1, f.signature) for f in received(links.robot, 2)] == [
        (1.0, Signature.BAD),  # the forgery
        (1.0, Signature.BAD),  # the replay: the stream still remembers the genuine frame
        (2.0, Signature.SIGNED),  # and the ground station's own time still counts
    ]


def test_the_ground_stations_signed_heartbeat_reaches_the_robot_and_an_unsigned_one_not(links):
    # not a command: only its good signature lets it through (the robot's GCS-lost failsafe)
    for link, status in ((links.intruder, mav.MAV_STATE_CRITICAL), (links.gcs, 0)):
        link.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, status)
    deadline = time.monotonic() + 5.0
    while (frame := links.robot.recv(0.1)) is None:
        assert time.monotonic() < deadline
    assert frame.msg.get_type() == "HEARTBEAT" and frame.signature is Signature.SIGNED
    assert frame.msg.system_status == 0  # the signed one
    assert links.robot.recv(0.3) is None  # the intruder's is dropped, whichever came first
    assert links.robot.signature_counts[GCS_SYSID] == {Signature.UNSIGNED: 1, Signature.SIGNED: 1}
