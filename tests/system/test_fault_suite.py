"""The fault-injection suite: whole missions (every process) with faults, judged by report.json.

Each mission is three robots around one target in the paper's world: 8 to 10 m from it
(about 25 s of sim time when nothing goes wrong), or 15 to 21 m (about two minutes) where
the fault needs a longer mission.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import pytest
from helpers import robots_toml, run_mission, small_scenario

pytestmark = pytest.mark.faults

NEAR = robots_toml((35.0, 50.0, 12.0), (48.0, 58.0, 8.0), (45.0, 45.0, 15.0))
AWAY = robots_toml((90.0, 10.0, 80.0), (95.0, 15.0, 85.0), (85.0, 5.0, 90.0))
FARTHER = robots_toml((30.0, 45.0, 15.0), (55.0, 60.0, 12.0), (45.0, 35.0, 20.0))


def scenario(faults: str = "", robots: str = NEAR) -> str:
    return small_scenario(robots) + faults


def fault(kind: str, at_s: float, **fields: Any) -> str:
    body = "".join(f"{k} = {json.dumps(v)}\n" for k, v in fields.items())
    return f'\n[[faults]]\nat_s = {at_s}\nkind = "{kind}"\n{body}'


def mission(tmp_path: Path, text: str, *, locked: bool = True) -> dict[str, Any]:
    sc = tmp_path / "faulty.toml"
    sc.write_text(text)
    r = run_mission(sc, tmp_path / "mission")
    assert r.returncode == (0 if locked else 1), r.stdout + r.stderr
    left = subprocess.run(["pgrep", "-f", str(sc)], capture_output=True, text=True).stdout
    assert not left.strip(), f"processes left behind: {left}"
    return json.loads((tmp_path / "mission" / "report.json").read_text())


def acoustic_drops(report: dict[str, Any]) -> dict[str, int]:
    return report["acoustic"]["drops"]


def test_acoustic_loss_of_30_percent_and_the_mission_completes(tmp_path):
    rep = mission(tmp_path, scenario(fault("acoustic_loss", 0.0, duration_s=3000.0, rate=0.3)))
    assert rep["all_locked"]
    out = rep["acoustic"]["outcomes"]
    share = out["injected_loss"] / (out["injected_loss"] + out["delivered"])
    assert 0.2 < share < 0.4, out


def test_burst_loss_and_the_mission_completes(tmp_path):
    burst = fault("acoustic_burst", 0.0, duration_s=3000.0, p_gb=0.1, p_bg=0.3)
    rep = mission(tmp_path, scenario(burst))
    assert rep["all_locked"]
    assert acoustic_drops(rep).get("injected_loss", 0) > 0


def test_a_60_s_partition_and_the_mission_completes(tmp_path):
    split = fault("acoustic_partition", 2.0, duration_s=60.0, groups=[[1], [2, 3]])
    rep = mission(tmp_path, scenario(split, FARTHER))
    assert rep["all_locked"]
    assert acoustic_drops(rep)["partition"] > 0
    (f,) = rep["faults"]
    assert f["kind"] == "acoustic_partition" and f["until_s"] == 62.0


def test_a_killed_agent_is_marked_and_the_others_complete(tmp_path):
    rep = mission(tmp_path, scenario(fault("kill_agent", 5.0, robot=3)))
    assert rep["all_locked"]
    assert rep["targets"][0]["locked_by"] in (1, 2)
    dead = rep["robots"]["3"]
    assert dead["exit_code"] == -9 and dead["process"]["starts"] == 1
    ((down, back),) = dead["process"]["down"]
    assert 5.0 <= down < 8.0 and back is None
    assert dead["last_status_s"] <= down + 0.1  # nothing from it after the kill
    assert 3 in rep["lockstep_dropped"]
    assert rep["faults"][0]["result"] == "killed"
    assert all(rep["robots"][r]["exit_code"] == 0 for r in ("1", "2"))


def test_a_restarted_agent_rejoins(tmp_path):
    # nobody is near the target, so the mission outlives the restart (and runs to its limit)
    text = small_scenario(AWAY).replace("max_time_s = 3600.0", "max_time_s = 60.0")
    faults = fault("kill_agent", 5.0, robot=3) + fault("restart_agent", 15.0, robot=3)
    rep = mission(tmp_path, text + faults, locked=False)
    robot = rep["robots"]["3"]
    assert robot["process"]["starts"] == 2 and robot["process"]["exit_codes"] == [-9, 0]
    ((down, back),) = robot["process"]["down"]
    assert 5.0 <= down < 8.0 and 15.0 <= back < 18.0
    assert robot["last_status_s"] > 55.0  # it reports again, to the end
    assert robot["loops"]["fast"]["runs"] > 10 * 50  # its fast loop runs again
    assert robot["mavlink"]["received_by_gcs"] > 0
    assert rep["faults"][1]["result"] == "restarted"
    # its counts cover both processes, the first to its last status before the kill (once
    # a second): at most 2 s of frames, 200 a second, are the ESC's and not yet the agent's
    # (and a few sent at the stop may be the agent's and not yet the ESC's)
    can = robot["can"]
    assert -20 <= can["taken_by_esc"] - can["sent_by_agent"] <= 2 * 200, can


def test_can_loss_of_20_percent_without_spurious_esc_timeouts(tmp_path):
    lossy = fault("can_loss", 2.0, robot=1, duration_s=30.0, rate=0.2)
    rep = mission(tmp_path, scenario(lossy))
    can = rep["robots"]["1"]["can"]
    window = (min(rep["sim_time_s"], 32.0) - 2.0) * 50 * 4  # four set-points a fast-loop run
    assert 0.15 * window < can["drops"]["fault"] < 0.25 * window
    assert can["esc_timeouts"] == 0 and can["esc_fault_reports"] == 0
    assert rep["robots"]["1"]["failsafes"]["esc"] == 0
    assert rep["all_locked"]


def test_can_loss_of_100_percent_zeroes_the_esc_and_the_agent_reports_it(tmp_path):
    rep = mission(tmp_path, scenario(fault("can_loss", 3.0, robot=1, duration_s=3.0, rate=1.0)))
    robot = rep["robots"]["1"]
    assert robot["can"]["esc_timeouts"] >= 4  # every jet timed out and went to rest
    assert robot["can"]["esc_fault_reports"] > 0  # the ESC said so in its status frames
    assert robot["failsafes"]["esc"] >= 1  # and the agent acted on it
    assert rep["all_locked"]  # and it recovered once frames flowed again


def test_corrupted_and_forged_mesh_frames_are_rejected_and_counted(tmp_path):
    faults = fault("mesh_corrupt", 2.0, robot=1, duration_s=5.0, rate_hz=20.0) + fault(
        "mesh_forge", 2.0, robot=2, duration_s=5.0, rate_hz=5.0
    )
    rep = mission(tmp_path, scenario(faults))
    injected = {f["kind"]: f["injected"] for f in rep["faults"]}
    assert injected == {"mesh_corrupt": 101, "mesh_forge": 26}
    assert sum(rep["robots"]["1"]["mesh"]["rejected"].values()) == 101
    assert rep["robots"]["2"]["mesh"]["modem_rejected"] == {"auth": 26}
    assert rep["all_locked"]


def test_ground_station_loss_trips_the_failsafe_and_it_clears(tmp_path):
    # nobody is near the target: the mission runs to its limit, past the station's return
    text = small_scenario(AWAY).replace("max_time_s = 3600.0", "max_time_s = 60.0")
    # from 8 s: every robot has heard the station by then (its failsafe arms only once it has)
    rep = mission(tmp_path, text + fault("gcs_loss", 8.0, duration_s=30.0), locked=False)
    for r in rep["robots"].values():
        assert r["failsafes"]["gcs_lost"] == 1, (r["failsafes"], r["mavlink"])
        assert r["counters"]["failsafe_gcs_lost_cleared"] == 1
        assert r["mavlink"]["gcs_final_link"] == "up"
