"""The 32-byte mission key shared by every robot and the ground station.

One key authenticates acoustic frames (HMAC tag) and signs MAVLink 2 commands.
A key file holds either the 32 raw bytes or 64 hexadecimal digits (an optional
trailing newline is allowed), so it can be made with ``head -c 32 /dev/urandom``
or typed by hand.
"""

from __future__ import annotations

import hashlib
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
    _write_private(Path(path), key.hex() + "\n")
    return key


def _write_private(p: Path, text: str) -> None:
    # made 0600 from the start: no moment where another user could read the secret
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    p.chmod(0o600)  # an existing file keeps its mode through O_TRUNC


def key_from_passphrase(passphrase: str) -> bytes:
    """The key MAVProxy makes of ``signing key <passphrase>``: SHA-256 of its ASCII bytes.
    One word (MAVProxy splits its command line on spaces), printable ASCII."""
    if (
        not passphrase
        or not passphrase.isascii()
        or not passphrase.isprintable()
        or any(c.isspace() for c in passphrase)
    ):
        raise KeyFileError("a passphrase is one word of printable ASCII (MAVProxy's rule)")
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def write_passphrase_key(path: str | os.PathLike[str], passphrase: str | None = None) -> str:
    """Write a mission key made from ``passphrase`` (or a fresh random one) to ``path``,
    and the passphrase beside it (``<path>.passphrase``), both readable by the owner only;
    return the passphrase. A MAVProxy user signs with ``signing key <passphrase>``."""
    passphrase = secrets.token_urlsafe(24) if passphrase is None else passphrase
    write_key(path, key_from_passphrase(passphrase))
    _write_private(passphrase_path(path), passphrase + "\n")
    return passphrase


def passphrase_path(key_path: str | os.PathLike[str]) -> Path:
    """Where ``write_passphrase_key`` puts the passphrase of the key at ``key_path``."""
    return Path(f"{os.fspath(key_path)}.passphrase")


def default_key() -> bytes:
    """The development key used when no ``--key`` is given: fixed, public, and not a secret.

    Every process started without a key file agrees on it, so a local run works out of
    the box; a field deployment passes ``--key`` with a real secret.
    """
    return bytes(range(KEY_BYTES))
