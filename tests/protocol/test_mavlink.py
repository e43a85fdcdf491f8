"""The MAVLink mapping and signed links, over real pymavlink UDP connections on loopback."""

from __future__ import annotations

import hashlib
import math
import socket
import time
from collections import Counter

import pytest
from helpers import free_port
from pymavlink.dialects.v20 import common as mav

from protocol.acoustic import Stage as AcousticStage
from protocol.mavlink import (
    COMMANDS,
    GCS_COMPID,
    GCS_SYSID,
    NAMED_VALUES,
    REFUSAL_RESULT,
    RESULT_ACCEPTED,
    ROBOT_COMPID,
    SENSOR_DEPTH,
    SENSOR_EKF,
    SENSOR_IMU,
    SENSOR_NAMES,
    SENSORS_ALL,
    STATUSTEXT_LEN,
    CustomMode,
    Event,
    NamedFloat,
    NamedInt,
    Refusal,
    Stage,
    alliance_text,
    base_mode,
    failed_sensors,
    failsafe_cleared_text,
    failsafe_text,
    heartbeat_fields,
    is_armed,
    locked_text,
    noticed_text,
    parse_status_text,
    refused_text,
    stage_of,
    stage_text,
    system_status,
)
from protocol.mission_key import KeyFileError, default_key
from protocol.transport import mavlink_link
from protocol.transport.mavlink_link import (
    SIGNING_EPOCH,
    Frame,
    Link,
    MavlinkPortError,
    Signature,
    check_command,
    open_link,
    send_ack,
    send_command,
    signing_timestamp,
)

KEY = default_key()
OTHER_KEY = bytes([0xA5]) * 32
TIMEOUT_S = 2.0


def recv_type(link: Link, kind: str, timeout: float = TIMEOUT_S) -> Frame:
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        frame = link.recv(remaining)
        if frame is not None and frame.msg.get_type() == kind:
            return frame
    raise AssertionError(f"no {kind} within {timeout} s")


def signing_time_of(raw: bytes) -> int:
    return int.from_bytes(raw[-12:-6], "little")


class Net:
    """A ground station on udpin, robot 1 on udpout to it, and whatever else a test opens."""

    def __init__(self) -> None:
        self.gcs_url = f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
        self._links: list[Link] = []

    def start(self) -> None:
        self.gcs = self.open(self.gcs_url, GCS_SYSID, GCS_COMPID, KEY, accept_unsigned=True)
        self.robot = self.open(self.robot_side_url, 1, ROBOT_COMPID, KEY)
        # The ground station learns where a robot is from its first datagram.
        self.robot.mav.heartbeat_send(**heartbeat_fields(Stage.IDLE, armed=False))
        recv_type(self.gcs, "HEARTBEAT")

    @property
    def robot_side_url(self) -> str:
        return "udpout:" + self.gcs_url.removeprefix("udpin:")

    @property
    def to_robot_url(self) -> str:
        """Where an intruder sends to reach robot 1 directly."""
        return f"udpout:127.0.0.1:{self.robot.conn.port.getsockname()[1]}"

    def open(self, *args: object, **kwargs: object) -> Link:
        link = open_link(*args, **kwargs)
        self._links.append(link)
        return link

    def close(self) -> None:
        for link in self._links:
            link.close()


@pytest.fixture
def net():
    n = Net()
    try:
        n.start()
        yield n
    finally:
        n.close()


# --- Live links ------------------------------------------------------------------------


def test_heartbeat_goes_out_as_signed_mavlink2(net):
    net.robot.mav.heartbeat_send(**heartbeat_fields(Stage.CRUISE, armed=True))
    frame = recv_type(net.gcs, "HEARTBEAT")

    assert frame.signature is Signature.SIGNED and frame.trusted
    raw = bytes(frame.msg.get_msgbuf())
    assert raw[0] == 0xFD  # MAVLink 2 magic
    assert raw[2] & mav.MAVLINK_IFLAG_SIGNED
    assert len(raw) == 10 + raw[1] + 2 + 13  # header, payload, CRC, signature block
    # The signature is SHA-256(key + frame up to the signature's hash)[:6]: made with our key.
    assert hashlib.sha256(KEY + raw[:-6]).digest()[:6] == raw[-6:]
    assert abs(signing_time_of(raw) - signing_timestamp()) < 5 * 100_000

    hb = frame.msg
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, ROBOT_COMPID)
    assert hb.type == mav.MAV_TYPE_SUBMARINE and hb.autopilot == mav.MAV_AUTOPILOT_GENERIC
    assert hb.custom_mode == Stage.CRUISE and stage_of(hb) is Stage.CRUISE
    assert is_armed(hb) and hb.system_status == mav.MAV_STATE_ACTIVE
    assert net.gcs.signature_counts[1] == Counter({Signature.SIGNED: 2})


def test_signing_timestamps_increase_per_frame(net):
    for _ in range(3):
        net.robot.mav.heartbeat_send(**heartbeat_fields(Stage.IDLE, armed=False))
    stamps = [
        signing_time_of(bytes(recv_type(net.gcs, "HEARTBEAT").msg.get_msgbuf())) for _ in range(3)
    ]
    assert stamps == sorted(set(stamps))


def test_quiet_link_keeps_its_signing_time_current(net):
    # pymavlink alone adds 1 per frame, so a link quiet for two minutes would sign with a
    # time the ground station rejects as a stale new stream (more than a minute old).
    robot = net.open(net.robot_side_url, 2, ROBOT_COMPID, KEY)
    robot.mav.signing.timestamp -= 120 * 100_000
    robot.mav.heartbeat_send(**heartbeat_fields(Stage.IDLE, armed=False))
    frame = recv_type(net.gcs, "HEARTBEAT")
    assert frame.msg.get_srcSystem() == 2 and frame.signature is Signature.SIGNED


def test_signed_command_is_accepted_and_acked(net):
    send_command(net.gcs, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    frame = recv_type(net.robot, "COMMAND_LONG")
    assert frame.signature is Signature.SIGNED
    assert check_command(frame) is None
    assert frame.msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM and frame.msg.param1 == 1

    send_ack(net.robot, frame.msg, RESULT_ACCEPTED)
    ack = recv_type(net.gcs, "COMMAND_ACK")
    assert ack.trusted
    assert ack.msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM
    assert ack.msg.result == mav.MAV_RESULT_ACCEPTED
    assert (ack.msg.target_system, ack.msg.target_component) == (GCS_SYSID, GCS_COMPID)


@pytest.mark.parametrize(
    ("key", "signature", "refusal"),
    [
        (None, Signature.UNSIGNED, Refusal.UNSIGNED),
        (OTHER_KEY, Signature.BAD, Refusal.BAD_SIGNATURE),
    ],
)
def test_unsigned_or_wrongly_signed_command_is_refused_with_ack(net, key, signature, refusal):
    intruder = net.open(net.to_robot_url, GCS_SYSID, GCS_COMPID, key, sign_outgoing=key is not None)
    send_command(intruder, 1, mav.MAV_CMD_MISSION_START)

    frame = recv_type(net.robot, "COMMAND_LONG")  # delivered, not dropped, so it can be refused
    assert bytes(frame.msg.get_msgbuf())[0] == 0xFD
    assert frame.signature is signature and not frame.trusted
    assert check_command(frame) is refusal
    result = REFUSAL_RESULT[refusal]
    assert result == mav.MAV_RESULT_DENIED

    send_ack(net.robot, frame.msg, result)
    status = refused_text(frame.msg.command, refusal)
    net.robot.mav.statustext_send(status.severity, status.text.encode())
    ack = recv_type(net.gcs, "COMMAND_ACK")
    assert (ack.msg.command, ack.msg.result) == (mav.MAV_CMD_MISSION_START, mav.MAV_RESULT_DENIED)
    text = recv_type(net.gcs, "STATUSTEXT").msg
    assert text.severity == mav.MAV_SEVERITY_WARNING
    assert parse_status_text(text.text) == (
        Event.REFUSED,
        {"command": mav.MAV_CMD_MISSION_START, "reason": refusal, "limit": ""},
    )


def test_replayed_command_is_refused(net):
    send_command(net.gcs, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    genuine = recv_type(net.robot, "COMMAND_LONG")
    assert genuine.trusted
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(bytes(genuine.msg.get_msgbuf()), net.robot.conn.port.getsockname())
    replay = recv_type(net.robot, "COMMAND_LONG")
    assert replay.signature is Signature.BAD
    assert check_command(replay) is Refusal.BAD_SIGNATURE


def test_forged_future_timestamp_does_not_lock_out_the_ground_station(net):
    # Same sysid, compid and link id as the ground station: the same signing stream.
    forger = net.open(net.to_robot_url, GCS_SYSID, GCS_COMPID, OTHER_KEY, link_id=0)
    forger.mav.signing.timestamp += 3600 * 100_000  # an hour ahead
    send_command(forger, 1, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert recv_type(net.robot, "COMMAND_LONG").signature is Signature.BAD

    send_command(net.gcs, 1, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert recv_type(net.robot, "COMMAND_LONG").signature is Signature.SIGNED


def test_robot_drops_untrusted_telemetry_but_counts_it(net):
    intruder = net.open(net.to_robot_url, GCS_SYSID, GCS_COMPID, None, sign_outgoing=False)
    intruder.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    send_command(intruder, 1, mav.MAV_CMD_MISSION_START)

    assert net.robot.recv(TIMEOUT_S).msg.get_type() == "COMMAND_LONG"  # heartbeat dropped
    assert net.robot.recv(0.1) is None
    assert net.robot.signature_counts[GCS_SYSID] == Counter({Signature.UNSIGNED: 2})


def test_robot_can_admit_chosen_unsigned_types(net):
    robot = net.open(net.robot_side_url, 2, ROBOT_COMPID, KEY, accept_unsigned={"HEARTBEAT"})
    robot.mav.heartbeat_send(**heartbeat_fields(Stage.IDLE, armed=False))
    recv_type(net.gcs, "HEARTBEAT")
    intruder = net.open(
        f"udpout:127.0.0.1:{robot.conn.port.getsockname()[1]}",
        GCS_SYSID,
        GCS_COMPID,
        None,
        sign_outgoing=False,
    )
    intruder.mav.system_time_send(0, 0)
    intruder.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    frame = robot.recv(TIMEOUT_S)
    assert frame.msg.get_type() == "HEARTBEAT" and frame.signature is Signature.UNSIGNED


def test_ground_station_tells_signed_unsigned_and_bad_robots_apart(net):
    unsigned = net.open(net.robot_side_url, 2, ROBOT_COMPID, None, sign_outgoing=False)
    wrong_key = net.open(net.robot_side_url, 3, ROBOT_COMPID, OTHER_KEY)
    for link in (net.robot, unsigned, wrong_key):
        link.mav.heartbeat_send(**heartbeat_fields(Stage.CRUISE, armed=True))
    seen = {}
    for _ in range(3):
        frame = recv_type(net.gcs, "HEARTBEAT")
        seen[frame.msg.get_srcSystem()] = frame.signature
    assert seen == {1: Signature.SIGNED, 2: Signature.UNSIGNED, 3: Signature.BAD}
    assert net.gcs.signature_counts[3] == Counter({Signature.BAD: 1})


def test_keyless_monitor_still_decodes_signed_telemetry(net):
    # What MAVProxy or QGroundControl without the key do: read signed frames unchecked.
    monitor = net.open(
        f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}",
        GCS_SYSID,
        GCS_COMPID,
        None,
        sign_outgoing=False,
        accept_unsigned=True,
    )
    robot = net.open("udpout:" + monitor.conn.address, 2, ROBOT_COMPID, KEY)
    robot.mav.heartbeat_send(**heartbeat_fields(Stage.CRUISE, armed=True))
    frame = recv_type(monitor, "HEARTBEAT")
    assert frame.signature is Signature.UNCHECKED and stage_of(frame.msg) is Stage.CRUISE


def test_robot_ignores_commands_for_others_and_takes_broadcasts(net):
    send_command(net.gcs, 7, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    send_command(net.gcs, 0, mav.MAV_CMD_MISSION_START)
    frame = recv_type(net.robot, "COMMAND_LONG")
    assert frame.msg.command == mav.MAV_CMD_MISSION_START and frame.trusted


def test_open_link_refuses_bad_arguments():
    url = f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
    with pytest.raises(ValueError, match="sysid"):
        open_link(url, 0, ROBOT_COMPID, KEY)
    with pytest.raises(ValueError, match="needs a key"):
        open_link(url, 1, ROBOT_COMPID, None)
    with pytest.raises(KeyFileError):
        open_link(url, 1, ROBOT_COMPID, b"short")


# --- The mapping -----------------------------------------------------------------------


def test_custom_mode_values():
    assert {s.name: s.value for s in Stage} == {
        "IDLE": 0,
        "CRUISE": 1,
        "ALLIANCE": 2,
        "CAPTURE": 3,
        "RETURN": 4,
        "FAILSAFE": 5,
    }
    assert len({int(s) for s in Stage}) == len(Stage)
    assert CustomMode is Stage is AcousticStage  # one stage enum for MAVLink and the modem


def test_heartbeat_modes_and_states():
    assert base_mode(False) == mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert base_mode(True) & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert system_status(Stage.IDLE, armed=True) == mav.MAV_STATE_STANDBY
    assert system_status(Stage.CRUISE, armed=False) == mav.MAV_STATE_STANDBY
    assert system_status(Stage.CAPTURE, armed=True) == mav.MAV_STATE_ACTIVE
    assert system_status(Stage.FAILSAFE, armed=False) == mav.MAV_STATE_CRITICAL


def test_named_value_names_fit_and_are_documented():
    names = [*NamedFloat, *NamedInt]
    assert all(len(n) <= 10 and n.isascii() for n in names)
    assert len(set(names)) == len(names)
    assert set(NAMED_VALUES) == set(names)


STATUS_CASES = [
    (stage_text(Stage.ALLIANCE), Event.STAGE, {"stage": Stage.ALLIANCE}),
    (noticed_text(3.64), Event.NOTICED, {"intensity": 3.6}),
    (alliance_text([12, 3, 5, 3]), Event.ALLIANCE, {"members": (3, 5, 12)}),
    (alliance_text(range(10, 22)), Event.ALLIANCE, {"members": tuple(range(10, 22))}),
    (locked_text((42.0, 53.04, -0.01)), Event.LOCKED, {"position": (42.0, 53.0, 0.0)}),
    (
        locked_text((-9999.9, 9999.9, 9999.9)),
        Event.LOCKED,
        {"position": (-9999.9, 9999.9, 9999.9)},
    ),
    (failsafe_text("ekf_diverged"), Event.FAILSAFE, {"name": "ekf_diverged"}),
    (failsafe_cleared_text("ekf_diverged"), Event.FAILSAFE_CLEARED, {"name": "ekf_diverged"}),
    (
        refused_text(mav.MAV_CMD_MISSION_START, Refusal.NOT_NOW),
        Event.REFUSED,
        {"command": mav.MAV_CMD_MISSION_START, "reason": Refusal.NOT_NOW, "limit": ""},
    ),
]


@pytest.mark.parametrize(("status", "event", "fields"), STATUS_CASES)
def test_status_texts_fit_and_round_trip(status, event, fields):
    assert len(status.text) <= STATUSTEXT_LEN
    assert parse_status_text(status.text) == (event, fields)
    assert mav.MAV_SEVERITY_EMERGENCY <= status.severity <= mav.MAV_SEVERITY_DEBUG


def test_status_texts_that_cannot_be_read_back_are_refused():
    with pytest.raises(ValueError):
        failsafe_text("two words")
    with pytest.raises(ValueError):
        alliance_text([])
    with pytest.raises(ValueError):
        alliance_text(range(100, 120))  # too long for 50 characters
    with pytest.raises(ValueError):
        noticed_text(math.nan)
    assert parse_status_text("PreArm: bad compass") is None
    assert parse_status_text("stage SLEEPING") is None


def test_sensor_bits_are_disjoint_and_decode():
    bits = list(SENSOR_NAMES)
    assert sum(bits) == SENSORS_ALL  # no bit used twice
    status = mav.MAVLink(None).sys_status_encode(
        SENSORS_ALL,
        SENSORS_ALL,
        SENSORS_ALL & ~SENSOR_EKF & ~mav.MAV_SYS_STATUS_SENSOR_3D_GYRO,
        0,
        0,
        -1,
        -1,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    assert sorted(failed_sensors(status)) == ["ekf", "imu"]
    assert SENSOR_IMU & mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL and SENSOR_DEPTH


def test_command_set_and_results():
    assert set(COMMANDS) == {
        mav.MAV_CMD_COMPONENT_ARM_DISARM,
        mav.MAV_CMD_MISSION_START,
        mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mav.MAV_CMD_DO_CHANGE_SPEED,
        mav.MAV_CMD_DO_SET_MODE,
        mav.MAV_CMD_REQUEST_MESSAGE,
        mav.MAV_CMD_SET_MESSAGE_INTERVAL,
        mav.MAV_CMD_GET_MESSAGE_INTERVAL,
        mav.MAV_CMD_GET_HOME_POSITION,
        mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    }
    assert set(REFUSAL_RESULT) == set(Refusal)
    assert REFUSAL_RESULT[Refusal.UNSUPPORTED] == mav.MAV_RESULT_UNSUPPORTED
    assert REFUSAL_RESULT[Refusal.NOT_NOW] == mav.MAV_RESULT_TEMPORARILY_REJECTED
    unknown = mav.MAVLink_command_long_message(
        1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0
    )
    unknown._header = mav.MAVLink_header(unknown.id, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    assert check_command(Frame(unknown, Signature.SIGNED)) is Refusal.UNSUPPORTED
    assert check_command(Frame(unknown, Signature.UNCHECKED)) is Refusal.BAD_SIGNATURE


def test_signing_timestamp_units():
    assert signing_timestamp(SIGNING_EPOCH) == 0
    assert signing_timestamp(SIGNING_EPOCH + 1.5) == 150_000
    assert signing_timestamp(0) == 0


# --- Attacks (issue 16) ----------------------------------------------------------------


@pytest.mark.security
def test_partial_headers_cost_only_their_own_datagrams(net):
    """A 23-byte datagram starting FD FF 01 (a header announcing 255 payload bytes) used to
    swallow the datagrams after it, and 30 a second starved the robot's MAVLink input."""
    robot_port = net.robot.conn.port.getsockname()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as flood:
        for i in range(30):
            flood.sendto(b"\xfd\xff\x01" + bytes(20), robot_port)
            send_command(net.gcs, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, i % 2)
    got = [recv_type(net.robot, "COMMAND_LONG") for _ in range(30)]
    assert all(f.trusted and check_command(f) is None for f in got)
    assert [f.msg.param1 for f in got] == [i % 2 for i in range(30)]
    assert net.robot.datagrams["no frame"] == 30


@pytest.mark.security
def test_a_robot_refuses_commands_from_anyone_but_the_ground_station(net):
    """Every robot holds the mission key; before, robot 2 could arm robot 1."""
    robot2 = net.open(net.to_robot_url, 2, ROBOT_COMPID, KEY)
    send_command(robot2, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    frame = recv_type(net.robot, "COMMAND_LONG")
    assert frame.trusted and check_command(frame) is Refusal.NOT_GCS
    assert REFUSAL_RESULT[Refusal.NOT_GCS] == mav.MAV_RESULT_DENIED
    assert len(refused_text(400, Refusal.NOT_GCS).text) <= STATUSTEXT_LEN


@pytest.mark.security
def test_a_captured_command_is_refused_by_a_robot_started_after_it(net):
    """pymavlink takes a new signing stream up to a minute old: a signed ARM captured
    before an agent started was accepted by it up to 59 s later."""
    send_command(net.gcs, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    captured = bytes(recv_type(net.robot, "COMMAND_LONG").msg.get_msgbuf())
    time.sleep(0.01)  # the restarted robot's link opens after the capture
    restarted = net.open(f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}", 1, ROBOT_COMPID, KEY)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(captured, restarted.conn.port.getsockname())
    replay = recv_type(restarted, "COMMAND_LONG")
    assert replay.signature is Signature.BAD and check_command(replay) is Refusal.BAD_SIGNATURE
    fresh = net.open(f"udpout:127.0.0.1:{restarted.conn.port.getsockname()[1]}",
                     GCS_SYSID, GCS_COMPID, KEY, link_id=1)  # fmt: skip
    send_command(fresh, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert recv_type(restarted, "COMMAND_LONG").trusted  # a stream begun since is taken


@pytest.mark.security
def test_a_second_listener_on_a_bound_port_is_refused(net):
    """mavutil binds with SO_REUSEADDR: a second ground station on the port started and
    took every datagram."""
    with pytest.raises(MavlinkPortError, match="is taken"):
        open_link(net.gcs_url, GCS_SYSID, GCS_COMPID, KEY)
    net.robot.mav.heartbeat_send(**heartbeat_fields(Stage.IDLE, armed=False))
    assert recv_type(net.gcs, "HEARTBEAT").trusted  # the first listener keeps its datagrams


@pytest.mark.security
def test_a_silent_peer_stops_getting_the_ground_stations_frames(monkeypatch):
    """One datagram to the ground station's port made pymavlink send that peer every frame
    after it, for ever."""
    monkeypatch.setattr(mavlink_link, "CLIENT_TIMEOUT_S", 0.5)
    url = f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
    with open_link(url, GCS_SYSID, GCS_COMPID, KEY, accept_unsigned=True) as gcs, \
         open_link("udpout:" + url.removeprefix("udpin:"), 1, ROBOT_COMPID, KEY) as robot, \
         socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:  # fmt: skip
        peer.settimeout(0.2)
        peer.sendto(b"hello", gcs.conn.port.getsockname())
        robot.mav.heartbeat_send(**heartbeat_fields(Stage.IDLE, armed=False))
        recv_type(gcs, "HEARTBEAT")

        def peer_hears() -> bool:
            gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            try:
                while True:
                    peer.recvfrom(300)
                    return True
            except TimeoutError:
                return False

        assert peer_hears()
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # the robot stays in touch, the peer does not
            robot.mav.heartbeat_send(**heartbeat_fields(Stage.IDLE, armed=False))
            gcs.recv(0.05)
        assert not peer_hears()
        assert recv_type(robot, "HEARTBEAT").msg.get_srcSystem() == GCS_SYSID
