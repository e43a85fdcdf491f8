"""The authenticated mesh in-process: certificates made from the mission key, mutual TLS
and the access-control policy, with real Zenoh sessions on loopback. Nobody without the
key gets a link; with it, each role says only its own keys, and an agent is sent only what
a robot may know."""

from __future__ import annotations

import json
import os
import stat
import time

import pytest
import zenoh
from helpers import mesh_endpoint

from protocol.mission_key import default_key
from protocol.transport import mesh_auth as A
from protocol.transport.zenoh_config import EPHEMERAL_ENDPOINT as EPHEMERAL
from protocol.transport.zenoh_config import make_config

KEY = default_key()
OTHER_KEY = bytes(range(32, 64))


def test_credentials_are_the_keys_own_and_chain_to_its_ca():
    from cryptography import x509

    a, b = A.credentials(KEY, "agent-3"), A.credentials(KEY, "agent-3")
    assert a == b  # made the same by every process of the mission
    cert, ca = x509.load_pem_x509_certificate(a.cert_pem), x509.load_pem_x509_certificate(a.ca_pem)
    cn = cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value
    assert cn == "agent-3" and cert.issuer == ca.subject
    cert.verify_directly_issued_by(ca)
    assert A.credentials(OTHER_KEY, "agent-3").ca_pem != a.ca_pem  # another mission, another CA
    with pytest.raises(ValueError, match="agent-<id>"):
        A.credentials(KEY, "agent-999")


def test_the_files_are_private(tmp_path):
    paths = A.write(A.credentials(KEY, "sim"), tmp_path / "sim")
    assert stat.S_IMODE((tmp_path / "sim").stat().st_mode) == 0o700
    for p in paths.values():
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o600


@pytest.fixture
def mesh():
    """A hub as the sim; ``join(role, key, **tls)`` opens more sessions to it."""
    ep = mesh_endpoint()
    sessions = []

    def join(role: str | None, key: bytes = KEY, *, listen: bool = False) -> zenoh.Session:
        if role is None:  # no credentials at all: TLS to the endpoint, no certificate
            ca = A.write(A.credentials(KEY, "observer"), A.runtime_dir(KEY, "observer"))["ca"]
            cfg = {"root_ca_certificate": ca}
            c = zenoh.Config.from_json5(json.dumps({
                "mode": "peer", "connect": {"endpoints": [ep]}, "listen": {"endpoints": []},
                "scouting": {"multicast": {"enabled": False}},
                "transport": {"link": {"tls": cfg}}}))  # fmt: skip
        else:
            # peers do not route for each other: each listens too, as processes do
            auth = A.MeshAuth(key, role, (1, 2))
            c = make_config(connect=[] if listen else [ep], listen=[ep if listen else EPHEMERAL],
                            auth=auth)  # fmt: skip
        sessions.append(zenoh.open(c))
        return sessions[-1]

    join("sim", listen=True)
    yield join
    for s in reversed(sessions):
        s.close()


def heard(session: zenoh.Session, key: str) -> list[bytes]:
    got: list[bytes] = []
    session.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    return got


def settle() -> None:
    time.sleep(1.5)  # links up, subscriptions known


def test_without_the_key_a_session_neither_hears_nor_is_heard(mesh):
    sim = mesh("sim")
    seen_by_sim = heard(sim, "asr/**")
    intruders = [mesh(None), mesh("agent-1", OTHER_KEY)]  # no certificate; another mission's
    heard_by = [heard(s, "asr/clock") for s in intruders]
    settle()
    for s in intruders:
        s.put("asr/faults", b"forged")
        s.put("asr/can/1/fc", b"forged")
    for _ in range(5):
        sim.put("asr/clock", b"tick")
        time.sleep(0.1)
    time.sleep(0.5)
    assert heard_by == [[], []]
    assert b"forged" not in seen_by_sim and seen_by_sim.count(b"tick") == 5  # its own, local


def arrived(mesh, sender: str, receiver: str, keys: tuple[str, ...]) -> list[bytes]:
    """Which of ``keys`` (each put with itself as payload) ``receiver`` got from ``sender``."""
    got = heard(mesh(receiver), "asr/**")
    speaker = mesh(sender)
    settle()
    for key in keys:
        speaker.put(key, key.encode())
    time.sleep(1.0)
    return sorted(got)


def test_a_credentialed_agent_says_only_its_own_keys(mesh):
    keys = ("asr/clock/ack/2", "asr/can/2/fc", "asr/clock/ack/1", "asr/can/1/fc",
            "asr/acoustic/tx/1", "asr/clock", "asr/faults", "asr/sim/1/truth")  # fmt: skip
    assert arrived(mesh, "agent-2", "observer", keys) == [b"asr/can/2/fc", b"asr/clock/ack/2"]


def test_an_agent_is_sent_only_what_a_robot_may_know(mesh):
    keys = ("asr/clock", "asr/sim/1/sensors", "asr/sim/1/sensors/imu", "asr/sim/1/truth",
            "asr/sim/2/sensors", "asr/can/1/esc", "asr/can/2/esc")  # fmt: skip
    assert arrived(mesh, "sim", "agent-1", keys) == [b"asr/can/1/esc", b"asr/sim/1/sensors"]


def test_the_credentials_command_makes_a_config_a_plain_zenoh_program_can_join_with(tmp_path):
    import subprocess
    import sys

    from protocol.mission_key import write_key

    key = write_key(tmp_path / "mission.key")
    ep = mesh_endpoint()
    sim = zenoh.open(make_config(connect=[], listen=[ep], auth=A.MeshAuth(key, "sim", (1,))))
    try:
        done = subprocess.run(
            [sys.executable, "-m", "asr_swarm", "credentials", "--key",
             str(tmp_path / "mission.key"), "--out", str(tmp_path / "obs"), "--connect", ep],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        tool = zenoh.open(zenoh.Config.from_file(str(tmp_path / "obs" / "zenoh.json5")))
        got = heard(tool, "asr/clock")
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:
            sim.put("asr/clock", b"tick")
            time.sleep(0.1)
        tool.close()
        assert got and got[0] == b"tick"
    finally:
        sim.close()
