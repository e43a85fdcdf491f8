"""``asr-swarm agent``: one robot's onboard agent as a process."""

from __future__ import annotations

import argparse
import contextlib
import logging
import threading
from pathlib import Path

import msgspec

from firmware_py.failsafe import Action
from firmware_py.search import METHODS, parse_method
from protocol import params as P
from protocol.errors import InputError
from protocol.mavlink import AGENT_URL
from protocol.scenario import Scenario, load_scenario
from protocol.shutdown import stop_on_signals
from protocol.transport import zenoh_config
from protocol.transport.mesh_auth import MeshAuth, agent_role

SIM_GONE_EXIT = 3  # the sim's ticks stopped and --sim-loss surface ended the agent


def _point(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, got {text!r}") from None
    return (x, y, z)


def _method(text: str) -> str:
    try:
        parse_method(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def read_params(path: Path) -> dict[str, float]:
    """The values a parameter file holds; none if it does not exist yet."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--params {path}: cannot read it ({exc})") from None
    return P.parse_file(text, f"--params {path}")


def with_params(sc: Scenario, values: dict[str, float], source: str) -> Scenario:
    """``sc`` with its ``[search]``, ``[control]`` and ``[failsafe]`` set from ``values``."""
    try:
        s = P.with_values(P.Settings(sc.search, sc.control, sc.failsafe), values)
    except P.ParamError as exc:
        raise InputError(f"{source}: {exc}") from None
    return msgspec.structs.replace(sc, search=s.search, control=s.control, failsafe=s.failsafe)


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    a = parser.add_argument
    a("--scenario", required=True, metavar="FILE", help="scenario file (TOML)")
    a("--id", required=True, type=int, metavar="N", help="this robot's id in the scenario")
    a("--gcs", default=AGENT_URL, metavar="URL", help=f"MAVLink out (default {AGENT_URL}); none")
    a(
        "--method",
        default="iabc",
        type=_method,
        help=f"search method: {', '.join(METHODS)}, each optionally +prescreen or +noprescreen",
    )
    a("--autostart", action="store_true", help="arm and start without waiting for commands")
    a("--goto", type=_point, metavar="X,Y,Z", help="bring-up: hold this goal, no search")
    a("--gcs-loss", choices=["hold", "surface"], default="hold",
      help="what the ground-station-loss failsafe does")  # fmt: skip
    a("--sim-loss", choices=["hold", "surface"], default="surface",
      help="when the sim's ticks stop: surface ends the agent (exit 3), hold waits")  # fmt: skip
    a("--can-log", type=Path, metavar="FILE",
      help="record its CAN frames; python-can format by suffix (.log .asc .blf)")  # fmt: skip
    a("--params", type=Path, metavar="FILE",
      help="parameter file: read at start if it exists (over the scenario's settings), "
           "rewritten on every PARAM_SET (NAME VALUE lines, as MAVProxy's param save)")  # fmt: skip
    zenoh_config.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run the agent until SIGINT or SIGTERM (exit 0), or until the sim is gone (exit 3)."""
    sc = load_scenario(args.scenario)
    try:
        sc.robot(args.id)
    except KeyError:
        raise InputError(f"--id {args.id}: no robot has that id in {args.scenario}") from None
    overrides = read_params(args.params) if args.params else {}
    if overrides:
        sc = with_params(sc, overrides, str(args.params))
    key = zenoh_config.mission_key_from_args(args)
    roster = tuple(r.id for r in sc.robots)
    cfg_z = zenoh_config.config_from_args(args, MeshAuth(key, agent_role(args.id), roster))
    import can

    from firmware_py.agent import Agent
    from firmware_py.config import from_scenario
    from firmware_py.drivers.mavlink_io import MavlinkIO
    from protocol.transport.can_bus import describe, open_bus

    log = logging.getLogger("asr.agent")
    stop = threading.Event()
    stop_on_signals(stop)
    with contextlib.ExitStack() as opened:  # closed in reverse: the bus before the mesh
        session = zenoh_config.open_session(cfg_z)
        opened.callback(session.close)
        mav = None
        if args.gcs != "none":
            try:
                mav = MavlinkIO(args.gcs, args.id, key)
            except Exception as exc:  # pymavlink raises OSError or its own for a bad URL
                raise InputError(f"--gcs {args.gcs}: {exc}") from None
            opened.callback(mav.close)
        can_log = None
        if args.can_log:
            try:
                can_log = can.Logger(args.can_log)
            except (OSError, ValueError) as exc:  # python-can: ValueError for a bad suffix
                raise InputError(f"--can-log {args.can_log}: {exc}") from None
            opened.callback(can_log.stop)
        bus = open_bus(args.id, "fc", session=session)
        opened.callback(bus.shutdown)
        actions = {"hold": Action.HOLD, "surface": Action.SURFACE}
        agent = Agent(
            from_scenario(
                sc,
                args.id,
                key,
                method=args.method,
                gcs_loss_action=actions[args.gcs_loss],
                sim_loss_action=actions[args.sim_loss],
            ),
            session,
            bus,
            mav,
            autostart=args.autostart or args.goto is not None,
            goto=args.goto,
            can_log=can_log,
            params_file=args.params,
            param_overrides=overrides,
        )
        opened.callback(agent.close)
        log.info("robot %d up; CAN %s; MAVLink %s", args.id, describe(bus), args.gcs)
        agent.run(stop)
    log.info("robot %d stopped", args.id)
    return SIM_GONE_EXIT if agent.sim_gone else 0
