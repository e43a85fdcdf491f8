"""Building capture alliances by auction (III-B), as pure functions.

Every target has the same value V and a robot's cost is its estimated distance, so a
robot's profit is G = V - C. Several robots win one target: an alliance needs
``size - 1`` robots besides the robot that noticed it (the auctioneer, always a member).
With several auctions open at once this is a transportation problem: robots are
supplies of one, each open target demands ``size - 1``. It is solved exactly by
expanding each target into that many slots and solving the assignment problem on
the slot matrix (scipy's linear_sum_assignment), maximising total profit; a robot
whose profit would be negative is not assigned.

Two robots that notice the same target at once both start auctions; the notice with
the higher intensity wins (nearer the target), ties to the lower id, and the loser
withdraws its own auction and bids in the winner's. Both decide alike from the same
two NOTICE frames; if one frame is lost, two alliances chase one target until the first
LOCKED dissolves the other.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.optimize import linear_sum_assignment

Ref = tuple[int, int]  # (owner id, owner's own target number)


def notice_wins(mine: tuple[float, int], theirs: tuple[float, int]) -> bool:
    """Does my notice (intensity, owner id) beat theirs for the same target?"""
    return (mine[0], -mine[1]) > (theirs[0], -theirs[1])


def allocate(
    members: Mapping[Ref, tuple[int, ...]],
    demand: Mapping[Ref, int],
    bids: Mapping[Ref, Mapping[int, float]],
    value: float,
) -> dict[Ref, tuple[int, ...]]:
    """Members of every open alliance after the auction: its present members (at least
    the auctioneer) plus the bidders assigned to its ``demand`` free places (sorted).

    ``bids`` holds the costs each robot bid per target. Present members are never
    assigned elsewhere. The result maximises the sum of V - C over the assignments.
    """
    refs = sorted(members)
    busy = {r for ref in refs for r in members[ref]}
    bidders = sorted({r for ref in refs for r in bids.get(ref, {}) if r not in busy})
    slots = [ref for ref in refs for _ in range(max(0, demand.get(ref, 0)))]
    out: dict[Ref, list[int]] = {ref: list(members[ref]) for ref in refs}
    if bidders and slots:
        profit = np.full((len(bidders), len(slots)), -1.0)  # no bid: a loss, never chosen
        for j, ref in enumerate(slots):
            for i, robot in enumerate(bidders):
                cost = bids.get(ref, {}).get(robot)
                if cost is not None and cost <= value:
                    profit[i, j] = value - cost
        rows, cols = linear_sum_assignment(profit, maximize=True)
        for i, j in zip(rows, cols, strict=True):
            if profit[i, j] >= 0:
                out[slots[j]].append(bidders[i])
    return {ref: tuple(sorted(m)) for ref, m in out.items()}
