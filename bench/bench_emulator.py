"""The acoustic emulator as a process in real time: how late it hands frames out.

Run as ``python -m bench.bench_emulator``: the sim bridge and the emulator on the paper
scenario over the S2C profile; a load process hands every robot's modem a frame every
2 s for 30 s; the emulator's own count of delivery lateness (how long after its due
sim time each frame went out) is printed, with its outcome totals.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from protocol import messages as m
from protocol import topics as T
from protocol.acoustic import Stage, Status, StatusFlag, encode
from protocol.mission_key import default_key
from protocol.transport.mesh_auth import MeshAuth
from protocol.transport.zenoh_config import make_config
from sim_bridge.mission.procs import free_port

ROOT = Path(__file__).resolve().parent.parent
SECONDS = 30.0


def main() -> None:
    text = (ROOT / "scenarios" / "paper.toml").read_text() + '\n[acoustic]\nprofile = "s2c"\n'
    with tempfile.TemporaryDirectory() as d:
        sc = Path(d) / "s2c.toml"
        sc.write_text(text)
        ep = f"tls/127.0.0.1:{free_port()}"
        cmd = [sys.executable, "-m", "asr_swarm"]
        quiet = ["--log-level", "WARNING"]
        sim = subprocess.Popen([*cmd, "sim", "--scenario", str(sc), "--listen", ep, *quiet])
        emu = subprocess.Popen(
            [*cmd, "acoustic", "--scenario", str(sc), "--connect", ep, *quiet],
            stdout=subprocess.PIPE,
            text=True,
        )
        auth = MeshAuth(default_key(), "observer", tuple(range(1, 7)))
        session = zenoh.open(make_config(connect=[ep], listen=[], auth=auth))
        ticks: list[tuple[float, m.Clock]] = []  # (wall on arrival, tick)
        session.declare_subscriber(
            T.CLOCK.key(),
            lambda s: ticks.append((time.monotonic(), T.CLOCK.decode(s.payload.to_bytes()))),
        )
        pubs = {i: session.declare_publisher(T.ACOUSTIC_TX.key(i)) for i in range(1, 7)}
        key = default_key()
        while not ticks:
            time.sleep(0.05)
        time.sleep(1.0)
        sent, seq, t_end = 0, 0, time.monotonic() + SECONDS
        while time.monotonic() < t_end:
            for i, pub in pubs.items():
                seq = (seq + 1) % 256
                msg = Status(i, seq, (10.0 * i, 50.0, 20.0), Stage.CRUISE, StatusFlag(0))
                f = encode(msg, key)
                wall, tick = ticks[-1]
                now = tick.t + time.monotonic() - wall  # the sim's time, as an agent keeps it
                pub.put(T.ACOUSTIC_TX.encode(m.AcousticTx(now, i, f)))
                sent += 1
                time.sleep(2.0 / len(pubs))
        time.sleep(1.0)
        emu.terminate()
        out = emu.communicate(timeout=20)[0]
        sim.terminate()
        sim.wait(timeout=20)
        session.close()
    late = re.search(r"lateness median ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms", out)
    print(f"frames handed to the modems: {sent} in {SECONDS:.0f} s (6 robots, S2C)")
    if late:
        print(f"delivery lateness: median {late[1]} ms, p99 {late[2]} ms, max {late[3]} ms")
    print(out)


if __name__ == "__main__":
    main()
