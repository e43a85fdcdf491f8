"""Encode and decode rates of the local (Zenoh) messages, per topic, on one core.

Run as ``python -m bench.bench_messages``. Each topic carries one representative message
(the sizes a six-robot run sends), timed through ``Topic.encode`` and ``Topic.decode``,
the only way messages go on and off the mesh. Prints a Markdown table.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from protocol import messages as m
from protocol.acoustic import Notice, TargetRef, encode
from protocol.mission_key import default_key
from protocol.scenario import AcousticLoss
from protocol.topics import TOPICS

RUNS = 3
# 12 topics x 2 directions x RUNS x RUN_SECONDS stays under 15 s in all.
RUN_SECONDS = 0.15
BATCH = 1000  # calls between two looks at the clock

_FRAME = encode(Notice(3, 17, TargetRef(3, 1), (42.1, 53.0, 10.2), 3.62), default_key())
_LOOP = m.LoopFigures(50.0, 90_000, 0.12, 0.9, 2.4, 3, 0)

SAMPLES: dict[type, object] = {
    m.Readings: m.Readings(  # a tick's: the IMU's reading, and the depth's every fifth
        m.Clock(617, 12.34, 0.02, "lockstep", 1.0),
        m.Imu(12.34, (0.11, -0.02, 9.79), (0.001, -0.002, 0.013), (0.01, -0.02, 1.57)),
        m.Depth(12.34, 10.52),
    ),
    m.Truth: m.Truth(12.34, 3, (42.0, 53.1, 10.3), (0.31, 0.02, -0.01), (0.0, 0.01, 1.57), 0),
    m.Clock: m.Clock(617, 12.34, 0.02, "lockstep", 1.0),
    m.ClockAck: m.ClockAck(3, 617),
    m.AcousticTx: m.AcousticTx(12.34, 3, _FRAME, 1, 30.0),
    m.AcousticRx: m.AcousticRx(12.41, 4, _FRAME, 12.5),
    m.AcousticStats: m.AcousticStats(
        12.34,
        [
            m.LinkCounts(src, dst, {"delivered": 120, "lost": 7, "collision": 2})
            for src in range(1, 7)
            for dst in range(1, 7)
            if src != dst
        ],
    ),
    m.CanFrames: m.CanFrames(  # a round of set-points
        tuple(
            m.CanFrame(
                0x5EED, 1234 + j, 12.34, 0x110 + j, False, False, False, False, 8, bytes(range(8))
            )
            for j in range(4)
        )
    ),
    m.AgentStatus: m.AgentStatus(
        12.34,
        3,
        2,
        {"fast": _LOOP, "stage": _LOOP, "telemetry": _LOOP},
        m.AgentCounters(
            can=m.CanCounts(2468, 0, 1234),
            mavlink=m.MavlinkCounts(390),
            modem=m.ModemCounts(41, 163),
        ),
    ),
    m.SimStats: m.SimStats(
        12.34,
        617,
        2.8,
        {str(i): {"can_received": 2468, "esc_frames": 2468, "collisions": 0} for i in range(1, 7)},
        0,
        [],
    ),
    m.FaultCommand: m.FaultCommand(AcousticLoss(at_s=300.0, duration_s=120.0, rate=0.3)),
}


def rate(op: Callable[[object], object], arg: object) -> float:
    """Calls of ``op(arg)`` per second: the best of RUNS runs of RUN_SECONDS each.

    The best run is the one least disturbed by whatever else shares the machine.
    """
    best = 0.0
    for _ in range(RUNS):
        done, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < RUN_SECONDS:
            for _ in range(BATCH):
                op(arg)
            done += BATCH
        best = max(best, done / elapsed)
    return best


def main() -> None:
    print("| topic | bytes | encode/s | decode/s |")
    print("|---|---:|---:|---:|")
    for topic in TOPICS:
        msg = SAMPLES[topic.type]
        data = topic.encode(msg)
        assert topic.decode(data) == msg, topic.name
        enc, dec = rate(topic.encode, msg), rate(topic.decode, data)
        print(f"| {topic.name} | {len(data)} | {enc:,.0f} | {dec:,.0f} |")


if __name__ == "__main__":
    main()
