"""The README's first command: the paper mission end to end, every process (2 to 4 min)."""

from __future__ import annotations

import json

import pytest
from helpers import SCENARIOS, assert_all_exited_cleanly, run_mission


@pytest.mark.slow
def test_the_paper_mission_locks_both_targets(tmp_path):
    out = tmp_path / "mission"
    r = run_mission(SCENARIOS / "paper.toml", out, timeout=1200)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["all_locked"] and len(rep["targets"]) == 2
    assert_all_exited_cleanly(rep, out)
    assert rep["lockstep_dropped"] == []
    for rid, robot in rep["robots"].items():
        assert robot["ekf_error_rms_m"] < 2.0, rid
        fast = robot["loops"]["fast"]
        # now and then a run goes past its 5 ms (0 to 3 of 11,800 per robot in one mission)
        assert fast["overruns"] <= 0.001 * fast["runs"], rid
        assert robot["can"]["drops"] == {"fault": 0}, rid
    assert rep["acoustic"]["outcomes"]["delivered"] > 0
