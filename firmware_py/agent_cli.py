"""``asr-swarm agent``: one robot's onboard agent as a process."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path

from firmware_py.failsafe import Action
from firmware_py.search import METHODS
from protocol import zenoh_config
from protocol.mavlink import AGENT_URL
from protocol.mission_key import KeyFileError, default_key, load_key
from protocol.scenario import ScenarioError, load_scenario


def _point(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, got {text!r}") from None
    return (x, y, z)


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    a = parser.add_argument
    a("--scenario", required=True, metavar="FILE", help="scenario file (TOML)")
    a("--id", required=True, type=int, metavar="N", help="this robot's id in the scenario")
    a("--key", metavar="FILE", help="mission key (32 bytes or 64 hex digits); default: dev key")
    a("--gcs", default=AGENT_URL, metavar="URL", help=f"MAVLink out (default {AGENT_URL}); none")
    a("--method", default="iabc", choices=sorted(METHODS), help="search method")
    a("--autostart", action="store_true", help="arm and start without waiting for commands")
    a("--goto", type=_point, metavar="X,Y,Z", help="bring-up: hold this goal, no search")
    a("--gcs-loss", choices=["hold", "surface"], default="hold",
      help="what the ground-station-loss failsafe does")  # fmt: skip
    a("--can-log", type=Path, metavar="FILE",
      help="record its CAN frames; python-can format by suffix (.log .asc .blf)")  # fmt: skip
    a("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    zenoh_config.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run the agent until SIGINT or SIGTERM; 2 with one line on bad input."""
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    try:
        sc = load_scenario(args.scenario)
        sc.robot(args.id)
        key = load_key(args.key) if args.key else default_key()
        cfg_z = zenoh_config.config_from_args(args)
    except (ScenarioError, KeyFileError, zenoh_config.ZenohConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyError:
        print(f"error: --id {args.id}: no robot has that id in {args.scenario}", file=sys.stderr)
        return 2
    import can

    from firmware_py.agent import Agent
    from firmware_py.config import from_scenario
    from firmware_py.drivers.mavlink_io import MavlinkIO
    from protocol.can_bus import describe, open_bus

    log = logging.getLogger("asr.agent")
    if not args.key:
        log.warning("no --key: using the public development key; commands are not secret")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = zenoh_config.open_session(cfg_z)
    except zenoh_config.ZenohConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        mav = None if args.gcs == "none" else MavlinkIO(args.gcs, args.id, key)
    except Exception as exc:  # pymavlink raises OSError or its own errors for a bad URL
        print(f"error: --gcs {args.gcs}: {exc}", file=sys.stderr)
        session.close()
        return 2
    try:
        can_log = can.Logger(args.can_log) if args.can_log else None
    except (OSError, ValueError) as exc:  # python-can: ValueError for an unknown suffix
        print(f"error: --can-log {args.can_log}: {exc}", file=sys.stderr)
        if mav:
            mav.close()
        session.close()
        return 2
    bus = open_bus(args.id, session=session)
    action = Action.HOLD if args.gcs_loss == "hold" else Action.SURFACE
    agent = Agent(
        from_scenario(sc, args.id, key, method=args.method, gcs_loss_action=action),
        session,
        bus,
        mav,
        autostart=args.autostart or args.goto is not None,
        goto=args.goto,
        can_log=can_log,
    )
    log.info("robot %d up; CAN %s; MAVLink %s", args.id, describe(bus), args.gcs)
    try:
        agent.run(stop)
    finally:
        agent.close()
        bus.shutdown()
        if can_log:
            can_log.stop()
        if mav:
            mav.close()
        session.close()
    log.info("robot %d stopped", args.id)
    return 0
