"""How the bridge learns a run's static scene from the world, over Zenoh queries.

Preferred: one ``Scene`` reply on ``rst/<run>/scene`` with every static shape (mapped or not) and
the resolved scenario, asked for as soon as the world is up, so the map is drawn before the first
tick. When that reply is not had (the world is not up yet, or gone a moment after a short run),
each agent's ``Config`` is asked for instead, once frames name the agents: that map holds the
mapped shapes only.
"""

from __future__ import annotations

from collections.abc import Sequence

import zenoh

from comms import messages
from comms.keys import Keys, check_name
from comms.schema import SceneGeometry
from viz import scene as sc
from viz.frames import Frame

QUERY_TIMEOUT = 2.0  # [s] per query


def _reply(z: zenoh.Session, key: str, kind: type) -> object | None:
    for reply in z.get(key, timeout=QUERY_TIMEOUT):
        if reply.ok is None:
            continue
        try:
            return messages.decode(reply.ok.payload.to_bytes(), kind)
        except messages.DecodeError:
            continue
    return None


def full_scene(z: zenoh.Session, keys: Keys) -> sc.Scene | None:
    """The world's ``Scene`` reply, or None when none (or a malformed one) came in time."""
    msg = _reply(z, keys.scene, messages.Scene)
    if not isinstance(msg, messages.Scene):
        return None
    if not isinstance(msg.geometry, dict) or not isinstance(msg.scenario, dict):
        return None
    try:
        return sc.from_scene(SceneGeometry.from_wire(msg.geometry), msg.scenario)
    except (KeyError, TypeError, ValueError, IndexError):  # DecodeError is a ValueError
        return None


def ids_in(frames: Sequence[Frame]) -> tuple[list[str], bool]:
    """Agent ids the frames name, and whether they come from a truth (which names them all, in
    the world's, i.e. the scenario's, order); else the telemetry senders, sorted."""
    ids: set[str] = set()
    for f in frames:
        try:
            m = messages.decode(f.payload)
        except messages.DecodeError:
            continue
        if isinstance(m, messages.Truth):
            return list(m.poses), True
        if isinstance(m, messages.Telemetry):
            ids.add(m.agent)
    return sorted(ids), False


def _valid(agent: object) -> bool:
    if not isinstance(agent, str):
        return False
    try:
        check_name("agent", agent)
    except ValueError:
        return False
    return True


def fetch_configs(
    z: zenoh.Session, keys: Keys, ids: Sequence[str], known: dict[str, messages.Config]
) -> dict[str, messages.Config]:
    """``known`` plus the configuration of each of ``ids`` and, transitively, of their peers."""
    todo = [a for a in ids if _valid(a) and a not in known]
    out = dict(known)
    while todo:
        aid = todo.pop(0)
        msg = _reply(z, keys.config(aid), messages.Config)
        if isinstance(msg, messages.Config) and isinstance(msg.agent, dict) and isinstance(msg.map, dict):
            out[aid] = msg
            todo += [p for p in msg.agent.get("peers", ()) if _valid(p) and p not in out and p not in todo]
    return out


def scene_of(configs: dict[str, messages.Config], order: Sequence[str]) -> sc.Scene | None:
    """The scene from the configurations, agents in ``order`` (then any others, sorted)."""
    ids = [a for a in order if a in configs] + sorted(a for a in configs if a not in order)
    if not ids:
        return None
    return sc.from_configs([(configs[a].agent, configs[a].map) for a in ids])
