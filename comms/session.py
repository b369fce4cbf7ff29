"""Zenoh session setup: explicit endpoints, multicast scouting off, loopback by default.

Topology (a choice, see README "Processes"): the world is a Zenoh *peer* listening on one
endpoint; agents and viewers are *clients* of it, so every peer message is routed through the
world's session. A star has no gossip race: once the world has seen an agent's liveliness token,
it has that agent's subscriptions too, so no early message is lost to a missing route.

Failure detection: a process that dies (even by SIGKILL) has its TCP connection closed by the
kernel, and Zenoh withdraws its liveliness tokens at once (measured on loopback: an agent's
crash reaches the world in ~1-10 ms, the world's reaches the agents well under 0.3 s; see
tests/test_faults.py). Zenoh's link lease (``transport/link/tx/lease``, 10 s by default) only
matters for a peer that stops answering without closing its socket (a host that vanishes, a
process stopped longer than the lease): it is then dropped as if it had crashed.

Lock-down (``run --secure``, docs/security.md): :func:`write_credentials` gives each process its
own Zenoh user and password, and the world's session enforces :func:`access_control`, so each
agent may publish only its own ``cmd``, ``stats``, ``net`` and ``telemetry`` keys and subscribe only to what
it needs. Zenoh itself drops anything else, before our code sees it.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import threading
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from comms.keys import TOPICS, Keys

LOOPBACK = "127.0.0.1"
VIEWER_USER = "viewer"


def free_port(host: str = LOOPBACK, udp: bool = False) -> int:
    """A TCP port that was free a moment ago (the OS picks it); with ``udp``, free for UDP too
    (a realtime run's world listens on both, on one port number)."""
    for _ in range(64):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind((host, 0))
            port = int(s.getsockname()[1])
        if not udp:
            return port
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
            try:
                u.bind((host, port))
            except OSError:
                continue
            return port
    raise OSError(f"no port free for both TCP and UDP on {host}")


def endpoint(host: str, port: int, proto: str = "tcp") -> str:
    return f"{proto}/{host}:{port}"


def make_config(
    *,
    mode: str,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    multicast: bool = False,
    config_file: str | Path | None = None,
    access: str | Path | None = None,
    connect_timeout: float | None = None,
) -> zenoh.Config:
    """A Zenoh config with only what we ask for: no multicast scouting, no default listeners, no
    shared memory.

    ``config_file`` is any Zenoh JSON5 config to start from (TLS, say); ``access`` a JSON file
    written by :func:`write_credentials`, laid over it key by key. With ``connect``, opening
    retries until ``connect_timeout`` [s] (None: forever) and then fails."""
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    if access:
        overlay(conf, json.loads(Path(access).read_text()))
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    # No shared-memory transport: our messages are small (a Sense is a few kB), and Zenoh's 16 MB
    # pool is mapped into every process (agents 88 -> 70 MB RSS at N = 30, ticks/s unchanged).
    conf.insert_json5("transport/shared_memory/enabled", "false")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        # keep retrying while the world starts up, quickly (the default first retry is 1 s, which
        # is most of a run's start-up); the launcher bounds the wait
        timeout_ms = -1 if connect_timeout is None else max(1, round(connect_timeout * 1000))
        conf.insert_json5("connect/timeout_ms", json.dumps(timeout_ms))
        conf.insert_json5(
            "connect/retry", '{"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 2}'
        )
    for ep in listen:
        host = ep.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
        if host not in (LOOPBACK, "localhost", "::1"):
            warnings.warn(f"listening on {ep}: reachable from other hosts", stacklevel=2)
    return conf


def overlay(conf: zenoh.Config, tree: Mapping[str, Any], path: str = "") -> None:
    """Insert every leaf of a nested JSON object into ``conf`` (lists are leaves)."""
    for key, value in tree.items():
        where = f"{path}/{key}" if path else key
        if isinstance(value, dict) and value:
            overlay(conf, value, where)
        else:
            conf.insert_json5(where, json.dumps(value))


def open_world_session(
    listen: str | Sequence[str],
    multicast: bool = False,
    config_file: str | None = None,
    access: str | None = None,
) -> zenoh.Session:
    """The world's peer session, listening on one endpoint or several (realtime: TCP and UDP)."""
    endpoints = [listen] if isinstance(listen, str) else list(listen)
    conf = make_config(
        mode="peer", listen=endpoints, multicast=multicast, config_file=config_file, access=access
    )
    return zenoh.open(conf)


def as_udp(endpoint: str) -> str:
    """Where a realtime world takes best-effort traffic, on the same port number:
    ``tcp/host:port`` -> ``udp/host:port``, and ``tls/host:port`` -> ``quic/host:port?rel=0``
    (QUIC datagrams: encrypted, unreliable; Zenoh reports the link ``is_streamed: False``)."""
    proto, sep, rest = endpoint.partition("/")
    rest = rest.split("?", 1)[0].split("#", 1)[0]
    if sep and proto in ("tcp", "udp"):
        return f"udp/{rest}"
    if sep and proto in ("tls", "quic"):
        return f"quic/{rest}?rel=0"
    raise ValueError(f"{endpoint!r}: a realtime run needs a tcp/HOST:PORT or tls/HOST:PORT endpoint")


def links(z: zenoh.Session) -> list[dict[str, Any]]:
    """This session's transport links as Zenoh's admin space reports them (``src``, ``dst``,
    ``reliability``: "Reliable" over TCP, "BestEffort" over UDP): what is really in use."""
    out = []
    for reply in z.get(f"@/{z.info.zid()}/session/transport/unicast/*/link/*", timeout=2.0):
        if reply.ok is not None:
            out.append(json.loads(reply.ok.payload.to_string()))
    return out


def has_subscribers(pub: zenoh.Publisher) -> bool:
    """Whether anyone subscribes to what ``pub`` publishes now: Zenoh's matching status, kept
    by the session from the subscriptions the router tells it of (no round trip; under 1 us).
    eclipse-zenoh 1.x's stub types it as a bool, its runtime returns a ``MatchingStatus``."""
    status: object = pub.matching_status
    return bool(getattr(status, "matching", status))


def open_client_session(
    connect: str, config_file: str | None = None, access: str | None = None, timeout: float | None = None
) -> zenoh.Session:
    """A client of the world at ``connect``; raises ``zenoh.ZError`` after ``timeout`` [s]."""
    conf = make_config(
        mode="client", connect=[connect], config_file=config_file, access=access, connect_timeout=timeout
    )
    return zenoh.open(conf)


def open_unless(stop: threading.Event, opener: Callable[[], zenoh.Session]) -> zenoh.Session | None:
    """``opener()`` in a helper thread, so that a stop (SIGTERM, Ctrl-C) is not held up while
    Zenoh blocks retrying its connection; None when stopped first. Re-raises opener's error."""
    box: list[zenoh.Session] = []
    errors: list[BaseException] = []

    def target() -> None:
        try:
            box.append(opener())
        except Exception as e:  # handed to the caller's thread
            errors.append(e)

    t = threading.Thread(target=target, name="zenoh-open", daemon=True)
    t.start()
    while t.is_alive():
        t.join(0.05)
        if stop.is_set():
            return None
    if errors:
        raise errors[0]
    return box[0]


# --------------------------------------------------------------------------- access control


def agent_user(agent: str) -> str:
    return f"agent-{agent}"


def _allow(rid: str, messages: Sequence[str], flow: str, keys: Sequence[str]) -> dict[str, Any]:
    return {
        "id": rid,
        "messages": list(messages),
        "flows": [flow],
        "permission": "allow",
        "key_exprs": list(keys),
    }


def _subject(sid: str, by: str) -> dict[str, Any]:
    """An ACL subject matched by Zenoh user name (``users``) or certificate common name (``certs``)."""
    if by not in ("users", "certs"):
        raise ValueError(f"access control by {by!r}: expected 'users' or 'certs'")
    return {"id": sid, ("usernames" if by == "users" else "cert_common_names"): [sid]}


ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


def access_control(
    keys: Keys, agents: Sequence[str], by: str = "users", trusted: Sequence[str] = ()
) -> dict[str, Any]:
    """The world's Zenoh ``access_control`` section: deny by default; agent X (user, or
    certificate common name with ``by="certs"``, ``agent-X``) may put only on its own ``cmd``,
    ``stats``, ``net/*`` and ``telemetry`` keys, subscribe only to its ``sense``, the world's ``relay``,
    every peer's ``net`` (realtime) and the run ``state``, query only its ``config``, and
    declare only its own liveliness token; the viewer (user ``viewer``) may only subscribe and
    ask for the static scene (``scene``, or any agent's ``config`` for its map).
    Rules are checked on the world's side of each client's link ("ingress": from the client,
    "egress": to it), so a refused message never reaches the world or any other agent.
    ``trusted`` subjects (certificate common names: the world, a router) may do anything under the
    run's prefix: a router enforces the per-agent rules where its agents connect, and the world
    then trusts the router (docs/multi-host.md)."""
    p = keys.prefix
    declarations = ["declare_subscriber", "declare_queryable", "liveliness_token"]
    rules = [
        # what every client may learn about: who subscribes (so it knows where to send) and the
        # world's liveliness token
        _allow("see-declarations", declarations, "egress", [f"{p}/**"]),
        _allow(
            "watch-world",
            ["declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            [keys.alive("world", "main")],
        ),
        _allow("hear-state", ["declare_subscriber"], "ingress", [keys.state]),
        _allow("get-state", ["put"], "egress", [keys.state]),
        _allow("viewer-subscribe", ["declare_subscriber"], "ingress", [keys.truth, keys.all_telemetry]),
        _allow("viewer-hear", ["put"], "egress", [keys.truth, keys.all_telemetry]),
        _allow("viewer-token", ["liveliness_token"], "ingress", [keys.all_alive("viewer")]),
        _allow("viewer-query", ["query"], "ingress", [f"{p}/scene", f"{p}/config/*"]),
        _allow("viewer-reply", ["reply"], "egress", [f"{p}/scene", f"{p}/config/*"]),
    ]
    subjects: list[dict[str, Any]] = [_subject(VIEWER_USER, by)]
    policies: list[dict[str, Any]] = [
        {
            "id": "viewer",
            "subjects": ["viewer"],
            "rules": [
                "see-declarations",
                "watch-world",
                "hear-state",
                "get-state",
                "viewer-subscribe",
                "viewer-hear",
                "viewer-token",
                "viewer-query",
                "viewer-reply",
            ],
        }
    ]
    for a in agents:
        own = [keys.cmd(a), keys.stats(a), *(keys.net(t, a) for t in TOPICS), keys.telemetry(a)]
        u = agent_user(a)  # also the prefix of its rule, subject and policy ids (all unique)
        rules += [
            _allow(f"{u}-publish", ["put"], "ingress", own),
            _allow(
                f"{u}-subscribe", ["declare_subscriber"], "ingress", [keys.sense(a), keys.relay, keys.all_net]
            ),
            _allow(f"{u}-hear", ["put"], "egress", [keys.sense(a), keys.relay, keys.all_net]),
            _allow(f"{u}-query", ["query"], "ingress", [keys.config(a)]),
            _allow(f"{u}-reply", ["reply"], "egress", [keys.config(a)]),
            _allow(f"{u}-token", ["liveliness_token"], "ingress", [keys.alive("agent", a)]),
        ]
        subjects.append(_subject(u, by))
        mine = [f"{u}-{r}" for r in ("publish", "subscribe", "hear", "query", "reply", "token")]
        policies.append(
            {
                "id": u,
                "subjects": [u],
                "rules": ["see-declarations", "watch-world", "hear-state", "get-state", *mine],
            }
        )
    for t in trusted:
        rid = f"trusted-{t}"
        rules += [
            _allow(f"{rid}-in", ALL_MESSAGES, "ingress", [f"{p}/**"]),
            _allow(f"{rid}-out", ALL_MESSAGES, "egress", [f"{p}/**"]),
        ]
        subjects.append({**_subject(t, by), "id": rid})
        policies.append({"id": rid, "subjects": [rid], "rules": [f"{rid}-in", f"{rid}-out"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


@dataclass(frozen=True)
class Credentials:
    """Files written by :func:`write_credentials` (pass them as ``--access FILE``)."""

    directory: Path
    world: Path  # the user dictionary and the ACL, for the world's session
    agents: dict[str, Path]  # agent id -> its user and password
    viewer: Path


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def write_credentials(directory: Path, run: str, agents: Sequence[str]) -> Credentials:
    """A fresh random password per agent and for the viewer, a user dictionary and the world's
    ACL, in ``directory`` (created private: mode 0700, files 0600)."""
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    users = {agent_user(a): secrets.token_urlsafe(24) for a in agents}
    users[VIEWER_USER] = secrets.token_urlsafe(24)
    dictionary = directory / "users.txt"
    _write_private(dictionary, "".join(f"{u}:{pw}\n" for u, pw in users.items()))

    def client(user: str) -> dict[str, Any]:
        return {"transport": {"auth": {"usrpwd": {"user": user, "password": users[user]}}}}

    world = {
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(dictionary.resolve())}}},
        "access_control": access_control(Keys(run), agents),
    }
    paths = {"world": directory / "world.json", "viewer": directory / "viewer.json"}
    _write_private(paths["world"], json.dumps(world, indent=1))
    _write_private(paths["viewer"], json.dumps(client(VIEWER_USER)))
    agent_paths = {}
    for a in agents:
        agent_paths[a] = directory / f"agent-{a}.json"
        _write_private(agent_paths[a], json.dumps(client(agent_user(a))))
    return Credentials(directory, paths["world"], agent_paths, paths["viewer"])
