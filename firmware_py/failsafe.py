"""Failsafes in the manner of ArduSub: each a small named rule with a timeout and an action.

A rule is fed the last time its condition was good (a heartbeat heard, the EKF healthy,
the ESCs fault-free, the IMU heard); it trips when that is ``timeout_s`` old and clears
when the condition is good again. The agent acts on the most severe tripped action and
reports every trip and clear (STATUSTEXT) and counts them. Pure logic.

Each rule is judged on the clock its ``t`` and its feed come on. The agent's loop feeds
every rule but ``stall`` and ``sim_lost`` on agent time (``gcs_lost``'s feed is the ground
station's wall-clock silence put into agent time: the station lives in real time). Its
watchdog thread feeds those two on the wall clock: agent time stops when the loop stops,
or when the sim's ticks do, so on it neither would ever last. ``update`` judges only the
rules it is fed, so the two callers share one table.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from protocol.scenario import FailsafeTimeouts


class Action(enum.IntEnum):
    """In rising severity: the agent does the most severe action any tripped rule asks."""

    NONE = 0
    HOLD = 1  # hold position and depth
    SURFACE = 2  # stop searching, rise to the surface
    STOP = 3  # zero thrust


@dataclass
class Rule:
    name: str
    timeout_s: float
    action: Action
    tripped: bool = False

    def update(self, t: float, last_ok: float | None) -> str | None:
        """'tripped' or 'cleared' when the state changes; None otherwise. ``last_ok`` None:
        the rule does not apply yet (e.g. no ground station has ever been heard)."""
        bad = last_ok is not None and t - last_ok >= self.timeout_s
        if bad and not self.tripped:
            self.tripped = True
            return "tripped"
        if not bad and self.tripped:
            self.tripped = False
            return "cleared"
        return None


@dataclass
class Failsafes:
    rules: dict[str, Rule] = field(default_factory=dict)

    @classmethod
    def standard(
        cls,
        gcs_loss_action: Action = Action.HOLD,
        timeouts: FailsafeTimeouts | None = None,
        sim_loss_action: Action = Action.SURFACE,
    ) -> Failsafes:
        """The agent's rules (the names are the STATUSTEXT names), timed by the scenario's
        ``[failsafe]`` table."""
        rules = [
            Rule("gcs_lost", 0.0, gcs_loss_action),  # heartbeat, once seen
            Rule("ekf", 0.0, Action.SURFACE),  # EKF unhealthy
            Rule("esc", 0.0, Action.SURFACE),  # an ESC fault bit, or no heartbeat
            Rule("sensor", 0.0, Action.STOP),  # the IMU silent: no prediction
            Rule("stall", 0.0, Action.STOP),  # the loop stopped (wall seconds)
            Rule("sim_lost", 0.0, sim_loss_action),  # no tick (wall seconds)
        ]
        out = cls({r.name: r for r in rules})
        out.retime(timeouts or FailsafeTimeouts())
        return out

    def retime(self, to: FailsafeTimeouts) -> None:
        """Each rule's timeout from ``to`` (``<rule>_timeout_s``), at once: a rule already
        tripped stays so until its condition is good, as before."""
        for name, rule in self.rules.items():
            rule.timeout_s = getattr(to, f"{name}_timeout_s")

    def update(self, t: float, last_ok: dict[str, float | None]) -> list[tuple[str, str]]:
        """Feed the named rules their last good time (the others keep their state); returns
        (rule, 'tripped' | 'cleared') events."""
        events = []
        for name, last in last_ok.items():
            change = self.rules[name].update(t, last)
            if change:
                events.append((name, change))
        return events

    @property
    def action(self) -> Action:
        return max((r.action for r in self.rules.values() if r.tripped), default=Action.NONE)

    @property
    def active(self) -> list[str]:
        return [n for n, r in self.rules.items() if r.tripped]
