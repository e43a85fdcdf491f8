"""Mission keys made from a passphrase are MAVProxy's keys; ``asr-swarm key`` writes them
private, refuses to overwrite, and refuses a passphrase MAVProxy could not be given."""

from __future__ import annotations

import stat
import subprocess
import sys

import pytest
from MAVProxy.modules.mavproxy_signing import SigningModule

from protocol.mission_key import (
    KeyFileError,
    key_from_passphrase,
    load_key,
    passphrase_path,
    write_passphrase_key,
)


def test_a_passphrase_key_is_the_one_mavproxy_makes():
    mavproxy = SigningModule.passphrase_to_key(None, "ocean-7-sphere")
    assert key_from_passphrase("ocean-7-sphere") == bytes(mavproxy)


@pytest.mark.parametrize("bad", ["", "two words", "tab\there", "naïve"])
def test_a_passphrase_mavproxy_cannot_take_is_refused(bad):
    with pytest.raises(KeyFileError, match="one word of printable ASCII"):
        key_from_passphrase(bad)


def test_written_private_and_read_back(tmp_path):
    key = tmp_path / "k"
    word = write_passphrase_key(key)
    assert load_key(key) == key_from_passphrase(word)
    assert passphrase_path(key).read_text() == word + "\n"
    for p in (key, passphrase_path(key)):
        assert stat.S_IMODE(p.stat().st_mode) == 0o600


def key_command(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "asr_swarm", "key", *args], capture_output=True,
                          text=True, timeout=60)  # fmt: skip


def test_the_key_command(tmp_path):
    key = tmp_path / "mission.key"
    done = key_command(str(key))
    assert done.returncode == 0 and "signing key $(cat" in done.stdout
    done = key_command(str(key))
    assert done.returncode == 2 and "--force" in done.stderr  # it exists
    (tmp_path / "word").write_text("deep-blue\n")
    assert (
        key_command(str(key), "--force", "--passphrase-file", str(tmp_path / "word")).returncode
        == 0
    )
    assert load_key(key) == key_from_passphrase("deep-blue")
    done = key_command(str(key), "--force", "--passphrase-file", str(tmp_path / "nope"))
    assert done.returncode == 2 and "nope" in done.stderr
