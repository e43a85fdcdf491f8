"""``asr-swarm agent`` against the real sim bridge, over Zenoh and the asr_zenoh CAN bus;
MAVLink commands, signing and the ground-station-loss failsafe."""

from __future__ import annotations

import signal
import socket
import time

import numpy as np
import pytest
from helpers import (
    ONE_ROBOT,
    Processes,
    free_port,
    mesh_endpoint,
    robots_toml,
    small_scenario,
    truth_listener,
)
from pymavlink.mavextra import distance_lat_lon

from protocol import mavlink as mp
from protocol.geodesy import to_geodetic
from protocol.mission_key import write_key
from protocol.scenario import parse_scenario
from protocol.transport.mavlink_link import open_link, send_command


@pytest.fixture
def procs():
    ps = Processes()
    yield ps
    ps.stop()


def test_agent_reaches_a_goal_in_lockstep(tmp_path, procs):
    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = mesh_endpoint()
    goal = np.array([62.0, 44.0, 26.0])  # 15.6 m away, deeper
    procs.start("sim", "--scenario", str(sc), "--listen", ep, "--lockstep", "--speedup", "max",
                "--duration", "120")  # fmt: skip
    session, _, seen = truth_listener(ep)
    procs.start("agent", "--scenario", str(sc), "--id", "1", "--connect", ep, "--gcs", "none",
                "--goto", ",".join(map(str, goal)))  # fmt: skip
    try:
        deadline = time.monotonic() + 150
        while (not seen or seen[-1].t < 119.0) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert seen and seen[-1].t >= 119.0, "the lockstep mission did not run to its end"
        track = [(t.t, np.array(t.position_m)) for t in seen]
        arrived = [t for t, p in track if np.linalg.norm(p - goal) < 1.0]
        assert arrived, f"closest {min(np.linalg.norm(p - goal) for _, p in track):.2f} m"
        assert arrived[0] < 90.0  # 15.6 m at 0.5 m/s is 31 s; allow for the start
        final = track[-1][1]
        assert np.linalg.norm(final - goal) < 1.0  # and it stays there
        speeds = [np.linalg.norm(t.velocity_m_s) for t in seen]
        assert max(speeds) < 0.5 * 1.25
    finally:
        session.close()
    errs = procs.stop()
    assert not any("Traceback" in e for e in errs), errs


def gcs_link(port: int, key: bytes | None):
    return open_link(f"udpin:127.0.0.1:{port}", mp.GCS_SYSID, mp.GCS_COMPID, key,
                     sign_outgoing=key is not None, accept_unsigned=True)  # fmt: skip


def wait_for(link, kind: str, timeout: float, pred=lambda m: True):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        f = link.recv(0.1)
        if f is not None and f.msg.get_type() == kind and pred(f.msg):
            return f
    return None


@pytest.fixture
def robot_and_gcs(tmp_path, procs):
    """Start the sim and robot 1's agent with a mission key; returns a function that
    starts them (with extra agent flags) and gives the ground station's signed link."""
    links = []

    def start(*agent_flags: str):
        sc = tmp_path / "one.toml"
        sc.write_text(ONE_ROBOT)
        keyfile = tmp_path / "mission.key"
        key = write_key(keyfile)
        ep = mesh_endpoint()
        port = free_port(socket.SOCK_DGRAM)
        procs.start("sim", "--scenario", str(sc), "--listen", ep, "--duration", "120",
                    "--key", str(keyfile))  # fmt: skip
        link = gcs_link(port, key)
        links.append(link)
        procs.start("agent", "--scenario", str(sc), "--id", "1", "--connect", ep,
                    "--gcs", f"udpout:127.0.0.1:{port}", "--key", str(keyfile),
                    *agent_flags)  # fmt: skip
        return link

    yield start
    for link in links:
        link.close()


def test_commands_signed_accepted_unsigned_refused(robot_and_gcs):
    signed = robot_and_gcs()
    hb = wait_for(signed, "HEARTBEAT", 30, lambda m: m.get_srcSystem() == 1)
    assert hb is not None and hb.trusted
    assert hb.msg.type == mp.MAV_TYPE
    arm = mp.mav.MAV_CMD_COMPONENT_ARM_DISARM
    # unsigned: sent through a keyless link on the same port
    signed.conn.mav.signing.sign_outgoing = False
    send_command(signed, 1, arm, 1.0)
    ack = wait_for(signed, "COMMAND_ACK", 10, lambda m: m.command == arm)
    assert ack is not None and ack.msg.result == mp.mav.MAV_RESULT_DENIED
    hb = wait_for(signed, "HEARTBEAT", 5, lambda m: m.get_srcSystem() == 1)
    assert not mp.is_armed(hb.msg)
    signed.conn.mav.signing.sign_outgoing = True
    send_command(signed, 1, arm, 1.0)
    ack = wait_for(signed, "COMMAND_ACK", 10, lambda m: m.command == arm)
    assert ack is not None and ack.msg.result == mp.mav.MAV_RESULT_ACCEPTED
    hb = wait_for(signed, "HEARTBEAT", 5, lambda m: m.get_srcSystem() == 1 and mp.is_armed(m))
    assert hb is not None
    # signed with another key: refused too
    signed.conn.mav.signing.secret_key = bytes(32)
    send_command(signed, 1, arm, 0.0)
    ack = wait_for(signed, "COMMAND_ACK", 10, lambda m: m.command == arm)
    assert ack is not None and ack.msg.result == mp.mav.MAV_RESULT_DENIED
    hb = wait_for(signed, "HEARTBEAT", 5, lambda m: m.get_srcSystem() == 1)
    assert mp.is_armed(hb.msg)  # the disarm was not executed


def agent_clock_s(link, until, timeout: float):
    """Read the robot's frames until ``until(msg)``: (that frame, the robot's own clock in
    s, from the last LOCAL_POSITION_NED before it); (None, clock) at the timeout."""
    t_agent, deadline = None, time.monotonic() + timeout
    while time.monotonic() < deadline:
        f = link.recv(0.05)
        if f is None or f.msg.get_srcSystem() != 1:
            continue
        if f.msg.get_type() == "LOCAL_POSITION_NED":
            t_agent = f.msg.time_boot_ms / 1000
        elif until(f.msg):
            return f, t_agent
    return None, t_agent


def test_ground_station_loss_failsafe_fires_at_five_seconds(robot_and_gcs):
    gcs = robot_and_gcs("--autostart")
    assert wait_for(gcs, "HEARTBEAT", 30, lambda m: m.get_srcSystem() == 1)
    for _ in range(3):  # the ground station is heard for a while
        gcs.mav.heartbeat_send(mp.mav.MAV_TYPE_GCS, mp.mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        time.sleep(0.5)
    # the robot's clock just before the last heartbeat: what it reads when it hears it is later
    _, before = agent_clock_s(gcs, lambda m: False, 0.3)
    gcs.mav.heartbeat_send(mp.mav.MAV_TYPE_GCS, mp.mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    last = time.monotonic()
    text, at = agent_clock_s(gcs, lambda m: m.get_type() == "STATUSTEXT" and "gcs_lost" in m.text,
                             15)  # fmt: skip
    assert text is not None and "failsafe" in text.msg.text
    # never before 5 s of silence: this test cannot see the text before the robot sends it
    assert time.monotonic() - last >= 4.9
    # and not much after, on the robot's own clock (which a realtime sim keeps at or behind
    # the wall's, so a slow sim cannot stretch it, nor can this test's reading late): 5 s,
    # plus up to a 10 Hz task period each to hear the heartbeat, to judge the rule and to
    # send the text, a 5 Hz one between position reports, and the loops' lateness
    assert before is not None and at is not None
    assert at - before <= 6.0, (before, at)


def test_sim_lost_trips_when_the_sim_freezes_and_clears_or_ends_the_agent(tmp_path, procs):
    """Issue 16: when the sim died no rule tripped and the agents neither ended nor
    surfaced. Robot 1 holds (waits for the ticks), robot 2 surfaces (ends, exit 3)."""
    sc = tmp_path / "two.toml"
    sc.write_text(small_scenario(robots_toml((50.0, 50.0, 20.0), (40.0, 60.0, 20.0)),
                                 extra="\n[failsafe]\nsim_lost_timeout_s = 1.0\n"))  # fmt: skip
    ep = mesh_endpoint()
    port = free_port(socket.SOCK_DGRAM)
    keyfile = tmp_path / "mission.key"
    key = write_key(keyfile)
    gcs = gcs_link(port, key)
    try:
        sim = procs.start("sim", "--scenario", str(sc), "--listen", ep, "--duration", "300",
                          "--key", str(keyfile))  # fmt: skip
        agents = {
            i: procs.start(
                "agent",
                "--scenario",
                str(sc),
                "--id",
                str(i),
                "--connect",
                ep,
                "--key",
                str(keyfile),
                "--gcs",
                f"udpout:127.0.0.1:{port}",
                "--sim-loss",
                loss,
            )
            for i, loss in ((1, "hold"), (2, "surface"))
        }
        for i in agents:
            assert wait_for(gcs, "HEARTBEAT", 60, lambda m, i=i: m.get_srcSystem() == i), i

        def text(i: int, says: str, timeout: float):
            return wait_for(gcs, "STATUSTEXT", timeout,
                            lambda m: m.get_srcSystem() == i and m.text == says)  # fmt: skip

        sim.send_signal(signal.SIGSTOP)  # the sim frozen: no tick, not even a repeat
        try:
            # sent by the watchdog itself: the loop that sends texts waits for ticks
            assert text(1, "failsafe sim_lost", 10.0) is not None
            assert agents[2].wait(timeout=15) == 3
            assert "no tick from the sim" in agents[2].stderr.read()
            assert agents[1].poll() is None  # it holds
        finally:
            sim.send_signal(signal.SIGCONT)
        assert text(1, "failsafe sim_lost cleared", 10.0) is not None
        assert wait_for(gcs, "HEARTBEAT", 5, lambda m: m.get_srcSystem() == 1) is not None
    finally:
        gcs.close()


def test_sys_status_the_named_values_and_the_global_position_are_sent(robot_and_gcs):
    """Issue 17: SYS_STATUS said 0 V while the ESCs reported about 12.4 V on the bus, and
    four documented NAMED_VALUE names (fitness, intensity, alliance, iter) were never sent."""
    from sim_bridge.world.esc import BATTERY_RESISTANCE_OHM, BATTERY_V

    gcs = robot_and_gcs("--autostart")
    ok = wait_for(gcs, "SYS_STATUS", 60, lambda m: m.get_srcSystem() == 1 and m.voltage_battery
                  != 0xFFFF)  # fmt: skip
    assert ok is not None, "no SYS_STATUS with the bus voltage"
    volts, amps = ok.msg.voltage_battery / 1000, ok.msg.current_battery / 100
    assert 0.0 <= amps < 50.0
    # the ESC's model: the battery less its resistance times the jets' current
    assert BATTERY_V - BATTERY_RESISTANCE_OHM * 200.0 < volts <= BATTERY_V
    names: set[str] = set()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and len(names) < len(mp.NAMED_VALUES):
        f = gcs.recv(0.1)
        if f is not None and f.msg.get_type() in ("NAMED_VALUE_FLOAT", "NAMED_VALUE_INT"):
            names.add(f.msg.name)
    assert names == {n.value for n in mp.NAMED_VALUES}

    # a map can place it: GLOBAL_POSITION_INT from the EKF, HOME_POSITION at its launch
    # point (50, 50, 20) and GPS_GLOBAL_ORIGIN at the world's corner, both at sea level
    origin = parse_scenario(ONE_ROBOT).world.origin_deg
    home = to_geodetic(origin, (50.0, 50.0, 20.0))
    seen = {}
    deadline = time.monotonic() + 20
    kinds = ("GLOBAL_POSITION_INT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN")
    while time.monotonic() < deadline and len(seen) < len(kinds):
        f = gcs.recv(0.1)
        if f is not None and f.msg.get_type() in kinds and f.msg.get_srcSystem() == 1:
            seen[f.msg.get_type()] = f.msg
    assert set(seen) == set(kinds)
    assert (seen["GPS_GLOBAL_ORIGIN"].latitude, seen["GPS_GLOBAL_ORIGIN"].longitude) == (
        round(origin[0] * 1e7), round(origin[1] * 1e7))  # fmt: skip
    assert (seen["HOME_POSITION"].latitude, seen["HOME_POSITION"].altitude) == (
        round(home[0] * 1e7), -20000)  # fmt: skip
    gp = seen["GLOBAL_POSITION_INT"]
    assert distance_lat_lon(gp.lat / 1e7, gp.lon / 1e7, home[0], home[1]) < 20.0
    assert gp.alt < 0 and gp.relative_alt == gp.alt  # under water: below sea level
