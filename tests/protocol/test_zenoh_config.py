"""protocol.transport.zenoh_config: the --mode flag (peer, client, router) and what each gets."""

from __future__ import annotations

import argparse
import json
import threading
import time

import pytest
from helpers import free_port

from protocol.mission_key import default_key
from protocol.transport.mesh_auth import MeshAuth
from protocol.transport.zenoh_config import (
    CLIENT_CONNECT_TIMEOUT_MS,
    DEFAULT_ENDPOINT,
    EPHEMERAL_ENDPOINT,
    ZenohConfigError,
    add_arguments,
    config_dict,
    config_from_args,
    make_config,
)


def parse(*argv: str, hub: bool = False) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="asr-swarm x")
    add_arguments(p, hub=hub)
    return p.parse_args(list(argv))


AUTH = MeshAuth(default_key(), "observer", (1, 2))


def cfa(args: argparse.Namespace, hub: bool = False):
    return config_from_args(args, AUTH, hub=hub)


def get(cfg, key: str):
    return json.loads(cfg.get_json(key))


def test_mode_flag_defaults_to_none_and_takes_the_three_modes():
    assert parse().mode is None
    for mode in ("peer", "client", "router"):
        assert parse("--mode", mode).mode == mode


def test_a_bad_mode_is_rejected_by_argparse(capsys):
    with pytest.raises(SystemExit) as exc:
        parse("--mode", "broker")
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--mode" in err and "invalid choice: 'broker'" in err


def test_a_bad_mode_is_rejected_by_the_functions_too():
    with pytest.raises(ZenohConfigError, match="not one of peer, client, router"):
        config_dict(mode="broker")
    with pytest.raises(ZenohConfigError, match="not one of"):
        make_config(mode="broker")


def test_default_is_the_peer_on_loopback_as_before():
    cfg = cfa(parse())
    assert get(cfg, "mode") == "peer"
    assert get(cfg, "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert get(cfg, "listen/endpoints") == [EPHEMERAL_ENDPOINT]
    assert get(cfg, "scouting/multicast/enabled") is False
    hub = cfa(parse(hub=True), hub=True)
    assert get(hub, "mode") == "peer"
    assert get(hub, "connect/endpoints") == []
    assert get(hub, "listen/endpoints") == [DEFAULT_ENDPOINT]


def test_a_client_listens_nowhere_and_waits_for_its_router():
    d = config_dict(connect=["tls/10.0.0.1:7447"], mode="client")
    assert d["listen"]["endpoints"] == []
    assert d["connect"]["timeout_ms"] == CLIENT_CONNECT_TIMEOUT_MS
    assert d["scouting"]["multicast"]["enabled"] is False
    cfg = cfa(parse("--mode", "client", "--connect", "tls/10.0.0.1:7447"))
    assert get(cfg, "mode") == "client"
    assert get(cfg, "connect/endpoints") == ["tls/10.0.0.1:7447"]
    assert get(cfg, "listen/endpoints") == []
    assert get(cfg, "connect/timeout_ms") == CLIENT_CONNECT_TIMEOUT_MS
    # without --connect a client goes to the default endpoint, like a peer
    assert get(cfa(parse("--mode", "client")), "connect/endpoints") == [DEFAULT_ENDPOINT]
    # told to listen, it does
    told = cfa(parse("--mode", "client", "--listen", "tls/10.0.0.2:7000"))
    assert get(told, "listen/endpoints") == ["tls/10.0.0.2:7000"]
    assert "timeout_ms" not in config_dict(mode="peer")["connect"]


def test_a_client_hub_needs_an_endpoint():
    with pytest.raises(ZenohConfigError, match="needs an endpoint"):
        cfa(parse("--mode", "client", hub=True), hub=True)
    cfg = cfa(parse("--mode", "client", "--connect", "tls/10.0.0.1:7447", hub=True),
                           hub=True)  # fmt: skip
    assert get(cfg, "listen/endpoints") == []


def test_a_router_hub_listens_where_the_peer_hub_does():
    cfg = cfa(parse("--mode", "router", hub=True), hub=True)
    assert get(cfg, "mode") == "router"
    assert get(cfg, "listen/endpoints") == [DEFAULT_ENDPOINT]
    assert get(cfg, "connect/endpoints") == []
    assert get(cfg, "scouting/multicast/enabled") is False
    two = cfa(parse("--mode", "router", "--listen", "tls/127.0.0.1:7447",
                                 "--listen", "tls/10.0.0.1:7447", hub=True), hub=True)  # fmt: skip
    assert get(two, "listen/endpoints") == ["tls/127.0.0.1:7447", "tls/10.0.0.1:7447"]


def test_the_flag_overrides_the_files_mode_only_when_given(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "client", connect: { endpoints: ["tls/10.0.0.1:7447"] },'
        " scouting: { multicast: { enabled: true } } }"
    )
    cfg = cfa(parse("--zenoh-config", str(f)))
    assert get(cfg, "mode") == "client"  # the file's
    assert get(cfg, "connect/endpoints") == ["tls/10.0.0.1:7447"]
    assert get(cfg, "connect/timeout_ms") == CLIENT_CONNECT_TIMEOUT_MS  # file gave none
    assert get(cfg, "scouting/multicast/enabled") is False
    cfg = cfa(parse("--zenoh-config", str(f), "--mode", "router"))
    assert get(cfg, "mode") == "router"
    assert get(cfg, "connect/endpoints") == ["tls/10.0.0.1:7447"]  # the rest is the file's
    assert get(cfg, "scouting/multicast/enabled") is False
    own = tmp_path / "own.json5"
    own.write_text('{ connect: { endpoints: ["tls/10.0.0.1:7447"], timeout_ms: 500 } }')
    cfg = cfa(parse("--zenoh-config", str(own), "--mode", "client"))
    assert get(cfg, "mode") == "client"
    assert get(cfg, "connect/timeout_ms") == 500  # the file's own wait is kept
    plain = tmp_path / "plain.json5"
    plain.write_text("{ }")
    assert get(make_config(plain), "mode") is None  # Zenoh's default: a peer


def role(name: str) -> MeshAuth:
    return MeshAuth(default_key(), name, (1, 2))


def test_clients_talk_through_a_router_and_a_late_router_is_waited_for():
    import zenoh

    ep = f"tls/127.0.0.1:{free_port()}"
    routers: list = []
    up = threading.Timer(0.3, lambda: routers.append(zenoh.open(make_config(
        connect=[], listen=[ep], mode="router", auth=role("router")))))  # fmt: skip
    up.start()
    t0 = time.monotonic()
    a = zenoh.open(make_config(connect=[ep], mode="client", auth=role("launcher")))  # first
    waited = time.monotonic() - t0
    b = zenoh.open(make_config(connect=[ep], mode="client", auth=role("observer")))
    try:
        assert waited >= 0.3
        got: list[bytes] = []
        b.declare_subscriber("asr/test/**", lambda s: got.append(s.payload.to_bytes()))
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:
            a.put("asr/test/x", b"through the router")
            time.sleep(0.05)
        assert got and got[0] == b"through the router"
        assert list(a.info.peers_zid()) == []  # no link between the clients themselves
    finally:
        b.close()
        a.close()
        up.join()
        for r in routers:
            r.close()


def test_the_authenticated_mesh_takes_only_tls_endpoints():
    with pytest.raises(ZenohConfigError, match=r"'tcp/127.0.0.1:7447': the mesh is authenticated"
                       r" \(mutual TLS\), so it is tls/127.0.0.1:7447"):  # fmt: skip
        cfa(parse("--connect", "tcp/127.0.0.1:7447"))


def test_a_files_zenoh_default_listen_becomes_ours(tmp_path):
    # Zenoh's own default is TCP on every address, per mode: not for this mesh
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer" }')
    cfg = cfa(parse("--zenoh-config", str(f)))
    assert get(cfg, "listen/endpoints") == [EPHEMERAL_ENDPOINT]
    assert get(cfg, "transport/link/tls/enable_mtls") is True
    assert get(cfg, "access_control/enabled") is True
