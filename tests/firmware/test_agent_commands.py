"""Every COMMAND_ACK result the agent gives, over a real signed MAVLink link on loopback
to an in-process agent: ACCEPTED, DENIED (unsigned, bad signature, bad param),
TEMPORARILY_REJECTED (not now: start while disarmed), UNSUPPORTED; each refusal with its
STATUSTEXT, and none of them acted on."""

from __future__ import annotations

import socket
import time

import can
import pytest
import zenoh
from helpers import SCENARIOS, free_port

from firmware_py.agent import Agent
from firmware_py.config import from_scenario
from firmware_py.drivers.mavlink_io import MavlinkIO
from protocol import mavlink as mp
from protocol.acoustic import Stage
from protocol.mission_key import default_key
from protocol.scenario import load_scenario
from protocol.transport.mavlink_link import open_link, send_command
from protocol.transport.zenoh_config import make_config

KEY = default_key()
mav = mp.mav
ARM, START = mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_MISSION_START
SPEED, RTL = mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH


class Robot:
    """An agent with its MAVLink link, and the ground station's end of it."""

    def __init__(self) -> None:
        port = free_port(socket.SOCK_DGRAM)
        self.gcs = open_link(f"udpin:127.0.0.1:{port}", mp.GCS_SYSID, mp.GCS_COMPID, KEY,
                             accept_unsigned=True)  # fmt: skip
        self.session = zenoh.open(make_config(connect=[], listen=[]))
        self.bus = can.Bus(interface="virtual", channel=f"commands-{port}")
        self.mav = MavlinkIO(f"udpout:127.0.0.1:{port}", 1, KEY)
        cfg = from_scenario(load_scenario(SCENARIOS / "paper.toml"), 1, KEY)
        self.agent = Agent(cfg, self.session, self.bus, self.mav)
        self.mav.heartbeat(Stage.IDLE, False)  # the station learns where the robot is
        assert self.gcs.recv(5.0) is not None

    def command(self, command: int, *params: float) -> tuple[int, list[str]]:
        """Send it, let the agent's telemetry task poll, and return the ACK's result and
        the texts that came with it (a refusal's at once, a stage's on the next run)."""
        send_command(self.gcs, 1, command, *params)
        result, texts, deadline = None, [], time.monotonic() + 5.0
        while result is None and time.monotonic() < deadline:
            self.agent._telemetry(0.0)
            while (f := self.gcs.recv(0.02)) is not None:
                if f.msg.get_type() == "COMMAND_ACK" and f.msg.command == command:
                    result = f.msg.result
                elif f.msg.get_type() == "STATUSTEXT":
                    texts.append(f.msg.text)
        assert result is not None, f"no COMMAND_ACK for {command}"
        self.agent._telemetry(0.0)
        while (f := self.gcs.recv(0.1)) is not None:
            if f.msg.get_type() == "STATUSTEXT":
                texts.append(f.msg.text)
        return result, texts

    def close(self) -> None:
        self.agent.close()
        self.mav.close()
        self.gcs.close()
        self.bus.shutdown()
        self.session.close()


@pytest.fixture
def robot():
    r = Robot()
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
    ("command", "params"),
    [(ARM, (0.5,)), (SPEED, (1.0, 99.0)), (SPEED, (1.0, 0.0))],
    ids=["arm-0.5", "speed-too-fast", "speed-zero"],
)
def test_a_bad_param_is_denied_and_not_acted_on(robot, command, params):
    speed = robot.agent.speed
    result, texts = robot.command(command, *params)
    assert result == mav.MAV_RESULT_DENIED
    assert texts == [f"cmd {command} refused: bad param"]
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
