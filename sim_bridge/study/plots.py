"""The study's figures: the traced run's paths (the paper's Figs. 6–9), its fitness curves
(Fig. 10), and the time to lock all targets per method.

Figures are drawn on Agg canvases of their own, so no pyplot state is shared.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from protocol.scenario import Scenario
from sim_bridge.study.report import display_name
from sim_bridge.study.run import RunResult

DPI = 120


def paths_3d(sc: Scenario, run: RunResult, path: Path) -> None:
    """3D paths of a traced run: robots as lines, targets as stars, obstacles as spheres."""
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    p = _trace(run)
    for i, robot in enumerate(sc.robots):
        c = _colour(i)
        ax.plot(p[:, i, 0], p[:, i, 1], p[:, i, 2], color=c, lw=1.2, label=f"robot {robot.id}")
        ax.scatter(*p[0, i], color=c, marker="o", s=25)
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    for k, ob in enumerate(sc.obstacles):
        x, y, z = (ob.center_m[j] + ob.radius_m * f for j, f in enumerate(_sphere(u, v)))
        ax.plot_surface(
            x, y, z, color="grey", alpha=0.35, linewidth=0, label="obstacle" if k == 0 else None
        )
    t = np.array([tg.position_m for tg in sc.targets])
    ax.scatter(t[:, 0], t[:, 1], t[:, 2], marker="*", s=300, c="gold", edgecolors="k", zorder=5,
               label="target", depthshade=False)  # fmt: skip
    if run.lock_positions:
        lk = np.array(run.lock_positions)
        ax.scatter(lk[:, 0], lk[:, 1], lk[:, 2], marker="X", s=70, c="k", label="lock",
                   depthshade=False)  # fmt: skip
    w = sc.world.size_m
    ax.set(xlim=(0, w[0]), ylim=(0, w[1]), zlim=(w[2], 0))  # depth grows downwards
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("depth z (m)")
    ax.set_title(_title(sc, run, "paths"))
    ax.legend(loc="upper left", fontsize=8)
    _save(fig, path)


def top_view(sc: Scenario, run: RunResult, path: Path) -> None:
    """The x-y projection of the traced run's paths (the paper's Fig. 9)."""
    fig = Figure(figsize=(7, 7))
    ax = fig.add_subplot()
    p = _trace(run)
    for i, robot in enumerate(sc.robots):
        c = _colour(i)
        ax.plot(p[:, i, 0], p[:, i, 1], color=c, lw=1.2, label=f"robot {robot.id}")
        ax.plot(*p[0, i, :2], color=c, marker="o", ms=5)
    for k, ob in enumerate(sc.obstacles):
        ax.add_patch(
            Circle(ob.center_m[:2], ob.radius_m, color="grey", alpha=0.4,
                   label="obstacle" if k == 0 else None)
        )  # fmt: skip
    t = np.array([tg.position_m for tg in sc.targets])
    ax.scatter(t[:, 0], t[:, 1], marker="*", s=300, c="gold", edgecolors="k", zorder=5,
               label="target")  # fmt: skip
    if run.lock_positions:
        lk = np.array(run.lock_positions)
        ax.scatter(lk[:, 0], lk[:, 1], marker="X", s=70, c="k", zorder=6, label="lock")
    w = sc.world.size_m
    ax.set(xlim=(0, w[0]), ylim=(0, w[1]), xlabel="x (m)", ylabel="y (m)", aspect="equal")
    ax.set_title(_title(sc, run, "top view"))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    _save(fig, path)


def fitness(sc: Scenario, run: RunResult, path: Path) -> None:
    """Best fitness against iteration, one curve per robot and alliance (the paper's Fig. 10)."""
    fig = Figure(figsize=(8, 4.5))
    ax = fig.add_subplot()
    for label, curve in run.fitness_curves.items():
        it, best = zip(*curve, strict=True)
        ax.plot(it, best, marker=".", ms=4, lw=1.2, label=label)
    ax.axhline(
        sc.signal.lock, color="k", ls="--", lw=1, label=f"lock level I2 = {sc.signal.lock:g}"
    )
    ax.set(xlabel="iteration", ylabel="best fitness")
    ax.set_title(_title(sc, run, "best fitness per robot and alliance"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    _save(fig, path)


def time_axis(times: Mapping[str, list[float]], max_time_s: float) -> tuple[float, bool]:
    """The time axis's top (the slowest run, and a margin) and whether a run reached the
    limit (failed runs sit at it)."""
    top = max((t for ts in times.values() for t in ts), default=max_time_s)
    return max(top, 1.0) * 1.08, top >= max_time_s


def time_to_lock_boxplot(times: Mapping[str, list[float]], max_time_s: float, path: Path) -> None:
    """Box plot of the time to lock all targets per method; failed runs sit at the limit.
    The axis runs to the data (the limit drawn only when a run reached it): with every run
    locking in minutes, an axis to a 3600 s limit squashed the boxes flat."""
    fig = Figure(figsize=(1.6 * len(times) + 2.5, 4.5))
    ax = fig.add_subplot()
    labels = [display_name(m) for m in times]
    ax.boxplot(list(times.values()))
    ax.set_xticks(range(1, len(labels) + 1), labels)  # not boxplot(labels=): renamed in 3.9
    for x, ts in enumerate(times.values(), start=1):
        jitter = np.linspace(-0.12, 0.12, len(ts)) if len(ts) > 1 else np.zeros(1)
        ax.plot(x + jitter, ts, ".", color="tab:blue", alpha=0.5, ms=5)
    top, reached = time_axis(times, max_time_s)
    if reached:
        ax.axhline(max_time_s, color="tab:red", ls="--", lw=1,
                   label=f"time limit {max_time_s:g} s (runs that failed)")  # fmt: skip
        ax.legend(fontsize=8)
    ax.set(ylabel="time to lock all targets (s)", ylim=(0, top))
    ax.set_title("Time to lock all targets per method")
    ax.tick_params(axis="x", labelsize=8)
    ax.grid(axis="y", alpha=0.3)
    _save(fig, path)


def noise_sweep(
    levels_db: list[float],
    blocks_by_level: Mapping[float, Mapping[str, Mapping]],
    out: Path,
    xlabel: str = "fading (dB)",
) -> list[Path]:
    """Success rate and median time to lock all (with its 95% CI) against a noise level, one
    line per method, from method_block()'s blocks per level; returns the two files."""
    levels = sorted(levels_db)
    methods = list(dict.fromkeys(m for x in levels for m in blocks_by_level[x]))
    success, timing = Figure(figsize=(7, 4.5)), Figure(figsize=(7, 4.5))
    ax_s, ax_t = success.add_subplot(), timing.add_subplot()
    for i, m in enumerate(methods):
        xs = [x for x in levels if m in blocks_by_level[x]]
        bs = [blocks_by_level[x][m] for x in xs]
        t = [b["time_to_all_locked_s"] for b in bs]
        med = np.array([ti["median"] for ti in t])
        ci = np.array([ti["ci95"] for ti in t]).reshape(-1, 2)
        style = {"color": _colour(i), "marker": "o", "label": display_name(m)}
        ax_s.plot(xs, [b["success_rate"] for b in bs], **style)
        ax_t.errorbar(xs, med, yerr=[med - ci[:, 0], ci[:, 1] - med], capsize=3, **style)
    ax_s.set(xlabel=xlabel, ylabel="success rate", ylim=(-0.05, 1.05))
    ax_s.set_title("Runs that locked every target")
    ax_t.set(xlabel=xlabel, ylabel="time to lock all, median (s)")
    ax_t.set_title("Median time to lock all targets (bars: 95% bootstrap CI)")
    files = [out / "noise_sweep_success.png", out / "noise_sweep_time.png"]
    for fig, ax, path in ((success, ax_s, files[0]), (timing, ax_t, files[1])):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        _save(fig, path)
    return files


def write_all(
    sc: Scenario, traced: Mapping[str, RunResult], results: list[RunResult], out: Path
) -> list[Path]:
    """Every figure of a study into out; returns the files written."""
    files = []
    for method, run in traced.items():
        for name, draw in (("paths_3d", paths_3d), ("top_view", top_view), ("fitness", fitness)):
            files.append(out / f"{name}_{method}.png")
            draw(sc, run, files[-1])
    times = {m: [r.time_to_all_locked_s for r in results if r.method == m] for m in traced}
    files.append(out / "time_to_lock_boxplot.png")
    time_to_lock_boxplot(times, sc.limits.max_time_s, files[-1])
    return files


def _trace(run: RunResult) -> np.ndarray:
    if not run.trace:
        raise ValueError(f"run {run.method}/{run.seed} has no trace")
    return np.asarray(run.trace, dtype=float)  # [time][robot][xyz]


def _sphere(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)


def _colour(i: int) -> tuple[float, ...]:
    return colormaps["tab10"](i % 10)


def _title(sc: Scenario, run: RunResult, what: str) -> str:
    status = f"all locked at {run.time_to_all_locked_s:.0f} s" if run.success else "not all locked"
    return f"{display_name(run.method)}: {what}\n{sc.name}, seed {run.seed}, {status}"


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
