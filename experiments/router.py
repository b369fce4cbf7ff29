"""``rasteirinho router``: a Zenoh router on this host, as a Python session in router mode (no
``zenohd`` binary is packaged for us; a session in router mode routes like one).

Agents on a host connect to their local router as clients; the router connects to the world
(or to the world's host's router) and relays. With ``--access`` (an overlay from
``python -m comms.tls``) it speaks mutual TLS and enforces the ACL by certificate common name on
the links where agents reach it: a client holding agent b's certificate may not publish agent
a's keys, and Zenoh refuses it there, before it reaches the world (docs/multi-host.md says which
process enforces what).
"""

from __future__ import annotations

import signal
import sys
import threading
from dataclasses import dataclass

import zenoh

from comms import session


@dataclass(frozen=True)
class RouterRequest:
    listen: tuple[str, ...]
    connect: tuple[str, ...] = ()
    zenoh_config: str | None = None
    access: str | None = None  # JSON overlay: certificate, key, CA and access_control


def config(req: RouterRequest) -> zenoh.Config:
    conf = session.make_config(
        mode="router", listen=req.listen, connect=req.connect, config_file=req.zenoh_config, access=req.access
    )
    # a router keeps trying its upstream forever (the world may start later, or restart)
    if req.connect:
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
    return conf


def serve(req: RouterRequest) -> int:
    """Route until SIGINT or SIGTERM; 0 then, 1 when Zenoh refuses the configuration."""
    stop = threading.Event()

    def handler(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    try:
        z = session.open_unless(stop, lambda: zenoh.open(config(req)))
    except zenoh.ZError as e:
        why = str(e).split(" at /", 1)[0]
        print(f"rasteirinho router: {why}", file=sys.stderr)
        return 1
    if z is None:
        return 0
    try:
        print(
            f"rasteirinho router: {z.info.zid()} listening on {', '.join(req.listen)}",
            file=sys.stderr,
            flush=True,
        )
        while not stop.wait(0.2):
            pass
    finally:
        z.close()
    return 0
