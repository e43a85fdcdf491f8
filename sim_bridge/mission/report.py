"""``report.json`` and ``trace.json`` of a mission, from what the launcher saw (a ``Watch``)
and what it did (``RunFacts``). Pure: plain dicts out, the launcher writes them.

Counters come from three sides of each link and are reported with their cause:
- acoustic: the emulator's outcome per (src, dst) frame (delivered, lost_per, collision, ...);
- CAN: frames the agent sent, frames the sim's ESC took, frames a fault dropped, frames
  either end refused as bad (by reason), and the ESC's set-point timeouts;
- MAVLink: frames the ground station received and the sequence gaps it counted, and what
  the agent received by signature (signed, unsigned, bad) and did with commands;
- the mesh: messages that did not decode, per topic, and modem frames refused, per reason.

The agent's side comes from its typed status (``protocol.messages.AgentCounters``); the
report's ``counters`` is the same, flat, under the names earlier reports gave them.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from protocol import messages as m
from protocol.acoustic import Stage
from sim_bridge.mission.watch import Watch, runs_json


@dataclass
class RobotFacts:
    """One robot's agent processes: each start's exit code and when it was down."""

    exit_codes: list[int | None] = field(default_factory=list)
    down: list[list[float | None]] = field(default_factory=list)  # [[killed at, back at], ...]
    # what the earlier processes counted, each to its last status: a new one counts from 0
    earlier: m.AgentCounters = field(default_factory=m.AgentCounters)


@dataclass
class RunFacts:
    wall_s: float
    mode: str
    method: str  # every agent's search method
    processes: dict[str, int | None]  # the last process of each name -> exit code
    robots: dict[int, RobotFacts]
    faults: list[dict[str, Any]]  # each launcher or scenario fault and what it did
    gcs: Mapping[str, Any] | None  # the ground station's own report.json, if it wrote one
    # why the mission ended: all locked, time limit, interrupted, or sim exited (<status>)
    stop_reason: str = ""


_RULES = m.FailsafeCounts.__struct_fields__  # the failsafe rules, by name


def _keyed(prefix: str, counts: Mapping[str, int]) -> dict[str, int]:
    return {f"{prefix}{k}": n for k, n in sorted(counts.items())}


def flat(c: m.AgentCounters) -> dict[str, int]:
    """The agent's counters as one sorted map, under the names report.json gives them."""
    can, mav, modem = c.can, c.mavlink, c.modem
    out = {
        "can_frames_sent": can.sent,
        "can_send_errors": can.send_errors,
        "esc_status": can.esc_status,
        "esc_heartbeat": can.esc_heartbeat,
        "esc_fault_reports": can.esc_fault_reports,
        **_keyed("can_bad_", can.bad),
        "mavlink_sent": mav.sent,
        **_keyed("mavlink_rx_", mav.received),
        **_keyed("mavlink_command_", mav.commands),
        "modem_frames_sent": modem.sent,
        "modem_frames_received": modem.received,
        "modem_dropped_idle": modem.dropped_idle,
        "modem_frames_in": modem.frames_in,
        "modem_frames_out": modem.frames_out,
        "modem_duplicates": modem.duplicates,
        **_keyed("modem_rejected_", modem.rejects),
        **_keyed("mesh_rejected_", c.mesh_rejected),
        **_keyed("ekf_rejected_", c.ekf.rejected),
        "ekf_late_dropped": c.ekf.late_dropped,
        **{f"failsafe_{r}_tripped": getattr(c.failsafe_tripped, r) for r in _RULES},
        **{f"failsafe_{r}_cleared": getattr(c.failsafe_cleared, r) for r in _RULES},
        "control_invalid": c.control_invalid,
        "stall_watchdog": c.stall_watchdog,
    }
    return dict(sorted(out.items()))


def _can(c: m.CanCounts, sim: Mapping[str, int]) -> dict[str, Any]:
    # the sim's counters are still one flat map (SimStats.robots): its ESC's refusals
    esc_bad = {k: n for k, n in sorted(sim.items()) if k.startswith("esc_bad_")}
    return {
        "sent_by_agent": c.sent,
        "taken_by_esc": sim.get("can_received", 0),
        "esc_timeouts": sim.get("esc_timeouts", 0),
        "esc_fault_reports": c.esc_fault_reports,
        "send_errors": c.send_errors,
        "drops": {
            "fault": sim.get("can_dropped_fault", 0),
            **esc_bad,
            **_keyed("agent_bad_", c.bad),
        },
    }


def _mavlink(c: m.MavlinkCounts, gcs_robot: Mapping[str, Any] | None) -> dict[str, Any]:
    gcs_robot = gcs_robot or {}
    return {
        "sent_by_agent": c.sent,
        "received_by_gcs": gcs_robot.get("received", 0),
        "agent_received": dict(sorted(c.received.items())),
        "commands": dict(sorted(c.commands.items())),
        "drops": {"sequence_gap": gcs_robot.get("missed", 0)},
        "gcs_final_link": gcs_robot.get("final_link"),
    }


def _robot(w: Watch, rid: int, facts: RobotFacts, gcs: Mapping[str, Any] | None) -> dict:
    st = w.status.get(rid)
    c = m.summed(facts.earlier, st.counters) if st else facts.earlier
    sim = w.sim.robots.get(str(rid), {}) if w.sim else {}
    rms = w.ekf_error[rid].rms if rid in w.ekf_error else None
    gcs_robot = (gcs or {}).get("robots", {}).get(str(rid))
    return {
        "loops": {
            name: {
                "rate_hz": f.rate_hz,
                "runs": f.runs,
                "lateness_p99_ms": round(f.lateness_p99_ms, 3),
                "overruns": f.overruns,
                "slips": f.slips,
                "run_mean_ms": round(f.run_mean_ms, 3),
            }
            for name, f in (st.loops.items() if st else ())
        },
        "final_stage": Stage(st.stage).name if st else None,
        "last_status_s": st.t if st else None,
        "ekf_error_rms_m": None if rms is None else round(rms, 3),
        "path_length_m": round(w.path_m[rid], 1),
        "collisions": sim.get("collisions", 0),
        "can": _can(c.can, sim),
        "mavlink": _mavlink(c.mavlink, gcs_robot),
        "mesh": {
            "rejected": dict(sorted(c.mesh_rejected.items())),
            "modem_rejected": dict(sorted(c.modem.rejects.items())),
        },
        "failsafes": {r: getattr(c.failsafe_tripped, r) for r in _RULES},
        "process": {
            "starts": len(facts.exit_codes),
            "exit_codes": facts.exit_codes,
            "down": facts.down,
        },
        "exit_code": facts.exit_codes[-1] if facts.exit_codes else None,
        "counters": flat(c),
    }


def _totals(robots: Mapping[str, Mapping[str, Any]], link: str) -> dict[str, int]:
    out: Counter[str] = Counter()
    for r in robots.values():
        out.update(r[link]["drops"])
    return dict(sorted(out.items()))


def report(w: Watch, facts: RunFacts) -> dict[str, Any]:
    """The mission's report.json (DESIGN.md §7)."""
    targets = []
    for k, tg in enumerate(w.sc.targets):
        at = w.locked_at.get(k)
        targets.append(
            {
                "position_m": list(tg.position_m),
                "locked": at is not None,
                "locked_at_s": None if at is None else round(at[0], 3),
                "locked_by": None if at is None else at[1],
            }
        )
    robots = {str(r.id): _robot(w, r.id, facts.robots[r.id], facts.gcs) for r in w.sc.robots}
    outcomes: Counter[str] = Counter()
    links = []
    for link in w.acoustic.links if w.acoustic else ():
        outcomes.update(link.outcomes)
        links.append({"src": link.src, "dst": link.dst, "outcomes": dict(link.outcomes)})
    return {
        "scenario": w.sc.name,
        "all_locked": w.all_locked,
        "stop_reason": facts.stop_reason,
        "targets": targets,
        "sim_time_s": round(w.t, 3),
        "start_unix": w.start_unix,
        "wall_time_s": round(facts.wall_s, 3),
        "real_time_factor": round(w.t / facts.wall_s, 3) if facts.wall_s > 0 else None,
        "mode": facts.mode,
        "method": facts.method,
        "robots": robots,
        "acoustic": {
            "outcomes": dict(sorted(outcomes.items())),
            "drops": {k: n for k, n in sorted(outcomes.items()) if k != "delivered"},
            "links": links,
        },
        "can": {"drops": _totals(robots, "can")},
        "mavlink": {"drops": _totals(robots, "mavlink")},
        "mesh": {"rejected_by_sim": w.sim.mesh_rejected if w.sim else 0},
        "lockstep_dropped": list(w.sim.lockstep_dropped) if w.sim else [],
        "faults": facts.faults,
        "processes": facts.processes,
    }


def _can_trace(can: Mapping[str, Any]) -> dict[str, int]:
    drops = can["drops"]
    return {
        "sent": can["sent_by_agent"],
        "dropped": drops["fault"],
        "esc_timeouts": can["esc_timeouts"],
        "bad": sum(n for k, n in drops.items() if k != "fault"),
    }


def _mavlink_trace(mav: Mapping[str, Any]) -> dict[str, int]:
    return {
        "received": mav["received_by_gcs"],
        "lost": mav["drops"]["sequence_gap"],
        "rejected": sum(n for k, n in mav["agent_received"].items() if k != "signed"),
    }


def trace(w: Watch, facts: RunFacts, rep: Mapping[str, Any]) -> dict[str, Any]:
    """The tracks and timelines the plots draw (``mission_plots.plot_mission``)."""
    robots = {}
    for r in w.sc.robots:
        truth, ekf, stages = w.truth_track[r.id], w.ekf_track[r.id], w.stages[r.id]
        robots[str(r.id)] = {
            "truth": truth.as_json(),
            "ekf": ekf.as_json(),
            "stage": runs_json(stages),
            "lost": facts.robots[r.id].down,
        }
    return {
        "scenario": w.sc.name,
        "world_size_m": list(w.sc.world.size_m),
        "targets": [
            {k: t[k] for k in ("position_m", "locked_at_s", "locked_by")} for t in rep["targets"]
        ],
        "obstacles": [
            {"center_m": list(o.center_m), "radius_m": o.radius_m} for o in w.sc.obstacles
        ],
        "robots": robots,
        "links": rep["acoustic"]["links"],
        "can": {rid: _can_trace(r["can"]) for rid, r in rep["robots"].items()},
        "mavlink": {rid: _mavlink_trace(r["mavlink"]) for rid, r in rep["robots"].items()},
        "faults": [
            {k: f.get(k) for k in ("at_s", "kind", "until_s", "robot")} for f in facts.faults
        ],
    }
