"""sim_bridge.mission.plots: a mission trace becomes four readable PNGs, even a bare one."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from sim_bridge.mission import plots as mission_plots
from sim_bridge.mission.plots import _stage_spans, plot_mission
from sim_bridge.mission.watch import StageRun, add_stage, runs_json

NAMES = ["tracks_3d.png", "top_view.png", "stage_timeline.png", "link_stats.png"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ROBOTS = ["tab:blue", "tab:orange", "tab:green"]  # tab10, in robot id order
STAGES = ["tab:blue", "tab:orange", "tab:red", "tab:green", "tab:purple"]  # cruise..failsafe

# matplotlib warns (UserWarning) e.g. of a singular axis limit on empty data; earlier
# tests' unraisable socket warnings are not this module's to judge
pytestmark = pytest.mark.filterwarnings("error::UserWarning")


def robot(start, heading, stages, lost=()):
    t = np.arange(0.0, 60.0, 0.5)
    xyz = np.asarray(start) + np.outer(t, heading)
    up = np.ones(t.size // 2, dtype=bool)  # a killed agent sends no stage
    for t0, t1 in lost:
        up &= (t[::2] < t0) | (t[::2] > t1)
    stage = np.repeat(stages, 60 // len(stages))
    runs: list[StageRun] = []
    for ts, s in zip(t[::2][up], stage[up], strict=True):
        add_stage(runs, float(ts), int(s))
    return {
        "truth": {"t": t.tolist(), "xyz": xyz.tolist()},
        # off the truth across the track, not along it: a diagonal robot's estimate
        # shifted along its own line hid under it (matplotlib 3.9 left 3 pixels)
        "ekf": {"t": t[::2].tolist(), "xyz": (xyz[::2] + np.array([0.7, -0.7, 0.7])).tolist()},
        "stage": runs_json(runs),
        "lost": [list(span) for span in lost],
    }


def small_trace():
    return {
        "scenario": "synthetic",
        "world_size_m": [100.0, 100.0, 50.0],
        "targets": [
            {"position_m": [55.0, 35.0, 7.0], "locked_at_s": 42.5, "locked_by": 2},
            {"position_m": [80.0, 70.0, 20.0], "locked_at_s": None, "locked_by": None},
        ],
        "obstacles": [{"center_m": [60.0, 50.0, 15.0], "radius_m": 6.0}],
        "robots": {
            "1": robot([10.0, 10.0, 2.0], [0.0, 1.2, 0.3], [1, 2, 3]),
            "2": robot([30.0, 10.0, 3.0], [0.6, 0.6, 0.1], [1, 2, 3, 4], lost=[(20.0, 35.0)]),
            "3": robot([50.0, 10.0, 1.0], [0.7, 0.1, 0.6], [1, 5]),
        },
        "links": [
            {"src": 1, "dst": 2, "outcomes": {"delivered": 120, "per_loss": 7, "collision": 2}},
            {"src": 2, "dst": 1, "outcomes": {"delivered": 110, "out_of_range": 4}},
            {"src": 3, "dst": 1, "outcomes": {"delivered": 0, "collision": 9}},
        ],
        "can": {"1": {"sent": 9000, "dropped": 3, "esc_timeouts": 1, "bad": 0}},
        "mavlink": {"1": {"received": 500, "lost": 3, "rejected": 0}, "2": {"received": 400}},
        "faults": [{"at_s": 20.0, "kind": "kill_agent", "until_s": None, "robot": 2}],
    }


def bare_trace():
    return {
        "scenario": "bare",
        "world_size_m": [100.0, 100.0, 100.0],
        "targets": [],
        "obstacles": [],
        "robots": {},
        "links": [],
        "can": {},
        "mavlink": {},
        "faults": [],
    }


def read_png(path):
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path.name
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 500, (path.name, img.shape)
    rgba = np.ascontiguousarray((img * 255).round().astype(np.uint8)).view(np.uint32)
    assert np.unique(rgba).size > 1, path.name
    return img


def pixels_of(img, colour):
    """How many pixels of img are colour, give or take rounding."""
    return int((np.abs(img[..., :3] - to_rgb(colour)) < 2 / 255).all(axis=-1).sum())


def test_a_small_mission_draws_four_pngs(tmp_path):
    files = plot_mission(small_trace(), tmp_path)
    assert [f.name for f in files] == NAMES
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(NAMES)
    for f in files:
        read_png(f)


def test_a_bare_trace_still_draws(tmp_path):
    for f in plot_mission(bare_trace(), tmp_path):
        read_png(f)


@pytest.mark.parametrize("key", ["truth", "ekf", "stage"])
def test_a_robot_that_never_reported_is_drawn(tmp_path, key):
    trace = small_trace()
    trace["robots"]["4"] = {
        "truth": {"t": [], "xyz": []},
        "ekf": {"t": [], "xyz": []},
        "stage": {"t": [], "until": [], "stage": []},
        "lost": [],
    }
    trace["robots"]["1"][key] = {"t": [], "xyz": [], "until": [], "stage": []}
    for f in plot_mission(trace, tmp_path):
        read_png(f)


def no_truth(trace):
    for rec in trace["robots"].values():
        rec["truth"] = {"t": [], "xyz": []}


def no_ekf(trace):
    for rec in trace["robots"].values():
        rec["ekf"] = {"t": [], "xyz": []}


def no_lost(trace):
    for rec in trace["robots"].values():
        rec["lost"] = []


def no_locks(trace):
    for tg in trace["targets"]:
        tg["locked_at_s"] = tg["locked_by"] = None


def no_stages(trace):
    for rec in trace["robots"].values():
        rec["stage"] = {"t": [], "until": [], "stage": []}


def no_links(trace):
    trace["links"] = []


def no_errors(trace):
    trace["can"] = {rid: {"sent": c["sent"]} for rid, c in trace["can"].items()}


@pytest.mark.parametrize(
    ("draw", "remove", "colours"),
    [
        (mission_plots.tracks_3d, no_truth, ROBOTS),
        (mission_plots.top_view, no_truth, ROBOTS),
        (mission_plots.tracks_3d, no_ekf, ROBOTS),
        (mission_plots.top_view, no_ekf, ROBOTS),
        (mission_plots.tracks_3d, no_locks, ["gold"]),
        (mission_plots.top_view, no_locks, ["gold"]),
        (mission_plots.stage_timeline, no_stages, STAGES),
        (mission_plots.stage_timeline, no_lost, ["whitesmoke"]),  # the hatched interval
        (mission_plots.link_stats, no_links, ["tab:green"]),  # delivered
        (mission_plots.link_stats, no_errors, [colormaps["Set1"](0)]),  # CAN dropped
    ],
    ids=lambda v: getattr(v, "__name__", None),
)
def test_each_figure_draws_its_data(tmp_path, draw, remove, colours):
    # the legend shows each colour too, so compare against the same figure without the data
    full, reduced = small_trace(), small_trace()
    remove(reduced)
    draw(full, tmp_path / "full.png")
    draw(reduced, tmp_path / "reduced.png")
    with_data, without = read_png(tmp_path / "full.png"), read_png(tmp_path / "reduced.png")
    gained = [pixels_of(with_data, c) - pixels_of(without, c) for c in colours]
    assert all(n > 80 for n in gained), list(zip(colours, gained, strict=True))


def test_stage_runs_hold_until_the_next_report_and_break_at_gaps():
    runs: list[StageRun] = []
    for t, s in zip([0.0, 1.0, 2.0, 3.0, 10.0, 11.0], [1, 1, 2, 2, 2, 1], strict=True):
        add_stage(runs, t, s)
    # the run of 2 stops at its last report (t = 3: the agent was down), then resumes at 10
    assert [(r.t, r.until, r.stage) for r in runs] == [
        (0.0, 2.0, 1), (2.0, 3.0, 2), (10.0, 11.0, 2), (11.0, 11.0, 1)]  # fmt: skip
    spans = _stage_spans(*runs_json(runs).values())
    assert spans == {1: [(0.0, 2.0), (11.0, 0.0)], 2: [(2.0, 1.0), (10.0, 1.0)]}
