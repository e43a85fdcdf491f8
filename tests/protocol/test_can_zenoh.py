"""The asr_zenoh python-can interface: between processes, with python-can's own tools. A
bus has two sides on two keys (the flight controller's and the ESCs'), and a monitor
that hears both."""

import json
import os
import queue
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import can.util
import pytest
import zenoh
from helpers import ROOT, mesh_endpoint

from protocol import topics as T
from protocol.messages import CanFrame, CanFrames
from protocol.transport.can_bus import CanBusError, describe, open_bus, send_frames
from protocol.transport.can_zenoh import ZenohBus

N_FRAMES = 10_000
PROBE, ACK = 0x7FF, 0x7FE  # handshake ids: the other process is up and reading
GARBAGE = [
    b"",
    b"\xc1not msgpack",
    T.CAN_FC.encode(CanFrames((CanFrame(1, 0, 0.0, 5, False, False, False, False, 9, bytes(9)),))),
]


def _frame(k: int, i: int) -> can.Message:
    """Frame i of sender k: the data carries (k, i), the id and length vary with i."""
    extended = i % 7 == 0
    return can.Message(
        arbitration_id=(i * 4099) & (0x1FFFFFFF if extended else 0x3FF),
        is_extended_id=extended,
        data=struct.pack("<BI", k, i) + bytes(i % 4),
    )


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    return {**env, "PYTHONUNBUFFERED": "1", **extra}


def _lines(proc: subprocess.Popen) -> queue.SimpleQueue:
    q: queue.SimpleQueue = queue.SimpleQueue()

    def pump() -> None:
        for line in proc.stdout:
            q.put(line)
        q.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return q


def _line(q: queue.SimpleQueue, deadline: float) -> str | None:
    try:
        return q.get(timeout=max(0.0, deadline - time.monotonic()))
    except queue.Empty:
        return None


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _until_heard(bus: ZenohBus, deadline: float) -> None:
    """Wait until the other process's subscription is known here: frames sent before may
    be delivered or not (the class's docstring), frames sent after all are."""
    while not bus.has_listeners:
        if time.monotonic() > deadline:
            pytest.fail("no subscriber from the other process")
        time.sleep(0.01)


def _handshake(bus: ZenohBus, deadline: float) -> None:
    """Probe, once the other side is subscribed, until it answers: it is reading."""
    _until_heard(bus, deadline)
    while time.monotonic() < deadline:
        bus.send(can.Message(arbitration_id=PROBE, is_extended_id=False))
        msg = bus.recv(0.05)
        if msg is not None and msg.arbitration_id == ACK:
            return
    pytest.fail("no answer from the other process")


RECEIVER = r"""
import json, struct, sys, time
import can
ep, n, senders, garbage = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
bus = can.Bus(interface="asr_zenoh", channel="1", side="esc", listen=ep, connect="")
print("ready", flush=True)
deadline = time.monotonic() + 20
expected = [0] * senders
problems, got, t_first, late = [], 0, None, 0.0
while got < n and time.monotonic() < deadline:
    msg = bus.recv(0.1)
    if msg is None:
        continue
    if msg.arbitration_id == 0x7FF and not msg.is_extended_id:
        bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"ack"))
        continue
    t_first = t_first or time.monotonic()
    k, i = struct.unpack_from("<BI", msg.data)
    extended = i % 7 == 0
    want_id = (i * 4099) & (0x1FFFFFFF if extended else 0x3FF)
    if (i != expected[k] or msg.arbitration_id != want_id or msg.is_extended_id != extended
            or len(msg.data) != 5 + i % 4 or not msg.is_rx):
        problems.append((k, i, expected[k], msg.arbitration_id, len(msg.data)))
    expected[k] = i + 1
    late = max(late, time.time() - msg.timestamp)
    got += 1
seconds = time.monotonic() - (t_first or time.monotonic())
while bus.rejected < garbage and time.monotonic() < deadline:
    bus.recv(0.05)
print(json.dumps({"got": got, "problems": problems[:5], "lost": bus.lost,
    "reordered": bus.reordered, "overflow": bus.overflow, "rejected": bus.rejected,
    "seconds": seconds, "max_age_s": late}), flush=True)
bus.shutdown()
"""


def test_10k_frames_between_two_processes_in_order_none_lost():
    ep = mesh_endpoint()
    proc = subprocess.Popen(
        [sys.executable, "-c", RECEIVER, ep, str(N_FRAMES), "2", str(len(GARBAGE))],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=_env(),
    )
    lines = _lines(proc)
    deadline = time.monotonic() + 30
    a = b = None
    try:
        assert _line(lines, deadline) == "ready\n"
        a = ZenohBus(1, side="fc", connect=ep)
        b = ZenohBus("1", side="fc", session=a.session)  # a second sender on the session
        _handshake(a, deadline)
        t0 = time.monotonic()
        for i in range(N_FRAMES // 2):
            a.send(_frame(0, i))
            b.send(_frame(1, i))
            if i in (10, 2000, 4000):
                # blocking like the bus's own puts: a dropped one would not be counted
                bad = GARBAGE[(10, 2000, 4000).index(i)]
                a.session.put(T.CAN_FC.key(1), bad,
                              congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
        sent_s = time.monotonic() - t0
        report = json.loads(_line(lines, deadline) or "null")
        assert report is not None, "receiver gave no report"
        assert report["got"] == N_FRAMES
        assert report["problems"] == []
        assert report["lost"] == report["reordered"] == report["overflow"] == 0
        assert report["rejected"] == len(GARBAGE)
        assert 0 <= report["max_age_s"] < 5  # timestamps are the sender's time.time()
        # A flight controller hears the ESCs' side only: the receiver's answers, not its
        # own frames nor another sender's on its side (nor the garbage there)
        heard_by_a = []
        while (msg := a.recv(0.5)) is not None:
            heard_by_a.append(msg)
        assert all(m.arbitration_id == ACK for m in heard_by_a)
        assert a.rejected == 0 and a.lost == 0
        print(
            f"\nasr_zenoh: {N_FRAMES} frames sent in {sent_s:.3f} s, received in "
            f"{report['seconds']:.3f} s: {N_FRAMES / report['seconds']:.0f} frames/s"
        )
    finally:
        for bus in (b, a):
            if bus is not None:
                bus.shutdown()
        _stop(proc)


def test_garbage_on_the_can_key_is_counted_not_raised():
    import zenoh

    from protocol.transport.zenoh_config import make_config

    session = zenoh.open(make_config(connect=[], listen=[]))
    bus = ZenohBus(1, side="esc", session=session)
    other = ZenohBus(1, side="fc", session=session)
    try:
        for payload in GARBAGE:
            session.put(T.CAN_FC.key(1), payload)
        other.send(can.Message(arbitration_id=0x42, is_extended_id=False, data=b"ok"))
        msg = bus.recv(2.0)
        assert msg is not None and bytes(msg.data) == b"ok"
        assert bus.rejected == len(GARBAGE) and bus.recv(0.05) is None
    finally:
        bus.shutdown()
        other.shutdown()
        session.close()


def test_a_batch_is_one_sample_in_order_and_a_bad_frame_in_it_costs_only_itself():
    import zenoh

    from protocol.transport.zenoh_config import make_config

    session = zenoh.open(make_config(connect=[], listen=[]))
    esc = ZenohBus(1, side="esc", session=session)
    fc = ZenohBus(1, side="fc", session=session)
    samples = []
    counter = session.declare_subscriber(T.CAN_FC.key(1), lambda s: samples.append(s))
    try:
        send_frames(fc, [can.Message(arbitration_id=0x100 + j, is_extended_id=False,
                                     data=[j]) for j in range(4)])  # fmt: skip
        good = CanFrame(5, 0, 0.0, 0x42, False, False, False, False, 1, b"\x01")
        bad = CanFrame(5, 1, 0.0, 0x43, False, False, False, False, 9, bytes(9))
        session.put(T.CAN_FC.key(1), T.CAN_FC.encode(CanFrames((bad, good))))
        got = [esc.recv(2.0) for _ in range(5)]
        assert [m.arbitration_id for m in got] == [0x100, 0x101, 0x102, 0x103, 0x42]
        assert esc.rejected == 1 and esc.recv(0.05) is None
        deadline = time.monotonic() + 2.0
        while len(samples) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(samples) == 2  # four set-points in one put, the forged batch in another
    finally:
        counter.undeclare()
        esc.shutdown()
        fc.shutdown()
        session.close()


def test_send_frames_sends_one_by_one_on_any_other_bus():
    with (
        can.Bus(interface="virtual", channel="sf") as tx,
        can.Bus(interface="virtual", channel="sf") as rx,
    ):
        send_frames(tx, [can.Message(arbitration_id=j, is_extended_id=False) for j in range(3)])
        assert [rx.recv(1.0).arbitration_id for _ in range(3)] == [0, 1, 2]


def test_receive_own_messages_and_shutdown():
    import zenoh

    from protocol.transport.zenoh_config import make_config

    session = zenoh.open(make_config(connect=[], listen=[]))
    echo = ZenohBus(2, side="fc", session=session, receive_own_messages=True)
    deaf = ZenohBus(2, side="esc", session=session)
    try:
        t = time.time()
        echo.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=b"\x01"))
        own = echo.recv(2.0)
        assert own is not None and not own.is_rx and own.channel == 2
        assert t <= own.timestamp <= time.time()
        other = deaf.recv(2.0)
        assert other is not None and other.arbitration_id == 0x10 and other.is_rx
        deaf.send(can.Message(arbitration_id=0x11, is_extended_id=False))
        assert deaf.recv(0.2) is None
        heard = echo.recv(2.0)
        assert heard is not None and heard.arbitration_id == 0x11 and heard.is_rx
    finally:
        echo.shutdown()
        deaf.shutdown()
    assert not session.is_closed()  # a shared session is its owner's to close
    session.close()
    with pytest.raises(can.CanOperationError):
        echo.send(can.Message(arbitration_id=1, is_extended_id=False))
    with pytest.raises(can.CanOperationError):
        echo.recv(0.0)


def test_a_monitor_hears_both_sides_and_sends_nothing():
    import zenoh

    from protocol.transport.zenoh_config import make_config

    session = zenoh.open(make_config(connect=[], listen=[]))
    fc, esc = ZenohBus(3, side="fc", session=session), ZenohBus(3, side="esc", session=session)
    monitor = ZenohBus(3, session=session)
    try:
        assert monitor.side == "monitor"
        fc.send(can.Message(arbitration_id=0x113, is_extended_id=False))
        esc.send(can.Message(arbitration_id=0x123, is_extended_id=False))
        got = {monitor.recv(2.0).arbitration_id, monitor.recv(2.0).arbitration_id}
        assert got == {0x113, 0x123}
        with pytest.raises(can.CanOperationError, match="side=fc sends as the robot's flight"):
            monitor.send(can.Message(arbitration_id=1, is_extended_id=False))
    finally:
        for bus in (monitor, esc, fc):
            bus.shutdown()
        session.close()


def test_has_listeners_while_a_bus_hears_this_side():
    from protocol.transport.zenoh_config import make_config

    session = zenoh.open(make_config(connect=[], listen=[]))
    fc = ZenohBus(4, side="fc", session=session)
    monitor = ZenohBus(4, session=session)

    def settles(want: bool) -> bool:
        deadline = time.monotonic() + 2
        while fc.has_listeners != want and time.monotonic() < deadline:
            time.sleep(0.01)
        return fc.has_listeners == want

    try:
        assert not monitor.has_listeners  # it sends nothing
        assert settles(True)  # the monitor hears the fc side
        monitor.shutdown()
        assert settles(False)
        other_robot = ZenohBus(5, side="esc", session=session)
        esc = ZenohBus(4, side="esc", session=session)
        assert settles(True)
        esc.shutdown()
        assert settles(False)  # robot 5's ESCs hear robot 5's flight controller only
        other_robot.shutdown()
    finally:
        fc.shutdown()
        session.close()


def test_a_bus_joining_mid_stream_hears_every_frame_sent_after_has_listeners():
    # Two sessions linked over TLS, as two processes: frames flow while the monitor joins.
    ep = mesh_endpoint()
    fc = ZenohBus(6, side="fc", listen=ep, connect="")
    stop, heard_from = threading.Event(), []

    def pump() -> None:
        i = 0
        while not stop.is_set():
            if not heard_from and fc.has_listeners:
                heard_from.append(i)
            fc.send(can.Message(arbitration_id=0x123, is_extended_id=False,
                                data=i.to_bytes(4, "little")))  # fmt: skip
            i += 1
            time.sleep(0.0005)

    sender = threading.Thread(target=pump)
    sender.start()
    monitor = None
    try:
        monitor = ZenohBus(6, connect=ep)
        got: list[int] = []
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if (msg := monitor.recv(0.1)) is not None:
                got.append(int.from_bytes(msg.data, "little"))
                if heard_from and got[-1] >= heard_from[0] + 200:
                    break
    finally:
        stop.set()
        sender.join()
        for bus in (monitor, fc):
            if bus is not None:
                bus.shutdown()
    assert heard_from, "the monitor's subscription never reached the sender"
    after = [i for i in got if i >= heard_from[0]]
    assert after[:1] == [heard_from[0]]
    assert after == list(range(after[0], after[0] + len(after)))


def test_bad_channel_side_and_taken_endpoint():
    with pytest.raises(ValueError, match="robot id"):
        can.Bus(interface="asr_zenoh", channel="vcan0", connect="", ignore_config=True)
    with pytest.raises(ValueError, match="side must be one of fc, esc, monitor"):
        ZenohBus(1, side="ecu", connect="")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        ep = f"tls/127.0.0.1:{s.getsockname()[1]}"
        with pytest.raises(can.CanInitializationError, match="cannot open the Zenoh session"):
            ZenohBus(1, connect="", listen=ep)


@pytest.mark.parametrize("rust_log", [None, "zenoh::net::runtime=info"])
def test_zenoh_log_is_errors_only_unless_rust_log_asks(rust_log):
    """A bus opened by a python-can tool prints none of Zenoh's chatter over the frames it
    lists, and RUST_LOG still turns Zenoh's log on when a user debugs the link."""
    env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}
    if rust_log:
        env["RUST_LOG"] = rust_log
    code = (
        "import can; "
        "can.Bus(interface='asr_zenoh', channel=1, connect='', side='monitor').shutdown()"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env,
        timeout=60, check=True,
    )  # fmt: skip
    log = out.stdout + out.stderr
    assert ("zenoh::net::runtime" in log) == bool(rust_log), log


# ------------------------------------------------------------- python-can's logger


def _logger(tmp_path, mode: str, ep: str) -> subprocess.Popen:
    # The logger prints its help when given no argument at all, so "-c 1" stays.
    cmd = [sys.executable, "-m", "can.logger", "-c", "1"]
    env = _env()
    if mode == "bus_kwargs":
        cmd += ["-i", "asr_zenoh", "--bus-kwargs", f"connect={ep}"]
    elif mode == "env":
        env |= {"CAN_INTERFACE": "asr_zenoh", "CAN_CONFIG": json.dumps({"connect": ep})}
    else:  # a can.conf file naming a json5 Zenoh config
        zcfg = tmp_path / "zenoh.json5"
        zcfg.write_text(json.dumps({"mode": "peer", "connect": {"endpoints": [ep]},
                                    "listen": {"endpoints": []}}))  # fmt: skip
        (tmp_path / "can.conf").write_text(
            f"[default]\ninterface = asr_zenoh\nzenoh_config = {zcfg}\n"
        )
        env["HOME"] = str(tmp_path)
    # Ctrl-C as a user's terminal gives it: a shell runs background jobs with SIGINT
    # ignored, and the logger, unlike our commands, keeps what it inherits
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip


@pytest.mark.parametrize("mode", ["bus_kwargs", "env", "can_conf"])
def test_python_can_logger_prints_frames_from_another_process(tmp_path, mode):
    ep = mesh_endpoint()
    bus = ZenohBus(1, side="fc", listen=ep, connect="")
    proc = _logger(tmp_path, mode, ep)
    lines = _lines(proc)
    out: list[str] = []
    deadline = time.monotonic() + 20

    def until(pred, within: float = 20.0) -> bool:
        end = min(deadline, time.monotonic() + within)
        while (line := _line(lines, end)) is not None:
            out.append(line)
            if pred(line):
                return True
        return False

    def said() -> str:  # what the logger printed, and whether it is still there
        rc = proc.poll()
        return "".join(out) + ("(still running)" if rc is None else f"(exited with {rc})")

    try:
        assert until(lambda s: "Connected to ZenohBus" in s), said()
        assert "asr_zenoh channel 1" in out[-1]
        _until_heard(bus, deadline)
        heard = False
        while not heard and time.monotonic() < deadline:  # the logger reads
            bus.send(can.Message(arbitration_id=PROBE, is_extended_id=False, data=b"\0"))
            heard = until(lambda s: "7ff" in s.lower(), within=0.1)
        assert heard, said()
        frames = [bytes([i, 0xA5, i]) for i in range(5)]
        for data in frames:
            bus.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=data))
        want = [" ".join(f"{b:02x}" for b in d) for d in frames]
        printed: list[str] = []

        def got_all(line: str) -> bool:
            if "ID:      123" in line:
                printed.append(line)
            return len(printed) == len(frames)

        assert until(got_all), said()
        assert [w in p for w, p in zip(want, printed, strict=True)] == [True] * len(frames)
    finally:
        _stop(proc)
        bus.shutdown()
    assert proc.returncode == 0  # SIGINT: the logger shuts the bus down and exits cleanly


# ------------------------------------------------------------- open_bus selection


def test_open_bus_defaults_to_asr_zenoh_without_vcan(no_can_config):
    robot = 217
    if Path(f"/sys/class/net/vcan{robot}").exists():
        pytest.skip(f"vcan{robot} exists here")
    bus = open_bus(robot, "fc", connect="", listen="")
    try:
        assert isinstance(bus, ZenohBus) and bus.channel == robot
        assert describe(bus).startswith("ZenohBus: asr_zenoh channel 217, fc side: asr/can/217/fc")
    finally:
        bus.shutdown()


def test_open_bus_names_a_configured_bus_it_cannot_open(no_can_config):
    no_can_config.setenv("CAN_INTERFACE", "bogus")
    with pytest.raises(CanBusError, match=r'CAN configuration: .*"bogus"'):
        open_bus(1, "fc")
    # no such device (or, without kernel CAN, no such address family): either way, named
    no_can_config.setenv("CAN_INTERFACE", "socketcan")
    no_can_config.setenv("CAN_CHANNEL", "nosuchcan{id}")
    with pytest.raises(CanBusError, match=r"robot 1 \(interface socketcan, channel nosuchcan1\)"):
        open_bus(1, "fc")


def test_open_bus_uses_the_configured_interface(no_can_config):
    no_can_config.setenv("CAN_INTERFACE", "virtual")
    no_can_config.setenv("CAN_CHANNEL", "robot{id}")
    bus = open_bus(5, "fc", connect="tls/127.0.0.1:1")  # zenoh kwargs do not apply to virtual
    try:
        assert type(bus).__name__ == "VirtualBus" and bus.channel_id == "robot5"
    finally:
        bus.shutdown()


def test_open_bus_configured_asr_zenoh_takes_the_robot_id_and_session(no_can_config):
    import zenoh

    from protocol.transport.zenoh_config import make_config

    no_can_config.setenv("CAN_INTERFACE", "asr_zenoh")
    session = zenoh.open(make_config(connect=[], listen=[]))
    try:
        bus = open_bus(4, "esc", session=session)
        assert isinstance(bus, ZenohBus) and bus.channel == 4 and bus.session is session
        assert bus.side == "esc"
        bus.shutdown()
    finally:
        session.close()
