"""After a run: ``report.json`` and PNG plots (tracks, stage timeline, link quality)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from groundstation.monitor import Monitor, Robot
from protocol.acoustic import Stage


def summary(monitor: Monitor, t0: float, t_end: float) -> dict[str, Any]:
    """The JSON summary of a run from ``t0`` to ``t_end`` (wall time, s)."""

    def robot(r: Robot) -> dict[str, Any]:
        gap = r.max_heartbeat_gap
        return {
            "first_seen_s": round(r.first_seen - t0, 3),
            "final_link": r.link_state(),
            "final_stage": r.stage.name if r.stage is not None else None,
            "stages": [{"t_s": round(t - t0, 3), "stage": s.name} for t, s in r.stages],
            "received": r.received,
            "missed": r.missed,
            "loss_pct": round(r.loss_pct, 3),
            "heartbeats": r.heartbeats,
            "max_heartbeat_gap_s": None if gap is None else round(gap, 3),
            "signatures": {s.value: n for s, n in r.signatures.items()},
            "failed": r.failed,
            "failsafes": sorted(r.failsafes),
            "final_position": None if r.position is None else list(r.position),
        }

    return {
        "duration_s": round(t_end - t0, 3),
        "robots": {str(s): robot(r) for s, r in sorted(monitor.robots.items())},
        "targets": [
            {
                "t_s": round(tg.t - t0, 3),
                "robot": tg.sysid,
                "locked": tg.locked,
                "position": None if tg.position is None else list(tg.position),
                "intensity": tg.intensity,
            }
            for tg in monitor.targets
        ],
        "events": dict(monitor.counts),
        "untrusted": {
            str(sysid): {sig.value: n for sig, n in counts.items()}
            for sysid, counts in sorted(monitor.untrusted.items())
        },
    }


def write_report(monitor: Monitor, out_dir: str | Path, t0: float, t_end: float) -> Path:
    """Write ``report.json``, ``tracks.png``, ``stages.png`` and ``link.png``; return the dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(summary(monitor, t0, t_end), indent=2) + "\n")
    robots = sorted(monitor.robots.values(), key=lambda r: r.sysid)

    fig, ax = plt.subplots(figsize=(6, 6))
    for r in robots:
        if len(r.track):
            x, y, _ = r.track.xyz.T
            ax.plot(y, x, label=f"robot {r.sysid}")
            ax.plot(y[-1], x[-1], "o", color=ax.lines[-1].get_color())
    for tg in monitor.targets:
        if tg.locked and tg.position is not None:
            ax.plot(tg.position[1], tg.position[0], "kx", markersize=10)
    ax.set(xlabel="East y (m)", ylabel="North x (m)", title="Tracks (telemetry, top view)")
    ax.set_aspect("equal", adjustable="datalim")
    if robots:
        ax.legend(loc="best", fontsize="small")
    fig.savefig(out / "tracks.png", dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 2 + 0.4 * max(1, len(robots))))
    for i, r in enumerate(robots):
        ends = [t for t, _ in r.stages[1:]] + [t_end]
        for (t, stage), t_next in zip(r.stages, ends, strict=True):
            ax.broken_barh([(t - t0, t_next - t)], (i - 0.4, 0.8), color=f"C{int(stage)}")
    ax.set_yticks(range(len(robots)), [f"robot {r.sysid}" for r in robots])
    ax.set(xlabel="time (s)", title="Stage per robot", xlim=(0, max(t_end - t0, 1e-3)))
    for s in Stage:
        ax.bar(0, 0, color=f"C{int(s)}", label=s.name)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    fig.tight_layout()
    fig.savefig(out / "stages.png", dpi=100)
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.5))
    names = [str(r.sysid) for r in robots]
    a1.bar(names, [r.loss_pct for r in robots])
    a1.set(xlabel="robot", ylabel="loss (%)", title="Packet loss (sequence numbers)")
    a2.bar(names, [r.max_heartbeat_gap or 0.0 for r in robots])
    a2.set(xlabel="robot", ylabel="s", title="Longest heartbeat gap")
    fig.tight_layout()
    fig.savefig(out / "link.png", dpi=100)
    plt.close(fig)
    return out
