import subprocess
import sys
from pathlib import Path

import can
import can.util
import pytest

# the launcher's, for the tests too (the alias marks it as conftest's to hand out)
from sim_bridge.mission import free_port as free_port

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@pytest.fixture
def no_can_config(monkeypatch):
    """No python-can configuration from the environment or files: open_bus's own choice."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    monkeypatch.setattr(can, "rc", {})
    return monkeypatch


@pytest.fixture
def paper_text() -> str:
    return (SCENARIOS / "paper.toml").read_text()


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


def run_mission(scenario: Path, out: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    """``asr-swarm mission`` as a user runs it, in lockstep (the default)."""
    return subprocess.run(
        [sys.executable, "-m", "asr_swarm", "mission", "--scenario", str(scenario),
         "--out", str(out)],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
