"""The sim bridge as a process: its CPU share in real time, and its unpaced speed.

Run as ``python -m bench.bench_bridge``: ``asr-swarm sim`` on the paper scenario (six
robots, sensors and truth published, ESCs on their CAN buses) for 20 s at 1x, then for
60 sim seconds unpaced; prints the CPU share (user + system time of the process over the
wall time) and the real-time factor.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from sim_bridge.mission.procs import free_port

ROOT = Path(__file__).resolve().parent.parent


def run(duration: float, speedup: str) -> tuple[float, float]:
    cmd = [sys.executable, "-m", "asr_swarm", "sim", "--scenario", "scenarios/paper.toml"]
    cmd += ["--duration", str(duration), "--speedup", speedup, "--log-level", "WARNING"]
    cmd += ["--listen", f"tls/127.0.0.1:{free_port()}"]
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, cwd=ROOT)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.monotonic() - t0
    if status != 0:
        raise RuntimeError(f"sim exited with status {status}")
    return wall, usage.ru_utime + usage.ru_stime


def main() -> None:
    wall, cpu = run(20.0, "1")
    print("| run | sim s | wall s | CPU s | CPU share | real-time factor |")
    print("|---|---:|---:|---:|---:|---:|")
    print(f"| real time, 6 robots | 20 | {wall:.1f} | {cpu:.2f} | {cpu / wall:.0%} | 1.0 |")
    wall, cpu = run(60.0, "max")
    print(
        f"| unpaced, 6 robots | 60 | {wall:.1f} | {cpu:.2f} | {cpu / wall:.0%} | {60 / wall:.1f} |"
    )
    print("\n(wall time includes the process start, about 1 s)")


if __name__ == "__main__":
    main()
