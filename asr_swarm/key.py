"""``asr-swarm key``: make a mission key from a passphrase, so that MAVProxy can sign too.

MAVProxy's ``signing key <passphrase>`` signs with SHA-256 of the passphrase; a key made
here is exactly that, so the ground station, the robots and a MAVProxy given the
passphrase share one key. Without ``--passphrase-file`` a random passphrase is drawn.
``asr-swarm mission`` makes its own key this way for every run (``mission.key`` and
``mission.key.passphrase`` in its output directory).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from protocol.errors import InputError
from protocol.mission_key import passphrase_path, write_passphrase_key


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    a = parser.add_argument
    a("file", type=Path, metavar="FILE", help="the key file to write (and FILE.passphrase)")
    a("--passphrase-file", metavar="P",
      help="read the passphrase (one word) from P, or stdin for -; default: random")  # fmt: skip
    a("--force", action="store_true", help="overwrite FILE if it exists")


def run(args: argparse.Namespace) -> int:
    """Write the key; print where the passphrase is and how MAVProxy uses it."""
    if args.file.exists() and not args.force:
        raise InputError(f"{args.file} exists; --force to overwrite it")
    passphrase = None
    if args.passphrase_file:
        try:
            src = sys.stdin if args.passphrase_file == "-" else open(args.passphrase_file)  # noqa: SIM115
            with src:
                passphrase = src.readline().strip()
        except OSError as exc:
            raise InputError(f"--passphrase-file {args.passphrase_file}: {exc.strerror}") from None
    try:
        write_passphrase_key(args.file, passphrase)
    except OSError as exc:
        raise InputError(f"{args.file}: cannot write it ({exc.strerror})") from None
    pp = passphrase_path(args.file)
    print(f"wrote {args.file} (pass it as --key) and {pp}")
    print(f"MAVProxy: signing key $(cat {pp})")
    return 0
