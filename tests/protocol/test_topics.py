"""The Zenoh key space and its typed messages."""

from __future__ import annotations

import random
import time
from collections import Counter

import msgspec
import pytest
from helpers import mesh_endpoint, mesh_session

from protocol import messages as m
from protocol import topics as T
from protocol.mission_key import default_key
from protocol.scenario import KillAgent
from protocol.transport.mesh_auth import MeshAuth
from protocol.transport.zenoh_config import ZenohConfigError, config_dict, make_config

SAMPLES: dict[type, msgspec.Struct] = {
    m.Readings: m.Readings(
        m.Clock(50, 1.0, 0.02, "lockstep", 1.0),
        m.Imu(1.0, (0.1, 0.2, 9.8), (0.0, 0.01, 0.02), (0.0, 0.0, 1.5)),
        m.Depth(1.0, 10.5),
        m.Intensity(1.0, 3.5),
        m.Sonar(1.0, (10.0, 3.0, 10.0, 10.0, 2.5, 10.0), 10.0),
        (m.Fix(1.0, 0.97, (10.0, 20.0, 30.0), 0.5),),
    ),
    m.Truth: m.Truth(1.0, 3, (1.0, 2.0, 3.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.3), 0),
    m.Clock: m.Clock(7, 0.14, 0.02, "lockstep", 1.0),
    m.ClockAck: m.ClockAck(3, 7),
    m.AcousticTx: m.AcousticTx(1.0, 3, b"\x01\x02", 2, 30.0),
    m.AcousticRx: m.AcousticRx(1.2, 4, b"\x01\x02", 12.5),
    m.AcousticStats: m.AcousticStats(9.0, [m.LinkCounts(1, 2, {"delivered": 3, "collision": 1})]),
    m.CanFrames: m.CanFrames(
        (m.CanFrame(99, 1, 0.5, 0x110, False, False, False, False, 8, bytes(8)),)
    ),
    m.AgentStatus: m.AgentStatus(
        2.0,
        1,
        1,
        {"fast": m.LoopFigures(50.0, 100, 0.1, 0.9, 1.2, 0, 0)},
        m.AgentCounters(can=m.CanCounts(sent=3), modem=m.ModemCounts(rejects={"auth": 2})),
    ),
    m.SimStats: m.SimStats(3.0, 150, 2.5, {"1": {"can_received": 10}}, 0, [2]),
    m.FaultCommand: m.FaultCommand(KillAgent(at_s=3.0, robot=2)),
}


def test_every_message_type_has_a_topic_and_a_sample():
    assert {t.type for t in T.TOPICS} == set(m.MESSAGE_TYPES) == set(SAMPLES)


@pytest.mark.parametrize("topic", T.TOPICS, ids=lambda t: t.name)
def test_round_trip(topic):
    msg = SAMPLES[topic.type]
    assert topic.decode(topic.encode(msg)) == msg


def test_keys_are_unique_and_under_the_prefix():
    keys = [t.key(1) for t in T.TOPICS]
    assert len(set(keys)) == len(keys)
    assert all(k.startswith(f"{T.PREFIX}/") for k in keys)
    assert T.TRUTH.key(3) == "asr/sim/3/truth"
    assert T.ACOUSTIC_TX.key(3) == "asr/acoustic/tx/3"
    assert T.ACOUSTIC_RX.wildcard() == "asr/acoustic/rx/*"
    assert T.CLOCK.key() == "asr/clock"
    assert T.SENSORS.key(3) == "asr/sim/3/sensors"
    assert T.robot_id_from_key("asr/sim/12/sensors") == 12


def test_per_robot_key_needs_an_id():
    with pytest.raises(ValueError, match="needs a robot id"):
        T.SENSORS.key()


def test_agents_may_not_read_truth():
    assert T.TRUTH not in T.AGENT_READABLE
    assert T.AGENT_STATUS not in T.AGENT_READABLE


def test_wrong_type_refused_on_encode():
    with pytest.raises(TypeError, match="topic sensors carries Readings, not"):
        T.SENSORS.encode(SAMPLES[m.Truth])


def test_errors_name_the_topic_and_the_problem():
    with pytest.raises(T.MessageError) as err:
        T.CLOCK_ACK.decode(b"\x92\xc3\xc3")  # [true, true]: an array, but not of ints
    assert err.value.topic == "clock_ack" and "int" in err.value.problem
    assert str(err.value) == f"clock_ack: {err.value.problem}"
    with pytest.raises(ValueError, match="no robot id in key 'asr/clock'"):
        T.robot_id_from_key("asr/clock")


@pytest.mark.parametrize("topic", T.TOPICS, ids=lambda t: t.name)
def test_garbage_raises_only_message_error(topic):
    rng = random.Random(topic.name)
    good = topic.encode(SAMPLES[topic.type])
    for _ in range(2000):
        if rng.random() < 0.5:
            data = rng.randbytes(rng.randrange(0, 40))
        else:
            b = bytearray(good)
            for _ in range(rng.randrange(1, 4)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b[: rng.randrange(len(b) + 1)])
        try:
            topic.decode(data)
        except T.MessageError as exc:
            assert exc.topic == topic.name


SIM = MeshAuth(default_key(), "sim", (1, 2, 3))


def readings(t: float, depth_m: float) -> m.Readings:
    """A tick at ``t`` whose one reading is a depth."""
    return m.Readings(m.Clock(round(t / 0.02), t, 0.02, "realtime", 1.0), depth=m.Depth(t, depth_m))


def test_config_has_multicast_scouting_off():
    d = config_dict()
    assert d["scouting"]["multicast"]["enabled"] is False
    assert d["connect"]["endpoints"] == ["tls/127.0.0.1:7447"]
    with pytest.raises(ZenohConfigError, match="proto/address"):
        config_dict(connect=["127.0.0.1:7447"])


def test_config_file_keeps_multicast_off(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer", scouting: { multicast: { enabled: true } } }')
    cfg = make_config(f, connect=["tcp/127.0.0.1:7000"])
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert "tcp/127.0.0.1:7000" in cfg.get_json("connect/endpoints")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ZenohConfigError, match=r"bad\.json5"):
        make_config(bad)


def test_two_sessions_exchange_a_typed_message_on_loopback():
    import zenoh

    ep = mesh_endpoint()
    hub = zenoh.open(make_config(connect=[], listen=[ep], auth=SIM))
    peer = mesh_session(ep)
    try:
        got: list[m.Readings] = []
        peer.declare_subscriber(
            T.SENSORS.wildcard(), lambda s: got.append(T.SENSORS.decode(s.payload.to_bytes()))
        )
        pub = hub.declare_publisher(T.SENSORS.key(2))
        sent = readings(1.0, 4.2)
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:
            pub.put(T.SENSORS.encode(sent))
            time.sleep(0.05)
        assert got and got[0] == sent
    finally:
        peer.close()
        hub.close()


def test_subscribe_delivers_good_messages_and_counts_bad_bytes_on_loopback():
    import zenoh

    def keep(msg: m.Readings) -> None:  # a sink refuses a message the way decode does
        if msg.depth is not None and msg.depth.depth_m < 0:
            raise T.MessageError("sensors", "above the surface")
        got.append(msg)

    ep = mesh_endpoint()
    hub = zenoh.open(make_config(connect=[], listen=[ep], auth=SIM))
    peer = mesh_session(ep)
    try:
        got: list[m.Readings] = []
        every: list[m.Readings] = []
        rejected: Counter[str] = Counter()
        subs = [
            T.SENSORS.subscribe(peer, keep, robot_id=2, rejected=rejected),
            T.SENSORS.subscribe(peer, every.append),  # every robot, nothing counted
        ]
        pub = hub.declare_publisher(T.SENSORS.key(2))
        other = hub.declare_publisher(T.SENSORS.key(3))
        good, last = readings(1.0, 10.5), readings(9.0, 1.0)
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:  # until the route is up
            pub.put(T.SENSORS.encode(good))
            time.sleep(0.05)
        assert got and got[0] == good
        garbage = [b"", b"\xc1", T.SENSORS.encode(good)[:-1], T.TRUTH.encode(SAMPLES[m.Truth])]
        for data in [*garbage, T.SENSORS.encode(readings(1.5, -1.0))]:
            pub.put(data)
        other.put(T.SENSORS.encode(readings(2.0, 3.0)))  # robot 3's key
        pub.put(T.SENSORS.encode(last))  # after the garbage: the callbacks survived it
        while last not in got or last not in every:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert rejected == Counter({"sensors": len(garbage) + 1})
        assert {r.clock.t for r in got} == {1.0, 9.0}
        assert {r.clock.t for r in every} == {1.0, 1.5, 2.0, 9.0}
        for sub in subs:
            sub.undeclare()
    finally:
        peer.close()
        hub.close()
