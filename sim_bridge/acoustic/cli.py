"""``asr-swarm acoustic``: the acoustic-link emulator as a process."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading

from protocol import zenoh_config
from protocol.scenario import ScenarioError, load_scenario


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    a = parser.add_argument
    a("--scenario", required=True, metavar="FILE", help="scenario file (TOML)")
    a("--duration", type=float, default=math.inf, metavar="S", help="stop at this sim time")
    a("--seed", type=int, metavar="S", help="channel seed (default: the scenario's)")
    a("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    zenoh_config.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run until SIGINT/SIGTERM or the duration; print the outcome counts on exit."""
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    try:
        sc = load_scenario(args.scenario)
        cfg = zenoh_config.config_from_args(args)
    except (ScenarioError, zenoh_config.ZenohConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not args.duration > 0:
        print("error: --duration must be positive", file=sys.stderr)
        return 2
    from sim_bridge.acoustic.channel import AcousticChannel
    from sim_bridge.acoustic.emulator import AcousticEmulator

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = zenoh_config.open_session(cfg)
    except zenoh_config.ZenohConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    channel = AcousticChannel.from_scenario(sc, sc.seed if args.seed is None else args.seed)
    emu = AcousticEmulator(sc, session, channel)
    log = logging.getLogger("asr.acoustic")
    log.info("modem %s for %d robots", channel.profile.name, len(emu.ids))
    try:
        emu.run(stop, args.duration)
        emu.publish_stats()
    finally:
        emu.close()
        session.close()
    print(emu.summary())
    return 0
