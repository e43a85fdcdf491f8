"""``asr-swarm acoustic``: the acoustic-link emulator as a process."""

from __future__ import annotations

import argparse
import logging
import math
import threading

from protocol.errors import InputError
from protocol.scenario import load_scenario
from protocol.shutdown import stop_on_signals
from protocol.transport import zenoh_config
from protocol.transport.mesh_auth import MeshAuth


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    a = parser.add_argument
    a("--scenario", required=True, metavar="FILE", help="scenario file (TOML)")
    a("--duration", type=float, default=math.inf, metavar="S", help="stop at this sim time")
    a("--seed", type=int, metavar="S", help="channel seed (default: the scenario's)")
    zenoh_config.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run until SIGINT/SIGTERM or the duration; print the outcome counts on exit."""
    sc = load_scenario(args.scenario)
    key = zenoh_config.mission_key_from_args(args)
    cfg = zenoh_config.config_from_args(
        args, MeshAuth(key, "acoustic", tuple(r.id for r in sc.robots))
    )
    if not args.duration > 0:
        raise InputError("--duration must be positive")
    from sim_bridge.acoustic.channel import AcousticChannel
    from sim_bridge.acoustic.emulator import AcousticEmulator

    stop = threading.Event()
    stop_on_signals(stop)
    session = zenoh_config.open_session(cfg)
    try:
        channel = AcousticChannel.from_scenario(sc, sc.seed if args.seed is None else args.seed)
        emu = AcousticEmulator(sc, session, channel)
        log = logging.getLogger("asr.acoustic")
        log.info("modem %s for %d robots", channel.profile.name, len(emu.ids))
        try:
            emu.run(stop, args.duration)
            emu.publish_stats()
        finally:
            emu.close()
    finally:
        session.close()
    print(emu.summary())
    return 0
