"""The 32-byte mission key shared by every robot and the ground station.

One key authenticates acoustic frames (HMAC tag) and signs MAVLink 2 commands.
A key file holds either the 32 raw bytes or 64 hexadecimal digits (an optional
trailing newline is allowed), so it can be made with ``head -c 32 /dev/urandom``
or typed by hand.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

from protocol.errors import InputError

KEY_BYTES = 32


class KeyFileError(InputError):
    """A key file that is missing or is not 32 bytes / 64 hex digits."""


def parse_key(data: bytes, source: str = "key") -> bytes:
    """Return the 32-byte key held in ``data`` (raw or hex), or raise KeyFileError."""
    if len(data) == KEY_BYTES:
        return bytes(data)
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise KeyFileError(
        f"{source}: a mission key is {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex digits, "
        f"got {len(data)} bytes"
    )


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read a mission key file."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise KeyFileError(f"{p}: cannot read key file ({exc.strerror})") from exc
    return parse_key(data, str(p))


def write_key(path: str | os.PathLike[str], key: bytes | None = None) -> bytes:
    """Write ``key`` (or a fresh random one) as hex to ``path``, readable by the owner only."""
    key = secrets.token_bytes(KEY_BYTES) if key is None else parse_key(key)
    p = Path(path)
    p.write_text(key.hex() + "\n")
    p.chmod(0o600)
    return key


def default_key() -> bytes:
    """The development key used when no ``--key`` is given: fixed, public, and not a secret.

    Every process started without a key file agrees on it, so a local run works out of
    the box; a field deployment passes ``--key`` with a real secret.
    """
    return bytes(range(KEY_BYTES))
