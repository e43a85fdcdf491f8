"""The ground station's I/O shell in-process, against a robot's real MAVLink driver."""

from __future__ import annotations

import socket
import threading
import time

from helpers import free_port

from firmware_py.drivers.mavlink_io import MavlinkIO
from groundstation import station as station_module
from groundstation.station import Station
from protocol.acoustic import Stage
from protocol.mission_key import write_key


def test_a_robot_hears_the_station_as_soon_as_it_appears(tmp_path, monkeypatch):
    # Its ground-station failsafe arms only once it has heard the station, so a robot must
    # not wait for the station's next once-a-second heartbeat to learn of it. With the
    # regular beat a minute apart, only the greeting can reach it within the deadline.
    monkeypatch.setattr(station_module, "HEARTBEAT_PERIOD_S", 60.0)
    key = write_key(tmp_path / "mission.key")
    port = free_port(socket.SOCK_DGRAM)
    station = Station(f"udpin:127.0.0.1:{port}", key)
    beats: list[float] = []
    first_beat = threading.Event()

    def on_loop(t: float, beat: bool) -> None:
        if beat:
            beats.append(t)
            first_beat.set()

    runner = threading.Thread(target=station.run, args=(lambda ev: None, on_loop), daemon=True)
    runner.start()
    robot = MavlinkIO(f"udpout:127.0.0.1:{port}", 1, key)
    try:
        assert first_beat.wait(10)  # the station's first beat went out to nobody
        robot.heartbeat(Stage.IDLE, armed=False)
        deadline = time.monotonic() + 5.0
        while robot.last_gcs_heartbeat is None and time.monotonic() < deadline:
            robot.poll(lambda msg: None)
            time.sleep(0.01)
        assert robot.last_gcs_heartbeat is not None, "the robot never heard the station"
        assert len(beats) == 1
    finally:
        station.stop.set()
        runner.join(5)
        station.close()
        robot.close()


def test_forwarding_is_two_way_signed_only_and_the_tlog_has_both_directions(tmp_path):
    """A GCS on an --out sees the robot's frames; its signed command reaches the robot and
    the robot's ACK comes back to it; its unsigned PARAM_REQUEST_LIST stays at the station
    with a text to say so; the tlog holds the robot's frames, the station's own heartbeat
    and the forwarded command."""
    from pymavlink import mavutil

    from protocol import mavlink as mp
    from protocol.transport.mavlink_link import open_link, send_command

    key = write_key(tmp_path / "mission.key")
    port, fwd = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    third = open_link(f"udpin:127.0.0.1:{fwd}", mp.GCS_SYSID, 230, key, accept_unsigned=True,
                      router=True)  # fmt: skip
    station = Station(f"udpin:127.0.0.1:{port}", key, [f"udpout:127.0.0.1:{fwd}"],
                      tmp_path / "run.tlog")  # fmt: skip
    runner = threading.Thread(target=station.run, args=(lambda ev: None,), daemon=True)
    runner.start()
    robot = MavlinkIO(f"udpout:127.0.0.1:{port}", 1, key)
    commands: list[int] = []

    def handle(msg):
        commands.append(msg.command)

    def until(pred, timeout=5.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            robot.heartbeat(Stage.IDLE, armed=False)
            robot.poll(handle)
            while (f := third.recv(0.02)) is not None:
                got.append(f)
            if pred():
                return True
        return False

    got: list = []
    try:
        assert until(lambda: any(f.msg.get_type() == "HEARTBEAT" for f in got))
        send_command(third, 1, mp.mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert until(lambda: any(f.msg.get_type() == "COMMAND_ACK" for f in got))
        assert commands == [mp.mav.MAV_CMD_COMPONENT_ARM_DISARM]
        ack = next(f.msg for f in got if f.msg.get_type() == "COMMAND_ACK")
        assert (ack.get_srcSystem(), ack.target_component) == (1, 230)  # the robot's answer
        third.conn.mav.signing.sign_outgoing = False
        third.mav.param_request_list_send(1, 1)
        assert until(lambda: any(f.msg.get_type() == "STATUSTEXT" for f in got))
        text = next(f.msg.text for f in got if f.msg.get_type() == "STATUSTEXT")
        assert text == station_module.REFUSED_TEXT
        assert station.forwarded["refused: unsigned"] == 1
    finally:
        station.stop.set()
        runner.join(5)
        station.close()
        robot.close()
        third.close()
    log = mavutil.mavlink_connection(str(tmp_path / "run.tlog"))
    seen = set()
    while (msg := log.recv_msg()) is not None:
        seen.add((msg.get_srcSystem(), msg.get_type()))
    assert {(1, "HEARTBEAT"), (1, "COMMAND_ACK"), (255, "HEARTBEAT"), (255, "COMMAND_LONG")} <= seen


def test_a_command_to_a_robot_never_heard_is_not_sent_and_says_so(tmp_path):
    key = write_key(tmp_path / "mission.key")
    station = Station(f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}", key)
    try:
        ev = station._command(0.0, "arm 7")
        assert (
            ev.kind == "error" and ev.text == "arm: no robot 7 heard (robots: none yet); not sent"
        )
        assert station.monitor.pending == {}
        ev = station._command(0.0, "arm all")  # to everyone heard: nobody yet, nothing pending
        assert ev.kind == "command" and station.monitor.pending == {}
    finally:
        station.close()
