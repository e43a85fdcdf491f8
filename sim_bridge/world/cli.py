"""``asr-swarm sim``: the sim bridge as a process."""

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


def _speedup(text: str) -> float:
    if text == "max":
        return math.inf
    try:
        k = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number or 'max': {text!r}") from None
    if not k > 0 or math.isnan(k):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return k


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 < v < math.inf:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    a = parser.add_argument
    a("--scenario", required=True, metavar="FILE", help="scenario file (TOML)")
    a("--speedup", type=_speedup, default=1.0, metavar="K", help="sim s per wall s, or 'max'")
    a("--lockstep", action="store_true", help="step a tick only when every agent finished it")
    a("--duration", type=_positive, metavar="S", help="sim seconds (default: limits.max_time_s)")
    a("--tick-hz", type=_positive, default=50.0, metavar="HZ", help="clock ticks per sim second")
    a("--physics-hz", type=_positive, default=400.0, metavar="HZ", help="physics steps per s")
    a("--ack-timeout", type=_positive, default=5.0, metavar="S",
      help="lockstep: wall seconds an agent may hold up a tick before it is dropped")  # fmt: skip
    a("--no-wait", action="store_true", help="lockstep: do not wait at the start for agents")
    zenoh_config.add_arguments(parser, hub=True)


def run(args: argparse.Namespace) -> int:
    """Run the bridge until the duration is over or SIGINT/SIGTERM."""
    sc = load_scenario(args.scenario)
    # routing for clients, the sim speaks for them too: it is the router (mesh_auth.py)
    role = "router" if zenoh_config.mode_of(args) == "router" else "sim"
    auth = MeshAuth(zenoh_config.mission_key_from_args(args), role, tuple(r.id for r in sc.robots))
    cfg = zenoh_config.config_from_args(args, auth, hub=True)
    if args.physics_hz < 200 or args.physics_hz < args.tick_hz:
        raise InputError("--physics-hz must be at least 200 and at least --tick-hz")
    from protocol.transport.can_bus import describe, open_bus
    from sim_bridge.world.bridge import BridgeOptions, SimBridge

    stop = threading.Event()
    stop_on_signals(stop)
    session = zenoh_config.open_session(cfg)
    buses = {}
    try:
        for r in sc.robots:
            buses[r.id] = open_bus(r.id, "esc", session=session)
        log = logging.getLogger("asr.sim")
        log.info("scenario %s: %d robots; CAN %s", sc.name, len(sc.robots),
                 describe(next(iter(buses.values()))))  # fmt: skip
        opts = BridgeOptions(
            speedup=args.speedup,
            lockstep=args.lockstep,
            tick_hz=args.tick_hz,
            physics_hz=args.physics_hz,
            ack_timeout_s=args.ack_timeout,
            expect_agents=not args.no_wait,
        )
        bridge = SimBridge(sc, session, buses, opts)
        bridge.run(args.duration or sc.limits.max_time_s, stop)
        log.info("stopped at t=%.2f s (tick %d)", bridge.t, bridge.tick)
        bridge.close()
    finally:
        for bus in buses.values():
            bus.shutdown()
        session.close()
    return 0
