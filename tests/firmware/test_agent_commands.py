"""Every COMMAND_ACK result the agent gives, over a real signed MAVLink link on loopback
to an in-process agent: ACCEPTED, DENIED (unsigned, bad signature, bad param),
TEMPORARILY_REJECTED (not now: start while disarmed), UNSUPPORTED; each refusal with its
STATUSTEXT, and none of them acted on."""

from __future__ import annotations

import pytest
from linked_agent import LinkedAgent

from protocol import mavlink as mp
from protocol.acoustic import Stage

KEY = LinkedAgent.KEY
mav = mp.mav
ARM, START = mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_MISSION_START
SPEED, RTL = mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH


@pytest.fixture
def robot():
    r = LinkedAgent()
    yield r
    r.close()


def test_arm_is_accepted(robot):
    assert robot.command(ARM, 1.0) == (mav.MAV_RESULT_ACCEPTED, [])
    assert robot.agent.armed
    assert robot.mav.commands == {"accepted": 1}


def test_start_while_disarmed_is_not_now_and_after_arming_is_accepted(robot):
    result, texts = robot.command(START)
    assert result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts == [f"cmd {START} refused: not now"]
    assert not robot.agent.searching and robot.agent.stage is Stage.IDLE
    assert robot.command(ARM, 1.0)[0] == mav.MAV_RESULT_ACCEPTED
    assert robot.command(START) == (mav.MAV_RESULT_ACCEPTED, ["stage CRUISE"])
    assert robot.agent.searching
    assert robot.agent.counters().mavlink.commands == {"refused: not now": 1, "accepted": 2}


def test_return_is_accepted_and_stops_the_search(robot):
    robot.agent.armed = robot.agent.searching = True
    result, texts = robot.command(RTL)
    assert result == mav.MAV_RESULT_ACCEPTED and texts == ["stage RETURN"]
    assert robot.agent.returning and not robot.agent.searching


@pytest.mark.parametrize(
    ("command", "params", "limit"),
    [(ARM, (0.5,), "1 arm, 0 disarm"), (SPEED, (1.0, 99.0), "0 < m/s <= 0.5"),
     (SPEED, (1.0, 0.0), "0 < m/s <= 0.5")],
    ids=["arm-0.5", "speed-too-fast", "speed-zero"],
)  # fmt: skip
def test_a_bad_param_is_denied_not_acted_on_and_the_limit_said(robot, command, params, limit):
    speed = robot.agent.speed
    result, texts = robot.command(command, *params)
    assert result == mav.MAV_RESULT_DENIED
    assert texts == [f"cmd {command} refused: bad param ({limit})"]
    assert not robot.agent.armed and robot.agent.speed == speed


def test_speed_is_set_and_reset(robot):
    assert robot.command(SPEED, 1.0, 0.2)[0] == mav.MAV_RESULT_ACCEPTED
    assert robot.agent.speed == pytest.approx(0.2)  # a float32 on the wire
    assert robot.command(SPEED, 1.0, -2.0)[0] == mav.MAV_RESULT_ACCEPTED  # -2: the default
    assert robot.agent.speed == robot.agent.cfg.model.max_speed_m_s


def test_a_command_outside_the_set_is_unsupported(robot):
    takeoff = mav.MAV_CMD_NAV_TAKEOFF
    result, texts = robot.command(takeoff)
    assert result == mav.MAV_RESULT_UNSUPPORTED
    assert texts == [f"cmd {takeoff} refused: unsupported"]


def test_the_agent_refuses_a_command_it_has_no_handler_for(robot):
    # the link lets through only the command set, all handled: the agent's own last line
    class Msg:
        command = mav.MAV_CMD_NAV_TAKEOFF

    assert robot.agent._on_command(Msg()) is mp.Refusal.UNSUPPORTED


@pytest.mark.parametrize("how", ["unsigned", "other key"])
def test_an_unsigned_or_badly_signed_command_is_denied_and_not_acted_on(robot, how):
    if how == "unsigned":
        robot.gcs.conn.mav.signing.sign_outgoing = False
    else:
        robot.gcs.conn.mav.signing.secret_key = bytes(32)
    result, texts = robot.command(ARM, 1.0)
    assert result == mav.MAV_RESULT_DENIED
    reason = "unsigned" if how == "unsigned" else "bad signature"
    assert texts == [f"cmd {ARM} refused: {reason}"]
    assert not robot.agent.armed
