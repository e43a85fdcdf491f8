"""An in-process agent on a real signed MAVLink link over loopback, and the ground
station's end of it: what the command and service tests drive. The agent's tasks are
run by hand (``agent._telemetry(t)``), so a test decides what agent time it is."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

import can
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


class LinkedAgent:
    """An agent with its MAVLink link, and the ground station's end of it."""

    KEY = default_key()

    def __init__(self, **agent_args: Any) -> None:
        port = free_port(socket.SOCK_DGRAM)
        self.gcs = open_link(f"udpin:127.0.0.1:{port}", mp.GCS_SYSID, mp.GCS_COMPID, self.KEY,
                             accept_unsigned=True)  # fmt: skip
        self.session = zenoh.open(make_config(connect=[], listen=[]))
        self.channel = f"services-{port}"
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.mav = MavlinkIO(f"udpout:127.0.0.1:{port}", 1, self.KEY)
        cfg = from_scenario(load_scenario(SCENARIOS / "paper.toml"), 1, self.KEY)
        self.agent = Agent(cfg, self.session, self.bus, self.mav, **agent_args)
        self.mav.heartbeat(Stage.IDLE, False)  # the station learns where the robot is
        assert self.gcs.recv(5.0) is not None
        self.t = 0.0

    def exchange(
        self, send: Callable[[], None], done: Callable[[list[Any]], bool], t: float | None = None
    ) -> list[Any]:
        """Send with ``send``, run the agent's telemetry task (at agent time ``t``) until the
        frames the station received make ``done`` true or 5 s pass; those frames."""
        send()
        got: list[Any] = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            self.agent._telemetry(self.t if t is None else t)
            while (f := self.gcs.recv(0.02)) is not None:
                got.append(f.msg)
            if done(got):
                return got
        raise AssertionError(f"no answer: got {[m.get_type() for m in got]}")

    def command(self, command: int, *params: float) -> tuple[int, list[str]]:
        """Send it, let the agent's telemetry task poll, and return the ACK's result and
        the texts that came with it (a refusal's at once, a stage's on the next run)."""

        def acked(got: list[Any]) -> bool:
            return any(m.get_type() == "COMMAND_ACK" and m.command == command for m in got)

        got = self.exchange(lambda: send_command(self.gcs, 1, command, *params), acked)
        self.agent._telemetry(self.t)
        while (f := self.gcs.recv(0.1)) is not None:
            got.append(f.msg)
        (result,) = [m.result for m in got if m.get_type() == "COMMAND_ACK"]
        return result, [m.text for m in got if m.get_type() == "STATUSTEXT"]

    def close(self) -> None:
        self.agent.close()
        self.mav.close()
        self.gcs.close()
        self.bus.shutdown()
        self.session.close()


def of_type(kind: str) -> Callable[[list[Any]], bool]:
    """``done`` for ``exchange``: a frame of this type arrived."""
    return lambda got: any(m.get_type() == kind for m in got)
