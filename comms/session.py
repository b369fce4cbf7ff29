"""Zenoh session setup: explicit endpoints, multicast scouting off, loopback by default.

Topology (a choice, see README "Processes"): the world is a Zenoh *peer* listening on one
endpoint; agents and viewers are *clients* of it, so every peer message is routed through the
world's session. A star has no gossip race: once the world has seen an agent's liveliness token,
it has that agent's subscriptions too, so no early message is lost to a missing route.
"""

from __future__ import annotations

import json
import socket
import warnings
from collections.abc import Sequence
from pathlib import Path

import zenoh

LOOPBACK = "127.0.0.1"


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port that was free a moment ago (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def endpoint(host: str, port: int, proto: str = "tcp") -> str:
    return f"{proto}/{host}:{port}"


def make_config(
    *,
    mode: str,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    multicast: bool = False,
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """A Zenoh config with only what we ask for: no multicast scouting, no default listeners."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        # keep retrying while the world starts up, quickly (the default first retry is 1 s, which
        # is most of a run's start-up); the launcher bounds the wait
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5(
            "connect/retry", '{"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 2}'
        )
    for ep in listen:
        host = ep.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
        if host not in (LOOPBACK, "localhost", "::1"):
            warnings.warn(f"listening on {ep}: reachable from other hosts", stacklevel=2)
    return conf


def open_world_session(listen: str, multicast: bool = False, config_file: str | None = None) -> zenoh.Session:
    return zenoh.open(make_config(mode="peer", listen=[listen], multicast=multicast, config_file=config_file))


def open_client_session(connect: str, config_file: str | None = None) -> zenoh.Session:
    return zenoh.open(make_config(mode="client", connect=[connect], config_file=config_file))
