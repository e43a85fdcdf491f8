"""What many tests share: paths, small scenarios, a free port and the mission as a user
runs it. Imported by name (pytest puts ``tests/`` on the path, see pyproject.toml)."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

# the launcher's, for the tests too
from sim_bridge.mission.procs import free_port as free_port

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def small_scenario(robots: str, extra: str = "") -> str:
    """The paper's world, signal and limits with these [[robots]] tables and one target."""
    head = (SCENARIOS / "paper.toml").read_text().split("[[robots]]")[0]
    return f"{head}{extra}\n{robots}\n[[targets]]\nposition_m = [42.0, 53.0, 10.0]\n"


ONE_ROBOT = small_scenario("[[robots]]\nid = 1\nposition_m = [50.0, 50.0, 20.0]\n")


def robots_toml(*positions: tuple[float, float, float]) -> str:
    """[[robots]] tables with ids 1, 2, ... at these positions."""
    return "".join(
        f"\n[[robots]]\nid = {i}\nposition_m = {list(p)}\n" for i, p in enumerate(positions, 1)
    )


def run_mission(
    scenario: Path, out: Path, timeout: float = 600, key: Path | None = None
) -> subprocess.CompletedProcess:
    """``asr-swarm mission`` as a user runs it, in lockstep (the default)."""
    flags = [] if key is None else ["--key", str(key)]
    return subprocess.run(
        [sys.executable, "-m", "asr_swarm", "mission", "--scenario", str(scenario),
         "--out", str(out), *flags],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def assert_all_exited_cleanly(report: dict, out: Path) -> None:
    """Every process of the mission exited 0; else the failure shows the logs of those
    that did not (a stack dump, when the launcher had to abort one)."""
    bad = {name: code for name, code in report["processes"].items() if code != 0}
    logs = "".join(
        f"\n--- {name} (exit {code}): {out / 'logs' / f'{name}.log'}\n"
        + (out / "logs" / f"{name}.log").read_text()[-6000:]
        for name, code in bad.items()
        if (out / "logs" / f"{name}.log").exists()
    )
    assert not bad, f"{bad}{logs}"


@contextlib.contextmanager
def vcan_link(name: str) -> Iterator[str]:
    """The vcan interface ``name``, up; made (and removed after) when it is missing.
    Skips the test, with the kernel's reason, where vcan cannot be made."""
    made = False
    if not Path(f"/sys/class/net/{name}").exists():
        try:
            r = subprocess.run(["ip", "link", "add", "dev", name, "type", "vcan"],
                               capture_output=True, text=True, timeout=10)  # fmt: skip
        except (OSError, subprocess.TimeoutExpired) as exc:
            pytest.skip(f"vcan unavailable: {exc}")
        if r.returncode != 0:
            pytest.skip(f"vcan unavailable: {(r.stderr or r.stdout).strip()}")
        made = True
    try:
        subprocess.run(["ip", "link", "set", "up", name], check=True, timeout=10)
        yield name
    finally:
        if made:
            subprocess.run(["ip", "link", "delete", "dev", name], check=False, timeout=10)


def mesh_endpoint() -> str:
    """A free loopback endpoint for a process's mesh (TLS: the mesh is authenticated)."""
    return f"tls/127.0.0.1:{free_port()}"


def mesh_session(
    endpoint: str, role: str = "observer", key: bytes | None = None, roster=range(1, 9)
) -> Any:
    """A Zenoh session joined to ``endpoint`` as ``role``, with the mission key ``key``
    (default: the development key, what processes use without --key)."""
    import zenoh

    from protocol.mission_key import default_key
    from protocol.transport.mesh_auth import MeshAuth
    from protocol.transport.zenoh_config import make_config

    auth = MeshAuth(default_key() if key is None else key, role, tuple(roster))
    return zenoh.open(make_config(connect=[endpoint], listen=[], auth=auth))


def truth_listener(endpoint: str, key_file: Path | None = None) -> tuple[object, object, list]:
    """A Zenoh session on ``endpoint`` (with the mission key in ``key_file``, else the
    development key) gathering robot 1's truth samples into a list: (session, subscriber,
    samples); close the session when done."""
    from protocol import topics as T
    from protocol.mission_key import load_key

    session = mesh_session(endpoint, key=None if key_file is None else load_key(key_file))
    seen: list = []
    sub = session.declare_subscriber(
        T.TRUTH.key(1), lambda s: seen.append(T.TRUTH.decode(s.payload.to_bytes()))
    )
    return session, sub, seen


class Processes:
    """``asr-swarm`` processes a test started (stderr piped); ``stop`` ends the ones still
    running and returns every one's stderr."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str, stdout: int = subprocess.DEVNULL) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, "-m", "asr_swarm", *args], stdout=stdout,
                             stderr=subprocess.PIPE, text=True)  # fmt: skip
        self.procs.append(p)
        return p

    def stop(self) -> list[str]:
        errs = []
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
            try:
                errs.append(p.communicate(timeout=10)[1])
            except subprocess.TimeoutExpired:
                p.kill()
                errs.append(p.communicate()[1])
        return errs
