"""groundstation.monitor: per-robot state from MAVLink frames, without I/O."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mav

from groundstation.commands import parse_command
from groundstation.monitor import Monitor
from protocol import mavlink as mp
from protocol.acoustic import Stage
from protocol.transport.mavlink_link import Signature

S = Signature.SIGNED


class Robot:
    """Encodes frames as one robot would send them, with its own sequence numbers."""

    def __init__(self, sysid: int):
        self.enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=mp.ROBOT_COMPID)

    def frame(self, name: str, *args, seq: int | None = None):
        if seq is not None:
            self.enc.seq = seq
        buf = getattr(self.enc, name + "_encode")(*args).pack(self.enc)
        self.enc.seq = (self.enc.seq + 1) % 256
        return mav.MAVLink(None).decode(bytearray(buf))

    def heartbeat(self, stage=Stage.IDLE, armed=False, **kw):
        f = mp.heartbeat_fields(stage, armed)
        return self.frame("heartbeat", f["type"], f["autopilot"], f["base_mode"],
                          f["custom_mode"], f["system_status"], **kw)  # fmt: skip

    def text(self, st: mp.StatusText):
        return self.frame("statustext", st.severity, st.text.encode())


def kinds(events):
    return [e.kind for e in events]


def test_link_lost_after_five_seconds_of_silence_and_back():
    m, r = Monitor(), Robot(3)
    assert kinds(m.feed(100.0, r.heartbeat(), S)) == ["appeared", "stage"]
    assert m.robots[3].link_state() == "up"
    assert m.tick(104.9) == []
    m.feed(105.0, r.frame("attitude", 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), S)  # not a heartbeat
    lost = m.tick(105.1)
    assert kinds(lost) == ["lost"] and m.robots[3].lost
    assert lost[0].fields == {"heartbeat_age_s": 5.1}
    assert m.tick(106.0) == []  # said once
    assert kinds(m.feed(112.0, r.heartbeat(), S)) == ["back"]
    assert m.robots[3].link_state() == "up"
    assert m.robots[3].max_heartbeat_gap == pytest.approx(12.0)
    assert m.robots[3].heartbeats == 2


def test_packet_loss_from_sequence_gaps_with_wrap():
    m, r = Monitor(), Robot(1)
    m.feed(0.0, r.heartbeat(seq=250), S)
    for seq in (251, 252, 255):  # 253, 254 missing
        m.feed(0.1, r.heartbeat(seq=seq), S)
    for seq in (0, 3):  # wraps 255 -> 0; 1, 2 missing
        m.feed(0.2, r.heartbeat(seq=seq), S)
    robot = m.robots[1]
    assert (robot.received, robot.missed) == (6, 4)
    assert robot.loss_pct == pytest.approx(40.0)
    other = Robot(2)  # counted per sysid
    m.feed(0.3, other.heartbeat(seq=7), S)
    assert m.robots[2].missed == 0


def test_stage_and_armed_from_heartbeat():
    m, r = Monitor(), Robot(1)
    m.feed(0.0, r.heartbeat(Stage.IDLE), S)
    ev = m.feed(1.0, r.heartbeat(Stage.CAPTURE, armed=True), S)
    assert kinds(ev) == ["stage"] and ev[0].fields == {"stage": "CAPTURE"}
    robot = m.robots[1]
    assert robot.stage is Stage.CAPTURE and robot.armed
    assert [s for _, s in robot.stages] == [Stage.IDLE, Stage.CAPTURE]
    assert m.feed(2.0, r.heartbeat(Stage.CAPTURE, armed=True), S) == []


def test_status_texts_become_events_targets_and_failsafes():
    m, r = Monitor(), Robot(4)
    m.feed(0.0, r.frame("local_position_ned", 0, 40.0, 50.0, 10.0, 0.0, 0.0, 0.0), S)
    assert m.robots[4].position == (40.0, 50.0, 10.0)
    ev = m.feed(1.0, r.text(mp.noticed_text(3.6)), S)
    assert kinds(ev) == ["noticed"] and ev[0].fields == {"intensity": 3.6}
    ev = m.feed(2.0, r.text(mp.locked_text((42.0, 53.0, 10.0))), S)
    assert ev[0].fields == {"position": [42.0, 53.0, 10.0]}
    assert [(t.locked, t.sysid) for t in m.targets] == [(False, 4), (True, 4)]
    assert m.targets[1].position == (42.0, 53.0, 10.0)
    m.feed(3.0, r.text(mp.failsafe_text("ekf_diverged")), S)
    assert m.robots[4].failsafes == {"ekf_diverged"}
    m.feed(4.0, r.text(mp.failsafe_cleared_text("ekf_diverged")), S)
    assert m.robots[4].failsafes == set()
    ev = m.feed(5.0, r.text(mp.stage_text(Stage.RETURN)), S)
    assert m.robots[4].stage is Stage.RETURN and ev[0].fields == {"stage": "RETURN"}
    ev = m.feed(6.0, r.text(mp.refused_text(300, mp.Refusal.NOT_NOW)), S)
    assert ev[0].kind == "refused" and ev[0].fields["reason"] == "not now"
    assert kinds(m.feed(7.0, r.text(mp.StatusText(6, "hello")), S)) == ["text"]


def test_failed_sensors_and_acks():
    m, r = Monitor(), Robot(1)
    healthy = mp.SENSORS_ALL & ~mp.SENSOR_DEPTH
    ev = m.feed(0.0, r.frame("sys_status", mp.SENSORS_ALL, mp.SENSORS_ALL, healthy,
                             0, 0, -1, -1, 0, 0, 0, 0, 0, 0), S)  # fmt: skip
    assert kinds(ev[1:]) == ["health"] and m.robots[1].failed == ["depth"]
    ev = m.feed(1.0, r.frame("command_ack", mav.MAV_CMD_MISSION_START,
                             mav.MAV_RESULT_TEMPORARILY_REJECTED), S)  # fmt: skip
    assert ev[0].fields == {"command": 300, "result": "TEMPORARILY_REJECTED"}
    assert m.robots[1].last_ack == "MISSION_START TEMPORARILY_REJECTED"


def test_unsigned_and_bad_signatures_are_recorded():
    m, r = Monitor(), Robot(2)
    assert kinds(m.feed(0.0, r.heartbeat(), S)) == ["appeared", "stage"]  # signed: no news
    ev = m.feed(1.0, r.heartbeat(), Signature.UNSIGNED)
    assert kinds(ev) == ["signature"] and m.robots[2].signature is Signature.UNSIGNED
    ev = m.feed(2.0, r.heartbeat(), Signature.BAD)
    assert ev[0].fields == {"signature": "bad"}
    assert m.robots[2].as_json(2.0)["signature"] == "bad"
    assert m.robots[2].signatures == {S: 1, Signature.UNSIGNED: 1, Signature.BAD: 1}
    assert m.robots[2].stage is not None and m.untrusted == {2: {Signature.UNSIGNED: 1,
                                                                 Signature.BAD: 1}}  # fmt: skip


def test_frames_not_signed_with_the_mission_key_stay_out_of_the_picture():
    """Issue 16: unsigned HEARTBEAT and STATUSTEXT frames put a phantom robot 99 and a fake
    lock into the station."""
    m, phantom = Monitor(), Robot(99)
    ev = m.feed(0.0, phantom.heartbeat(), Signature.UNSIGNED)
    assert kinds(ev) == ["untrusted"] and "left out: unsigned" in ev[0].text
    locked = mp.locked_text((42.0, 53.0, 10.0))
    ev = m.feed(0.5, phantom.frame("statustext", locked.severity, locked.text.encode()),
                Signature.UNSIGNED)  # fmt: skip
    assert ev == [] and m.robots == {} and m.targets == []  # noted once, then counted
    m.feed(1.0, phantom.heartbeat(), Signature.BAD)
    assert m.untrusted == {99: {Signature.UNSIGNED: 2, Signature.BAD: 1}}
    assert m.tick(30.0) == []  # nothing to lose either


def test_ground_station_frames_are_not_robots():
    m = Monitor()
    assert m.feed(0.0, Robot(mp.GCS_SYSID).heartbeat(), S) == []
    assert m.robots == {}


@pytest.mark.parametrize(
    ("line", "target", "command", "params"),
    [
        ("arm 1", 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)),
        ("disarm all", 0, mav.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,)),
        ("start all", 0, mav.MAV_CMD_MISSION_START, ()),
        ("ABORT 2", 2, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()),
        ("return all", 0, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()),
        ("speed 3 0.4", 3, mav.MAV_CMD_DO_CHANGE_SPEED, (0.0, 0.4)),
    ],
)
def test_command_lines(line, target, command, params):
    c = parse_command(line)
    assert (c.target, c.command, c.params) == (target, command, params)


@pytest.mark.parametrize("line", ["", "fly 1", "arm", "arm 0", "arm 255", "arm x", "speed 1 -1"])
def test_bad_command_lines(line):
    with pytest.raises(ValueError):
        parse_command(line)


def test_a_command_no_ack_answers_is_reported_once_after_the_timeout():
    from groundstation.monitor import ACK_TIMEOUT_S

    m, r1, r2 = Monitor(), Robot(1), Robot(2)
    m.feed(0.0, r1.heartbeat(), S)
    m.feed(0.0, r2.heartbeat(), S)
    arm = mav.MAV_CMD_COMPONENT_ARM_DISARM
    assert m.expect_ack(1.0, 0, arm) == [1, 2]  # "all": every robot not lost
    m.feed(1.2, r1.frame("command_ack", arm, mav.MAV_RESULT_ACCEPTED), S)
    assert m.tick(1.0 + ACK_TIMEOUT_S - 0.1) == []
    late = [e for e in m.tick(1.0 + ACK_TIMEOUT_S + 0.1) if e.kind == "no_ack"]
    assert [(e.sysid, e.text) for e in late] == [(2, "no ACK for COMPONENT_ARM_DISARM in 3 s")]
    assert not [e for e in m.tick(10.0) if e.kind == "no_ack"]  # said once


def test_battery_and_depth_from_sys_status_and_position():
    m, r = Monitor(), Robot(4)
    m.feed(0.0, r.heartbeat(), S)
    status = r.frame("sys_status", mp.SENSORS_ALL, mp.SENSORS_ALL, mp.HEALTH_ALL, 0, 12400, -1,
                     -1, 0, 0, 0, 0, 0, 0)  # fmt: skip
    m.feed(0.1, status, S)
    m.feed(0.2, r.frame("local_position_ned", 0, 1.0, 2.0, 7.5, 0.0, 0.0, 0.0), S)
    robot = m.robots[4]
    assert robot.battery_v == 12.4 and robot.depth == 7.5 and robot.failed == []
    assert robot.as_json(0.3)["battery_v"] == 12.4


def test_ten_hours_of_telemetry_keep_the_monitor_the_same_size():
    m, r = Monitor(), Robot(1)
    hb = r.heartbeat()
    pos = r.frame("local_position_ned", 0, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
    for k in range(10 * 3600 * 4):  # 4 Hz positions, a heartbeat a second, for 10 hours
        t = k / 4
        m.feed(t, pos, S)
        if k % 4 == 0:
            m.feed(t, hb, S)
            m.note(t, 1, "text", "a text a second")
    robot = m.robots[1]
    assert len(robot.track) <= 4096 and robot.track.t[-1] > 9.9 * 3600
    assert len(m.log) == 2000 and m.counts["text"] == 36000
    assert robot.heartbeats == 36000 and robot.max_heartbeat_gap == pytest.approx(1.0)
