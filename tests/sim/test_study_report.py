"""results.json blocks, the paired comparisons and the table, from hand-made runs."""

import random

import pytest

from sim_bridge.study import plots, report
from sim_bridge.study.run import RunResult

LIMIT = 3600.0
BASE = [120.0, 95.5, 300.0, 210.0, 88.0, 150.5, 99.0, 400.0]  # one time per seed 0..7


def run(method: str, seed: int, t: float, **kw) -> RunResult:
    fields = {
        "success": t < LIMIT,
        "locked_at_s": [t if t < LIMIT else None],
        "in_range_at_s": [t / 2],
        "capture_iterations": 10,
        "evaluations": 40,
        "path_length_m": 500.0,
        "bytes_sent_per_robot": 64.0,
        "collisions": 0,
        "compute_s": 0.1,
        "frames_sent": 20,
        "frames_lost": 2,
    } | kw
    return RunResult(method=method, seed=seed, time_to_all_locked_s=t, **fields)


def runs(method: str, times: list[float], **kw) -> list[RunResult]:
    return [run(method, s, t, **kw) for s, t in enumerate(times)]


def groups() -> dict[str, list[RunResult]]:
    """iabc the fastest; pso exactly twice as slow on every seed; abc mixed about iabc."""
    noise = [6.0, -3.0, 4.0, -5.0, 3.0, 0.0, 8.0, -7.0]
    return {
        "pso": runs("pso", [2 * t for t in BASE]),
        "iabc": runs("iabc", BASE),
        "abc": runs("abc", [t + d for t, d in zip(BASE, noise, strict=True)]),
    }


OLD_KEYS = {
    "runs",
    "success_rate",
    "time_to_all_locked_s",
    "capture_iterations",
    "path_length_m",
    "bytes_sent_per_robot",
    "collisions",
    "compute_s_per_run",
    "evaluations",
}


def test_block_keeps_every_key_and_adds_the_new_ones():
    rs = [
        run("iabc", 0, 100.0, frames_offered=30, frames_delivered=25, alliances=2, give_ups=1,
            capture_efficiency=0.5),
        run("iabc", 1, 200.0, frames_offered=10, frames_delivered=10, alliances=1,
            capture_efficiency=0.9),
        run("iabc", 2, LIMIT, frames_offered=5, frames_delivered=0, alliances=3, give_ups=3,
            false_locks=1),
    ]  # fmt: skip
    b = report.method_block(rs)
    assert set(b) > OLD_KEYS
    assert b["success_rate"] == round(2 / 3, 4)
    t = b["time_to_all_locked_s"]
    assert t["median"] == 200.0
    low, high = t["ci95"]
    assert low <= t["median"] <= high and high <= LIMIT
    assert (b["frames_offered"], b["frames_delivered"]) == (45, 35)
    assert isinstance(b["frames_offered"], int)
    assert b["alliances"] == {"total": 6}
    assert b["give_ups"] == {"total": 4}
    assert b["false_locks"] == {"total": 1}
    assert b["capture_efficiency"] == {"median": 0.7}  # over the two runs that have one
    assert b["time_to_all_in_range_s"] == {"median": 100.0}  # each run's t / 2
    never = report.method_block([run("iabc", 0, LIMIT, in_range_at_s=[None])])
    assert never["time_to_all_in_range_s"] == {"median": LIMIT}  # never in range: the limit
    detail = b["runs_detail"]
    assert [d["seed"] for d in detail] == [0, 1, 2]
    assert detail[2] == {  # every figure of the run, none of its traces
        "seed": 2,
        "success": False,
        "time_to_all_locked_s": LIMIT,
        "locked_at_s": [None],
        "in_range_at_s": [LIMIT / 2],
        "capture_iterations": 10,
        "evaluations": 40,
        "path_length_m": 500.0,
        "bytes_sent_per_robot": 64.0,
        "collisions": 0,
        "compute_s": 0.1,
        "frames_sent": 20,
        "frames_lost": 2,
        "frames_offered": 5,
        "frames_delivered": 0,
        "alliances": 3,
        "give_ups": 3,
        "false_locks": 1,
        "capture_efficiency": None,
        "lock_positions": [],
    }


def test_block_ci_is_rounded_and_the_block_ignores_the_order_of_runs():
    rs = runs("iabc", [t + 0.123 for t in BASE])
    b = report.method_block(rs)
    assert all(x == round(x, 1) for x in b["time_to_all_locked_s"]["ci95"])
    random.Random(1).shuffle(rs)
    assert report.method_block(rs) == b


def test_capture_efficiency_is_null_when_no_run_has_one():
    assert report.method_block(runs("iabc", [LIMIT, LIMIT]))["capture_efficiency"] == {
        "median": None
    }


def test_best_is_the_lowest_median_then_success_then_name():
    assert report.best_method(groups()) == "iabc"
    same = {"b": runs("b", [100.0, 200.0, 300.0]), "a": runs("a", [100.0, 200.0, 300.0])}
    assert report.best_method(same) == "a"
    # equal medians (200 s); c locked every run, d failed one at the limit
    ties = {"d": runs("d", [100.0, 200.0, LIMIT]), "c": runs("c", [200.0, 200.0, 300.0])}
    assert report.best_method(ties) == "c"


def test_paired_is_the_best_against_every_other_method():
    out = {p["against"]: p for p in report.paired(groups())}
    assert set(out) == {"pso", "abc"}
    pso = out["pso"]
    assert pso["method"] == "iabc"
    assert pso["ratio"] == 2.0  # median(against) / median(method)
    assert pso["pairs"] == 8
    assert pso["p_value"] == pytest.approx(2 / 2**8, rel=1e-2)
    assert pso["significant"] is True
    assert out["abc"]["ratio"] > 1.0 and out["abc"]["significant"] is False


def test_paired_uses_only_seeds_both_ran_and_a_given_best():
    g = groups()
    g["pso"] = g["pso"][:5]
    out = report.paired(g, best="pso")
    assert [(p["method"], p["against"]) for p in out] == [("pso", "iabc"), ("pso", "abc")]
    assert out[0]["pairs"] == 5
    assert out[0]["ratio"] == 0.5


def test_cooperation_gain_only_when_solo_ran():
    assert report.cooperation_gain(groups()) == {}
    g = groups() | {"solo": runs("solo", [3 * t for t in BASE])}
    gains = report.cooperation_gain(g)
    assert set(gains) == {"pso", "iabc", "abc"}
    # solo 3x slower on every seed
    assert gains["iabc"] == {"gain": 3.0, "ci95": [3.0, 3.0], "against": "solo"}
    assert gains["pso"]["gain"] == 1.5
    low, high = gains["abc"]["ci95"]
    assert low <= gains["abc"]["gain"] <= high


def test_a_method_s_own_modem_off_runs_are_its_gain_s_reference():
    g = groups() | {"pso+solo": runs("pso+solo", [4 * t for t in BASE])}
    gains = report.cooperation_gain(g)
    assert gains == {"pso": {"gain": 2.0, "ci95": [2.0, 2.0], "against": "pso+solo"}}
    g |= {"solo": runs("solo", [3 * t for t in BASE])}
    gains = report.cooperation_gain(g)
    assert set(gains) == {"pso", "iabc", "abc"}  # none for the modem-off runs themselves
    assert gains["pso"]["against"] == "pso+solo" and gains["iabc"]["against"] == "solo"


def table(notes=()) -> str:
    g = groups()
    blocks = {m: report.method_block(rs) for m, rs in g.items()}
    fitness = {"pso": 1.5, "iabc": 2.25, "abc": None}
    return report.markdown_table(
        blocks, fitness, "paper", LIMIT, paired=report.paired(g), notes=notes
    )


def cells(md: str) -> dict[str, dict[str, str]]:
    rows = [[c.strip() for c in ln.strip("|").split("|")] for ln in md.splitlines()
            if ln.startswith("| ")]  # fmt: skip
    header, body = rows[0], rows[1:]
    return {row[0]: dict(zip(header, row, strict=True)) for row in body}


def test_table_keeps_table_one_and_has_the_new_columns():
    md = table()
    header = next(ln for ln in md.splitlines() if ln.startswith("| "))
    assert header.startswith("| Method | Fitness | Iterations | Cost time")
    for col in (
        "95% CI",
        "vs best",
        "Alliances / give-ups",
        "Capture efficiency",
        "Frames delivered/offered",
    ):
        assert col in header, col
    rows = cells(md)
    assert list(rows) == ["PSO (constriction)", "I-ABC (ours)", "ABC (Karaboga)"]
    assert rows["I-ABC (ours)"]["vs best"] == "best"
    assert rows["I-ABC (ours)"]["Frames delivered/offered"] == "0 / 0"
    assert rows["I-ABC (ours)"]["Alliances / give-ups"] == "0 / 0"
    assert rows["I-ABC (ours)"]["Capture efficiency"] == "–"


def test_table_marks_significance_only_where_it_is():
    rows = cells(table())
    pso, abc = rows["PSO (constriction)"]["vs best"], rows["ABC (Karaboga)"]["vs best"]
    assert pso.startswith("2.00×") and pso.endswith("*")
    assert not abc.endswith("*") and "p " in abc


def test_table_legend_explains_the_pairing_the_test_and_carries_notes():
    md = table(notes=["Tuned on seeds 0..99, disjoint from the reported ones."])
    assert "Wilcoxon signed-rank" in md and "two-sided" in md
    assert "same placement" in md and "noise stream" in md
    assert "locked or not" in md
    assert "- Tuned on seeds 0..99, disjoint from the reported ones." in md


def test_display_names():
    assert report.display_name("iabc-paper") == "I-ABC (paper)"
    assert report.display_name("abc+prescreen") == "ABC (Karaboga) + pre-screen"
    assert report.display_name("new") == "new"
    assert report.display_name("new+prescreen") == "new + pre-screen"
    assert report.display_name("lawnmower+solo") == "Lawnmower + I-ABC (modem off)"
    assert report.display_name("iabc+noprescreen") == "I-ABC (ours) without pre-screen"


def test_noise_sweep_writes_two_figures(tmp_path):
    levels = [0.0, 3.0, 6.0]
    by_level = {
        x: {m: report.method_block(runs(m, [t + 10 * x for t in BASE])) for m in ("iabc", "pso")}
        for x in levels
    }
    del by_level[6.0]["pso"]  # a method may miss a level
    files = plots.noise_sweep(levels, by_level, tmp_path)
    assert [f.name for f in files] == ["noise_sweep_success.png", "noise_sweep_time.png"]
    assert all(f.stat().st_size > 1000 for f in files)


def test_the_time_axis_runs_to_the_data_and_to_the_limit_only_if_reached():
    from sim_bridge.study.plots import time_axis

    assert time_axis({"iabc": [120.0, 250.0], "pso": [300.0]}, 3600.0) == (324.0, False)
    top, reached = time_axis({"iabc": [120.0, 3600.0]}, 3600.0)
    assert reached and top == pytest.approx(3888.0)
