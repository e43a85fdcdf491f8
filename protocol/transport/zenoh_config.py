"""Zenoh session configuration shared by every process (DESIGN.md §5 and §8).

Multicast scouting is always off, so nothing is ever sent to a multicast group on a real
interface; every session is told the endpoint it connects to. Every process's session is
authenticated (``protocol.transport.mesh_auth``): mutual TLS with its role's certificate,
made from the mission key, and the mission's access-control policy; so its endpoints are
``tls/``. Only a session with no links at all (a test's, in-process) goes without. Three
modes:

- ``peer`` (the default): TCP on loopback. Peers find each other through one well-known
  endpoint (the sim bridge listens on it by default) and Zenoh's gossip over the links
  that exist. Peers do not route for each other, so each also listens on a free loopback
  port and gossip tells the others where: the mesh is complete. One host only.
- ``router``: the session forwards between every session connected to it, so those need
  not reach each other. Across machines the sim bridge runs as the router and listens on
  an address the other hosts can reach.
- ``client``: one link, to the router (or a peer) it connects to; it listens on nothing
  unless told to, since it needs no inbound link. A client waits up to
  ``CLIENT_CONNECT_TIMEOUT_MS`` at start for that link (Zenoh's own default is to fail
  at once), then the open fails.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from typing import Any

from protocol.errors import InputError
from protocol.mission_key import default_key, load_key
from protocol.transport.mesh_auth import MeshAuth, acl, tls_section

DEFAULT_ENDPOINT = "tls/127.0.0.1:7447"
# Peers do not route for each other, so every peer also listens (on a free loopback port
# unless told otherwise) and gossip tells the others where: the mesh is complete.
EPHEMERAL_ENDPOINT = "tls/127.0.0.1:0"
MODES = ("peer", "client", "router")
DEFAULT_MODE = "peer"
# A client started a little before its router still gets in (Zenoh retries the link at
# 1, 2, 4 s); the bound keeps a process that is told to stop from hanging in the open.
CLIENT_CONNECT_TIMEOUT_MS = 10_000


class ZenohConfigError(InputError):
    """A Zenoh config file, endpoint or mode that cannot be used."""


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ZenohConfigError(f"zenoh mode {mode!r} is not one of {', '.join(MODES)}")


def config_dict(
    connect: Sequence[str] = (DEFAULT_ENDPOINT,),
    listen: Sequence[str] = (),
    mode: str = DEFAULT_MODE,
    auth: MeshAuth | None = None,
) -> dict[str, Any]:
    """The project's Zenoh config as a plain dict (also the shape of a json5 file); with
    ``auth``, mutual TLS as that role and the mission's access control."""
    _check_mode(mode)
    for ep in (*connect, *listen):
        if "/" not in ep:
            raise ZenohConfigError(f"zenoh endpoint {ep!r} is not of the form proto/address")
        if auth is not None:
            check_endpoint(ep)
    if mode == "client" and not connect:
        raise ZenohConfigError("a zenoh client needs an endpoint to connect to (--connect)")
    d: dict[str, Any] = {
        "mode": mode,
        "connect": {"endpoints": list(connect)},
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
    }
    if mode == "client":
        d["connect"]["timeout_ms"] = CLIENT_CONNECT_TIMEOUT_MS
    if auth is not None:
        d.update(auth_sections(auth))
    return d


def check_endpoint(ep: str) -> None:
    """ZenohConfigError unless ``ep`` is a TLS endpoint: the mesh takes no other."""
    proto, _, rest = ep.partition("/")
    if proto != "tls":
        raise ZenohConfigError(f"zenoh endpoint {ep!r}: the mesh is authenticated (mutual "
                               f"TLS), so it is tls/{rest.split('#')[0]}")  # fmt: skip


def auth_sections(auth: MeshAuth) -> dict[str, Any]:
    """The config sections that make a session ``auth.role`` on the mission's mesh."""
    return {
        "transport": {"link": {"tls": tls_section(auth.files())}},
        "access_control": acl(auth.roster),
    }


def default_listen(mode: str, *, hub: bool = False) -> list[str]:
    """Where a process listens when not told: a hub (the sim bridge) on DEFAULT_ENDPOINT,
    any other peer or router on a free loopback port, a client nowhere."""
    _check_mode(mode)
    if mode == "client":
        return []
    return [DEFAULT_ENDPOINT if hub else EPHEMERAL_ENDPOINT]


def make_config(
    config_file: str | os.PathLike[str] | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
    mode: str | None = None,
    auth: MeshAuth | None = None,
) -> Any:
    """A ``zenoh.Config``: from a json5 file or from endpoints; multicast scouting off;
    with ``auth``, authenticated as its role (``auth_sections``, over a file's own).

    Endpoints and a mode given here override the file's. Without a file the mode is
    ``peer`` unless given; without endpoints the process connects to DEFAULT_ENDPOINT and
    listens as ``default_listen`` says.
    """
    import zenoh  # imported here so that protocol/ stays importable without a session

    if mode is not None:
        _check_mode(mode)
    if config_file is not None:
        try:
            cfg = zenoh.Config.from_file(os.fspath(config_file))
        except Exception as exc:  # zenoh raises its own ZError for parse problems
            raise ZenohConfigError(f"{config_file}: not a usable Zenoh config ({exc})") from None
        cfg.insert_json5("scouting/multicast/enabled", "false")
        try:
            if mode is not None:
                cfg.insert_json5("mode", json.dumps(mode))
            if connect is not None:
                cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
            if listen is not None:
                cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
        except Exception as exc:
            raise ZenohConfigError(f"{config_file}: zenoh rejected an override: {exc}") from None
        file_mode = json.loads(cfg.get_json("mode"))
        if file_mode == "client" and json.loads(cfg.get_json("connect/timeout_ms")) is None:
            cfg.insert_json5("connect/timeout_ms", str(CLIENT_CONNECT_TIMEOUT_MS))
        if auth is not None:
            listening = json.loads(cfg.get_json("listen/endpoints"))
            if not isinstance(listening, list):  # Zenoh's own, per mode: TCP on every address
                listening = default_listen(file_mode or DEFAULT_MODE)
                cfg.insert_json5("listen/endpoints", json.dumps(listening))
            for ep in (*json.loads(cfg.get_json("connect/endpoints")), *listening):
                check_endpoint(ep)
            sections = auth_sections(auth)
            cfg.insert_json5("transport/link/tls", json.dumps(sections["transport"]["link"]["tls"]))
            cfg.insert_json5("access_control", json.dumps(sections["access_control"]))
        return cfg
    mode = DEFAULT_MODE if mode is None else mode
    d = config_dict(
        connect=(DEFAULT_ENDPOINT,) if connect is None else connect,
        listen=default_listen(mode) if listen is None else listen,
        mode=mode,
        auth=auth,
    )
    try:
        return zenoh.Config.from_json5(json.dumps(d))
    except Exception as exc:
        raise ZenohConfigError(f"zenoh endpoints rejected: {exc}") from None


def add_arguments(parser: Any, *, hub: bool = False) -> None:
    """The Zenoh flags every process takes. A hub (the sim bridge) listens on the default
    endpoint; everyone else connects to it."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--key",
        metavar="FILE",
        help="the mission key (32 bytes or 64 hex "
        "digits): joins the authenticated mesh; default: the public dev key",
    )
    connect_default = "none" if hub else DEFAULT_ENDPOINT
    listen_default = DEFAULT_ENDPOINT if hub else f"{EPHEMERAL_ENDPOINT} (a free port)"
    g.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh json5 config file")
    g.add_argument(
        "--mode",
        choices=MODES,
        help=f"Zenoh mode (default: the file's, else {DEFAULT_MODE}); across machines the "
        "sim is the router and remote processes are clients",
    )
    g.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        help=f"connect to this endpoint, repeatable (default: {connect_default})",
    )
    g.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        help=f"listen on this endpoint, repeatable (default: {listen_default}; none for a client)",
    )


def mode_of(args: Any) -> str:
    """The mode a process started with these flags runs in: ``--mode``, else its config
    file's, else the default."""
    if args.mode is not None:
        return str(args.mode)
    if args.zenoh_config is not None:
        return json.loads(make_config(args.zenoh_config).get_json("mode")) or DEFAULT_MODE
    return DEFAULT_MODE


def mission_key_from_args(args: Any) -> bytes:
    """The ``--key`` file's mission key, or the public development key with a warning."""
    if args.key:
        return load_key(args.key)
    logging.getLogger("asr.mesh").warning(
        "no --key: the public development key; anyone on this host can join the mesh"
    )
    return default_key()


def config_from_args(args: Any, auth: MeshAuth, *, hub: bool = False) -> Any:
    """The ``zenoh.Config`` for parsed ``add_arguments`` flags, joining as ``auth.role``."""
    connect, listen, mode = args.connect, args.listen, args.mode
    if args.zenoh_config is None:
        mode = DEFAULT_MODE if mode is None else mode
        if connect is None:
            connect = [] if hub else [DEFAULT_ENDPOINT]
        if listen is None:
            listen = default_listen(mode, hub=hub)
    return make_config(args.zenoh_config, connect=connect, listen=listen, mode=mode, auth=auth)


def open_session(cfg: Any) -> Any:
    """``zenoh.open``, with Zenoh's own log at errors only (``RUST_LOG`` overrides) and its
    own error (an endpoint taken, a router not reachable) turned into a ZenohConfigError
    that says so."""
    import zenoh

    zenoh.init_log_from_env_or("error")
    try:
        return zenoh.open(cfg)
    except Exception as exc:  # zenoh raises its own ZError
        raise ZenohConfigError(f"cannot open the Zenoh session: {exc}") from None
