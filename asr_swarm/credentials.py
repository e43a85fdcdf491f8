"""``asr-swarm credentials``: one role's mesh credentials as files, for a tool of your own.

The project's processes make their credentials from the mission key themselves (``--key``
is all they need, on any host: copy the key file there). A tool that is not one of ours,
a plain Zenoh program, ``zenohd``, or a python-can tool given a Zenoh config file, needs
them as files: the mission CA, the role's certificate and key, and a Zenoh json5 config
that uses them with the mission's access control. Default role: ``observer``, which hears
every topic and may say nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from protocol.errors import InputError
from protocol.scenario import load_scenario
from protocol.transport import mesh_auth, zenoh_config


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    a = parser.add_argument
    a("--key", required=True, metavar="FILE", help="the mission key file")
    a("--out", required=True, type=Path, metavar="DIR", help="where to write the files")
    a("--role", default="observer", help="sim, router, acoustic, launcher, observer or "
      "agent-<id> (default: observer)")  # fmt: skip
    a("--scenario", metavar="FILE", help="the mission's scenario: its robots name the "
      "policy's agents (default: ids 1 to 254)")  # fmt: skip
    a("--connect", action="append", metavar="ENDPOINT",
      help=f"where the config connects (default: {zenoh_config.DEFAULT_ENDPOINT})")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """Write ca.pem, ROLE.pem, ROLE.key and zenoh.json5 into ``--out``."""
    key = zenoh_config.mission_key_from_args(args)
    try:
        mesh_auth.check_role(args.role)
    except ValueError as exc:
        raise InputError(f"--role: {exc}") from None
    roster = tuple(range(1, 255))
    if args.scenario:
        roster = tuple(r.id for r in load_scenario(args.scenario).robots)
    auth = mesh_auth.MeshAuth(key, args.role, roster, directory=args.out)
    try:
        cfg = zenoh_config.config_dict(connect=args.connect or [zenoh_config.DEFAULT_ENDPOINT],
                                       listen=[], auth=auth)  # fmt: skip
        (args.out / "zenoh.json5").write_text(json.dumps(cfg, indent=2) + "\n")
    except OSError as exc:
        raise InputError(f"--out {args.out}: {exc.strerror or exc}") from None
    print(f"wrote {args.role}'s credentials and {args.out / 'zenoh.json5'}")
    return 0
