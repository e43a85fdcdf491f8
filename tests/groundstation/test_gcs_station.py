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
