"""A finished mission's figures, drawn from its trace (see ``plot_mission``): the robots'
tracks in 3D and from above, each robot's stage over time, and the link counters.

Positions are NED, z being depth (positive down). Every list in the trace may be empty.
Figures are drawn on Agg canvases of their own, so no pyplot state is shared.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle

from protocol.acoustic import Stage

DPI = 120
Event = tuple[float, str, str, str]  # time, label, colour, line style
STAGE_COLOURS = {
    Stage.IDLE: "lightgrey",
    Stage.CRUISE: "tab:blue",
    Stage.ALLIANCE: "tab:orange",
    Stage.CAPTURE: "tab:red",
    Stage.RETURN: "tab:green",
    Stage.FAILSAFE: "tab:purple",
}
ERROR_COUNTERS = (
    ("can", "dropped"),
    ("can", "esc_timeouts"),
    ("can", "bad"),
    ("mavlink", "lost"),
    ("mavlink", "rejected"),
)
_LOST_STYLE = {"facecolor": "whitesmoke", "edgecolor": "dimgrey", "hatch": "///", "lw": 0.5}
_LEGEND_OUTSIDE = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 8}


def tracks_3d(trace: Mapping[str, Any], path: Path) -> None:
    """3D tracks: truth solid, EKF dashed, targets as stars, obstacles as spheres."""
    fig = Figure(figsize=(10, 7.5))
    ax = fig.add_subplot(projection="3d")
    _draw_scene(ax, trace, dims=3)
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    unit = (np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v))
    for ob in trace.get("obstacles", ()):
        c, r = ob["center_m"], ob["radius_m"]
        ax.plot_surface(*(c[j] + r * unit[j] for j in range(3)), color="grey", alpha=0.3, lw=0)
    w = trace["world_size_m"]
    ax.set(xlim=(0, w[0]), ylim=(0, w[1]), zlim=(w[2], 0))  # depth grows downwards
    ax.set_box_aspect(w)  # true proportions, so spheres look round
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("depth z (m)")
    ax.set_title(_title(trace, "tracks"))
    _save(fig, path)


def top_view(trace: Mapping[str, Any], path: Path) -> None:
    """The tracks seen from above (x-y), with the world boundary and obstacle circles."""
    fig = Figure(figsize=(9.5, 7))
    ax = fig.add_subplot()
    _draw_scene(ax, trace, dims=2)
    w = trace["world_size_m"]
    ax.add_patch(Rectangle((0, 0), w[0], w[1], fill=False, ec="k", lw=1.2))
    for ob in trace.get("obstacles", ()):
        ax.add_patch(Circle(ob["center_m"][:2], ob["radius_m"], color="grey", alpha=0.4))
    pad = 0.03 * max(w[0], w[1])
    ax.set(xlim=(-pad, w[0] + pad), ylim=(-pad, w[1] + pad), aspect="equal")
    ax.set(xlabel="x (m)", ylabel="y (m)", title=_title(trace, "top view"))
    ax.grid(alpha=0.3)
    _save(fig, path)


def stage_timeline(trace: Mapping[str, Any], path: Path) -> None:
    """One row per robot coloured by stage, agent-down intervals hatched, locks and faults."""
    robots = _robots(trace)
    end = _end_time(trace)
    fig = Figure(figsize=(11, 1.6 + 0.55 * max(len(robots), 1)))
    ax = fig.add_subplot()
    for row, (_rid, rec) in enumerate(robots):
        st = rec.get("stage", {})
        runs = (st.get(k, []) for k in ("t", "until", "stage"))
        for stage, spans in _stage_spans(*runs).items():
            ax.broken_barh(spans, (row - 0.4, 0.8), color=_stage_colour(stage), lw=0)
        lost = [(t0, (end if t1 is None else t1) - t0) for t0, t1 in rec.get("lost", [])]
        ax.broken_barh(lost, (row - 0.4, 0.8), **_LOST_STYLE)
    _event_lines(ax, _events(trace), min_gap=0.02 * end)
    if not robots:
        _no_data(ax, "no robots in the trace")
    ax.set_yticks(range(len(robots)), [f"robot {rid}" for rid, _ in robots])
    ax.set(xlim=(0, end), ylim=(max(len(robots), 1) - 0.5, -0.5), xlabel="sim time (s)")
    fig.suptitle(_title(trace, "stage per robot"))
    handles = [Patch(color=_stage_colour(s), label=s.name.lower()) for s in Stage]
    handles.append(Patch(**_LOST_STYLE, label="agent down"))
    ax.legend(handles=handles, **_LEGEND_OUTSIDE)
    _save(fig, path)


def link_stats(trace: Mapping[str, Any], path: Path) -> None:
    """Acoustic outcomes per link (stacked bars) over per-robot CAN and MAVLink error counts."""
    links = trace.get("links", [])
    fig = Figure(figsize=(11, 5.5 + 0.28 * len(links)))
    top, bottom = fig.subplots(2, 1, height_ratios=(2 + 0.28 * len(links), 3.5))
    _link_outcomes(top, links)
    _error_counters(bottom, trace)
    fig.suptitle(_title(trace, "link statistics"))
    _save(fig, path)


def plot_mission(trace: Mapping[str, Any], out_dir: Path) -> list[Path]:
    """Every figure of a mission's trace into out_dir (made if need be); returns the files."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    files = []
    for name, draw in (
        ("tracks_3d", tracks_3d),
        ("top_view", top_view),
        ("stage_timeline", stage_timeline),
        ("link_stats", link_stats),
    ):
        files.append(Path(out_dir) / f"{name}.png")
        draw(trace, files[-1])
    return files


def _draw_scene(ax: Axes, trace: Mapping[str, Any], dims: int) -> None:
    """Tracks, start points, targets and the legend, shared by the 3D and top views."""
    handles = []
    for i, (rid, rec) in enumerate(_robots(trace)):
        c = _colour(i)
        truth, ekf = _xyz(rec.get("truth", {})), _xyz(rec.get("ekf", {}))
        ax.plot(*truth[:, :dims].T, color=c, lw=1.2)
        ax.plot(*ekf[:, :dims].T, color=c, lw=1.2, ls="--")
        ax.plot(*truth[:1, :dims].T, color=c, marker="o", ms=6, mec="k", ls="")
        handles.append(Line2D([], [], color=c, lw=2, label=f"robot {rid}"))
    for k, tg in enumerate(trace.get("targets", ()), 1):  # numbered as the user counts
        p = tg["position_m"][:dims]
        locked = tg.get("locked_at_s") is not None
        ax.plot(*np.array(p)[:, None], marker="*", ms=18, mec="k",
                mfc="gold" if locked else "none", ls="", zorder=5)  # fmt: skip
        _annotate(ax, p, _target_label(k, tg))
    handles += [
        Line2D([], [], color="k", lw=1.2, label="truth"),
        Line2D([], [], color="k", lw=1.2, ls="--", label="EKF estimate"),
        Line2D([], [], color="w", marker="o", mfc="w", mec="k", label="start"),
        Line2D([], [], color="w", marker="*", ms=14, mfc="gold", mec="k", label="target, locked"),
        Line2D(
            [], [], color="w", marker="*", ms=14, mfc="none", mec="k", label="target, not locked"
        ),
    ]
    if trace.get("obstacles"):
        handles.append(Patch(color="grey", alpha=0.4, label="obstacle"))
    ax.legend(handles=handles, **_LEGEND_OUTSIDE)


def _annotate(ax: Axes, p: Sequence[float], text: str) -> None:
    if len(p) == 3:  # a 3D text's box would cover its star: it cannot be offset in points
        ax.text(*p, f"   {text}", fontsize=8, zorder=6)
    else:
        box = {"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.75}
        ax.annotate(text, p, xytext=(9, 6), textcoords="offset points", fontsize=8, bbox=box)


def _target_label(k: int, tg: Mapping[str, Any]) -> str:
    if tg.get("locked_at_s") is None:
        return f"target {k}: not locked"
    by = tg.get("locked_by")
    return f"target {k}: {tg['locked_at_s']:.0f} s" + ("" if by is None else f" by robot {by}")


def _link_outcomes(ax: Axes, links: Sequence[Mapping[str, Any]]) -> None:
    if not links:
        _no_data(ax, "no acoustic links recorded")
        return
    names = _outcome_names(links)
    y = np.arange(len(links))
    left = np.zeros(len(links))
    for name, colour in zip(names, _outcome_colours(names), strict=True):
        n = np.array([link["outcomes"].get(name, 0) for link in links], dtype=float)
        ax.barh(y, n, left=left, color=colour, label=name)
        left += n
    for yi, total, link in zip(y, left, links, strict=True):
        lost = 1 - link["outcomes"].get("delivered", 0) / total if total else 0.0
        ax.annotate(f" {total:.0f} frames, {lost:.0%} not delivered", (total, yi),
                    va="center", fontsize=7)  # fmt: skip
    ax.set_yticks(y, [f"{link['src']} → {link['dst']}" for link in links], fontsize=8)
    ax.set(ylim=(len(links) - 0.5, -0.5), xlim=(0, left.max() * 1.3 or 1))
    ax.set(xlabel="acoustic frames", ylabel="link (src → dst)")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(title="outcome", **_LEGEND_OUTSIDE)


def _error_counters(ax: Axes, trace: Mapping[str, Any]) -> None:
    ids = sorted({*trace.get("can", {}), *trace.get("mavlink", {})}, key=_id_key)
    if not ids:
        _no_data(ax, "no CAN or MAVLink counters recorded")
        return
    x = np.arange(len(ids))
    width = 0.8 / len(ERROR_COUNTERS)
    counts = [[trace.get(bus, {}).get(rid, {}).get(counter, 0) for rid in ids]
              for bus, counter in ERROR_COUNTERS]  # fmt: skip
    if not any(map(any, counts)):
        _no_data(ax, "no CAN or MAVLink drops or errors", keep_axes=True)
    for j, ((bus, counter), n) in enumerate(zip(ERROR_COUNTERS, counts, strict=True)):
        label = f"{'CAN' if bus == 'can' else 'MAVLink'} {counter}"
        ax.bar(x + (j - (len(ERROR_COUNTERS) - 1) / 2) * width, n, width, label=label,
               color=colormaps["Set1"](j))  # fmt: skip
    ax.set_xticks(x, [_counter_tick(trace, rid) for rid in ids], fontsize=8)
    ax.set(ylabel="count", ylim=(0, None))
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(title="drops and errors", **_LEGEND_OUTSIDE)


def _counter_tick(trace: Mapping[str, Any], rid: str) -> str:
    sent = trace.get("can", {}).get(rid, {}).get("sent")
    received = trace.get("mavlink", {}).get(rid, {}).get("received")
    lines = [f"robot {rid}"]
    lines += [] if sent is None else [f"CAN sent {sent}"]
    lines += [] if received is None else [f"MAVLink rx {received}"]
    return "\n".join(lines)


def _outcome_names(links: Iterable[Mapping[str, Any]]) -> list[str]:
    """Every outcome seen, "delivered" first, the rest in order of first appearance."""
    names = dict.fromkeys(name for link in links for name in link["outcomes"])
    return sorted(names, key=lambda n: n != "delivered")


def _stage_spans(
    t: Sequence[float], until: Sequence[float], stage: Sequence[int]
) -> dict[int, list[tuple[float, float]]]:
    """(start, width) spans per stage, from the runs the launcher kept (``watch.add_stage``)."""
    spans: dict[int, list[tuple[float, float]]] = {}
    for t0, t1, s in zip(t, until, stage, strict=True):
        spans.setdefault(int(s), []).append((t0, t1 - t0))
    return spans


def _event_lines(ax: Axes, events: Iterable[Event], min_gap: float) -> None:
    """Vertical lines labelled just above the axes, so the labels never cover the rows; the
    labels of events closer than min_gap are joined into one, else they would overprint."""
    groups: list[list[Event]] = []
    for ev in sorted(events):
        ax.axvline(ev[0], color=ev[2], ls=ev[3], lw=1.2)
        if groups and ev[0] - groups[-1][-1][0] < min_gap:
            groups[-1].append(ev)
        else:
            groups.append([ev])
    for group in groups:
        colours = {ev[2] for ev in group}
        ax.text(group[0][0], 1.01, ", ".join(ev[1] for ev in group),
                color=colours.pop() if len(colours) == 1 else "k", fontsize=7, rotation=90,
                ha="center", va="bottom", transform=ax.get_xaxis_transform())  # fmt: skip


def _events(trace: Mapping[str, Any]) -> list[Event]:
    """(time, label, colour, line style) of every lock, fault and fault end."""
    events = [
        (tg["locked_at_s"], f"target {k}", "k", "-")
        for k, tg in enumerate(trace.get("targets", ()), 1)
        if tg.get("locked_at_s") is not None
    ]
    for f in trace.get("faults", ()):
        what = f["kind"] + ("" if f.get("robot") is None else f" r{f['robot']}")
        events.append((f["at_s"], what, "tab:brown", "--"))
        if f.get("until_s") is not None:
            events.append((f["until_s"], f"end {what}", "tab:brown", ":"))
    return events


LAST_TIME = (("truth", "t"), ("ekf", "t"), ("stage", "until"))  # where each record ends


def _end_time(trace: Mapping[str, Any]) -> float:
    """The latest time anything in the trace happened (at least 1 s, so axes have a width)."""
    times = [t for _, rec in _robots(trace) for key, last in LAST_TIME
             for t in rec.get(key, {}).get(last, [])[-1:]]  # fmt: skip
    times += [t for _, rec in _robots(trace) for span in rec.get("lost", ()) for t in span]
    times += [ev[0] for ev in _events(trace)]
    return max((t for t in times if t is not None), default=0.0) or 1.0


def _robots(trace: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    return sorted(trace.get("robots", {}).items(), key=lambda kv: _id_key(kv[0]))


def _id_key(rid: str) -> tuple[int, str]:
    """Numeric ids in numeric order ("2" before "10"), anything else after them."""
    return (int(rid), "") if str(rid).isdigit() else (1 << 30, str(rid))


def _xyz(series: Mapping[str, Any]) -> np.ndarray:
    return np.asarray(series.get("xyz", []), dtype=float).reshape(-1, 3)


def _outcome_colours(names: Iterable[str]) -> list[str | tuple[float, ...]]:
    """Green for delivered, the other tab10 colours for the ways a frame is lost."""
    others = itertools.cycle(colormaps["tab10"](i) for i in range(10) if i != 2)
    return ["tab:green" if n == "delivered" else next(others) for n in names]


def _stage_colour(stage: int) -> str:
    return STAGE_COLOURS.get(stage, "black")


def _colour(i: int) -> tuple[float, ...]:
    return colormaps["tab10"](i % 10)


def _no_data(ax: Axes, text: str, keep_axes: bool = False) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="grey")
    if not keep_axes:
        ax.set_axis_off()


def _title(trace: Mapping[str, Any], what: str) -> str:
    targets = trace.get("targets", [])
    locked = sum(tg.get("locked_at_s") is not None for tg in targets)
    return f"{trace.get('scenario', 'mission')}: {what} ({locked}/{len(targets)} targets locked)"


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
