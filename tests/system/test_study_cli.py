"""``asr-swarm study`` end to end: the real command in a subprocess (DESIGN.md §7)."""

import json
import subprocess
import sys

import pytest
from helpers import ROOT, SCENARIOS

METHODS = ("iabc", "pso")
BLOCK_KEYS = {
    "runs",
    "success_rate",
    "time_to_all_locked_s",
    "capture_iterations",
    "path_length_m",
    "bytes_sent_per_robot",
    "collisions",
    "compute_s_per_run",
    "evaluations",
    "frames_offered",
    "frames_delivered",
    "alliances",
    "give_ups",
    "capture_efficiency",
    "runs_detail",
}


def study(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "asr_swarm", "study", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def paper_study(out, jobs: str) -> subprocess.CompletedProcess:
    return study(
        "--scenario", str(SCENARIOS / "paper.toml"), "--methods", ",".join(METHODS),
        "--runs", "2", "--jobs", jobs, "--out", str(out),
    )  # fmt: skip


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    proc = paper_study(d, jobs="2")
    assert proc.returncode == 0, proc.stderr
    assert str(d / "results.json") in proc.stdout
    return d


def test_results_json_has_every_key_with_sane_values(out):
    doc = json.loads((out / "results.json").read_text())
    assert doc["scenario"]["name"] == "paper"
    assert doc["seeds"]["per_run"] == [1000, 1001]  # the scenario's seed 1, * 1000 + index
    assert doc["options"]["dt_s"] > 0
    assert list(doc["methods"]) == list(METHODS)
    for b in doc["methods"].values():
        assert set(b) == BLOCK_KEYS
        assert b["runs"] == 2
        assert b["success_rate"] == 1.0  # both methods lock both paper targets on these seeds
        t = b["time_to_all_locked_s"]
        assert 0.0 < t["median"] <= t["p90"] <= 3600.0
        for key in ("capture_iterations", "path_length_m", "bytes_sent_per_robot", "evaluations"):
            assert b[key]["median"] > 0, key
        c = b["collisions"]
        assert isinstance(c["total"], int) and 0 <= c["median"] <= c["total"]
        assert b["compute_s_per_run"] > 0


def test_table_has_a_row_per_method(out):
    rows = [ln for ln in (out / "table.md").read_text().splitlines() if ln.startswith("| ")]
    assert rows[0].startswith("| Method | Fitness | Iterations | Cost time")
    assert [r.split("|")[1].strip() for r in rows[1:]] == ["I-ABC (ours)", "PSO (constriction)"]


def test_plots_exist_and_are_not_empty(out):
    names = ["time_to_lock_boxplot.png"] + [
        f"{kind}_{m}.png" for m in METHODS for kind in ("paths_3d", "top_view", "fitness")
    ]
    for name in names:
        assert (out / name).stat().st_size > 1000, name


def test_same_seed_same_results_whatever_the_jobs(out, tmp_path):
    proc = paper_study(tmp_path, jobs="1")
    assert proc.returncode == 0, proc.stderr

    def blocks(d):
        doc = json.loads((d / "results.json").read_text())
        return {m: {k: v for k, v in b.items() if k != "compute_s_per_run"}
                for m, b in doc["methods"].items()}  # fmt: skip

    assert blocks(tmp_path) == blocks(out)


@pytest.mark.parametrize(
    ("flag", "value"), [("--methods", "foo"), ("--runs", "0"), ("--loss", "1.5")]
)
def test_bad_flag_is_one_line_naming_it(tmp_path, flag, value):
    args = {"--methods": "iabc", "--runs": "1", "--loss": "0"} | {flag: value}
    proc = study(
        "--scenario", str(SCENARIOS / "paper.toml"), "--out", str(tmp_path / "o"),
        *(x for kv in args.items() for x in kv),
    )  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ") and flag in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


def test_bad_scenario_is_the_loaders_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((SCENARIOS / "paper.toml").read_text().replace("max_time_s", "max_tim_s"))
    proc = study("--scenario", str(bad), "--methods", "iabc", "--runs", "1", "--out", str(tmp_path))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("error: ") and "max_tim_s" in proc.stderr
