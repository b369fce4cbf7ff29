"""Every Zenoh key expression of a run, under its own prefix ``rst/<run>/`` (docs/design.md table).

Concurrent runs on one machine never hear each other because every key starts with the run id.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "rst"
_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,62}$")
TOPICS = ("pose", "obstacle")  # lossy peer topics


def check_name(kind: str, name: str) -> str:
    """Run, agent and mover ids become key chunks: keep them to a safe alphabet."""
    if not _NAME.match(name):
        raise ValueError(f"{kind} id {name!r} must match [a-z0-9][a-z0-9_-]* (at most 63 characters)")
    return name


@dataclass(frozen=True)
class Keys:
    run: str

    def __post_init__(self) -> None:
        check_name("run", self.run)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run}"

    def config(self, agent: str) -> str:
        return f"{self.prefix}/config/{agent}"

    def sense(self, agent: str) -> str:
        return f"{self.prefix}/sense/{agent}"

    def cmd(self, agent: str) -> str:
        return f"{self.prefix}/cmd/{agent}"

    def stats(self, agent: str) -> str:
        return f"{self.prefix}/stats/{agent}"

    def net(self, topic: str, agent: str) -> str:
        return f"{self.prefix}/net/{topic}/{agent}"

    def telemetry(self, agent: str) -> str:
        return f"{self.prefix}/telemetry/{agent}"

    @property
    def truth(self) -> str:
        return f"{self.prefix}/truth"

    @property
    def scene(self) -> str:
        return f"{self.prefix}/scene"

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    @property
    def relay(self) -> str:
        """Lockstep: every agent's peer messages of the tick before, in one sample per tick."""
        return f"{self.prefix}/relay"

    def alive(self, role: str, ident: str) -> str:
        return f"{self.prefix}/alive/{role}/{ident}"

    # wildcards, for subscribers
    @property
    def all_cmd(self) -> str:
        return f"{self.prefix}/cmd/*"

    @property
    def all_stats(self) -> str:
        return f"{self.prefix}/stats/*"

    @property
    def all_net(self) -> str:
        return f"{self.prefix}/net/*/*"

    @property
    def all_telemetry(self) -> str:
        return f"{self.prefix}/telemetry/*"

    def all_alive(self, role: str = "*") -> str:
        return f"{self.prefix}/alive/{role}/*"

    @staticmethod
    def last_chunk(key: str) -> str:
        """The id at the end of a key such as ``rst/r1/cmd/a``."""
        return key.rsplit("/", 1)[-1]

    @staticmethod
    def net_parts(key: str) -> tuple[str, str] | None:
        """``(topic, sender)`` of a ``rst/<run>/net/<topic>/<sender>`` key; None for a key of
        another shape (a relayed key is data: it may be anything)."""
        parts = key.split("/")
        if len(parts) != 5 or parts[0] != ROOT or parts[2] != "net" or not parts[3] or not parts[4]:
            return None
        return parts[3], parts[4]
