"""The terminal view keeps every robot on one line from 80 columns up, with its battery,
depth and link quality, and shows every field on a wide terminal."""

from __future__ import annotations

import pytest
from rich.console import Console
from test_gcs_monitor import Robot, S

from groundstation.monitor import Monitor
from groundstation.tui import NARROW_COLUMNS, WIDE_COLUMNS, Prompt, render, robots_table
from protocol import mavlink as mp
from protocol.acoustic import Stage


def swarm(n: int) -> Monitor:
    m = Monitor()
    for sysid in range(1, n + 1):
        r = Robot(sysid)
        m.feed(0.0, r.heartbeat(Stage.CAPTURE, armed=True), S)
        m.feed(0.1, r.frame("sys_status", mp.SENSORS_ALL, mp.SENSORS_ALL, mp.HEALTH_ALL, 0,
                            12400, -1, -1, 0, 0, 0, 0, 0, 0), S)  # fmt: skip
        m.feed(0.2, r.frame("local_position_ned", 0, 10.0 * sysid, 20.0, 5.0 + sysid, 0, 0, 0), S)
    m.robots[min(3, n)].failsafes.add("gcs_lost")
    return m


def shown(renderable, width: int, height: int = 60) -> list[str]:
    console = Console(width=width, height=height, record=True, color_system=None)
    console.print(renderable)
    return console.export_text().splitlines()


@pytest.mark.parametrize("width", [80, 100, 149])
def test_narrow_terminals_keep_every_robot_on_one_line(width):
    m = swarm(8)
    lines = shown(robots_table(m, 1.0, width), width)
    assert max(len(line) for line in lines) <= width
    rows = [line for line in lines if line.split() and line.split()[0].isdigit()]
    assert [int(line.split()[0]) for line in rows] == list(range(1, 9))  # one line each
    assert all("12.4V" in line and "CAPTURE" in line for line in rows)
    assert "6.0m" in rows[0] and "gcs_lost" in rows[2]


def test_a_wide_terminal_shows_every_field():
    lines = shown(robots_table(swarm(2), 1.0, 200), 200)
    header = next(line for line in lines if "signature" in line)
    assert all(col in header for col in WIDE_COLUMNS)
    assert set(NARROW_COLUMNS) - set(WIDE_COLUMNS) == {"alerts"}


def test_the_whole_view_fits_80_columns_with_every_robot():
    m = swarm(6)
    lines = shown(render(m, 0.0, Prompt(lambda line: None), 40, 80), 80, 40)
    assert max(len(line) for line in lines) <= 80
    assert sum(1 for line in lines if line.split() and line.split()[0] in "123456") >= 6
