"""Who may join the mesh, and what each may say on it: mutual TLS with certificates made
from the mission key, and Zenoh's access control by certificate common name.

Every process's session speaks TLS (``tls/`` endpoints) and shows a certificate; a peer
with no certificate signed by the mission's CA does not get a link at all, so it neither
receives a sample nor gets one taken. The CA and every role's certificate are derived from
the mission key (HKDF-SHA256, labelled per role, as Ed25519 keys), so ``--key FILE`` is
all a process needs, on one host or several, and a new mission key makes a new CA. The
roles, by common name: ``sim``, ``acoustic``, ``launcher``, ``observer`` (bus tools and
listeners: reads everything, says nothing), ``agent-<id>``, and ``router``: the sim when
it routes for clients on other hosts (``--mode router``). Behind a router, a client hears
everything from the router's link, so a router's word is taken for any key: it enforces
the policy on what each client gives it, and what it passes on was checked there.

The access-control policy (``acl``; default deny) then says what each role may put, and
every process enforces it on what it receives, so a credentialed agent cannot publish as
another: agent N only its tick acks, its modem's frames, its status and the flight
controller's side of its CAN bus (``asr/can/N/fc``); the sim the clock, ``asr/sim/**`` and
the ESCs' side of every bus (``asr/can/*/esc``); the emulator ``asr/acoustic/rx/*`` and its
statistics; the launcher anything (it carries out the scenario's faults, mesh faults
included), and only it ``asr/faults``. What is sent to an agent is limited too: the clock,
its own sensors, its modem's deliveries and its ESCs, never another robot's data nor the
truth.

Why mutual TLS and not usrpwd over TLS: a user name and password are one shared secret
that a process shows to whoever it connects to, so every peer would learn the others' and
could log in as them; a certificate proves its key without giving it away, and carries the
role the access control names. The limit, as for the MAVLink signatures and the acoustic
tags: every process holds the mission key, so a process that is compromised can make any
role's certificate. What the key protects against is everyone who does not hold it.
"""

from __future__ import annotations

import datetime
import hashlib
import ipaddress
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PREFIX = "asr"
# Fixed validity: the certificates are the key's, the same whenever they are made.
NOT_BEFORE = datetime.datetime(2020, 1, 1, tzinfo=datetime.UTC)
NOT_AFTER = datetime.datetime(2100, 1, 1, tzinfo=datetime.UTC)
CA_NAME = "asr-swarm mission CA"
FIXED_ROLES = ("sim", "router", "acoustic", "launcher", "observer")


@dataclass(frozen=True)
class MeshAuth:
    """What a process needs to join the mesh: the mission key, its role, and the mission's
    robots (the access-control policy names each agent)."""

    key: bytes
    role: str
    roster: tuple[int, ...]
    directory: Path | None = None  # where its files go; None: ``runtime_dir``

    def __post_init__(self) -> None:
        check_role(self.role)

    def files(self) -> dict[str, str]:
        """The role's PEM files, written to ``directory``; their paths."""
        where = self.directory or runtime_dir(self.key, self.role)
        return write(credentials(self.key, self.role), where)


def agent_role(robot_id: int) -> str:
    return f"agent-{int(robot_id)}"


def check_role(role: str) -> str:
    """``role`` if it is one (ValueError naming the roles if not)."""
    if role in FIXED_ROLES:
        return role
    head, _, tail = role.partition("-")
    if head == "agent" and tail.isdigit() and 1 <= int(tail) <= 254:
        return role
    raise ValueError(f"mesh role {role!r} is not one of {', '.join(FIXED_ROLES)}, agent-<id>")


def _seed(key: bytes, label: str) -> bytes:
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.kdf.hkdf import HKDF

    return HKDF(hashes.SHA256(), 32, salt=b"asr-swarm mesh", info=label.encode()).derive(key)


@dataclass(frozen=True)
class Credentials:
    """One role's certificate and key, and the mission CA's certificate (PEM)."""

    role: str
    ca_pem: bytes
    cert_pem: bytes
    key_pem: bytes


def _ca_usage() -> Any:
    from cryptography import x509

    return x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                         content_commitment=False, key_encipherment=False,
                         data_encipherment=False, key_agreement=False, encipher_only=False,
                         decipher_only=False)  # fmt: skip


def credentials(key: bytes, role: str) -> Credentials:
    """``role``'s credentials for the mission whose key is ``key`` (deterministic)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ed25519
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    check_role(role)
    ca_key = ed25519.Ed25519PrivateKey.from_private_bytes(_seed(key, "ca"))
    me = ed25519.Ed25519PrivateKey.from_private_bytes(_seed(key, f"role {role}"))
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, CA_NAME)])

    def builder(subject: x509.Name, public: Any, serial: bytes) -> x509.CertificateBuilder:
        return (
            x509.CertificateBuilder()
            .subject_name(subject)
            .issuer_name(ca_name)
            .public_key(public)
            .serial_number(int.from_bytes(serial[:8], "big") | 1)
            .not_valid_before(NOT_BEFORE)
            .not_valid_after(NOT_AFTER)
        )

    ca = (
        builder(ca_name, ca_key.public_key(), _seed(key, "ca serial"))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_ca_usage(), critical=True)
        .sign(ca_key, None)
    )
    # The name TLS checks is not the identity here (the CA-signed common name is): a
    # link's host name is not checked (verify_name_on_connect off), these are for tools.
    names = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, role)])
    usage = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
    leaf = (
        builder(subject, me.public_key(), _seed(key, f"serial {role}"))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(x509.ExtendedKeyUsage(usage), critical=False)
        .sign(ca_key, None)
    )
    pem = serialization.Encoding.PEM
    key_pem = me.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    return Credentials(role, ca.public_bytes(pem), leaf.public_bytes(pem), key_pem)


def write(creds: Credentials, directory: Path) -> dict[str, str]:
    """The three PEM files in ``directory`` (made 0700, files 0600); their paths."""
    directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    directory.chmod(0o700)
    files = {"ca": ("ca.pem", creds.ca_pem), "cert": (f"{creds.role}.pem", creds.cert_pem),
             "key": (f"{creds.role}.key", creds.key_pem)}  # fmt: skip
    paths = {}
    for what, (name, data) in files.items():
        path = directory / name
        tmp = directory / f".{name}.{os.getpid()}"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)  # processes of one mission write the same bytes: any wins
        paths[what] = str(path)
    return paths


def runtime_dir(key: bytes, role: str) -> Path:
    """Where a process keeps its role's PEM files: per user, mission key and role, so that
    runs do not pile them up (the files are the same for every run with that key)."""
    fingerprint = hashlib.sha256(b"asr-swarm mesh files" + key).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"asr-mesh-{os.getuid()}" / fingerprint / role


def tls_section(paths: dict[str, str]) -> dict[str, Any]:
    """Zenoh's ``transport/link/tls`` for these files: mutual TLS, both directions."""
    return {
        "root_ca_certificate": paths["ca"],
        "enable_mtls": True,
        "listen_private_key": paths["key"],
        "listen_certificate": paths["cert"],
        "connect_private_key": paths["key"],
        "connect_certificate": paths["cert"],
        "verify_name_on_connect": False,
    }


# --- The access-control policy -----------------------------------------------------------

SUBSCRIBING = ["declare_subscriber", "declare_queryable", "liveliness_token",
               "declare_liveliness_subscriber", "liveliness_query"]  # fmt: skip


def may_put(role: str) -> list[str]:
    """The keys ``role`` may publish."""
    check_role(role)
    if role == "sim":
        return [f"{PREFIX}/clock", f"{PREFIX}/sim/**", f"{PREFIX}/can/*/esc"]
    if role == "acoustic":
        return [f"{PREFIX}/acoustic/rx/*", f"{PREFIX}/acoustic/stats"]
    if role in ("launcher", "router"):
        return [f"{PREFIX}/**"]
    if role == "observer":
        return []
    n = int(role.split("-")[1])
    return [f"{PREFIX}/clock/ack/{n}", f"{PREFIX}/acoustic/tx/{n}",
            f"{PREFIX}/agent/{n}/status", f"{PREFIX}/can/{n}/fc"]  # fmt: skip


def may_get(role: str) -> list[str]:
    """The keys a process sends ``role``: an agent what a robot may know (never truth)."""
    check_role(role)
    if not role.startswith("agent-"):
        return [f"{PREFIX}/**"]
    n = int(role.split("-")[1])
    return [f"{PREFIX}/sim/{n}/sensors", f"{PREFIX}/acoustic/rx/{n}", f"{PREFIX}/can/{n}/esc"]


def acl(roster: Iterable[int]) -> dict[str, Any]:
    """Zenoh's ``access_control`` for a mission whose robots are ``roster``: every role may
    subscribe to anything; ``may_put`` what it may say (taken in), ``may_get`` what it is
    sent (sent out). Default deny."""
    roles = [*FIXED_ROLES, *(agent_role(i) for i in sorted(set(roster)))]
    rules: list[dict[str, Any]] = [{"id": "subscribe", "messages": SUBSCRIBING,
                                    "flows": ["ingress", "egress"], "permission": "allow",
                                    "key_exprs": [f"{PREFIX}/**"]}]  # fmt: skip
    policies = []
    subjects = []
    for role in roles:
        subjects.append({"id": role, "cert_common_names": [role]})
        mine = ["subscribe"]
        for flow, keys in (("ingress", may_put(role)), ("egress", may_get(role))):
            if keys:
                rule = f"{flow} {role}"
                rules.append({"id": rule, "messages": ["put", "delete"], "flows": [flow],
                              "permission": "allow", "key_exprs": keys})  # fmt: skip
                mine.append(rule)
        policies.append({"rules": mine, "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}  # fmt: skip
