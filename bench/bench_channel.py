"""How many frames per second the acoustic channel model schedules, on one core.

Run as ``python -m bench.bench_channel``. Six robots random-walk in a 1000 x 1000 x 100 m
world. Frames (a mix of types, mostly STATUS and SHARE, like the brains) are handed to
random robots' modems at Poisson times, at an offered load of ``LOAD`` airtimes per second;
after each ``send`` the host collects what arrived (``receive``), and every ``MOVE_EVERY``
frames it moves the robots (``set_positions``). A frame counts once per ``send``, whatever
its outcome; the table also shows what became of them.
"""

from __future__ import annotations

import time

import numpy as np

from protocol.scenario.schema import World
from sim_bridge.acoustic import PROFILES, AcousticChannel, Impairment

ROBOTS = 6
FRAMES = 20_000
LOAD = 0.3  # offered airtime per unit time, all robots together (ALOHA's G)
MOVE_EVERY = 10  # frames between position updates
PROFILES_RUN = ("ideal", "s2c", "nanomodem", "micromodem-rate0")
# type -> (weight, size in bytes): the protocol's frame sizes
MIX = {1: (0.4, 15), 2: (0.05, 18), 3: (0.1, 13), 4: (0.05, 24), 5: (0.35, 19), 6: (0.05, 18)}


def run(name: str, faults: bool) -> tuple[float, float, dict[str, float]]:
    """(frames per wall second, frames per sim second, outcome shares)."""
    rng = np.random.default_rng(1)
    world = World(size_m=(1000.0, 1000.0, 100.0))
    ids = list(range(1, ROBOTS + 1))
    imps = [Impairment("burst", p_gb=0.05, p_bg=0.3), Impairment("delay", jitter_s=0.2)]
    profile = PROFILES[name]
    ch = AcousticChannel(ids, profile, world, seed=1, faults=imps if faults else ())
    weights = np.array([w for w, _ in MIX.values()])
    kinds = rng.choice(list(MIX), size=FRAMES, p=weights / weights.sum())
    frames = {k: bytes([(1 << 5) | (k << 1)]) + bytes(n - 1) for k, (_, n) in MIX.items()}
    mean_air = sum(w * profile.airtime_s(n) for w, n in MIX.values()) / weights.sum()
    rate = LOAD / mean_air if mean_air > 0 else 10.0  # frames per sim second, all robots
    times = np.cumsum(rng.exponential(1.0 / rate, FRAMES))
    senders = rng.integers(0, ROBOTS, FRAMES)
    pos = rng.uniform((0, 0, 0), world.size_m, (ROBOTS, 3))
    walks = rng.normal(0.0, 0.5, (FRAMES // MOVE_EVERY + 1, ROBOTS, 3))
    t0 = time.perf_counter()
    for k in range(FRAMES):
        t = float(times[k])
        if k % MOVE_EVERY == 0:
            pos = np.clip(pos + walks[k // MOVE_EVERY], 0.0, world.size_m)
            ch.set_positions(t, dict(zip(ids, map(tuple, pos.tolist()), strict=True)))
        ch.send(t, ids[senders[k]], frames[int(kinds[k])])
        ch.receive(t)
    ch.receive(float(times[-1]) + 1e4)
    wall = time.perf_counter() - t0
    totals = ch.totals()
    pairs = sum(totals.values())
    return ch.sent / wall, rate, {k: n / pairs for k, n in totals.most_common()}


def main() -> None:
    print(f"{ROBOTS} robots, {FRAMES} frames per row, offered load G = {LOAD}, one core\n")
    print(
        "| profile | faults | frames/s (wall) | frames/s (sim) | outcomes, per frame x receiver |"
    )
    print("|---|---|---:|---:|---|")
    for name in PROFILES_RUN:
        for faults in (False, True):
            wall_rate, sim_rate, shares = run(name, faults)
            mix = ", ".join(f"{k} {v:.0%}" for k, v in shares.items() if v >= 0.005)
            label = "burst + jitter" if faults else "none"
            print(f"| {name} | {label} | {wall_rate:,.0f} | {sim_rate:.2f} | {mix} |")


if __name__ == "__main__":
    main()
