"""``asr-swarm mission`` end to end: every process started, the lock seen, all stopped."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import small_scenario

# one robot 4 m from the target: it notices at once and locks alone
NEAR = small_scenario("[[robots]]\nid = 1\nposition_m = [42.0, 53.0, 14.0]\n")


@pytest.mark.slow  # 9 s usually, but twice over 100 s for a reason not yet found
def test_mission_runs_every_process_and_reports_the_lock(tmp_path):
    sc = tmp_path / "near.toml"
    sc.write_text(NEAR)
    out = tmp_path / "mission"
    r = subprocess.run(
        [sys.executable, "-m", "asr_swarm", "mission", "--scenario", str(sc), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "locked at" in r.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["all_locked"] and report["mode"] == "lockstep"
    (target,) = report["targets"]
    assert target["locked"] and target["locked_by"] == 1
    assert 0 < target["locked_at_s"] <= report["sim_time_s"]
    robot = report["robots"]["1"]
    assert {"fast", "stage", "modem", "telemetry", "failsafe", "status"} <= set(robot["loops"])
    assert robot["ekf_error_rms_m"] is not None and robot["ekf_error_rms_m"] < 2.0
    assert robot["path_length_m"] > 0
    assert all(code == 0 for code in report["processes"].values()), report["processes"]
    assert (out / "mission.tlog").stat().st_size > 0
