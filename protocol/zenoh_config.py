"""Zenoh session configuration shared by every process (DESIGN.md §5 and §8).

Peer mode over TCP on loopback; multicast scouting is always off, so nothing is ever
sent to a multicast group on a real interface. Peers find each other through one
well-known endpoint (the sim bridge listens on it by default) and Zenoh's gossip over
the links that exist. A second host joins by connecting to an endpoint it can reach.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
# Peers do not route for each other, so every process also listens (on a free loopback
# port unless told otherwise) and gossip tells the others where: the mesh is complete.
EPHEMERAL_ENDPOINT = "tcp/127.0.0.1:0"


class ZenohConfigError(ValueError):
    """A Zenoh config file or endpoint that cannot be used."""


def config_dict(
    connect: Sequence[str] = (DEFAULT_ENDPOINT,),
    listen: Sequence[str] = (),
    mode: str = "peer",
) -> dict[str, Any]:
    """The project's Zenoh config as a plain dict (also the shape of a json5 file)."""
    for ep in (*connect, *listen):
        if "/" not in ep:
            raise ZenohConfigError(f"zenoh endpoint {ep!r} is not of the form proto/address")
    return {
        "mode": mode,
        "connect": {"endpoints": list(connect)},
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
    }


def make_config(
    config_file: str | os.PathLike[str] | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
) -> Any:
    """A ``zenoh.Config``: from a json5 file or from endpoints; multicast scouting off.

    Endpoints given here override the file's. Without either, the process connects to
    DEFAULT_ENDPOINT and listens on a free loopback port.
    """
    import zenoh  # imported here so that protocol/ stays importable without a session

    if config_file is not None:
        try:
            cfg = zenoh.Config.from_file(os.fspath(config_file))
        except Exception as exc:  # zenoh raises its own ZError for parse problems
            raise ZenohConfigError(f"{config_file}: not a usable Zenoh config ({exc})") from None
        cfg.insert_json5("scouting/multicast/enabled", "false")
        if connect is not None:
            cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if listen is not None:
            cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
        return cfg
    d = config_dict(
        connect=(DEFAULT_ENDPOINT,) if connect is None else connect,
        listen=(EPHEMERAL_ENDPOINT,) if listen is None else listen,
    )
    try:
        return zenoh.Config.from_json5(json.dumps(d))
    except Exception as exc:
        raise ZenohConfigError(f"zenoh endpoints rejected: {exc}") from None


def add_arguments(parser: Any, *, hub: bool = False) -> None:
    """The Zenoh flags every process takes. A hub (the sim bridge) listens on the default
    endpoint; everyone else connects to it."""
    g = parser.add_argument_group("zenoh")
    connect_default = "none" if hub else DEFAULT_ENDPOINT
    listen_default = DEFAULT_ENDPOINT if hub else f"{EPHEMERAL_ENDPOINT} (a free port)"
    g.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh json5 config file")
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
        help=f"listen on this endpoint, repeatable (default: {listen_default})",
    )


def config_from_args(args: Any, *, hub: bool = False) -> Any:
    """The ``zenoh.Config`` for parsed ``add_arguments`` flags."""
    connect, listen = args.connect, args.listen
    if args.zenoh_config is None:
        connect = connect if connect is not None else ([] if hub else [DEFAULT_ENDPOINT])
        listen = (
            listen if listen is not None else ([DEFAULT_ENDPOINT] if hub else [EPHEMERAL_ENDPOINT])
        )
    return make_config(args.zenoh_config, connect=connect, listen=listen)
