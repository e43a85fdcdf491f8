"""``asr-swarm``: one console command, one subcommand per process or tool.

Each subcommand lives in its own module with ``configure(parser)`` and ``run(args)``;
the module is imported only when its subcommand runs, so ``asr-swarm validate`` does
not pay for Zenoh or matplotlib, and no package imports another it may not (DESIGN.md §2).
What every command shares is here: ``--log-level``, and bad input (an ``InputError``
from ``run``) as one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import logging
import sys
from collections.abc import Sequence

from protocol.errors import InputError

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
LOG_LEVELS = ["DEBUG", "INFO", "WARNING", "ERROR"]

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "validate": ("asr_swarm.validate", "check a scenario file and print its summary"),
    "sim": ("sim_bridge.world.cli", "the sim bridge: the robots and the water on the mesh"),
    "agent": ("firmware_py.agent_cli", "one robot's onboard agent"),
    "acoustic": ("sim_bridge.acoustic.cli", "the acoustic-link emulator between the modems"),
    "study": ("sim_bridge.study.cli", "compare search methods in fast time over many runs"),
    "mission": ("sim_bridge.mission.cli", "run every process of a mission and write its report"),
    "gcs": ("groundstation.cli", "the ground station: watch and command the swarm over MAVLink"),
    "key": ("asr_swarm.key", "make a mission key from a passphrase (MAVProxy can sign with it)"),
    "credentials": ("asr_swarm.credentials", "a mesh role's credentials as files, for other tools"),
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="asr-swarm",
        description="Cooperative target search by a swarm of amphibious spherical robots.",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, help_text) in COMMANDS.items():
        # add_help=False: the command's own parser, built on demand, owns --help
        sub.add_parser(name, help=help_text, add_help=False)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        _parser().parse_args(argv)  # prints usage, or the error for an unknown command
        return 2
    # a crash, or the launcher's SIGABRT to a process that outstayed its stop grace,
    # leaves every thread's stack on stderr (the process's log)
    faulthandler.enable()
    name, rest = argv[0], argv[1:]
    module_name, help_text = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"asr-swarm {name}", description=help_text)
    # a bad flag gets one line ("asr-swarm sim: error: ..."), not the usage block too
    parser.print_usage = lambda file=None: None  # type: ignore[method-assign]
    # before configure, so that a command can change its default with set_defaults
    parser.add_argument("--log-level", default="INFO", choices=LOG_LEVELS,
                        help="what goes to stderr (default %(default)s)")  # fmt: skip
    module.configure(parser)
    args = parser.parse_args(rest)
    logging.basicConfig(level=args.log_level, format=LOG_FORMAT)
    try:
        return int(module.run(args))
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
