"""What many tests share: paths, small scenarios, a free port and the mission as a user
runs it. Imported by name (pytest puts ``tests/`` on the path, see pyproject.toml)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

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
