"""The swarm across two hosts: two network namespaces joined by a veth pair.

Host A runs the sim bridge as the Zenoh router (listening on loopback and on its veth
address), the acoustic emulator (a peer on A's loopback) and the ground station; host B
runs two agents and a probe, each a Zenoh client of A's router. Nothing on B can reach
A's loopback, so every sample between the hosts went through the router. Multicast
scouting is off everywhere and the veth pair is the only link (DESIGN.md §8). Every
process holds the mission key file and nothing else: the mesh is mutual TLS with the
key's certificates, and a sniffer on B's end of the link sees no Zenoh key in clear.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from helpers import ROOT, small_scenario

from protocol.mission_key import write_passphrase_key

DURATION_S = 10.0
PORT = 7447  # a fresh namespace has every port free: the default one, as in the docs
TWO = small_scenario(
    "[[robots]]\nid = 1\nposition_m = [40.0, 50.0, 20.0]\n\n"
    "[[robots]]\nid = 2\nposition_m = [60.0, 50.0, 20.0]\n"
)

# On B, as a client of A's router: truth (A -> B) and the emulator's deliveries; prints
# what it saw as one JSON line when terminated.
PROBE = """
import json, signal, sys, threading
import zenoh
from protocol import topics as T
from protocol.acoustic import FrameKeys
from protocol.mission_key import load_key
from protocol.transport.mesh_auth import MeshAuth
from protocol.transport.zenoh_config import make_config

stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *_: stop.set())
key = load_key(sys.argv[2])
auth = MeshAuth(key, "observer", (1, 2))
session = zenoh.open(make_config(connect=[sys.argv[1]], mode="client", auth=auth))
truth, rx = {}, []
keys = FrameKeys(key)  # its epoch from the sim's clock

def on_truth(s):
    t = T.TRUTH.decode(s.payload.to_bytes())
    truth.setdefault(t.id, []).append(t.position_m)

def on_rx(s):
    r = T.ACOUSTIC_RX.decode(s.payload.to_bytes())
    if r.frame:  # in lockstep an empty frame marks each tick as delivered
        rx.append((r.dst, keys.decode(r.frame, r.t).src))

def on_clock(s):
    keys.epoch = T.CLOCK.decode(s.payload.to_bytes()).epoch

subs = [session.declare_subscriber(T.TRUTH.wildcard(), on_truth),
        session.declare_subscriber(T.CLOCK.key(), on_clock),
        session.declare_subscriber(T.ACOUSTIC_RX.wildcard(), on_rx)]
print("ready", [str(z) for z in session.info.routers_zid()], flush=True)
stop.wait()
ends = {i: (p[0], p[-1]) for i, p in truth.items()}
print(json.dumps({"truth": ends, "rx": rx}), flush=True)
session.close()
"""


# Every TCP payload on host B's end of the link, for the run: the key expressions Zenoh
# frames carry ("asr/...") must never be seen in it.
SNIFFER = """
import json, signal, socket, threading
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *_: stop.set())
s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x0003))
s.bind(("veth0", 0))
s.settimeout(0.2)
print("ready", flush=True)
seen, tcp, clear = 0, 0, 0
while not stop.is_set():
    try:
        frame = s.recv(65535)
    except TimeoutError:
        continue
    seen += 1
    if frame[12:14] != b"\\x08\\x00" or frame[23] != 6:  # IPv4, TCP
        continue
    ihl = (frame[14] & 0x0F) * 4
    data = frame[14 + ihl + (frame[14 + ihl + 12] >> 4) * 4:]
    tcp += len(data)
    clear += data.count(b"asr/")
print(json.dumps({"frames": seen, "tcp_bytes": tcp, "clear": clear}), flush=True)
"""


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@dataclass
class Hosts:
    a: str  # namespace names
    b: str
    addr_a: str  # veth addresses
    addr_b: str


def _delete(ns: str) -> None:
    # anything still running in our own namespace was started by this test
    pids = _ip("netns", "pids", ns).stdout.split()
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)
    _ip("netns", "del", ns)


@pytest.fixture
def hosts():
    """Two fresh namespaces, A and B, with lo up and a veth pair on a private /30."""
    if os.geteuid() != 0:
        pytest.skip("needs root to make network namespaces (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2's ip for network namespaces")
    token = secrets.token_hex(3)
    a, b = f"asr-mh-a-{token}", f"asr-mh-b-{token}"
    net = f"10.213.{int(token[:2], 16)}"
    made: list[str] = []
    try:
        for ns in (a, b):
            r = _ip("netns", "add", ns)
            if r.returncode != 0:
                pytest.skip(f"ip netns add does not work here: {r.stderr.strip()}")
            made.append(ns)
        # the pair is made inside the namespaces: nothing appears on the host's side
        steps = [
            ("link", "add", "veth0", "netns", a, "type", "veth", "peer", "name", "veth0",
             "netns", b),
            ("-n", a, "addr", "add", f"{net}.1/30", "dev", "veth0"),
            ("-n", b, "addr", "add", f"{net}.2/30", "dev", "veth0"),
        ]  # fmt: skip
        for ns in (a, b):
            if shutil.which("sysctl"):  # no IPv6 on the pair: not even neighbour discovery
                steps.append(("netns", "exec", ns, "sysctl", "-qw",
                              "net.ipv6.conf.veth0.disable_ipv6=1"))  # fmt: skip
            steps += [("-n", ns, "link", "set", "lo", "up"),
                      ("-n", ns, "link", "set", "veth0", "up"),
                      ("netns", "exec", ns, sys.executable, "-c", "pass")]  # fmt: skip
        for step in steps:
            r = _ip(*step)
            if r.returncode != 0:
                pytest.skip(f"ip {' '.join(step)} does not work here: {r.stderr.strip()}")
        yield Hosts(a, b, f"{net}.1", f"{net}.2")
    finally:
        for ns in made:
            _delete(ns)


class Procs:
    """Processes started in a namespace, their output in files (no pipe fills up)."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, ns: str, *args: str) -> subprocess.Popen:
        env = dict(os.environ, CAN_INTERFACE="asr_zenoh")  # the CAN buses ride the mesh
        with open(self.tmp / f"{name}.out", "w") as out, open(self.tmp / f"{name}.err", "w") as err:
            p = subprocess.Popen(
                ["ip", "netns", "exec", ns, sys.executable, *args],
                cwd=ROOT,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=err,
            )
        self.procs[name] = p
        return p

    def out(self, name: str) -> str:
        return (self.tmp / f"{name}.out").read_text()

    def err(self, name: str) -> str:
        return (self.tmp / f"{name}.err").read_text()

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def procs(hosts, tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.stop()  # before the namespaces go


def _wait_line(path: Path, prefix: str, timeout: float) -> str | None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for line in path.read_text().splitlines():
            if line.startswith(prefix):
                return line
        time.sleep(0.05)
    return None


def test_agents_on_another_host_join_through_the_router(hosts, procs, tmp_path):
    sc = tmp_path / "two.toml"
    sc.write_text(TWO)
    key = tmp_path / "mission.key"
    write_passphrase_key(key)  # every host gets this file; it is all they need
    router = f"tls/{hosts.addr_a}:{PORT}"
    dur = str(DURATION_S)
    asr = ("-m", "asr_swarm")
    procs.start("sniffer", hosts.b, "-c", SNIFFER)
    assert _wait_line(tmp_path / "sniffer.out", "ready", 30), procs.err("sniffer")
    procs.start("sim", hosts.a, *asr, "sim", "--scenario", str(sc), "--lockstep",
                "--speedup", "max", "--duration", dur, "--ack-timeout", "30", "--mode", "router",
                "--listen", f"tls/127.0.0.1:{PORT}", "--listen", router,
                "--key", str(key))  # fmt: skip
    procs.start("acoustic", hosts.a, *asr, "acoustic", "--scenario", str(sc),
                "--duration", dur, "--key", str(key))  # fmt: skip
    procs.start("gcs", hosts.a, *asr, "gcs", "--headless", "--key", str(key),
                "--listen", f"udpin:{hosts.addr_a}:14550")  # fmt: skip
    procs.start("probe", hosts.b, "-c", PROBE, router, str(key))
    # a client's open returns once it has its router (a few retries if the sim is slow)
    assert _wait_line(tmp_path / "probe.out", "ready", 30), procs.err("probe")
    for rid in (1, 2):
        procs.start(f"agent{rid}", hosts.b, *asr, "agent", "--scenario", str(sc),
                    "--id", str(rid), "--autostart", "--mode", "client", "--connect", router,
                    "--gcs", f"udpout:{hosts.addr_a}:14550", "--key", str(key))  # fmt: skip
    sim = procs.procs["sim"]
    try:
        sim.wait(timeout=90)
        procs.procs["acoustic"].wait(timeout=15)
    finally:
        procs.stop()
    errs = {name: procs.err(name) for name in procs.procs}
    for name, err in errs.items():
        assert "Traceback" not in err, f"{name}:\n{err}"
    sim_err = errs["sim"]
    assert sim.returncode == 0, sim_err

    # the agents on B joined the lockstep and held it to the end
    status = re.findall(r"t=(\S+) s tick=(\d+) .* agents=(\d+) .* can_rx=(\d+)", sim_err)
    assert len(status) == int(DURATION_S), sim_err
    assert all(agents == "2" for _, _, agents, _ in status), sim_err
    assert status[-1][1] == str(int(DURATION_S * 50))
    assert f"stopped at t={DURATION_S:.2f} s" in sim_err
    assert "dropped from the lockstep" not in sim_err
    # their set-points crossed to the sim's ESCs: eight frames a tick (four jets each)
    can_rx = [int(c) for _, _, _, c in status]
    assert can_rx[0] > 0 and can_rx == sorted(can_rx)
    assert can_rx[-1] >= 0.9 * 8 * DURATION_S * 50

    # truth crossed A -> B, and shows the robots moved
    seen = json.loads(procs.out("probe").splitlines()[-1])
    for rid in ("1", "2"):
        first, last = seen["truth"][rid]
        moved = sum((p - q) ** 2 for p, q in zip(first, last, strict=True)) ** 0.5
        assert moved > 0.5, f"robot {rid} moved {moved:.2f} m"
    # each robot's acoustic frames went B -> A, through the emulator, and back to the other
    pairs = {tuple(x) for x in seen["rx"]}
    assert {(1, 2), (2, 1)} <= pairs, seen["rx"]
    delivered = re.search(r"^\s+delivered\s+(\d+)$", procs.out("acoustic"), re.M)
    assert delivered and int(delivered.group(1)) >= 2, procs.out("acoustic")

    # MAVLink from B reached the ground station on A
    lines = [json.loads(line) for line in procs.out("gcs").splitlines()]
    heard = {x["id"] for x in lines if x.get("event") == "appeared"}
    heard |= {x["id"] for x in lines if x["type"] == "robot" and x["received"] > 0}
    assert heard == {1, 2}, procs.out("gcs")

    # and nothing crossed in the clear: the link carried TLS, no Zenoh key in sight
    sniffed = json.loads(procs.out("sniffer").splitlines()[-1])
    assert sniffed["tcp_bytes"] > 100_000 and sniffed["clear"] == 0, sniffed
