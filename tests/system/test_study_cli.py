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
    "time_to_all_in_range_s",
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
    "false_locks",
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
        assert 0.0 <= b["time_to_all_in_range_s"]["median"] <= t["median"]  # found, then locked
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
        # all but the compute times, which are the machine's
        doc = json.loads((d / "results.json").read_text())
        for b in doc["methods"].values():
            del b["compute_s_per_run"]
            for run in b["runs_detail"]:
                del run["compute_s"]
        return doc["methods"]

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


def test_results_pair_every_method_with_the_best(out):
    doc = json.loads((out / "results.json").read_text())
    (pair,) = doc["paired"]
    assert {pair["method"], pair["against"]} == set(METHODS)
    medians = {m: b["time_to_all_locked_s"]["median"] for m, b in doc["methods"].items()}
    assert medians[pair["method"]] <= medians[pair["against"]]
    assert pair["ratio"] >= 1.0 and 0.0 <= pair["p_value"] <= 1.0
    assert "cooperation_gain" not in doc  # no solo ran
    for b in doc["methods"].values():
        low, high = b["time_to_all_locked_s"]["ci95"]
        assert low <= b["time_to_all_locked_s"]["median"] <= high
        assert 0 < b["frames_delivered"] <= b["frames_offered"]


def quick(out, *extra: str) -> subprocess.CompletedProcess:
    """A cheap study: the paper scenario cut to 600 s, a coarse step, two runs."""
    out.parent.mkdir(parents=True, exist_ok=True)
    short = out.parent / "short.toml"
    short.write_text((SCENARIOS / "paper.toml").read_text().replace("3600.0", "600.0"))
    return study(
        "--scenario", str(short), "--runs", "2", "--dt", "1.0", "--out", str(out), *extra,
    )  # fmt: skip


def test_solo_beside_a_method_gives_its_cooperation_gain(tmp_path):
    proc = quick(tmp_path / "o", "--methods", "iabc,solo")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "o" / "results.json").read_text())
    gain = doc["cooperation_gain"]["iabc"]
    t = {m: doc["methods"][m]["time_to_all_locked_s"]["median"] for m in ("iabc", "solo")}
    assert gain["gain"] == pytest.approx(t["solo"] / t["iabc"], rel=1e-3)
    assert doc["methods"]["solo"]["frames_offered"] == 0  # its modem is off


def test_a_method_beside_its_modem_off_self_gains_against_it_on_the_same_parameters(tmp_path):
    tuned = tmp_path / "tuned.json"
    tuned.write_text(json.dumps({"methods": {"lawnmower": {"params": {"abc_step_m": 5.0}}}}))
    both = ("lawnmower", "lawnmower+solo")
    proc = quick(tmp_path / "o", "--methods", ",".join(both), "--tuned", str(tuned))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "o" / "results.json").read_text())
    assert doc["params"]["lawnmower+solo"] == doc["params"]["lawnmower"]
    assert doc["params"]["lawnmower"]["abc_step_m"] == 5.0
    assert doc["methods"]["lawnmower+solo"]["frames_offered"] == 0
    assert doc["methods"]["lawnmower"]["frames_offered"] > 0
    gain = doc["cooperation_gain"]
    assert list(gain) == ["lawnmower"] and gain["lawnmower"]["against"] == "lawnmower+solo"
    t = {m: doc["methods"][m]["time_to_all_locked_s"]["median"] for m in both}
    assert gain["lawnmower"]["gain"] == pytest.approx(
        t["lawnmower+solo"] / t["lawnmower"], rel=1e-3
    )
    assert "Lawnmower + I-ABC (modem off)" in (tmp_path / "o" / "table.md").read_text()


def test_a_family_places_each_run_anew_and_a_variant_takes_the_prescreen(tmp_path):
    proc = quick(tmp_path / "o", "--methods", "abc+prescreen", "--family", "wide-shallow")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "o" / "results.json").read_text())
    assert doc["scenario"]["family"] == "wide-shallow"
    assert doc["params"]["abc+prescreen"]["prescreen"] is None  # the suffix, not [search]
    assert "ABC (Karaboga) + pre-screen" in (tmp_path / "o" / "table.md").read_text()


def test_noise_sweep_writes_a_study_per_level_and_the_sweep(tmp_path):
    proc = quick(tmp_path / "o", "--methods", "iabc", "--runs", "1", "--noise-sweep", "0,3")
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "o"
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["fading_db"] == [0.0, 3.0]
    for level in ("0", "3"):
        sub = json.loads((out / f"fading-{level}dB" / "results.json").read_text())
        assert sub["options"]["fading_db"] == float(level)
    for name in ("noise_sweep_success.png", "noise_sweep_time.png"):
        assert (out / name).stat().st_size > 1000


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (("--methods", "abc+turbo"), "--methods"),
        (("--methods", "iabc", "--noise-sweep", "0,x"), "--noise-sweep"),
        (("--methods", "iabc", "--fading", "-1"), "--fading"),
        (("--methods", "iabc", "--cluster", "tcp://127.0.0.1:1"), "--cluster"),
        (("--methods", "iabc", "--tuned", "/nonexistent/tuned.json"), "--tuned"),
        (("--methods", "iabc", "--tune", "0"), "--tune"),
    ],
)
def test_bad_new_flags_are_one_line_naming_them(tmp_path, flags, named):
    proc = quick(tmp_path / "o", *flags)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and named in lines[0], proc.stderr
