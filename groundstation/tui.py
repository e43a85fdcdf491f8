"""The live terminal view (rich): robots, targets, a top-view map, the event log, a prompt.

Keys are read by a thread in cbreak mode (no echo) and shown in the prompt line; Enter
hands the line to the station (``groundstation.commands`` says what it may be).
"""

from __future__ import annotations

import os
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable

from rich import box
from rich.console import Console, Group
from rich.layout import Layout
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from groundstation.commands import HELP
from groundstation.monitor import Monitor, Robot
from groundstation.station import Station

MAP_W, MAP_H = 44, 14
LINK_STYLE = {"up": "green", "lost": "bold red", "no heartbeat": "yellow"}
SIG_STYLE = {"signed": "green", "unsigned": "yellow", "bad": "bold red", "unchecked": "yellow"}


WIDE = 150  # columns from which the robots table shows every field


def _robot_cells(r: Robot, t: float) -> dict[str, Text | str]:
    age = r.heartbeat_age(t)
    link = r.link_state()
    sig = r.signature.value if r.signature else "-"
    alerts = r.failed + sorted(r.failsafes)
    return {
        "id": str(r.sysid),
        "link": Text(link, LINK_STYLE[link]),
        "hb age": "-" if age is None else f"{age:.1f}s",
        "stage": r.stage.name if r.stage is not None else "-",
        "armed": "yes" if r.armed else "no",
        "x,y,z (m)": "-" if r.position is None else "{:.1f},{:.1f},{:.1f}".format(*r.position),
        "depth": "-" if r.depth is None else f"{r.depth:.1f}m",
        "batt": "-" if r.battery_v is None else f"{r.battery_v:.1f}V",
        "health": Text(",".join(r.failed) or "ok", "red" if r.failed else "green"),
        "failsafes": Text(",".join(sorted(r.failsafes)) or "-", "bold red" if r.failsafes else ""),
        "alerts": Text(",".join(alerts) or "ok", "bold red" if alerts else "green"),
        "signature": Text(sig, SIG_STYLE.get(sig, "")),
        "loss %": f"{r.loss_pct:.1f}",
        "last ack": r.last_ack or "-",
    }


# the columns, as wide and as narrow terminals get them (narrow: one line per robot at 80)
WIDE_COLUMNS = ("id", "link", "hb age", "stage", "armed", "x,y,z (m)", "depth", "batt",
                "health", "failsafes", "signature", "loss %", "last ack")  # fmt: skip
NARROW_COLUMNS = ("id", "link", "stage", "armed", "depth", "batt", "loss %", "alerts", "last ack")


def robots_table(m: Monitor, t: float, width: int = WIDE) -> Table:
    """A row per robot, never wrapped: below ``WIDE`` columns the narrow set (failed
    units and failsafes as one "alerts" cell), cells cut with an ellipsis, so every robot
    stays on screen from 80 columns up."""
    wide = width >= WIDE
    columns = WIDE_COLUMNS if wide else NARROW_COLUMNS
    tb = Table(expand=True, title="Robots", title_justify="left",
               box=box.HEAVY_HEAD if wide else box.SIMPLE_HEAD, pad_edge=wide)  # fmt: skip
    for col in columns:
        tb.add_column(col, no_wrap=True, overflow="ellipsis")
    for r in sorted(m.robots.values(), key=lambda r: r.sysid):
        cells = _robot_cells(r, t)
        tb.add_row(*(cells[c] for c in columns))
    if m.untrusted:  # frames left out of the picture: the operator should know they come
        tb.caption = "left out, not signed with the mission key: " + ", ".join(
            f"{n} {sig.value} from {sysid}"
            for sysid, counts in sorted(m.untrusted.items())
            for sig, n in sorted(counts.items())
        )
    return tb


def targets_table(m: Monitor, t0: float) -> Table:
    tb = Table(expand=True)
    for col in ("t (s)", "robot", "event", "where / I"):
        tb.add_column(col)
    for tg in m.targets[-8:]:
        where = (
            "{:.1f},{:.1f},{:.1f}".format(*tg.position) if tg.locked and tg.position
            else f"I={tg.intensity:.1f}"
        )  # fmt: skip
        tb.add_row(f"{tg.t - t0:.0f}", str(tg.sysid),
                   Text("LOCKED", "bold green") if tg.locked else "noticed", where)  # fmt: skip
    return tb


def top_map(m: Monitor) -> Text:
    """Characters on a grid: North up, East right; robots by id digit, locked targets X."""
    pts = [(p[0], p[1]) for r in m.robots.values() for p in r.track.xyz[-500:]]
    locked = [tg.position for tg in m.targets if tg.locked and tg.position]
    pts += [(p[0], p[1]) for p in locked]
    if not pts:
        return Text("(no positions yet)")
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    x0, x1, y0, y1 = min(xs) - 2, max(xs) + 2, min(ys) - 2, max(ys) + 2
    span = max(x1 - x0, (y1 - y0) * MAP_H / MAP_W, 1.0)

    def cell(x: float, y: float) -> tuple[int, int]:
        row = MAP_H - 1 - int((x - x0) / span * (MAP_H - 1))
        col = int((y - y0) / (span * MAP_W / MAP_H) * (MAP_W - 1))
        return min(max(row, 0), MAP_H - 1), min(max(col, 0), MAP_W - 1)

    grid = [[" "] * MAP_W for _ in range(MAP_H)]
    for r in m.robots.values():
        for x, y, _ in r.track.xyz[-500::5]:
            row, col = cell(x, y)
            grid[row][col] = "."
    for p in locked:
        row, col = cell(p[0], p[1])
        grid[row][col] = "X"
    for r in m.robots.values():
        if r.position:
            row, col = cell(r.position[0], r.position[1])
            grid[row][col] = str(r.sysid % 10)
    scale = f"N up, E right; x {x0:.0f}..{x0 + span:.0f} m, y from {y0:.0f} m"
    return Text("\n".join("".join(line) for line in grid) + "\n" + scale)


def event_log(m: Monitor, t0: float, rows: int) -> Text:
    lines = []
    for ev in list(m.log)[-rows:]:
        who = "gcs" if ev.sysid == 0 and ev.kind == "error" else f"{ev.sysid or 'all'}"
        lines.append(f"{ev.t - t0:7.1f}  {who:>3}  {ev.kind:<9} {ev.text}")
    return Text("\n".join(lines))


class Prompt:
    """The line being typed, read key by key from the terminal by a daemon thread."""

    def __init__(self, submit: Callable[[str], None]) -> None:
        self.buffer = ""
        self._submit = submit

    def read_keys(self) -> None:
        fd = sys.stdin.fileno()
        while True:
            ch = os.read(fd, 1).decode(errors="ignore")
            if not ch:
                return
            if ch in "\r\n":
                line, self.buffer = self.buffer, ""
                self._submit(line)
            elif ch in "\x7f\b":
                self.buffer = self.buffer[:-1]
            elif ch == "\x03":
                self._submit("quit")
            elif ch.isprintable():
                self.buffer += ch


def render(m: Monitor, t0: float, prompt: Prompt, height: int, width: int = WIDE) -> Layout:
    t = time.time()
    layout = Layout()
    n = len(m.robots)
    layout.split_column(
        Layout(robots_table(m, t, width), name="robots", size=n + 5),
        Layout(name="mid", size=MAP_H + 3),
        Layout(name="log"),
        Layout(name="prompt", size=3),
    )
    layout["mid"].split_row(
        Layout(Panel(targets_table(m, t0), title="targets")),
        Layout(Panel(top_map(m), title="map"), size=MAP_W + 4),
    )
    rows = max(3, height - n - 5 - MAP_H - 3 - 3 - 2)
    layout["log"].update(Panel(event_log(m, t0, rows), title="events"))
    layout["prompt"].update(
        Panel(Group(Text("> " + prompt.buffer + "_", "bold")), title=HELP, title_align="left")
    )
    return layout


def run_tui(station: Station, duration: float | None) -> None:
    """Show the live view until the station stops; restore the terminal afterwards."""
    console = Console()
    t0 = time.time()
    prompt = Prompt(station.submit)
    saved = None
    if sys.stdin.isatty():
        saved = termios.tcgetattr(sys.stdin.fileno())
        tty.setcbreak(sys.stdin.fileno())
        threading.Thread(target=prompt.read_keys, daemon=True).start()
    last = 0.0
    try:
        with Live(console=console, screen=True, auto_refresh=False) as live:

            def refresh(*_: object) -> None:
                nonlocal last
                now = time.monotonic()
                if now - last >= 0.2:
                    last = now
                    view = render(station.monitor, t0, prompt, console.height, console.width)
                    live.update(view, refresh=True)

            station.run(on_event=refresh, on_loop=refresh, duration=duration, poll_s=0.1)
    finally:
        if saved is not None:
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, saved)
