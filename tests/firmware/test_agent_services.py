"""The agent's MAVLink services over a real signed link to an in-process agent: the PARAM
protocol (list, read, set live, refused sets answered, persisted), AUTOPILOT_VERSION,
REQUEST_MESSAGE, SET/GET_MESSAGE_INTERVAL, the read-only mission, TIMESYNC, modes, the
new telemetry (BATTERY_STATUS, VFR_HUD, SYSTEM_TIME), and refusal texts rate-limited."""

from __future__ import annotations

import math

import can
import pytest
from helpers import SCENARIOS
from linked_agent import LinkedAgent, of_type

from firmware_py.agent_cli import read_params, with_params
from firmware_py.telemetry import IntervalError, Streams
from protocol import mavlink as mp
from protocol import messages as m
from protocol import params as P
from protocol import thrusters
from protocol.acoustic import Stage
from protocol.errors import InputError
from protocol.scenario import load_scenario
from protocol.transport.mavlink_link import open_link, send_command

mav = mp.mav
KEY = LinkedAgent.KEY


@pytest.fixture
def robot():
    r = LinkedAgent()
    yield r
    r.close()


def param_values(got):
    return [m for m in got if m.get_type() == "PARAM_VALUE"]


def texts(got):
    return [m.text for m in got if m.get_type() == "STATUSTEXT"]


def set_param(r, name, value, link=None):
    link = link or r.gcs
    send = lambda: link.mav.param_set_send(1, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32)  # noqa: E731
    done = lambda got: param_values(got) or any("refused" in t for t in texts(got))  # noqa: E731
    return r.exchange(send, done)


# ---------------------------------------------------------------- PARAM


def test_param_list_is_every_setting_with_its_scenario_value(robot):
    got = robot.exchange(
        lambda: robot.gcs.mav.param_request_list_send(1, 1),
        lambda got: len(param_values(got)) >= len(P.PARAMS),
    )
    values = {m.param_id: m for m in param_values(got)}
    assert len(values) == len(P.PARAMS) == 50
    assert {m.param_count for m in values.values()} == {50}
    assert sorted(m.param_index for m in values.values()) == list(range(50))
    sc = load_scenario(SCENARIOS / "paper.toml")
    assert values["SRCH_STEP_MAX"].param_value == pytest.approx(sc.search.step_max_m)
    assert values["SRCH_STEP_MAX"].param_type == mav.MAV_PARAM_TYPE_REAL32
    assert values["SRCH_ALLY_SIZE"].param_value == sc.search.alliance_size
    assert values["SRCH_ALLY_SIZE"].param_type == mav.MAV_PARAM_TYPE_INT32
    assert values["SRCH_LIMIT"].param_value == 0  # unset: the method's own
    assert values["FS_GCS_TIMEOUT"].param_value == sc.failsafe.gcs_lost_timeout_s


def test_param_read_by_name_and_by_index(robot):
    got = robot.exchange(
        lambda: robot.gcs.mav.param_request_read_send(1, 1, b"CTL_POS_BW", -1),
        of_type("PARAM_VALUE"),
    )
    (v,) = param_values(got)
    assert v.param_id == "CTL_POS_BW" and v.param_index == P.INDEX["CTL_POS_BW"]
    got = robot.exchange(
        lambda: robot.gcs.mav.param_request_read_send(1, 1, b"", 3), of_type("PARAM_VALUE")
    )
    assert param_values(got)[0].param_id == P.PARAMS[3].name


def test_param_set_is_live_answered_persisted_and_read_back_at_start(tmp_path):
    path = tmp_path / "robot1.parm"
    r = LinkedAgent(params_file=path)
    try:
        got = set_param(r, "CTL_POS_BW", 0.5)
        (v,) = param_values(got)
        assert (v.param_id, v.param_value) == ("CTL_POS_BW", 0.5)
        assert r.agent.controller.gains.position_bandwidth_rad_s == 0.5
        assert "param CTL_POS_BW = 0.5" in texts(got)
        set_param(r, "FS_GCS_TIMEOUT", 2.0)
        assert r.agent.failsafes.rules["gcs_lost"].timeout_s == 2.0
        set_param(r, "SRCH_BID_WIN", 40.0)
        assert r.agent.brain.prm.bid_window_s == 40.0  # above the modem's own floor
        assert r.agent.brain.alliances.prm.bid_window_s == 40.0
        got = set_param(r, "SRCH_CELL", 12.0)  # applies at the next start
        assert param_values(got)[0].param_value == 12.0
        assert r.agent.brain.prm.memory_cell_m != 12.0
        assert "param SRCH_CELL = 12 at start" in texts(got)
    finally:
        r.close()
    saved = read_params(path)
    assert saved == {"CTL_POS_BW": 0.5, "FS_GCS_TIMEOUT": 2.0, "SRCH_BID_WIN": 40.0,
                     "SRCH_CELL": 12.0}  # fmt: skip
    sc = with_params(load_scenario(SCENARIOS / "paper.toml"), saved, "f")
    assert sc.search.memory_cell_m == 12.0 and sc.control.position_bandwidth_rad_s == 0.5


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("SRCH_STEP_MAX", 3.0, "must be >= 6"),  # below SRCH_STEP_MIN: the scenario's check
        ("CTL_FORCE_FRAC", 1.5, "must be 0..1"),
        ("SRCH_ALLY_SIZE", 2.5, "must be whole"),
        ("FS_EKF_TIMEOUT", -1.0, "must be > 0"),
        ("FS_EKF_TIMEOUT", math.nan, "must be finite"),
        ("SRCH_PRESCREEN", 2.0, "must be -1, 0 or 1"),
    ],
)
def test_a_bad_param_set_is_answered_with_the_value_kept_and_a_reason(robot, name, value, reason):
    before = P.value_of(robot.agent.params.settings, P.BY_NAME[name])
    got = set_param(robot, name, value)
    (v,) = param_values(got)
    assert v.param_id == name and v.param_value == pytest.approx(before)
    assert f"param {name} refused: {reason}" in texts(got)
    assert P.value_of(robot.agent.params.settings, P.BY_NAME[name]) == before


def test_an_unknown_param_is_refused_and_nothing_answers_for_it(robot):
    got = set_param(robot, "NO_SUCH_PARAM", 1.0)
    assert param_values(got) == [] and "param NO_SUCH_PARAM refused: unknown" in texts(got)


def test_only_the_ground_station_may_set_a_param(robot):
    port = robot.mav.link.conn.port.getsockname()[1]  # the agent's own socket
    peer = open_link(f"udpout:127.0.0.1:{port}", 2, mp.ROBOT_COMPID, KEY)  # robot 2's key
    try:
        peer.mav.heartbeat_send(0, 0, 0, 0, 0)
        got = set_param(robot, "CTL_POS_BW", 0.9, link=peer)
    finally:
        peer.close()
    assert robot.agent.controller.gains.position_bandwidth_rad_s != 0.9
    assert any("refused: not the ground station" in t for t in texts(got)), texts(got)


# ---------------------------------------------------------------- messages


def test_autopilot_version_on_request_and_on_capabilities(robot):
    for cmd, p1 in ((mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                    (mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)):  # fmt: skip
        got = robot.exchange(lambda c=cmd, p=p1: send_command(robot.gcs, 1, c, p),
                             of_type("AUTOPILOT_VERSION"))  # fmt: skip
        (v,) = [m for m in got if m.get_type() == "AUTOPILOT_VERSION"]
        assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        assert v.uid == 1 and v.flight_sw_version >> 16 & 0xFF == 1  # 0.1.x
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [mav.MAV_RESULT_ACCEPTED]


def test_home_position_on_request(robot):
    got = robot.exchange(
        lambda: send_command(robot.gcs, 1, mav.MAV_CMD_GET_HOME_POSITION), of_type("HOME_POSITION")
    )
    home = next(m for m in got if m.get_type() == "HOME_POSITION")
    lat, lon = robot.agent.cfg.origin_deg
    assert abs(home.latitude / 1e7 - lat) < 0.01 and abs(home.longitude / 1e7 - lon) < 0.01


def count(r, kind, t0, t1, dt=0.1):
    n, t = 0, t0
    while t < t1 - 1e-9:
        r.agent._telemetry(t)
        while (f := r.gcs.recv(0.0 if n else 0.01)) is not None:
            n += f.msg.get_type() == kind
        t += dt
    while (f := r.gcs.recv(0.05)) is not None:
        n += f.msg.get_type() == kind
    return n


def test_set_message_interval_changes_a_stream_and_get_tells_it(robot):
    att = mav.MAVLINK_MSG_ID_ATTITUDE
    robot.exchange(lambda: None, lambda got: True, t=0.0)
    assert 9 <= count(robot, "ATTITUDE", 0.1, 2.1) <= 11  # 5 Hz by default
    assert robot.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, 1e6)[0] == mav.MAV_RESULT_ACCEPTED
    assert 2 <= count(robot, "ATTITUDE", 2.1, 5.1) <= 4  # 1 Hz
    got = robot.exchange(lambda: send_command(robot.gcs, 1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, att),
                         of_type("MESSAGE_INTERVAL"))  # fmt: skip
    iv = next(m for m in got if m.get_type() == "MESSAGE_INTERVAL")
    assert (iv.message_id, iv.interval_us) == (att, 1_000_000)
    assert robot.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1)[0] == mav.MAV_RESULT_ACCEPTED
    assert count(robot, "ATTITUDE", 5.1, 7.1) == 0
    assert robot.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0)[0] == mav.MAV_RESULT_ACCEPTED
    assert 9 <= count(robot, "ATTITUDE", 7.1, 9.1) <= 11  # the default again


@pytest.mark.parametrize(
    ("msg_id", "interval_us"),
    [(mav.MAVLINK_MSG_ID_ATTITUDE, 20_000), (mav.MAVLINK_MSG_ID_HEARTBEAT, 2e6), (60000, 1e6)],
    ids=["faster-than-the-task", "heartbeat-is-fixed", "no-such-message"],
)
def test_set_message_interval_refuses_what_it_cannot_keep(robot, msg_id, interval_us):
    result, _ = robot.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
    assert result == mav.MAV_RESULT_DENIED


def test_request_message_for_a_message_it_does_not_send_is_unsupported(robot):
    result, _ = robot.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_RAW_IMU)
    assert result == mav.MAV_RESULT_UNSUPPORTED


def test_streams_timetable():
    s = Streams(fastest_hz=10.0)
    assert set(s.due(0.0)) == set(mp.TELEMETRY_RATES_HZ) - {"HEARTBEAT"}  # all, at first
    assert s.due(0.05) == []
    s.set("ATTITUDE", 500_000)
    sent = [t for t in (i / 10 for i in range(1, 31)) if "ATTITUDE" in s.due(t)]
    assert len(sent) == 6  # 2 Hz over 3 s
    with pytest.raises(IntervalError):
        s.set("HEARTBEAT", 1e6)
    with pytest.raises(IntervalError):
        s.set("ATTITUDE", 50_000)
    assert s.interval_us("ATTITUDE") == 500_000 and s.interval_us("PARAM_VALUE") == 0


def test_battery_vfr_hud_and_system_time(robot):
    esc = can.Bus(interface="virtual", channel=robot.channel)
    try:
        esc.send(thrusters.encode(thrusters.EscHeartbeat(0, thrusters.EscState.STANDBY, 12.4)))
        robot.agent._can_in(0.0)
    finally:
        esc.shutdown()
    assert robot.agent.bus_voltage_v == pytest.approx(12.4, abs=0.05)
    kinds = ("BATTERY_STATUS", "VFR_HUD", "SYSTEM_TIME")
    got = robot.exchange(lambda: None, lambda got: all(of_type(k)(got) for k in kinds), t=3.0)
    bat = next(m for m in got if m.get_type() == "BATTERY_STATUS")
    assert bat.voltages[0] == pytest.approx(12400, abs=60) and bat.voltages[1] == 0xFFFF
    hud = next(m for m in got if m.get_type() == "VFR_HUD")
    assert hud.alt == pytest.approx(-robot.agent.ekf.position[2], abs=0.01)
    st = next(m for m in got if m.get_type() == "SYSTEM_TIME")
    assert st.time_boot_ms == 3000 and st.time_unix_usec > 1.7e15


# ---------------------------------------------------------------- mission, time, modes


def mission_count(r, mission_type=mav.MAV_MISSION_TYPE_MISSION):
    got = r.exchange(lambda: r.gcs.mav.mission_request_list_send(1, 1, mission_type),
                     of_type("MISSION_COUNT"))  # fmt: skip
    return next(m for m in got if m.get_type() == "MISSION_COUNT").count


def test_mission_is_empty_while_searching_and_uploads_are_refused(robot):
    assert mission_count(robot) == 0
    got = robot.exchange(lambda: robot.gcs.mav.mission_count_send(1, 1, 3), of_type("MISSION_ACK"))
    assert next(m for m in got if m.get_type() == "MISSION_ACK").type == mav.MAV_MISSION_UNSUPPORTED


def test_goto_mode_has_its_goal_as_the_one_waypoint():
    r = LinkedAgent(goto=(30.0, 40.0, 5.0))
    try:
        assert mission_count(r) == 1
        assert mission_count(r, mav.MAV_MISSION_TYPE_FENCE) == 0
        got = r.exchange(
            lambda: r.gcs.mav.mission_request_int_send(1, 1, 0), of_type("MISSION_ITEM_INT")
        )
        item = next(m for m in got if m.get_type() == "MISSION_ITEM_INT")
        assert item.command == mav.MAV_CMD_NAV_WAYPOINT and item.z == pytest.approx(-5.0)
        got = r.exchange(
            lambda: r.gcs.mav.mission_request_int_send(1, 1, 4), of_type("MISSION_ACK")
        )
        ack = next(m for m in got if m.get_type() == "MISSION_ACK")
        assert ack.type == mav.MAV_MISSION_INVALID_SEQUENCE
    finally:
        r.close()


def test_timesync_is_answered_with_agent_time(robot):
    robot.agent.clock.on_tick(m.Clock(375, 7.5, 0.02, "lockstep", 1.0), 0.0)
    got = robot.exchange(lambda: robot.gcs.mav.timesync_send(0, 123456), of_type("TIMESYNC"))
    ts = next(m for m in got if m.get_type() == "TIMESYNC")
    assert ts.ts1 == 123456 and ts.tc1 == 7_500_000_000


CUSTOM = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def test_do_set_mode_chooses_the_stages_a_user_may(robot):
    mode = mav.MAV_CMD_DO_SET_MODE
    assert robot.command(mode, CUSTOM, Stage.CRUISE)[0] == mav.MAV_RESULT_TEMPORARILY_REJECTED
    robot.agent.armed = True
    assert robot.command(mode, CUSTOM, Stage.CRUISE) == (mav.MAV_RESULT_ACCEPTED, ["stage CRUISE"])
    assert robot.agent.searching
    assert robot.command(mode, CUSTOM, Stage.CAPTURE)[0] == mav.MAV_RESULT_DENIED
    assert robot.command(mode, 0, Stage.IDLE)[0] == mav.MAV_RESULT_DENIED  # no custom-mode flag
    assert robot.command(mode, CUSTOM, Stage.IDLE)[0] == mav.MAV_RESULT_ACCEPTED
    assert robot.agent.stage is Stage.IDLE and robot.agent.armed
    assert robot.command(mode, CUSTOM, Stage.RETURN)[0] == mav.MAV_RESULT_ACCEPTED
    assert robot.agent.returning


def test_set_mode_message_is_acknowledged_as_message_11(robot):
    robot.agent.armed = True
    got = robot.exchange(lambda: robot.gcs.mav.set_mode_send(1, CUSTOM, Stage.RETURN),
                         of_type("COMMAND_ACK"))  # fmt: skip
    ack = next(m for m in got if m.get_type() == "COMMAND_ACK")
    assert (ack.command, ack.result) == (mav.MAVLINK_MSG_ID_SET_MODE, mav.MAV_RESULT_ACCEPTED)
    assert robot.agent.returning


def test_a_polled_refusal_is_acked_every_time_but_texted_once(robot):
    takeoff = mav.MAV_CMD_NAV_TAKEOFF
    results, all_texts = [], []
    for _ in range(5):
        result, got_texts = robot.command(takeoff)
        results.append(result)
        all_texts += got_texts
    assert results == [mav.MAV_RESULT_UNSUPPORTED] * 5
    assert all_texts == [f"cmd {takeoff} refused: unsupported"]
    assert robot.mav.counts().texts_held == 4


def test_a_bad_parameter_file_is_one_line_naming_the_line(tmp_path):
    f = tmp_path / "p.parm"
    f.write_text("CTL_POS_BW 0.5\nSRCH_NOPE 1\n")
    with pytest.raises(InputError, match=r"p.parm:2: SRCH_NOPE: no such parameter"):
        read_params(f)
    f.write_text("CTL_POS_BW\n")
    with pytest.raises(InputError, match=r":1: expected NAME VALUE"):
        read_params(f)
    f.write_text("SRCH_STEP_MIN 20\n")  # above the scenario's step_max_m: the pair's check
    with pytest.raises(InputError, match=r"SRCH_STEP_MAX: must be at least"):
        with_params(load_scenario(SCENARIOS / "paper.toml"),
                    read_params(f), str(f))  # fmt: skip
    assert read_params(tmp_path / "missing.parm") == {}


def test_ftp_has_no_files_so_a_param_file_request_is_refused_at_once(robot):
    from firmware_py.services import FTP_HEADER, FTP_NAK

    open_ro = FTP_HEADER.pack(7, 3, 4, 12, 0, 0, 0, 0) + b"@PARAM/param.pck"  # OpenFileRO
    got = robot.exchange(
        lambda: robot.gcs.mav.file_transfer_protocol_send(0, 1, 1, list(open_ro.ljust(251, b"\0"))),
        of_type("FILE_TRANSFER_PROTOCOL"),
    )
    reply = next(m for m in got if m.get_type() == "FILE_TRANSFER_PROTOCOL")
    seq, session, opcode, size, req_opcode, *_ = FTP_HEADER.unpack_from(bytes(reply.payload))
    assert (seq, session, opcode, size, req_opcode) == (8, 3, FTP_NAK, 1, 4)
    assert bytes(reply.payload)[FTP_HEADER.size] == 10  # FileNotFound
    assert (reply.target_system, reply.target_component) == (mp.GCS_SYSID, mp.GCS_COMPID)


@pytest.mark.parametrize("value", [math.nan, math.inf, 2.5])
def test_a_mode_or_message_id_that_is_no_whole_number_is_denied_not_raised(robot, value):
    mode = mav.MAV_CMD_DO_SET_MODE
    assert robot.command(mode, value, Stage.IDLE)[0] == mav.MAV_RESULT_DENIED
    assert robot.command(mode, CUSTOM, value)[0] == mav.MAV_RESULT_DENIED
    result, said = robot.command(mav.MAV_CMD_REQUEST_MESSAGE, value)
    assert result == mav.MAV_RESULT_DENIED and said == ["cmd 512 refused: bad param (a message id)"]
