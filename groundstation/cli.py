"""``asr-swarm gcs``: the ground station, as a live terminal view or headless JSON lines.

Headless, stdout gets one JSON object per line: ``{"type": "robot", ...}`` per robot once
a second and ``{"type": "event", ...}`` per event (``groundstation.monitor``). Command
lines (``arm all``, ``start 2``, ``abort all``; see ``groundstation.commands``) are read
from stdin, one per line, and acknowledged in the event stream.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

from protocol.errors import InputError
from protocol.mavlink import GCS_URL
from protocol.mission_key import default_key, load_key
from protocol.shutdown import stop_on_signals


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    parser.set_defaults(log_level="WARNING")  # the terminal view owns the screen
    a = parser.add_argument
    a("--listen", default=GCS_URL, metavar="URL", help=f"MAVLink in (default {GCS_URL})")
    a("--key", metavar="FILE", help="mission key (32 bytes or 64 hex digits); default: dev key")
    a(
        "--out",
        action="append",
        default=[],
        metavar="URL",
        help="forward every received frame here (repeatable), e.g. udpout:127.0.0.1:14551",
    )
    a("--tlog", metavar="FILE", help="record every received frame to this .tlog")
    a("--headless", action="store_true",
      help="no terminal view: JSON lines on stdout, command lines on stdin")  # fmt: skip
    a("--report", metavar="DIR", help="write report.json and plots here after the run")
    a("--duration", type=float, metavar="S", help="stop after S seconds (default: run on)")
    a("--link-id", type=int, default=0, metavar="N",
      help="MAVLink signing link id, if another GCS signs as sysid 255 too")  # fmt: skip


def _emit(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def _read_stdin(submit: Any) -> None:
    for line in sys.stdin:
        submit(line)


def run(args: argparse.Namespace) -> int:
    """Run until SIGINT, SIGTERM, ``quit`` or ``--duration``."""
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0, got {args.duration}")
    key = load_key(args.key) if args.key else default_key()
    from groundstation.station import Station
    from protocol.transport.mavlink_link import MavlinkPortError

    try:
        station = Station(args.listen, key, args.out, args.tlog, link_id=args.link_id)
    except MavlinkPortError as exc:
        raise InputError(f"--listen {exc}: is another ground station running?") from None
    except Exception as exc:  # pymavlink raises OSError, ValueError or its own for bad URLs
        raise InputError(f"--listen {args.listen} / --out {args.out}: {exc}") from None
    stop_on_signals(station.stop)
    t0 = time.time()
    try:
        if args.headless:
            threading.Thread(target=_read_stdin, args=(station.submit,), daemon=True).start()

            def each_second(t: float, beat: bool) -> None:
                if beat:
                    for r in sorted(station.monitor.robots.values(), key=lambda r: r.sysid):
                        _emit(r.as_json(t))

            station.run(on_event=lambda ev: _emit(ev.as_json()), on_loop=each_second,
                        duration=args.duration)  # fmt: skip
        else:
            from groundstation.tui import run_tui

            run_tui(station, args.duration)
    finally:
        station.close()
    if args.report:
        from groundstation.report import write_report

        write_report(station.monitor, args.report, t0, time.time())
    return 0
